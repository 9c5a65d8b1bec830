"""
The parameters of the three nodes, each declared once: descriptor, validation, README table.

Every parameter is one :class:`Param`: its default, description, read-only flag and
rules (a numeric range, a set of choices, an array length, an extra check). From
that one definition come

* the :class:`rcl_interfaces.msg.ParameterDescriptor` the node declares it with (the
  range as ``floating_point_range``/``integer_range``, choices and array rules as
  ``additional_constraints``, the read-only flag);
* the check that the node's on-set callback runs at start and at runtime (a rejected
  value keeps the old one, the reason names the parameter);
* the row of the node's table in the README, which ``test_params_tables.py`` compares
  with this file (``python -m ddmr_lti_controller.ros.params --write README.md``
  regenerates them).
"""
from __future__ import annotations

import argparse
import re
import sys
from dataclasses import dataclass
from typing import Callable, Optional

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.parameter import Parameter

from ..controller import CONTROL_LAWS, DEFAULT_KANAYAMA_GAINS
from ..features import FEATURE_KINDS, POSE_COMPONENTS, check_observed
from ..feedforward import FEEDFORWARD_MODES
from ..model import ROBOT_RANGES, SATURATION_MODES, RobotParams
from ..scenario import METHODS
from ..validation import number_problem

#: README markers around each node's table.
BEGIN, END = "<!-- parameters:{node} -->", "<!-- /parameters -->"


#: Longest frame id or node name [characters].
MAX_NAME_LENGTH = 128
#: The characters of a frame id (tf2 and REP 105 names: letters, digits, ``_ / . -``).
_FRAME_RE = re.compile(r"[A-Za-z0-9_./-]+")
#: The characters of a node name as ``controller_nodes`` takes it (ROS names, ``~``).
_NODE_RE = re.compile(r"[A-Za-z0-9_/~]+")


def _name_problem(value, pattern, what: str) -> Optional[str]:
    text = str(value)
    if len(text) > MAX_NAME_LENGTH:
        return f"must be at most {MAX_NAME_LENGTH} characters, got {len(text)}"
    if not pattern.fullmatch(text):
        return f"must be a non-empty {what}, got {text[:40]!r}"
    return None


def frame_name(value) -> Optional[str]:
    """Frame ids: 1 to :data:`MAX_NAME_LENGTH` characters of ``A-Z a-z 0-9 _ / . -``."""
    return _name_problem(value, _FRAME_RE, "frame id of letters, digits and _ / . -")


def node_name(value) -> Optional[str]:
    """Node names: 1 to :data:`MAX_NAME_LENGTH` characters of ``A-Z a-z 0-9 _ / ~``."""
    return _name_problem(value, _NODE_RE, "node name of letters, digits and _ / ~")


def path_value(value) -> Optional[str]:
    """Return a file path parameter: no NUL or newline (empty means: not set)."""
    if any(c in str(value) for c in "\0\n"):
        return f"must be a file path, got {value!r}"
    return None


def observed_components(value) -> Optional[str]:
    """``observed``: the rule of :func:`features.check_observed`."""
    try:
        check_observed(list(value))
    except ValueError as exc:
        return str(exc)  # starts with "observed": used as the whole reason
    return None


#: Most controllers one synthesis node notifies.
MAX_CONTROLLER_NODES = 64


def node_names(value) -> Optional[str]:
    """Return a non-empty list of node names."""
    names = list(value)
    if not names:
        return "must name at least one node"
    if len(names) > MAX_CONTROLLER_NODES:
        return f"must name at most {MAX_CONTROLLER_NODES} nodes, got {len(names)}"
    for name in names:
        reason = node_name(name)
        if reason is not None:
            return f"entry {name!r} {reason}"
    return None


