"""
The ``lti_controller``'s start: its parameters declared and its core built.

The gains file is read first: its K, features, observed, saturation, period and
feed-forward are declared as the parameters' values and fixed (an override of them is
ignored). Its robot (``wheel_radius``, ``wheel_base``, ``max_wheel_speed``) is the one K
was synthesised for: a parameter that gives this controller another value refuses the
start, naming both. Then the reference (``scenario_file``) and the
:class:`~ddmr_lti_controller.controller.ControllerCore`. Every failure is an
:class:`rclpy.exceptions.InvalidParameterValueException` naming the parameter, so that
the node does not start (exit code 2 from its executable).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

from rclpy.exceptions import InvalidParameterValueException

from .params import CONTROLLER
from .. import model
from ..controller import ControllerCore, SettingError
from ..features import Features
from ..gains import GainsFileError, load_gains
from ..reference import ScenarioReference
from ..resources import ResourceError, resolve_confined


@dataclass
class Setup:
    """What :func:`configure` built: the core, the scenario (or None), the parameters."""

    core: ControllerCore
    scenario: Optional[object]
    source: str  # where K came from, for the log
    values: dict


def configure(node, features_declared: Callable[[Features], None]) -> Setup:
    """Declare the controller's parameters on ``node`` and build its core (module doc)."""
    CONTROLLER.declare(node, ["gains_file"])
    path = str(node.get_parameter("gains_file").value)
    from_file = {}
    if path:
        try:
            from_file = load_gains(resolve_confined(path, "gains_file"),
                                   node.get_name()).parameters()
        except (GainsFileError, ResourceError) as exc:
            raise InvalidParameterValueException("gains_file", path,
                                                 f"gains_file {exc}") from None
    CONTROLLER.declare(node, ["features", "observed"], from_file, fixed=from_file)
    features = Features(node.get_parameter("features").value,
                        list(node.get_parameter("observed").value))
    features_declared(features)
    robot = {name: from_file[name] for name in model.ROBOT_RANGES if name in from_file}
    CONTROLLER.declare(node, values=from_file, fixed=set(from_file) - set(robot))
    for name, synthesised in robot.items():  # a robot is what it is: no silent override
        running = node.get_parameter(name).value
        if running != synthesised:
            raise InvalidParameterValueException(
                name, running, f"{name}: the gains file {path} holds a K synthesised for "
                f"{name} = {synthesised!r}, but this controller is given {name} = {running!r}: "
                f"synthesise K for this robot (the scenario's robot.{name}), or drop {name} "
                "from the controller's parameters to take the file's")
    p = CONTROLLER.values(node)
    if p["feedforward"] == "auto":
        p["feedforward"] = features.default_feedforward
    scenario, reference = None, None
    if p["scenario_file"]:
        from ..scenario import ScenarioError, load_scenario
        try:
            scenario = load_scenario(resolve_confined(p["scenario_file"], "scenario_file"))
        except (ScenarioError, ResourceError) as exc:
            raise InvalidParameterValueException("scenario_file", p["scenario_file"],
                                                 f"scenario_file {exc}") from None
        reference = ScenarioReference.from_scenario(scenario)
    try:
        core = ControllerCore.from_settings(p, features, reference,
                                            reference_topic=bool(p["reference_topic"]))
    except SettingError as exc:
        raise InvalidParameterValueException(exc.name, p[exc.name], str(exc)) from None
    return Setup(core, scenario, f"gains_file {path}" if path else "parameter gain_matrix", p)
