"""LTI trajectory-tracking controller node ``lti_controller``.

The node applies the constant-gain feedback law of the paper,

.. math::  u = \\mathrm{sat}(K \\phi(q)),

to the pose ``q = [x, y, theta]`` read from odometry (``nav_msgs/Odometry`` on
``odom``) and publishes the body twist of the saturated wheel speeds on ``cmd_vel``
(``geometry_msgs/Twist``, or ``TwistStamped`` when ``use_stamped`` is true, as the
Jazzy ``diff_drive_controller`` expects) and the wheel speeds themselves on
``~/wheel_speeds`` (``std_msgs/Float64MultiArray``, ``[u_R, u_L]`` [rad/s]).
Everything that concerns the model (features, saturation, wheel/twist conversion,
heading unwrapping) comes from :mod:`ddmr_lti_controller.model` and
:mod:`ddmr_lti_controller.features`, so the node computes exactly what the offline
rollout computes.

Heading
    The features use the *continuous* heading. The yaw of every accepted odometry
    message is unwrapped against the previous heading
    (:func:`model.unwrap_heading`). The first accepted yaw is used as it is, i.e.
    in (-pi, pi]; a scenario whose initial heading lies in (-pi, pi] therefore
    starts the controller on exactly the heading of the offline rollout.

Triggers
    ``trigger: odom`` (default, used with the lockstep simulator) answers every
    odometry message with exactly one command; a ``TwistStamped`` command then
    carries the stamp of the odometry it answers. ``trigger: timer`` computes a new
    command every ``control_period`` seconds (steady clock) from the latest accepted
    odometry (real-time operation), and re-publishes the command in force every
    ``cmd_keepalive_period`` seconds in between (keep-alive). The command is the
    same over the whole period (zero-order hold, as K was synthesised), but a
    receiver that stops the robot when no command came for a while (``epuck_sim``
    ``cmd_timeout``, ``diff_drive_controller`` ``cmd_vel_timeout``, 0.5 s each by
    default) is then fed every 0.1 s instead of every 0.4 s, so a late timer on a
    loaded machine does not stop the robot.

Gains
    A controller in ``lti`` mode needs a gain: it fails at start when neither
    ``gains_file`` nor ``gain_matrix`` is given (it never drives with K = 0).
    At start K comes from ``gains_file`` when it is given: the file's
    ``gain_matrix``, ``features``, ``observed``, ``saturation``, ``wheel_radius``,
    ``wheel_base``, ``max_wheel_speed`` and ``control_period`` then override any
    other value of these parameters. Otherwise K is the ``gain_matrix`` parameter.
    ``gain_matrix`` may be set at runtime (validated: ``2 * features.dim`` finite
    values; a rejected value keeps the old K). ``~/reload_gains``
    (``std_srvs/Trigger``) re-reads ``gains_file``; on any problem it answers
    ``success = false`` with the reason and the last good K stays in force.

Safety
    * No valid odometry for ``odom_timeout`` [s] (steady clock, checked every
      :data:`WATCHDOG_PERIOD` s): one zero command is published and the controller
      holds (publishes nothing) until valid odometry returns.
    * Odometry with a NaN/Inf anywhere in the pose or twist, a zero-norm
      quaternion, or a position jump of more than ``max_pose_jump`` [m] from the
      last accepted position is ignored with a throttled warning and answered with
      a zero command. A non-unit (non-zero) quaternion is normalised and used. The
      jump reference is cleared by an odometry timeout, so a pose that persists for
      longer than ``odom_timeout`` is eventually accepted again.
    * Whatever the input, a published command is finite and within
      ``+-max_wheel_speed``; a non-finite result of the law is replaced by zero.

Tracking output (only with ``scenario_file``)
    ``~/desired_path`` (``nav_msgs/Path``, transient local, published once),
    ``~/driven_path`` (the poses used for the commands) and ``~/tracking_error``
    (``std_msgs/Float64``, position error [m]). The reference time is the
    odometry stamp minus the stamp of the first accepted odometry, so lockstep
    runs use the simulated time.

Controller modes
    ``controller_mode: lti`` (default) or ``kanayama`` (the Kanayama 1990 tracking
    law of :mod:`ddmr_lti_controller.baselines`, which needs ``scenario_file`` for
    the reference pose and twist, with gains ``kanayama_gains = [k_x, k_y,
    k_theta]``); ``kanayama`` is offered only when that module is installed.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry, Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from . import model
from .features import FEATURE_KINDS, POSE_COMPONENTS, Features
from .gains_file import GainsFileError, load_gains, validate_gain_vector
from .resources import ResourceError, resolve_path
from .ros_common import (ParamSpec, check_frame, check_nonnegative, check_positive, choice,
                         constraints, declare, float_range, int_range, latched_qos, reliable_qos,
                         robot_parameters, run_node, validate)

try:  # optional baseline law; the kanayama mode is offered only if it is importable
    from .baselines import kanayama_wheels
except ImportError:  # pragma: no cover - depends on the installed package
    kanayama_wheels = None

NODE_NAME = "lti_controller"
TRIGGERS = ("odom", "timer")
CONTROLLER_MODES = ("lti", "kanayama") if kanayama_wheels is not None else ("lti",)

#: Period [s] of the odometry watchdog (resolution of ``odom_timeout``).
WATCHDOG_PERIOD = 0.05
#: Minimum interval [s] between two warnings about rejected odometry.
INVALID_WARN_THROTTLE = 1.0
#: A quaternion whose norm is below this is treated as zero (no orientation).
QUATERNION_MIN_NORM = 1e-9
#: Longest ``~/driven_path`` [poses]; older poses are dropped.
MAX_PATH_POSES = 10_000
#: Default ``[k_x 1/s, k_y 1/m^2, k_theta 1/m]`` of the Kanayama law: the textbook gains
#: (damping 0.7, natural frequency 1 rad/s) at the paper line's speed v_r = 0.0471 m/s.
DEFAULT_KANAYAMA_GAINS = [1.4, 450.0, 29.7]

_NS_PER_S = 1_000_000_000


# ======================================================================================
# Pure command computation (no DDS): used by the node and directly by the tests.
# ======================================================================================

@dataclass
class Command:
    """One controller decision.

    Attributes
    ----------
    u : ndarray (2,)
        Saturated wheel speeds ``[u_R, u_L]`` [rad/s] to publish (zero when rejected).
    v, omega : float
        Body twist of ``u`` [m/s], [rad/s].
    pose : ndarray (3,) or None
        Pose ``[x m, y m, theta rad]`` (continuous heading) the command was computed
        from; None when the odometry was rejected.
    t : float or None
        Reference time [s] of that odometry (stamp minus the first accepted stamp).
    reason : str or None
        Why a zero command replaced the law's output; None for a normal command.
    """

    u: np.ndarray
    v: float
    omega: float
    pose: Optional[np.ndarray] = None
    t: Optional[float] = None
    reason: Optional[str] = None

    @property
    def valid(self) -> bool:
        return self.reason is None


def stamp_to_ns(stamp) -> int:
    """``builtin_interfaces/Time`` -> integer nanoseconds."""
    return int(stamp.sec) * _NS_PER_S + int(stamp.nanosec)


def odometry_values(msg: Odometry) -> np.ndarray:
    """The 13 numbers of an odometry message that the controller reads.

    Position (x, y, z) [m], orientation quaternion (x, y, z, w), linear (x, y, z)
    [m/s] and angular (x, y, z) [rad/s] twist.
    """
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    return np.array([p.x, p.y, p.z, o.x, o.y, o.z, o.w, lin.x, lin.y, lin.z, ang.x, ang.y, ang.z],
                    dtype=float)


def planar_pose(msg: Odometry) -> tuple[Optional[np.ndarray], Optional[str]]:
    """``([x, y, yaw], None)`` of a sane odometry message, else ``(None, reason)``.

    The quaternion is normalised (scaled first by its largest component, so that
    huge components do not overflow); a zero-norm quaternion is rejected.
    """
    values = odometry_values(msg)
    if not np.all(np.isfinite(values)):
        names = ("position.x", "position.y", "position.z", "orientation.x", "orientation.y",
                 "orientation.z", "orientation.w", "linear.x", "linear.y", "linear.z",
                 "angular.x", "angular.y", "angular.z")
        bad = int(np.flatnonzero(~np.isfinite(values))[0])
        return None, f"non-finite odometry ({names[bad]} = {values[bad]})"
    quat = values[3:7]
    scale = float(np.max(np.abs(quat)))
    norm = scale * float(np.sqrt(np.sum((quat / scale) ** 2))) if scale > 0.0 else 0.0
    if not norm >= QUATERNION_MIN_NORM:
        return None, f"zero-norm orientation quaternion (norm {norm:.3g})"
    qx, qy, qz, qw = (quat / scale) / float(np.sqrt(np.sum((quat / scale) ** 2)))
    return np.array([values[0], values[1], model.yaw_from_quaternion(qx, qy, qz, qw)]), None


class ControllerCore:
    """Odometry -> wheel-speed command, without ROS communication.

    Holds the state the law needs between messages: the continuous heading, the
    last accepted position (for the jump check) and the stamp of the first
    accepted odometry (reference time origin).

    Parameters
    ----------
    K : array_like (2, features.dim)
        Gain.
    features : Features
    robot : RobotParams
    saturation : {'clip', 'scale'}
    max_pose_jump : float
        Largest accepted position change [m] between consecutive accepted messages.
    reference : callable or None
        ``reference(t) -> (q_ref (3,), v_r, omega_r)`` for modes that need it.
    mode : {'lti', 'kanayama'}
    kanayama_gains : sequence of 3 floats
    """

    def __init__(self, K, features: Features, robot: model.RobotParams, saturation: str = "clip",
                 max_pose_jump: float = 0.5, reference: Optional[Callable] = None,
                 mode: str = "lti", kanayama_gains=DEFAULT_KANAYAMA_GAINS):
        self.features = features
        self.robot = robot
        self.saturation = saturation
        self.max_pose_jump = float(max_pose_jump)
        self.reference = reference
        self.mode = mode
        self.kanayama_gains = tuple(float(k) for k in kanayama_gains)
        if mode == "kanayama" and (kanayama_wheels is None or reference is None):
            raise ValueError("controller_mode kanayama needs ddmr_lti_controller.baselines and a reference")
        self.K = validate_gain_vector(np.ravel(K), features)
        self.heading: Optional[float] = None          # continuous heading [rad]
        self.last_position: Optional[np.ndarray] = None  # last accepted [x, y] [m]
        self.first_stamp_ns: Optional[int] = None

    # -------------------------------------------------------------- state changes

    def set_gain(self, K) -> None:
        """Replace K (validated against the features; raises ValueError)."""
        self.K = validate_gain_vector(np.ravel(K), self.features)

    def clear_jump_reference(self) -> None:
        """Forget the last accepted position: the next sane pose is accepted whatever it is."""
        self.last_position = None

    # -------------------------------------------------------------- computation

    def zero(self, reason: str) -> Command:
        return Command(np.zeros(2), 0.0, 0.0, None, None, reason)

    def measure(self, msg: Odometry) -> tuple[Optional[np.ndarray], Optional[float], Optional[str]]:
        """Validate an odometry message and update the state.

        Returns
        -------
        pose : ndarray (3,) or None
            ``[x, y, theta]`` with the continuous heading, None when rejected.
        t : float or None
            Reference time [s] (stamp minus the first accepted stamp).
        reason : str or None
            Why the message was rejected.
        """
        pose, reason = planar_pose(msg)
        if pose is None:
            return None, None, reason
        if self.last_position is not None:
            with np.errstate(over="ignore", invalid="ignore"):  # 1e308 - (-1e308) -> inf: a jump
                jump = float(np.hypot(*(pose[:2] - self.last_position)))
            if not jump <= self.max_pose_jump:
                return None, None, (f"position jump of {jump:.3g} m exceeds max_pose_jump = "
                                    f"{self.max_pose_jump} m")
        stamp = stamp_to_ns(msg.header.stamp)
        if self.first_stamp_ns is None:
            self.first_stamp_ns = stamp
        # first accepted yaw is used as it is (in (-pi, pi]); then continuous
        theta = pose[2] if self.heading is None else model.unwrap_heading(self.heading, pose[2])
        self.heading = float(theta)
        self.last_position = pose[:2].copy()
        return np.array([pose[0], pose[1], theta]), (stamp - self.first_stamp_ns) / _NS_PER_S, None

    def law(self, pose: np.ndarray, t: Optional[float] = None) -> Command:
        """The saturated command for an accepted pose; zero if the result is not finite."""
        with np.errstate(all="ignore"):
            if self.mode == "kanayama":
                q_ref, v_r, w_r = self.reference(0.0 if t is None else t)
                u = np.asarray(kanayama_wheels(pose, q_ref, v_r, w_r, self.kanayama_gains,
                                               self.robot, self.saturation), dtype=float).reshape(2)
            else:
                u_raw = self.K @ self.features.value(pose)
                u = model.saturate(u_raw, self.robot.max_wheel_speed, self.saturation)
        umax = self.robot.max_wheel_speed
        if not (np.all(np.isfinite(u)) and np.all(np.abs(u) <= umax)):
            return Command(np.zeros(2), 0.0, 0.0, pose, t, f"non-finite or out-of-range command {u.tolist()}")
        v, omega = model.wheels_to_twist(u, self.robot)
        return Command(u, float(v), float(omega), pose, t, None)

    def command(self, msg: Odometry) -> Command:
        """Odometry message -> command (what the node publishes with ``trigger: odom``)."""
        pose, t, reason = self.measure(msg)
        if pose is None:
            return self.zero(reason)
        return self.law(pose, t)


# ======================================================================================
# Parameters
# ======================================================================================






def _check_observed(value) -> Optional[str]:
    try:
        Features("pose", tuple(value))
    except (ValueError, TypeError) as exc:
        return f"is invalid: {exc}"
    return None


def _check_kanayama_gains(value) -> Optional[str]:
    values = list(value)
    if len(values) != 3 or not all(math.isfinite(v) and v >= 0.0 for v in values):
        return f"must be [k_x, k_y, k_theta], 3 finite numbers >= 0, got {values}"
    return None




# name -> (default, description, read_only, extra descriptor fields, checker).
# gain_matrix is checked against the features by the node (its default depends on them).
# Names in _FROM_GAINS_FILE take the gains file's value when gains_file is set.
_PARAMETERS = {
    **robot_parameters(),
    "gains_file": ParamSpec(
        "", "Gains file (ROS 2 parameters YAML written by ddmr-synthesize or gain_synthesis; "
        "package://<pkg>/<path> and ~/ are resolved). At start its gain_matrix, features, "
        "observed, saturation, wheel_radius, wheel_base, max_wheel_speed and control_period "
        "override these parameters; ~/reload_gains re-reads it. Without gains_file, gain_matrix "
        "must be given.",
        False, {}),
    "features": ParamSpec(
        "pose", "Feature map phi(q): 'pose' (phi = C q) or 'pose_affine' (phi = [C q, 1]).", True,
        constraints("one of: " + ", ".join(FEATURE_KINDS)), choice(FEATURE_KINDS)),
    "observed": ParamSpec(
        list(POSE_COMPONENTS), "Observed pose components (non-empty subset of x, y, theta).", True,
        constraints("non-empty subset of x, y, theta"), _check_observed),
    "gain_matrix": ParamSpec(
        Parameter.Type.DOUBLE_ARRAY, "Gain K, row-major, 2 x features.dim values (columns: the observed components in "
        "the order x, y, theta, then 1 for pose_affine). Not set by default: without gains_file "
        "the node refuses to start. Runtime changes are validated; a rejected value keeps the "
        "old K.",
        False, constraints("2 * features.dim finite numbers")),
    "control_period": ParamSpec(
        0.4, "Control period h [s] (the period K was synthesized for; timer trigger period).",
        True, float_range(1e-3, 100.0), check_positive),
    "use_stamped": ParamSpec(
        False, "Publish geometry_msgs/TwistStamped on cmd_vel instead of Twist "
        "(as the Jazzy diff_drive_controller expects).", True, {}),
    "trigger": ParamSpec(
        "odom", "'odom': answer every odometry message with exactly one command (lockstep); "
        "'timer': publish every control_period from the latest odometry (real time).", True,
        constraints("one of: odom, timer"), choice(TRIGGERS)),
    "cmd_keepalive_period": ParamSpec(
        0.1, "trigger timer: re-publish the command in force every this many seconds between "
        "two control updates, so that a receiver's command timeout (epuck_sim cmd_timeout, "
        "diff_drive_controller cmd_vel_timeout) does not stop the robot while the controller "
        "runs; 0 disables.", True, float_range(0.0, 100.0), check_nonnegative),
    "controller_mode": ParamSpec(
        "lti", "Control law: 'lti' (u = sat(K phi(q))) or 'kanayama' (baseline; needs "
        "scenario_file).", True,
        constraints("one of: " + ", ".join(CONTROLLER_MODES)), choice(CONTROLLER_MODES)),
    "kanayama_gains": ParamSpec(
        DEFAULT_KANAYAMA_GAINS, "Kanayama law gains [k_x 1/s, k_y 1/m^2, k_theta 1/m].", False,
        constraints("3 finite numbers >= 0"), _check_kanayama_gains),
    "scenario_file": ParamSpec(
        "", "Optional scenario YAML: enables ~/desired_path, ~/driven_path and ~/tracking_error "
        "(reference timed from the first accepted odometry).", True, {}),
    "odom_timeout": ParamSpec(
        0.5, "Without valid odometry for this long [s] a zero command is published once and the "
        "controller holds until odometry returns.", False,
        float_range(1e-3, 3600.0), check_positive),
    "max_pose_jump": ParamSpec(
        0.5, "Largest accepted position change [m] between consecutive odometry messages; "
        "larger jumps are ignored (zero command).", False,
        float_range(1e-6, 1e6), check_positive),
    "odom_queue_depth": ParamSpec(
        10, "Depth of the odometry subscription and command publisher queues (reliable, keep "
        "last): how many messages a stall of the controller may leave waiting without a loss. "
        "Raise it for high-rate odometry (500 Hz: 10 messages are 20 ms); every queued message "
        "is answered, so a deep queue also replays old poses after a stall.", True,
        int_range(1, 10000), check_positive),
    "odom_frame": ParamSpec("odom", "frame_id of the published paths.", False, {}, check_frame),
    "base_frame": ParamSpec("base_link", "frame_id of a TwistStamped command.", False, {}, check_frame),
}

_FROM_GAINS_FILE = ("features", "observed", "gain_matrix", "saturation", "wheel_radius",
                    "wheel_base", "max_wheel_speed", "control_period")


class LtiControllerNode(Node):
    """ROS 2 node running ``u = sat(K phi(q))`` on odometry (see the module docstring).

    Parameters
    ----------
    **node_kwargs
        Passed to :class:`rclpy.node.Node`, e.g. ``context=``, ``namespace=`` and
        ``parameter_overrides=``; ``node_name`` overrides the default ``lti_controller``.

    Raises
    ------
    rclpy.exceptions.InvalidParameterValueException
        If a parameter value is invalid (also an unreadable ``gains_file`` or
        ``scenario_file``); the reason starts with the parameter name.
    rclpy.exceptions.InvalidParameterTypeException
        If a parameter has the wrong type.
    """

    def __init__(self, **node_kwargs):
        node_name = node_kwargs.pop("node_name", NODE_NAME)
        super().__init__(node_name, **node_kwargs)
        self._features: Optional[Features] = None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        try:
            self._declare_parameters()
            self._configure()
        except Exception:
            self.destroy_node()
            raise
        self.add_post_set_parameters_callback(self._on_parameters_set)

        self._last_valid_wall: Optional[float] = None  # time.monotonic() [s] of the last valid odometry
        self._holding = False        # timed out: zero published, waiting for odometry
        # timer trigger: (pose, t, stamp) of the latest accepted odometry
        self._latest: Optional[tuple] = None
        self.command_count = 0       # commands published since start (keep-alives not counted)
        self.keepalive_count = 0     # keep-alive re-publications (trigger timer)
        self.last_command: Optional[Command] = None

        self._cmd_pub = self.create_publisher(
            TwistStamped if self._use_stamped else Twist, "cmd_vel", reliable_qos(self._queue_depth))
        self._wheel_pub = self.create_publisher(Float64MultiArray, "~/wheel_speeds", reliable_qos(10))
        self._odom_sub = self.create_subscription(Odometry, "odom", self._on_odom,
                                                  reliable_qos(self._queue_depth))
        self._reload_srv = self.create_service(Trigger, "~/reload_gains", self._on_reload_gains)
        if self._scenario is not None:
            self._desired_pub = self.create_publisher(Path, "~/desired_path", latched_qos())
            self._driven_pub = self.create_publisher(Path, "~/driven_path", reliable_qos(10))
            self._error_pub = self.create_publisher(Float64, "~/tracking_error", reliable_qos(10))
            self._driven = Path()
        self._wall_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._watchdog = self.create_timer(WATCHDOG_PERIOD, self._on_watchdog, clock=self._wall_clock)
        self._control_timer = self._keepalive_timer = None
        if self._trigger == "timer":
            self._control_timer = self.create_timer(self._control_period, self._on_control_tick,
                                                    clock=self._wall_clock)
            if 0.0 < self._keepalive_period < self._control_period:
                self._keepalive_timer = self.create_timer(self._keepalive_period, self._on_keepalive,
                                                          clock=self._wall_clock)
        source = f"gains_file {self._gains_source}" if self._gains_source else "parameter gain_matrix"
        self.get_logger().info(
            f"LTI controller ready ({self._mode}, trigger {self._trigger}, h={self._control_period} s); "
            f"K from {source} = {self._core.K.tolist()}, features {self._features.kind} "
            f"{list(self._features.observed)}, saturation {self._core.saturation}, "
            f"u_max={self._core.robot.max_wheel_speed} rad/s")
        if self._mode == "lti" and not np.any(self._core.K):
            self.get_logger().warning("K is all zero: the controller commands zero wheel speeds")
        if self._keepalive_timer is not None:
            self.get_logger().info(f"keep-alive: the command in force is re-published every "
                                   f"{self._keepalive_period} s between control updates")

    # ------------------------------------------------------------------ parameters

    def _declare(self, name: str, value=None, ignore_override: bool = False) -> None:
        declare(self, name, _PARAMETERS[name], value, ignore_override)

    def _declare_parameters(self) -> None:
        """Declare everything; with a gains file its values win (``ignore_override``)."""
        self._declare("gains_file")
        path = str(self.get_parameter("gains_file").value)
        file_values = {}
        self._gains_source = None
        if path:
            try:
                file_values = load_gains(resolve_path(path), self.get_name()).parameters()
            except (GainsFileError, ResourceError) as exc:
                raise InvalidParameterValueException("gains_file", path, f"gains_file {exc}") from None
            self._gains_source = path
        for name in ("features", "observed"):
            self._declare(name, file_values.get(name), ignore_override=name in file_values)
        self._features = Features(str(self.get_parameter("features").value),
                                  tuple(self.get_parameter("observed").value))
        self._declare("gain_matrix", file_values.get("gain_matrix"),
                      ignore_override="gain_matrix" in file_values)
        for name in _PARAMETERS:
            if not self.has_parameter(name):
                self._declare(name, file_values.get(name), ignore_override=name in file_values)

    def _configure(self) -> None:
        """Build the core from the declared parameters (start-up only)."""
        get = lambda name: self.get_parameter(name).value  # noqa: E731
        self._use_stamped = bool(get("use_stamped"))
        self._trigger = str(get("trigger"))
        self._mode = str(get("controller_mode"))
        self._control_period = float(get("control_period"))  # [s]
        robot = model.RobotParams(float(get("wheel_radius")), float(get("wheel_base")),
                                  float(get("max_wheel_speed")))
        self._scenario = None
        scenario_file = str(get("scenario_file"))
        reference = None
        if scenario_file:
            from .scenario import ScenarioError, load_scenario
            try:
                self._scenario = load_scenario(resolve_path(scenario_file))
            except (ScenarioError, ResourceError) as exc:
                raise InvalidParameterValueException("scenario_file", scenario_file,
                                                     f"scenario_file {exc}") from None
            reference = self._reference
        if self._mode == "kanayama" and self._scenario is None:
            raise InvalidParameterValueException(
                "controller_mode", self._mode,
                "controller_mode kanayama needs scenario_file for the reference trajectory")
        gain = self.get_parameter_or("gain_matrix", None)
        if gain is None or gain.value is None:
            if self._mode == "lti":
                raise InvalidParameterValueException(
                    "gain_matrix", None,
                    "no gains: set gains_file (a gains file written by ddmr-synthesize or the "
                    "gain_synthesis service) or gain_matrix (K row-major, 2 x "
                    f"{self._features.dim} values for features {self._features.kind} "
                    f"{list(self._features.observed)}); the controller does not drive with K = 0")
            K = np.zeros(2 * self._features.dim)  # kanayama mode: K is not used
        else:
            K = np.asarray(gain.value, float)
        self._core = ControllerCore(K, self._features, robot,
                                    str(get("saturation")), float(get("max_pose_jump")),
                                    reference=reference, mode=self._mode,
                                    kanayama_gains=list(get("kanayama_gains")))
        self._odom_timeout = float(get("odom_timeout"))  # [s]
        self._keepalive_period = float(get("cmd_keepalive_period"))  # [s]
        self._queue_depth = int(get("odom_queue_depth"))  # [messages]
        self._odom_frame = str(get("odom_frame"))
        self._base_frame = str(get("base_frame"))

    def _reference(self, t: float):
        """Scenario reference at time ``t`` [s]: ``(q_ref (3,), v_r m/s, omega_r rad/s)``."""
        traj = self._scenario.trajectory
        v, w = traj.twist(np.array([t]))
        return traj.pose(np.array([t]))[0], float(v[0]), float(w[0])

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Reject any invalid value with a reason that starts with the parameter name."""
        return validate(_PARAMETERS, params, special=self._check_gain_matrix)

    def _check_gain_matrix(self, param) -> Optional[str]:
        """gain_matrix is checked against the features (its length depends on them)."""
        if param.name != "gain_matrix":
            return None
        if param.value is None:  # not set: allowed at declaration (checked after it), never later
            return "" if getattr(self, "_core", None) is None else "gain_matrix cannot be unset"
        try:
            validate_gain_vector(list(param.value), self._features)
        except ValueError as exc:
            return str(exc)
        return ""

    def _on_parameters_set(self, params) -> None:
        """Apply accepted runtime changes to the core."""
        for param in params:
            name, value = param.name, param.value
            if name == "gain_matrix":
                self._core.set_gain(np.asarray(value, float))
                self.get_logger().info(f"gain_matrix set: K = {self._core.K.tolist()}")
            elif name == "saturation":
                self._core.saturation = str(value)
            elif name == "max_wheel_speed":
                self._core.robot = dataclasses.replace(self._core.robot, max_wheel_speed=float(value))
            elif name == "max_pose_jump":
                self._core.max_pose_jump = float(value)
            elif name == "kanayama_gains":
                self._core.kanayama_gains = tuple(float(v) for v in value)
            elif name == "odom_timeout":
                self._odom_timeout = float(value)
            elif name == "odom_frame":
                self._odom_frame = str(value)
            elif name == "base_frame":
                self._base_frame = str(value)

    # ------------------------------------------------------------------ accessors

    @property
    def K(self) -> np.ndarray:
        """Copy of the gain in force, shape (2, features.dim)."""
        return self._core.K.copy()

    @property
    def core(self) -> ControllerCore:
        """The pure command computation (shared state; for tests and tools)."""
        return self._core

    @property
    def holding(self) -> bool:
        """True after an odometry timeout until valid odometry returns."""
        return self._holding

    # ------------------------------------------------------------------ gains reload

    def reload_gains(self) -> tuple[bool, str]:
        """Re-read ``gains_file`` and apply its K (and saturation, max_wheel_speed).

        The file must use the running controller's features, wheel geometry and
        control period (read-only parameters). On any problem nothing changes.

        Returns
        -------
        success : bool
        message : str
            The new K, or the reason of the refusal.
        """
        path = str(self.get_parameter("gains_file").value)
        if not path:
            return False, "gains_file is not set"
        try:
            gains = load_gains(resolve_path(path), self.get_name())
        except (GainsFileError, ResourceError) as exc:
            return False, str(exc)
        robot = self._core.robot
        mismatches = []
        if gains.features != self._features:
            mismatches.append(f"features {gains.features.kind} {list(gains.features.observed)} "
                              f"(running: {self._features.kind} {list(self._features.observed)})")
        for name, mine, theirs in (("wheel_radius", robot.wheel_radius, gains.robot.wheel_radius),
                                   ("wheel_base", robot.wheel_base, gains.robot.wheel_base),
                                   ("control_period", self._control_period, gains.control_period)):
            if not math.isclose(mine, theirs, rel_tol=1e-12, abs_tol=0.0):
                mismatches.append(f"{name} {theirs} (running: {mine})")
        if mismatches:
            return False, (f"{path}: not applicable without a restart (read-only parameters differ): "
                           + "; ".join(mismatches) + "; the previous K stays in force")
        params = gains.parameters()
        result = self.set_parameters_atomically([
            Parameter("gain_matrix", value=params["gain_matrix"]),
            Parameter("saturation", value=params["saturation"]),
            Parameter("max_wheel_speed", value=params["max_wheel_speed"])])
        if not result.successful:
            return False, f"{path}: rejected: {result.reason}; the previous K stays in force"
        return True, f"loaded K = {self._core.K.tolist()} from {path}"

    def _on_reload_gains(self, request, response):
        response.success, response.message = self.reload_gains()
        if response.success:
            self.get_logger().info(f"reload_gains: {response.message}")
        else:
            self.get_logger().warning(f"reload_gains failed: {response.message}")
        return response

    # ------------------------------------------------------------------ control loop

    def _on_odom(self, msg: Odometry) -> None:
        pose, t, reason = self._core.measure(msg)
        if pose is None:
            self.get_logger().warning(f"ignoring odometry: {reason}; commanding zero",
                                      throttle_duration_sec=INVALID_WARN_THROTTLE)
            self._latest = None  # timer trigger: no command from an older pose after a bad one
            self._publish(self._core.zero(reason))
            return
        self._last_valid_wall = time.monotonic()
        if self._holding:
            self._holding = False
            self.get_logger().info("odometry resumed")
        if self._trigger == "odom":
            self._command_from(pose, t, msg.header.stamp)
        else:
            self._latest = (pose, t, msg.header.stamp)

    def _on_control_tick(self) -> None:
        if self._latest is None or self._holding:
            return
        self._command_from(*self._latest)

    def _on_keepalive(self) -> None:
        """Re-publish the command in force (trigger timer), unless holding after a timeout."""
        if self._holding or self.last_command is None or self._latest is None:
            return
        self._publish(self.last_command, keepalive=True)

    def _command_from(self, pose: np.ndarray, t: float, stamp) -> None:
        cmd = self._core.law(pose, t)
        if not cmd.valid:
            self.get_logger().warning(f"{cmd.reason}; commanding zero",
                                      throttle_duration_sec=INVALID_WARN_THROTTLE)
        # trigger odom: a TwistStamped carries the stamp of the odometry it answers, so a
        # lockstep simulator can drop an answer to a stale (re-published) odometry
        self._publish(cmd, stamp if self._trigger == "odom" else None)
        if self._scenario is not None:
            self._publish_tracking(pose, t, stamp)

    def _on_watchdog(self) -> None:
        if self._last_valid_wall is None or self._holding:
            return
        if time.monotonic() - self._last_valid_wall > self._odom_timeout:
            self._holding = True
            self._latest = None
            self._core.clear_jump_reference()
            self.get_logger().warning(
                f"no valid odometry for more than odom_timeout = {self._odom_timeout} s: "
                "zero command published, holding until odometry returns")
            self._publish(self._core.zero("odometry timeout"))

    def _publish(self, cmd: Command, stamp=None, keepalive: bool = False) -> None:
        """Publish a command (already guaranteed finite and within +-max_wheel_speed).

        ``stamp`` (TwistStamped only): the stamp of the odometry the command answers;
        None stamps it with the node clock. ``keepalive``: a re-publication of the command
        in force (counted in :attr:`keepalive_count`, not :attr:`command_count`).
        """
        twist = Twist()
        twist.linear.x = cmd.v
        twist.angular.z = cmd.omega
        if self._use_stamped:
            msg = TwistStamped()
            msg.header.stamp = stamp if stamp is not None else self.get_clock().now().to_msg()
            msg.header.frame_id = self._base_frame
            msg.twist = twist
        else:
            msg = twist
        self._cmd_pub.publish(msg)
        if keepalive:
            self.keepalive_count += 1
            return
        self._wheel_pub.publish(Float64MultiArray(data=[float(cmd.u[0]), float(cmd.u[1])]))
        self.command_count += 1
        self.last_command = cmd

    # ------------------------------------------------------------------ tracking output

    def _pose_stamped(self, x: float, y: float, theta: float, stamp) -> PoseStamped:
        ps = PoseStamped()
        ps.header.stamp = stamp
        ps.header.frame_id = self._odom_frame
        ps.pose.position.x, ps.pose.position.y = float(x), float(y)
        qx, qy, qz, qw = model.quaternion_from_yaw(theta)
        ps.pose.orientation.x, ps.pose.orientation.y = qx, qy
        ps.pose.orientation.z, ps.pose.orientation.w = qz, qw
        return ps

    def _publish_tracking(self, pose: np.ndarray, t: float, stamp) -> None:
        from builtin_interfaces.msg import Time as TimeMsg

        scenario = self._scenario
        if not self._driven.poses:  # first command: the whole desired path, once (latched)
            first = self._core.first_stamp_ns
            desired = Path()
            desired.header.frame_id = self._odom_frame
            desired.header.stamp = stamp
            for tk, q in zip(scenario.times, scenario.reference()):
                ns = first + round(tk * _NS_PER_S)
                desired.poses.append(self._pose_stamped(
                    q[0], q[1], q[2], TimeMsg(sec=ns // _NS_PER_S, nanosec=ns % _NS_PER_S)))
            self._desired_pub.publish(desired)
        self._driven.header.frame_id = self._odom_frame
        self._driven.header.stamp = stamp
        self._driven.poses.append(self._pose_stamped(pose[0], pose[1], pose[2], stamp))
        if len(self._driven.poses) > MAX_PATH_POSES:
            del self._driven.poses[0]
        # the whole path is converted at every publish (O(poses) per command): skip it when
        # nobody listens (a later subscriber still gets the whole path at the next command)
        if self._driven_pub.get_subscription_count() > 0:
            self._driven_pub.publish(self._driven)
        q_ref = scenario.trajectory.pose(np.array([t]))[0]
        self._error_pub.publish(Float64(data=float(np.hypot(*(pose[:2] - q_ref[:2])))))


def main(args=None) -> int:
    """Entry point of the ``lti_controller`` executable (exit code 2 on invalid parameters)."""
    return run_node(NODE_NAME, LtiControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