@dataclass(frozen=True)
class Param:
    """
    One parameter of a node.

    Attributes
    ----------
    name : str
    default : object
        The default value, or a :class:`rclpy.parameter.Parameter.Type`: then the
        parameter is declared with that type and is not set unless an override sets it.
    description : str
    read_only : bool
        Cannot change while the node runs.
    range : tuple (low, high) or None
        Closed range of a number, or of every element of a number array.
    choices : tuple of str or None
        The allowed strings.
    length : int or None
        Exact length of an array.
    check : callable or None
        Extra rule, ``check(value) -> reason or None``.
    constraint : str or None
        Words for a rule the fields above do not express (shown in the descriptor and README).
    ceiling : bool
        A limit that protects the robot: at runtime it may be lowered, never raised above
        the value the node started with.

    """

    name: str
    default: object
    description: str
    read_only: bool = False
    range: Optional[tuple] = None
    choices: Optional[tuple] = None
    length: Optional[int] = None
    check: Optional[Callable] = None
    constraint: Optional[str] = None
    ceiling: bool = False

    @property
    def is_array(self) -> bool:
        return isinstance(self.default, (list, tuple)) or self.default in (
            Parameter.Type.DOUBLE_ARRAY, Parameter.Type.STRING_ARRAY,
            Parameter.Type.INTEGER_ARRAY)

    @property
    def is_integer(self) -> bool:
        return isinstance(self.default, int) and not isinstance(self.default, bool)

    def rules(self) -> str:
        """Return the rules in words (README column, ``additional_constraints``)."""
        parts = []
        if self.choices:
            parts.append("one of: " + ", ".join(self.choices))
        if self.range is not None:
            low, high = self.range
            span = f"[{low:g}, {high:g}]" if not self.is_integer else f"[{low}, {high}]"
            parts.append(("every entry in " if self.is_array else "") + span)
        if self.length is not None:
            parts.append(f"exactly {self.length} numbers")
        if self.constraint:
            parts.append(self.constraint)
        if self.ceiling:
            parts.append("at runtime at most its value at start")
        return "; ".join(parts)

    def descriptor(self) -> ParameterDescriptor:
        desc = ParameterDescriptor(description=self.description, read_only=self.read_only)
        if self.range is not None and not self.is_array:
            low, high = self.range
            if self.is_integer:
                desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                   step=1)]
            else:
                desc.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                                to_value=float(high), step=0.0)]
        text = self.rules()
        if text and (self.is_array or self.choices or self.constraint or self.ceiling):
            desc.additional_constraints = text
        return desc

    def problem(self, value) -> Optional[str]:
        """Why ``value`` is not acceptable (a phrase after the name), or None."""
        if value is None:
            return None  # not set (only allowed where the default is a type)
        if self.choices is not None and value not in self.choices:
            return f"must be one of {list(self.choices)}, got {value!r}"
        if self.is_array and not isinstance(value, str):
            values = list(value)
            if self.length is not None and len(values) != self.length:
                return f"must have exactly {self.length} values, got {len(values)}: {values}"
            if self.range is not None:
                for i, v in enumerate(values):
                    reason = number_problem(v, low=self.range[0], high=self.range[1])
                    if reason is not None:
                        return f"[{i}] {reason}"
        elif self.range is not None:
            reason = number_problem(value, low=self.range[0], high=self.range[1],
                                    integer=self.is_integer)
            if reason is not None:
                return reason
        return self.check(value) if self.check is not None else None

    def default_text(self) -> str:
        if isinstance(self.default, Parameter.Type):
            return "(not set)"
        return f"`{self.default!r}`"


class ParamTable:
    """The parameters of one node, in declaration order."""

    def __init__(self, node: str, params: list):
        self.node = node
        self.params = {p.name: p for p in params}

    def __getitem__(self, name: str) -> Param:
        return self.params[name]

    def __iter__(self):
        return iter(self.params.values())

    def declare(self, node, names=None, values: Optional[dict] = None, fixed=()) -> None:
        """
        Declare ``names`` (default: all not yet declared) on ``node``.

        ``values`` replace defaults; a name in ``fixed`` takes its value from ``values``
        even over a ``-p``/``--params-file`` override (e.g. a gains file's K).
        """
        values = values or {}
        for name in (names if names is not None else list(self.params)):
            if node.has_parameter(name):
                continue
            p = self.params[name]
            node.declare_parameter(name, values.get(name, p.default), p.descriptor(),
                                   ignore_override=name in fixed)

    def validate(self, params, special: Optional[Callable] = None,
                 start: Optional[dict] = None) -> SetParametersResult:
        """
        Return the on-set-parameters verdict for ``params`` (rclpy Parameter objects).

        ``special(param)`` may judge a parameter itself: a reason rejects it, ``""``
        accepts it, None leaves it to the table's rules. ``start`` holds the values at
        start of the :attr:`Param.ceiling` limits (empty while the node declares them).
        """
        for param in params:
            verdict = special(param) if special is not None else None
            if verdict is None and param.name in self.params:
                rule = self.params[param.name]
                reason = rule.problem(param.value)
                if reason is None and rule.ceiling and start and param.name in start \
                        and param.value > start[param.name]:
                    reason = (f"may be lowered at runtime, not raised above its value at start "
                              f"({start[param.name]}), got {param.value!r}")
                verdict = None if reason is None else (
                    reason if reason.startswith(param.name) else f"{param.name} {reason}")
            if verdict:
                return SetParametersResult(successful=False, reason=verdict)
        return SetParametersResult(successful=True)

    def values(self, node) -> dict:
        """Name -> current value of every declared parameter of the table (None: not set)."""
        out = {}
        for name in self.params:
            p = node.get_parameter_or(name, None)
            out[name] = None if p is None else p.value
        return out

    def markdown(self) -> str:
        """Return the README table of this node."""
        rows = ["| parameter | default | rules | read-only | description |",
                "|---|---|---|---|---|"]
        for p in self:
            rows.append(f"| `{p.name}` | {p.default_text()} | {p.rules()} | "
                        f"{'yes' if p.read_only else ''} | {p.description} |")
        return "\n".join(rows)


