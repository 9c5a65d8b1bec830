"""LTI trajectory-tracking control of a differential-drive mobile robot.

The ROS-free core (kinematic model, feedback features, trajectories, rollout,
adjoint gradients and gain synthesis) lives in the submodules of this package;
the ROS 2 nodes import it but nothing here imports rclpy.
"""

__version__ = "0.1.0"
