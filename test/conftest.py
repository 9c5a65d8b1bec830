"""
Shared pytest set-up: DDS stays on this machine, and the project's paths.

The environment is fixed at import time, before any test imports rclpy, so that a plain
``pytest`` run (without ``make``) cannot talk to other hosts. ROS fixtures live in
``test/ros/conftest.py``; ``test/core`` never imports rclpy.
"""
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))  # the package itself, also without an install
sys.path.insert(0, HERE)                   # helpers.py

from ddmr_lti_controller.ros.environment import configure_environment  # noqa: E402

configure_environment(force_localhost=True)
