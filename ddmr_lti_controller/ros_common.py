"""ROS 2 plumbing shared by the three nodes: parameter tables, QoS, ``main()``.

Each node describes its parameters in one table of :class:`ParamSpec`; this
module declares them with descriptors (description, range, read-only) and
validates every value, at start and at runtime, with the spec's checker. A
checker returns ``None`` for an acceptable value, else the reason (a phrase
that follows the parameter name: ``"rate must be a finite number > 0, got -1.0"``).
"""
from __future__ import annotations

import math
import sys
from typing import Callable, NamedTuple, Optional

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


class ParamSpec(NamedTuple):
    """One declared parameter: default, description, read-only flag, extra descriptor
    fields (``floating_point_range``, ``integer_range``, ``additional_constraints``)
    and the checker used at start and at runtime."""

    default: object
    description: str
    read_only: bool = False
    extra: dict = {}
    check: Callable[[object], Optional[str]] = lambda value: None


def float_range(low: float, high: float) -> dict:
    """Descriptor field of a closed floating-point range [low, high]."""
    return {"floating_point_range": [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]}


def int_range(low: int, high: int) -> dict:
    """Descriptor field of a closed integer range [low, high]."""
    return {"integer_range": [IntegerRange(from_value=int(low), to_value=int(high), step=1)]}


def constraints(text: str) -> dict:
    """Descriptor field stating a constraint rclpy cannot check itself (arrays, choices)."""
    return {"additional_constraints": text}


def reliable_qos(depth: int = 10) -> QoSProfile:
    """Reliable, volatile, keep-last: commands and odometry (a best-effort publisher
    cannot reach a reliable subscriber)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def latched_qos() -> QoSProfile:
    """Reliable, transient local, depth 1: a message published once for late joiners."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


# --------------------------------------------------------------------------- checkers

def check_positive(value) -> Optional[str]:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value <= 0:
        return f"must be a finite number > 0, got {value!r}"
    return None


def check_nonnegative(value) -> Optional[str]:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value < 0:
        return f"must be a finite number >= 0, got {value!r}"
    return None


def check_frame(value) -> Optional[str]:
    if not value.strip() or any(c.isspace() for c in value):
        return f"must be a non-empty name without whitespace, got {value!r}"
    return None


def choice(options) -> Callable[[object], Optional[str]]:
    options = tuple(options)

    def check(value) -> Optional[str]:
        if value not in options:
            return f"must be one of {list(options)}, got {value!r}"
        return None
    return check


def choice_field(options) -> dict:
    return constraints("one of: " + ", ".join(options))


def robot_parameters() -> dict:
    """The robot's parameters, named and ranged alike in every node and in the gains file."""
    from .model import SATURATION_MODES
    return {
        "wheel_radius": ParamSpec(0.0205, "Wheel radius r [m].", True, float_range(1e-4, 1.0), check_positive),
        "wheel_base": ParamSpec(0.052, "Distance l between the two wheels [m].", True,
                                float_range(1e-4, 10.0), check_positive),
        "max_wheel_speed": ParamSpec(7.0, "Wheel speed limit u_max [rad/s]: abs(u_R), abs(u_L) <= u_max.",
                                     False, float_range(1e-3, 1e4), check_positive),
        "saturation": ParamSpec("clip", "Wheel saturation: 'clip' each wheel, or 'scale' both "
                                "(keeps the curvature).", False, choice_field(SATURATION_MODES),
                                choice(SATURATION_MODES)),
    }


# --------------------------------------------------------------------------- declaration

def declare_all(node, table: dict) -> None:
    """Declare every parameter of ``table``; on an invalid value destroy the node and re-raise."""
    try:
        for name, spec in table.items():
            declare(node, name, spec)
    except Exception:
        node.destroy_node()
        raise


def declare(node, name: str, spec: ParamSpec, value=None, ignore_override: bool = False) -> None:
    """Declare ``name`` on ``node`` with the spec's descriptor (``value`` replaces the default).

    A spec whose default is a :class:`rclpy.parameter.Parameter.Type` declares a statically
    typed parameter that is not set unless an override (``-p``, ``--params-file``) sets it.
    """
    node.declare_parameter(name, spec.default if value is None else value,
                           ParameterDescriptor(description=spec.description, read_only=spec.read_only,
                                               **spec.extra),
                           ignore_override=ignore_override)


def validate(table: dict, params, special: Optional[Callable] = None) -> SetParametersResult:
    """The on-set-parameters verdict for ``params`` against ``table``.

    ``special(param)`` may handle a parameter itself and return a reason (or ``""``
    for accepted); returning ``None`` falls back to the table's checker.
    """
    for param in params:
        if special is not None:
            verdict = special(param)
            if verdict:
                return SetParametersResult(successful=False, reason=verdict)
            if verdict is not None:
                continue
        spec = table.get(param.name)
        if spec is None:
            continue
        reason = spec.check(param.value)
        if reason is not None:
            return SetParametersResult(successful=False, reason=f"{param.name} {reason}")
    return SetParametersResult(successful=True)


def run_node(name: str, make_node: Callable, args=None,
             make_executor: Optional[Callable] = None) -> int:
    """Body of every node's ``main()``: init, spin, and always destroy and shut down.

    ``make_executor()`` builds the executor (default: a SingleThreadedExecutor) *after*
    ``rclpy.init``: an executor binds to the default context when it is created, so one
    made before ``init`` cannot spin.

    Returns the process exit code: 0, or 2 when a parameter is invalid (the message,
    which names the parameter, goes to stderr).
    """
    rclpy.init(args=args)
    node = None
    executor = None
    code = 0
    try:
        executor = (make_executor or SingleThreadedExecutor)()
        node = make_node()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterException as exc:
        print(f"{name}: invalid parameter: {exc}", file=sys.stderr)
        code = 2
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