# ======================================================================================
# the tables
# ======================================================================================

_ROBOT = RobotParams()  # the defaults of every robot parameter


def _robot() -> list:
    return [
        Param("wheel_radius", _ROBOT.wheel_radius, "Wheel radius r [m].", True,
              range=ROBOT_RANGES["wheel_radius"]),
        Param("wheel_base", _ROBOT.wheel_base, "Distance l between the two wheels [m].", True,
              range=ROBOT_RANGES["wheel_base"]),
        Param("max_wheel_speed", _ROBOT.max_wheel_speed, "Wheel speed limit u_max [rad/s]: "
              "abs(u_R), abs(u_L) <= u_max; the robot's own limit, so a runtime change may only "
              "lower it.", range=ROBOT_RANGES["max_wheel_speed"], ceiling=True),
        Param("saturation", "clip", "Wheel saturation: 'clip' each wheel, or 'scale' both "
              "(keeps the curvature).", choices=SATURATION_MODES),
    ]


SIMULATOR = ParamTable("epuck_sim", _robot() + [
    Param("initial_pose", [-1.5, 0.0, 0.0], "Initial and reset pose [x m, y m, theta rad] in "
          "the odom frame (a runtime change takes effect at the next reset).", length=3,
          range=(-1e9, 1e9)),
    Param("rate", 50.0, "Real-time tick rate [Hz] (one odometry message per tick).", True,
          range=(0.1, 1000.0)),
    Param("max_time_step", 0.1, "Real time: longest time [s] integrated at one tick; each tick "
          "integrates the time elapsed since the previous one, up to this (a later tick is "
          "reported).", True, range=(1e-3, 10.0)),
    Param("control_period", 0.4, "Step duration h [s] per received command in lockstep mode.",
          True, range=(1e-3, 100.0)),
    Param("lockstep", False, "If true, advance exactly one control_period per command "
          "(simulated time, published on /clock).", True),
    Param("odom_noise", [0.0, 0.0], "Std. dev. of Gaussian noise on the published pose "
          "[sigma_position m, sigma_heading rad]; the true state is noise-free.", length=2,
          range=(0.0, 1e3)),
    Param("seed", 0, "Seed of the odometry noise generator (re-applied on reset).", True,
          range=(0, 2**31 - 1)),
    Param("wheel_radius_scale", [1.0, 1.0], "Plant mismatch: the simulated right and left "
          "wheels have radii [s_R r, s_L r]; commands are still converted with the nominal r "
          "(as a motor driver does). 1: the nominal robot.", True, length=2, range=(0.1, 10.0)),
    Param("wheel_base_scale", 1.0, "Plant mismatch: the simulated wheel base is this times "
          "wheel_base (the Webots e-puck needs 1.095 for its odometry).", True,
          range=(0.1, 10.0)),
    Param("cmd_timeout", 0.5, "Real time: a command older than this [s] stops the wheels.",
          True, range=(1e-3, 3600.0)),
    Param("use_stamped", False, "Subscribe geometry_msgs/TwistStamped instead of Twist on "
          "cmd_vel.", True),
    Param("odom_frame", "odom", "header.frame_id of the published odometry.", check=frame_name),
    Param("base_frame", "base_link", "child_frame_id of the published odometry.",
          check=frame_name),
])

