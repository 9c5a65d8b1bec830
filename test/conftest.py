"""
Shared pytest set-up: DDS stays on this machine (the paths are pytest's ``pythonpath``).

The environment is fixed at import time, before any test imports rclpy, so that a plain
``pytest`` run (without ``make``) cannot talk to other hosts. ROS fixtures live in
``test/ros/conftest.py``; ``test/core`` never imports rclpy.
"""
from ddmr_lti_controller.ros.environment import configure_environment

configure_environment(force_localhost=True)
