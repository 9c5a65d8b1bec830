"""
The ``lti_controller`` node: odometry in, one wheel command out.

``odom`` (nav_msgs/Odometry) -> :class:`~ddmr_lti_controller.controller.ControllerCore`
(guards, continuous heading, the law) -> ``cmd_vel`` (Twist, or TwistStamped with
``use_stamped``) and ``~/wheel_speeds`` (``[u_R, u_L]`` rad/s). Parameters:
:data:`ddmr_lti_controller.ros.params.CONTROLLER`; the start: :mod:`.controller_setup`.

* Trigger ``odom``: every odometry message gets exactly one command, stamped with it.
  ``timer``: a command every ``control_period`` (steady clock) from the latest accepted
  odometry, re-published every ``cmd_keepalive_period`` in between, so that a receiver's
  command timeout does not stop the robot when a timer runs late.
* Gains from ``gains_file`` or ``gain_matrix`` (the node does not start without);
  ``~/reload_gains`` (:mod:`.gains_reload`) re-reads the file.
* No valid odometry for ``odom_timeout`` [s]: one zero command, then nothing until
  odometry returns. A rejected message, or a fault in a callback
  (:func:`.run.survive_fault`), gets a zero command and a log line.
* The reference from ``scenario_file`` (``t = 0`` at the first accepted odometry) or
  ``~/reference`` (:mod:`.reference_topic`); tracking output: :mod:`.tracking`.
"""
from __future__ import annotations

import sys
import threading
import time
from typing import Optional

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from std_msgs.msg import String

from . import conversions as cv
from .command_output import CommandOutput, endpoint_name, shown
from .controller_setup import configure
from .fleet import run_fleet
from .gains_reload import GainsReload
from .params import CONTROLLER
from .qos import latched_qos, reliable_qos
from .reference_topic import ReferenceTopic
from .run import GuardedNode, run_node
from .throttle import Throttled
from .tracking import TrackingOutput
from ..controller import ControllerCore
from ..features import Features
from ..gains import Gains, dump_gains, gains_header, validate_gain_vector
from ..resources import ResourceError, resolve_confined

NODE_NAME = "lti_controller"
#: Period [s] of the odometry watchdog (resolution of ``odom_timeout``).
WATCHDOG_PERIOD = 0.05
#: [s] How often the controller looks for cmd_vel subscribers of the other Twist type.
GRAPH_CHECK_PERIOD = 1.0
#: [s] Without any odometry for this long since the start, the controller says so (once).
NO_ODOMETRY_WARNING = 5.0
#: cmd_vel subscribers of another type named in the log at most (the last line says so).
MAX_MISMATCHES_SAID = 16
TWIST_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")


def keepalive_plan(trigger: str, control_period: float, keepalive: float):
    """
    Return ``(period [s] of the keep-alive timer or None, what the start log says of it)``.

    The keep-alive re-publishes the command in force between two control updates of
    ``trigger: timer``. It runs only when ``0 < cmd_keepalive_period < control_period``:
    at or above the period every control update already re-publishes the command, every
    ``control_period``; with ``trigger: odom`` each odometry message gets one command and
    nothing is re-published.
    """
    if keepalive <= 0.0:
        return None, "keep-alive off (cmd_keepalive_period 0)"
    if trigger != "timer":
        return None, (f"no keep-alive: cmd_keepalive_period = {keepalive:g} s applies to "
                      "trigger timer only; with trigger odom each odometry message gets one "
                      "command")
    if keepalive >= control_period:
        return None, (f"no keep-alive timer: cmd_keepalive_period = {keepalive:g} s is not below "
                      f"control_period = {control_period:g} s, so every control update "
                      f"re-publishes the command, every {control_period:g} s")
    return keepalive, f"keep-alive every {keepalive:g} s"


#: Minimum interval [s] between two warnings about rejected odometry.
WARN_THROTTLE = 1.0
#: Node settings that may change at runtime -> attribute (the core takes its own).
NODE_RUNTIME = {"odom_timeout": "_odom_timeout", "odom_frame": "_odom_frame",
                "base_frame": "_base_frame"}


