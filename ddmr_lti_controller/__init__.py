"""
LTI trajectory-tracking control of a differential-drive mobile robot.

The ROS-free core (kinematic model, feedback features, trajectories, rollout, adjoint
gradients, gain synthesis, the controller and the simulated plant) lives in the
modules of this package; :mod:`ddmr_lti_controller.ros` holds the ROS 2 nodes and
:mod:`ddmr_lti_controller.tools` the command-line tools. Nothing outside ``ros`` (and
the tools that start nodes) imports rclpy.
"""
from importlib import metadata as _metadata

try:
    #: The package version, from the installed metadata (setup.py reads package.xml).
    __version__ = _metadata.version("ddmr_lti_controller")
except _metadata.PackageNotFoundError:  # pragma: no cover - running from an uninstalled tree
    __version__ = "unknown"