CONTROLLER = ParamTable("lti_controller", _robot() + [
    Param("gains_file", "", "Gains file (written by ddmr-synthesize or gain_synthesis; "
          "package://<pkg>/<path> and ~/ are resolved). At start its gain_matrix, features, "
          "observed, feedforward, saturation, wheel_radius, wheel_base, max_wheel_speed and "
          "control_period override these parameters; ~/reload_gains re-reads it. Without "
          "gains_file, gain_matrix must be given. Fixed at start; a symbolic link to a file "
          "outside its folder is refused.", True, check=path_value),
    Param("features", "pose", "Feature map phi: 'pose' (phi = C q), 'pose_affine' "
          "(phi = [C q, 1]), 'tracking_error' ([e_x, e_y, e_theta] in the robot frame) or "
          "'tracking_error_kanayama' (with v_r e_y, v_r sin e_theta, v_r (cos e_theta - 1)); the "
          "tracking maps need a reference (scenario_file or reference_topic).", True,
          choices=FEATURE_KINDS),
    Param("feedforward", "auto", "Feed-forward u_ff of u = sat(u_ff + K phi): 'none', 'twist' "
          "(the reference's twist), 'arc' (the exact arc to the next reference pose) or 'auto' "
          "(the features' default: arc for the tracking maps, none for the pose maps).", True,
          choices=("auto",) + FEEDFORWARD_MODES),
    Param("reference_topic", False, "Subscribe ~/reference (nav_msgs/Path, absolute stamps, "
          "frame odom_frame; reliable, transient local): a new Path replaces the reference at "
          "once; before its first stamp the robot holds still, after its last it stabilises at "
          "the last pose.", True),
    Param("observed", list(POSE_COMPONENTS), "Observed pose components.", True,
          check=observed_components, constraint="non-empty subset of x, y, theta"),
    Param("gain_matrix", Parameter.Type.DOUBLE_ARRAY, "Gain K, row-major, 2 x features.dim "
          "values (columns: the observed components in the order x, y, theta, then 1 for "
          "pose_affine). Without it and without gains_file the node does not start. Runtime "
          "changes are validated; a rejected value keeps the old K.",
          constraint="2 * features.dim finite numbers"),
    Param("control_period", 0.4, "Control period h [s] (the period K was synthesized for; "
          "timer trigger period).", True, range=(1e-3, 100.0)),
    Param("use_stamped", False, "Publish geometry_msgs/TwistStamped on cmd_vel instead of "
          "Twist (as the Jazzy diff_drive_controller expects).", True),
    Param("trigger", "odom", "'odom': answer every odometry message with exactly one command "
          "(lockstep); 'timer': a command every control_period from the latest odometry (real "
          "time).", True, choices=("odom", "timer")),
    Param("cmd_keepalive_period", 0.1, "trigger timer: re-publish the command in force every "
          "this many seconds between two control updates, so that a receiver's command timeout "
          "(epuck_sim cmd_timeout, diff_drive_controller cmd_vel_timeout) does not stop the "
          "robot while the controller runs; 0 disables.", True, range=(0.0, 100.0)),
    Param("controller_mode", "lti", "Control law: 'lti' (u = sat(u_ff + K phi)) or 'kanayama' "
          "(baseline; needs scenario_file or reference_topic).", True, choices=CONTROL_LAWS),
    Param("kanayama_gains", list(DEFAULT_KANAYAMA_GAINS), "Kanayama law gains [k_x 1/s, "
          "k_y 1/m^2, k_theta 1/m].", length=3, range=(0.0, 1e9)),
    Param("scenario_file", "", "Optional scenario YAML: its trajectory is the reference of the "
          "tracking-error features, the feed-forward and the kanayama mode, timed from the "
          "first accepted odometry (t = 0 there, again after a restart); enables "
          "~/desired_path, ~/driven_path and ~/tracking_error. With reference_topic too, the "
          "first Path replaces it.", True,
          check=path_value),
    Param("odom_timeout", 0.5, "Without valid odometry for this long [s] a zero command is "
          "published once and the controller holds until odometry returns.", True,
          range=(1e-3, 3600.0)),
    Param("max_pose_jump", 0.5, "Largest accepted position change [m] between consecutive "
          "odometry messages; larger jumps are ignored (zero command).", True,
          range=(1e-6, 1e6)),
    Param("speed_margin", 1.5, "Odometry whose position moved faster than speed_margin x "
          "wheel_radius x max_wheel_speed (the values at start), plus max_position_noise, since "
          "the last accepted message or within the last second is ignored (zero command); 0 "
          "turns this guard off.", True, range=(0.0, 100.0),
          constraint="0 (off) or >= 1", check=lambda v: None if v == 0.0 or v >= 1.0 else
          f"must be 0 (off) or >= 1, got {v!r}"),
    Param("max_position_noise", 0.05, "Position noise [m] of the odometry that the speed guard "
          "allows on top of the speed (raise it above 7 sigma for a noisy pose source).", True,
          range=(0.0, 10.0)),
    Param("max_stamp_lead", 1.0, "Odometry stamped more than max_stamp_lead + control_period "
          "[s] ahead of the node's clock is ignored (zero command), so that one forged stamp "
          "cannot become the time base of the reference.", True, range=(0.0, 3600.0)),
    Param("max_reference_poses", 100_000, "Most poses of a ~/reference Path; a larger Path is "
          "refused by its size, before it is deserialised.", True, range=(2, 10_000_000)),
    Param("odom_queue_depth", 10, "Depth of the odometry subscription and command publisher "
          "queues (reliable, keep last): how many messages a stall of the controller may leave "
          "waiting without a loss. Raise it for high-rate odometry (500 Hz: 10 messages are "
          "20 ms); every queued message is answered, so a deep queue also replays old poses "
          "after a stall.", True, range=(1, 10000)),
    Param("odom_frame", "odom", "frame_id of the published paths.", check=frame_name),
    Param("base_frame", "base_link", "frame_id of a TwistStamped command.", check=frame_name),
])

