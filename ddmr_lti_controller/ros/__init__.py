"""
ROS 2 plumbing: the nodes and what they share.

Everything in here converts messages and parameters to the numbers the ROS-free core
takes (:mod:`ddmr_lti_controller.controller`, :mod:`ddmr_sim.simulator`,
:mod:`ddmr_lti_controller.synthesis`); no rule of the robot, the law or the plant is
written here.
"""
