"""
LTI trajectory-tracking control of a differential-drive mobile robot.

The ROS-free core (kinematic model, feedback features, trajectories, rollout, adjoint
gradients, gain synthesis, the controller and the simulated plant) lives in the
modules of this package; :mod:`ddmr_lti_controller.ros` holds the ROS 2 nodes and
:mod:`ddmr_lti_controller.tools` the command-line tools. Nothing outside ``ros`` (and
the tools that start nodes) imports rclpy.

The public Python API is what ``__all__`` lists, importable from the package itself::

    from ddmr_lti_controller import load_scenario, synthesize, Gains, ControllerCore

Each name is loaded on first use (PEP 562), so that importing a runtime module of the
package (a node) never loads the offline synthesis through this file.
"""
import importlib as _importlib
from importlib import metadata as _metadata

try:
    #: The package version, from the installed metadata (setup.py reads package.xml).
    __version__ = _metadata.version("ddmr_lti_controller")
except _metadata.PackageNotFoundError:  # pragma: no cover - running from an uninstalled tree
    __version__ = "unknown"


#: Public name -> the module that defines it.
_EXPORTS = {
    "Scenario": "scenario", "ScenarioError": "scenario", "load_scenario": "scenario",
    "loads_scenario": "scenario",
    "synthesize": "synthesis", "run_synthesis": "synthesis",
    "SynthesisResult": "synthesis_result", "SynthesisError": "synthesis_result",
    "Gains": "gains", "GainsFileError": "gains", "load_gains": "gains", "write_gains": "gains",
    "ControllerCore": "controller",
    "RobotParams": "model", "Features": "features", "Problem": "rollout", "metrics": "rollout",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name):
    """Load a public name from its module on first use (module docstring)."""
    if name in _EXPORTS:
        value = getattr(_importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