SYNTHESIS = ParamTable("gain_synthesis", [
    Param("scenario_file", "", "Scenario YAML to synthesize K for (read at every request; "
          "package://<pkg>/<path> and ~/ are resolved). Fixed at start; a symbolic link to a "
          "file outside its folder is refused.", True, check=path_value),
    Param("gains_file", "", "Gains file to write (atomically) and that the controllers reload "
          "(package://<pkg>/<path> and ~/ are resolved). Fixed at start; a symbolic link to a "
          "file outside its folder is refused (never written through).", True,
          check=path_value),
    Param("method", "lbfgs", "Synthesis method.", choices=METHODS),
    Param("n_starts", 0, "Starting gains of lbfgs (0: the scenario's synthesis.n_starts, "
          "whose default is 1024 on the nominal robot, max(16, 1024 // members) over an "
          "ensemble).", range=(0, 4096)),
    Param("controller_nodes", ["lti_controller"], "Controllers whose ~/reload_gains is called "
          "after a successful synthesis (relative names resolve in this node's namespace).",
          check=node_names, constraint="non-empty list of node names"),
    Param("reload_timeout", 10.0, "Longest wait [s] for each controller's reload_gains "
          "answer (the request is re-sent every 1 s meanwhile).",
          range=(1e-3, 600.0)),
])

TABLES = (SIMULATOR, CONTROLLER, SYNTHESIS)


def readme_with_tables(text: str) -> str:
    """``text`` (the README) with every node's table between its markers regenerated."""
    for table in TABLES:
        begin = BEGIN.format(node=table.node)
        start = text.index(begin) + len(begin)
        stop = text.index(END, start)
        text = text[:start] + "\n" + table.markdown() + "\n" + text[stop:]
    return text


def main(argv=None) -> int:
    """``python -m ddmr_lti_controller.ros.params [--write README.md | --check README.md]``."""
    ap = argparse.ArgumentParser(description="Print or update the README parameter tables.")
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--write", metavar="README", help="regenerate the tables in this file")
    group.add_argument("--check", metavar="README", help="exit 1 if its tables are out of date")
    args = ap.parse_args(argv)
    if args.write or args.check:
        path = args.write or args.check
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
        new = readme_with_tables(text)
        if args.check:
            return 0 if new == text else 1
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(new)
        return 0
    for table in TABLES:
        print(f"#### `{table.node}`\n\n{table.markdown()}\n")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