class LtiControllerNode(GuardedNode):
    """The node of the module docstring; ``node_kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, **node_kwargs):
        #: ~/reference on a node of its own (the EventsExecutor of a fleet: .reference_topic)
        self._own_reference_node = bool(node_kwargs.pop("own_reference_node", False))
        super().__init__(node_kwargs.pop("node_name", NODE_NAME), **node_kwargs)
        self._features: Optional[Features] = None
        self._core: Optional[ControllerCore] = None
        self._start_limits: dict = {}  # values at start of the limits that may only be lowered
        # held by every callback that uses the core, and by the ~/reference worker's swap
        self._lock = threading.RLock()
        self._reference_input = None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        try:  # a node that does not start leaves nothing behind (a fleet process goes on)
            self._configure()
            self._start()
        except Exception:
            self.destroy_node()
            raise

    def _start(self) -> None:
        """After the core: the guards' state, the topics, the services and the timers."""
        self._start_limits = {"max_wheel_speed": self._core.robot.max_wheel_speed}
        self._warn_odometry = Throttled(self.get_logger(), WARN_THROTTLE)
        self._warn_command = Throttled(self.get_logger(), WARN_THROTTLE)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        # time.monotonic() of the last valid odometry
        self._last_valid_wall: Optional[float] = None
        self._holding = False           # timed out: zero published, waiting for odometry
        #: the odometry's (frame, child frame) when they first differed from the parameters
        self.frame_mismatch: Optional[tuple] = None
        self.odometry_count = 0         # odometry messages taken (valid or not)
        self.no_odometry_said = False   # the warning that no odometry came was given
        self._started_wall = time.monotonic()
        # timer trigger: (pose, stamp_ns) of the latest odometry
        self._latest: Optional[tuple] = None
        self.watchdog_ticks = 0         # watchdog runs (tests wait on it instead of on time)
        self._waiting_logged = object()  # the reference whose "waiting" was logged
        self._stopped_logged: Optional[str] = None  # the divergence stop that was logged
        depth = int(self.get_parameter("odom_queue_depth").value)
        self.output = CommandOutput(self, self._use_stamped, depth, lambda: self._base_frame)
        self._publish = self.output.publish
        self._odom_sub = self.create_subscription(Odometry, "odom", self._on_odom,
                                                  reliable_qos(depth))
        self.gains_reload = GainsReload(self, lambda: (
            self._features, self._core.robot, self._period, self._core.feedforward,
            self._core.latency_compensation))
        self._gains_pub = self.create_publisher(String, "~/gains", latched_qos())
        self.gains_loaded()
        self._tracking = (TrackingOutput(self) if self._scenario or self._reference_topic
                          else None)
        self._reference_input = (
            ReferenceTopic(self, self._core, lambda: self._odom_frame, self._lock,
                           int(self.get_parameter("max_reference_poses").value),
                           own_node=self._own_reference_node)
            if self._reference_topic else None)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._watchdog = self.create_timer(WATCHDOG_PERIOD, self._on_watchdog, clock=wall)
        self._control_timer = self._keepalive_timer = None
        keepalive, self.keepalive_note = keepalive_plan(
            self._trigger, self._period, float(self.get_parameter("cmd_keepalive_period").value))
        if self._trigger == "timer":
            self._control_timer = self.create_timer(self._period, self._on_control_tick,
                                                    clock=wall)
            if keepalive is not None:
                self._keepalive_timer = self.create_timer(keepalive, self._on_keepalive,
                                                          clock=wall)
        #: (node, type) -> the warning, of the cmd_vel subscribers of another type reported
        self.type_mismatches: dict = {}
        self._warn_graph = Throttled(self.get_logger(), WARN_THROTTLE)
        self._graph_check = self.create_timer(GRAPH_CHECK_PERIOD, self._on_graph_check,
                                              clock=wall)
        self.get_logger().info(
            f"LTI controller ready ({self._core.mode}, trigger {self._trigger}, "
            f"h={self._period} s, {self.keepalive_note}); K from {self._gains_source} = "
            f"{self._core.describe()}")

    def _configure(self) -> None:
        """Declare the parameters (a gains file's values win) and build the core."""
        setup = configure(self, self._features_declared)
        self._core, self._scenario, self._gains_source = setup.core, setup.scenario, setup.source
        p = setup.values
        self._use_stamped, self._trigger = bool(p["use_stamped"]), str(p["trigger"])
        self._period = float(p["control_period"])  # [s]
        self._reference_topic = bool(p["reference_topic"])
        for name, attribute in NODE_RUNTIME.items():
            setattr(self, attribute, p[name])

    def _features_declared(self, features: Features) -> None:
        self._features = features  # the gain_matrix check needs them from here on

    def _on_set_parameters(self, params):
        return CONTROLLER.validate(params, special=self._check_gain_matrix,
                                   start=self._start_limits)

    def _check_gain_matrix(self, param) -> Optional[str]:
        """gain_matrix is checked against the features (its length depends on them)."""
        if param.name != "gain_matrix":
            return None
        if param.value is None:  # not set: allowed while declaring (refused after it), never later
            return "" if self._core is None else "gain_matrix cannot be unset"
        try:
            validate_gain_vector(list(param.value), self._features)
        except ValueError as exc:
            return str(exc)
        return ""

    def _on_parameters_set(self, params) -> None:
        changes = {p.name: p.value for p in params}
        with self._lock:
            self._core.update(**{k: v for k, v in changes.items()
                                 if k in ControllerCore.RUNTIME})
        for name, attribute in NODE_RUNTIME.items():
            if name in changes:
                setattr(self, attribute, changes[name])
        if "gain_matrix" in changes:
            self.get_logger().info(f"gain_matrix set: K = {self._core.K.tolist()}")
            # the file's header no longer describes this K (a reload reads it again)
            self._gains_header, self._gains_source = "", "parameter gain_matrix (set at runtime)"
        if {"gain_matrix", "saturation", "max_wheel_speed"} & set(changes):
            self.publish_gains()

    def gains_loaded(self, source: Optional[str] = None) -> None:
        """Read the header of ``gains_file`` (its K is in force now) and publish ``~/gains``."""
        if source is not None:
            self._gains_source = source
        path = str(self.get_parameter("gains_file").value)
        self._gains_header = ""
        if path:
            try:
                self._gains_header = gains_header(resolve_confined(path, "gains_file"))
            except ResourceError:  # (it was read at the start: a link replaced since)
                pass
        self.publish_gains()

    def gains_text(self) -> str:
        """
        Return the gains in force as a gains file: a header, then their parameters.

        What ``~/gains`` carries (latched): the comments that open the gains file the K in
        force came from (how it was made, what it gives on held-out robots; none once
        ``gain_matrix`` was set at runtime), and the K, robot and law running now.
        """
        header = self._gains_header
        header = (header + "\n" if header else "") + (
            f"in force in {self.get_fully_qualified_name()}, K from {self._gains_source}")
        core = self._core
        gains = Gains(core.K.reshape(2, self._features.dim), self._features, core.saturation,
                      core.robot, self._period, core.feedforward, core.latency_compensation)
        return dump_gains(gains, header)

    def publish_gains(self) -> None:
        """Publish :meth:`gains_text` on ``~/gains`` (at the start and when K changes)."""
        if getattr(self, "_gains_pub", None) is None:  # a change while starting
            return
        self._gains_pub.publish(String(data=self.gains_text()))

    @property
    def K(self) -> np.ndarray:
        """Copy of the gain in force, shape (2, features.dim)."""
        return self._core.K.copy()

    @property
    def core(self) -> ControllerCore:
        return self._core

    @property
    def references_received(self) -> int:
        """Count the ``~/reference`` Paths taken or refused (0 without reference_topic)."""
        return self._reference_input.received if self._reference_input else 0

    @property
    def holding(self) -> bool:
        """Return True after an odometry timeout until valid odometry returns."""
        return self._holding

    def fail_safe(self, reason: str) -> None:
        """After a fault in a callback: publish a zero command (and forget the latest pose)."""
        with self._lock:
            self._latest = None
            self._publish(self._core.zero(f"fault: {reason}", self._now_ns()))

    def destroy_node(self):
        if self._reference_input is not None:
            self._reference_input.close()
        return super().destroy_node()

    def _on_odom(self, msg: Odometry) -> None:
        with self._lock:
            self._take_odom(msg)

    def _take_odom(self, msg: Odometry) -> None:
        self.odometry_count += 1
        if self.frame_mismatch is None and (msg.header.frame_id != self._odom_frame
                                            or msg.child_frame_id != self._base_frame):
            self._warn_frames(msg.header.frame_id, msg.child_frame_id)
        stamp_ns = cv.stamp_to_ns(msg.header.stamp)
        pose, reason = self._core.measure(cv.odometry_values(msg), stamp_ns,
                                          self.get_clock().now().nanoseconds)
        if pose is None:
            self._warn_odometry(f"ignoring odometry: {reason}; commanding zero")
            self._latest = None  # timer trigger: no command from an older pose after a bad one
            self._publish(self._core.zero(reason, self._now_ns()))
            return
        self._last_valid_wall = time.monotonic()
        if self._holding:
            self._holding = False
            self.get_logger().info("odometry resumed")
        if self._trigger == "odom":
            self._command_from(pose, stamp_ns)
        else:
            self._latest = (pose, stamp_ns)

    def _warn_frames(self, frame: str, child: str) -> None:
        """Say once that the odometry's frames are not odom_frame -> base_frame (kept going)."""
        frames = (shown(frame), shown(child))
        self.frame_mismatch = frames
        self.get_logger().warning(
            f"odom: the odometry is {frames[0]} -> {frames[1]}, but odom_frame is "
            f"'{self._odom_frame}' and base_frame '{self._base_frame}': the reference, the paths "
            "and a TwistStamped are in these frames. Set the parameters odom_frame and "
            "base_frame to the driver's frames if the odometry is right (said once; the pose is "
            "used as it comes)")

    def _now_ns(self) -> int:
        """Return the node clock [ns]: the instant a command is issued (for the prediction)."""
        return self.get_clock().now().nanoseconds

    def _on_control_tick(self) -> None:
        with self._lock:
            if self._latest is not None and not self._holding:
                self._command_from(*self._latest)

    def _on_keepalive(self) -> None:
        """Re-publish the command in force (trigger timer), unless holding after a timeout."""
        with self._lock:
            last = self.output.last_command
            if not self._holding and last is not None and self._latest is not None:
                self._publish(last, keepalive=True)

    def _command_from(self, pose: np.ndarray, stamp_ns: int) -> None:
        cmd = self._core.law(pose, stamp_ns, self._now_ns())
        if cmd.waiting:  # normal: once per reference, not a warning
            if self._waiting_logged is not self._core.reference:
                self._waiting_logged = self._core.reference
                self.get_logger().info(f"{cmd.reason}; commanding zero")
        elif cmd.reason is not None and cmd.reason is self._core.stopped:
            if self._stopped_logged is not cmd.reason:  # once per stop
                self._stopped_logged = cmd.reason
                self.get_logger().error(f"{cmd.reason}; commanding zero")
        elif not cmd.valid:
            self._warn_command(f"{cmd.reason}; commanding zero")
        # trigger odom: the command carries the stamp of the odometry it answers (lockstep)
        self._publish(cmd, stamp_ns if self._trigger == "odom" else None)
        if self._tracking is not None:
            self._tracking.publish(pose, stamp_ns, self._core.first_stamp_ns,
                                   self._core.reference, self._odom_frame)

    def _on_graph_check(self) -> None:
        """Say once when no odometry came, and once per cmd_vel subscriber of the other type."""
        try:
            self._check_graph()
        except Exception as exc:  # a diagnostic: its fault must never stop the robot
            self._warn_graph(f"the ROS graph check failed ({type(exc).__name__}: "
                             f"{str(exc)[:200]}); the control loop is not affected")

    def _check_graph(self) -> None:
        if (not self.no_odometry_said and self._last_valid_wall is None
                and self.odometry_count == 0
                and time.monotonic() - self._started_wall > NO_ODOMETRY_WARNING):
            self.no_odometry_said = True
            topic = self._odom_sub.topic_name
            found = [f"{shown(endpoint_name(i))} ({shown(i.topic_type)})"
                     for i in self.get_publishers_info_by_topic(topic)]
            self.get_logger().warning(
                f"no odometry on {topic} for {NO_ODOMETRY_WARNING:g} s since the start; "
                + (f"its publishers: {', '.join(found[:5])} (check their QoS and type)"
                   if found else "it has no publisher")
                + ": start the robot's driver, or remap the topic to the driver's "
                "(--ros-args -r odom:=/the/drivers/odom)")
        if len(self.type_mismatches) >= MAX_MISMATCHES_SAID:
            return
        for name, wanted in self.output.other_type_subscribers():
            if (name, wanted) in self.type_mismatches:
                continue
            if wanted in TWIST_TYPES:
                fix = "true" if wanted.endswith("TwistStamped") else "false"
                text = (f"cmd_vel: {shown(name)} subscribes {wanted}, but this controller "
                        f"publishes {self.output.message_type}, so it receives no command: set "
                        f"the parameter use_stamped: {fix} (a Jazzy diff_drive_controller takes "
                        "TwistStamped, the e-puck2 driver Twist)")
            else:
                text = (f"cmd_vel: {shown(name)} subscribes {shown(wanted)}, which is no "
                        f"command type: this controller publishes {self.output.message_type} "
                        "(use_stamped chooses Twist or TwistStamped); it receives nothing")
            if len(self.type_mismatches) == MAX_MISMATCHES_SAID - 1:
                text += f" ({MAX_MISMATCHES_SAID} such subscribers named: no more will be)"
            self.type_mismatches[(name, wanted)] = text
            self.get_logger().warning(text)
            if len(self.type_mismatches) >= MAX_MISMATCHES_SAID:
                return

    def _on_watchdog(self) -> None:
        with self._lock:
            last = self._last_valid_wall
            if (last is not None and not self._holding
                    and time.monotonic() - last > self._odom_timeout):
                self._holding, self._latest = True, None
                self._core.clear_jump_reference()
                self.get_logger().warning(
                    f"no valid odometry for more than odom_timeout = {self._odom_timeout} s: "
                    "zero command published, holding until odometry returns")
                self._publish(self._core.zero("odometry timeout", self._now_ns()))
        self.watchdog_ticks += 1


def main(args=None) -> int:
    """Entry point of the ``lti_controller`` executable (exit code 2 on invalid parameters)."""
    return run_node(NODE_NAME, LtiControllerNode, args)


def fleet_main(args=None) -> int:
    """Entry point of ``lti_controller_fleet``: one controller per namespace of ``robots``."""
    return run_fleet("lti_controller_fleet",
                     lambda **kw: LtiControllerNode(own_reference_node=True, **kw),
                     NODE_NAME, args)


if __name__ == "__main__":
    sys.exit(main())
