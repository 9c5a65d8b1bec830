"""
Kinematic e-puck simulator (ROS 2 node ``epuck_sim``).

It is built on :mod:`ddmr_lti_controller.model`.
"""
