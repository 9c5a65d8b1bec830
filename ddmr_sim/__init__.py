"""Kinematic e-puck simulator (ROS 2 node ``epuck_sim``) built on :mod:`ddmr_lti_controller.model`."""
