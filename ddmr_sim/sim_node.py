"""
The ``epuck_sim`` node: a kinematic e-puck that closes the loop over DDS.

Subscribes ``cmd_vel`` (Twist, or TwistStamped with ``use_stamped``; ``linear.x``
[m/s] and ``angular.z`` [rad/s]), steps :class:`ddmr_sim.simulator.Simulator`
and publishes ``odom`` (nav_msgs/Odometry, ``odom`` -> ``base_link``, the applied body
twist, the noise's covariance). Service ``~/reset`` (std_srvs/Trigger). Parameters:
:data:`ddmr_lti_controller.ros.params.SIMULATOR`.

real time (``lockstep: false``)
    A tick thread of the node's own at ``rate`` Hz (steady clock): each tick integrates
    the elapsed time (at most ``max_time_step``; late ticks are reported) and publishes
    one odometry message stamped with the node clock, both clocks read at one instant.
    No command for ``cmd_timeout`` s stops the wheels. The ticks do not share a thread
    with the executor, and ``cmd_vel`` keeps only the newest command (keep-last 1, as a
    motor driver does): the subscription is raw, its callback only keeps the newest bytes
    and their arrival time, and the tick deserialises that one command. A flood of
    commands costs the executor a take per message and cannot delay the odometry.
lockstep (``lockstep: true``)
    Each command advances exactly one ``control_period`` and publishes one odometry
    message stamped ``k h`` (simulated time, also on ``/clock``). With ``use_stamped`` a
    command must carry the stamp of the current odometry (else it is dropped, so a late
    answer to a re-published odometry adds no step). Until the first command the initial
    odometry is re-published every :data:`INITIAL_REPUBLISH_PERIOD`; with ``use_stamped``
    a step no command answered for :data:`STALL_REPUBLISH_PERIOD` is re-published too,
    so a restarted controller picks the loop up.
"""
from __future__ import annotations

import sys
import threading
import time
from typing import Optional

from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import Trigger

from ddmr_lti_controller.model import RobotParams, wheels_to_twist
from ddmr_lti_controller.ros import conversions as cv
from ddmr_lti_controller.ros.params import SIMULATOR
from ddmr_lti_controller.ros.qos import reliable_qos
from ddmr_lti_controller.ros.run import GuardedNode, run_node, survive_fault
from ddmr_lti_controller.ros.throttle import Throttled

from .simulator import Simulator

NODE_NAME = "epuck_sim"
#: Lockstep: period [s] of the initial odometry's re-publication until the first command.
INITIAL_REPUBLISH_PERIOD = 0.1
#: Lockstep with use_stamped: a step no command answered for this long [s] is re-published.
STALL_REPUBLISH_PERIOD = 1.0
#: Minimum interval [s] between two warnings of one kind.
WARN_THROTTLE = 1.0
LATE_WARN_THROTTLE = 5.0
#: Node settings that may change at runtime -> attribute (the simulator takes its own).
NODE_RUNTIME = {"odom_frame": "_odom_frame", "base_frame": "_base_frame"}


class EpuckSimNode(GuardedNode):
    """The node of the module docstring; ``node_kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, **node_kwargs):
        super().__init__(node_kwargs.pop("node_name", NODE_NAME), **node_kwargs)
        self._start_limits: dict = {}  # values at start of the limits that may only be lowered
        self._lock = threading.RLock()  # the simulator: the tick thread and the callbacks
        self._stop_ticks, self._ticker = threading.Event(), None
        self._warn_command = Throttled(self.get_logger(), WARN_THROTTLE)
        self._warn_late = Throttled(self.get_logger(), LATE_WARN_THROTTLE)
        self.add_on_set_parameters_callback(
            lambda params: SIMULATOR.validate(params, start=self._start_limits))
        try:
            SIMULATOR.declare(self)
        except Exception:
            self.destroy_node()
            raise
        p = SIMULATOR.values(self)
        self._start_limits = {"max_wheel_speed": p["max_wheel_speed"]}
        self._lockstep, self._use_stamped = bool(p["lockstep"]), bool(p["use_stamped"])
        for name, attribute in NODE_RUNTIME.items():
            setattr(self, attribute, p[name])
        self.sim = Simulator(RobotParams(p["wheel_radius"], p["wheel_base"], p["max_wheel_speed"]),
                             p["saturation"], p["initial_pose"], p["control_period"], p["rate"],
                             p["max_time_step"], p["cmd_timeout"], p["odom_noise"], p["seed"],
                             p["wheel_radius_scale"], p["wheel_base_scale"])
        self.add_post_set_parameters_callback(self._on_parameters_set)
        # lockstep + use_stamped: answers to older odometry dropped
        self.stale_commands = 0
        self._waiting_for_command = True  # lockstep: re-publish the initial odometry meanwhile
        self._last_step = None            # lockstep: (ClockMsg, Odometry) of the current step
        self._published_at = 0.0          # lockstep: time.monotonic() of its last publication
        self._odom_pub = self.create_publisher(Odometry, "odom", reliable_qos())
        self._clock_pub = self.create_publisher(ClockMsg, "/clock", reliable_qos()) \
            if self._lockstep else None
        # lockstep: every command is a step; real time: only the newest command counts
        self._cmd_type = TwistStamped if self._use_stamped else Twist
        self._newest = None  # real time: (bytes, time.monotonic()) of the newest command
        self._newest_lock = threading.Lock()  # the hand-off between the two threads
        if self._lockstep:
            self._cmd_sub = self.create_subscription(self._cmd_type, "cmd_vel",
                                                     self._on_cmd_vel, reliable_qos())
        else:
            self._cmd_sub = self.create_subscription(self._cmd_type, "cmd_vel",
                                                     self._on_raw_command, reliable_qos(1),
                                                     raw=True)
        self._reset_srv = self.create_service(Trigger, "~/reset", self._on_reset)
        wall = Clock(clock_type=ClockType.STEADY_TIME)  # never our own /clock
        if self._lockstep:
            self._step_timer = None
            self._republish_timer = self.create_timer(INITIAL_REPUBLISH_PERIOD, self._republish,
                                                      clock=wall)
            self._publish_step()
        else:
            self._republish_timer = None
            self._ticker = threading.Thread(target=self._tick_loop, name="epuck_sim_ticks",
                                            daemon=True)
            self._ticker.start()
        mode = (f"lockstep, h={self.sim.control_period} s" if self._lockstep
                else f"real time, {p['rate']} Hz")
        self.get_logger().info(
            f"e-puck simulator ready ({mode}); r={p['wheel_radius']} m, l={p['wheel_base']} m, "
            f"u_max={p['max_wheel_speed']} rad/s, saturation={p['saturation']}, "
            f"initial pose={list(p['initial_pose'])}"
            + ("" if self.sim.plant is None else
               f"; plant mismatch: wheel radii x{list(p['wheel_radius_scale'])}, wheel base "
               f"x{p['wheel_base_scale']}"))

    def _on_parameters_set(self, params) -> None:
        with self._lock:
            self._apply_parameters(params)

    def _apply_parameters(self, params) -> None:
        changes = {p.name: p.value for p in params}
        self.sim.update(**{k: v for k, v in changes.items() if k in Simulator.RUNTIME})
        for name, attribute in NODE_RUNTIME.items():
            if name in changes:
                setattr(self, attribute, changes[name])

    def fail_safe(self, reason: str) -> None:
        """After a fault in a callback: the wheels stop until the next valid command."""
        with self._lock:
            self.sim.stop()

    def destroy_node(self):
        with self._lock:  # a tick in progress ends first; none starts after this
            self._stop_ticks.set()
        if self._ticker is not None:
            self._ticker.join(timeout=5.0)
        return super().destroy_node()

    @property
    def pose(self):
        """Copy of the true pose ``[x m, y m, theta rad]`` (continuous heading)."""
        return self.sim.q.copy()

    @property
    def steps(self) -> int:
        """Lockstep steps since start or reset."""
        return self.sim.steps

    # ------------------------------------------------------------------ callbacks

    def _on_cmd_vel(self, msg) -> None:
        with self._lock:
            self._take_command(msg)

    def _on_raw_command(self, data: bytes) -> None:
        """Real time, executor thread: keep the newest command's bytes (O(1))."""
        received = (data, time.monotonic())
        with self._newest_lock:
            self._newest = received

    def _take_newest_command(self) -> None:
        """Real time, tick thread: apply the newest command received since the last tick."""
        with self._newest_lock:
            newest, self._newest = self._newest, None
        if newest is None:
            return
        try:
            msg = deserialize_message(newest[0], self._cmd_type)
        except Exception as exc:  # noqa: BLE001 - malformed bytes from the domain
            self._warn_command(f"ignoring a cmd_vel that does not deserialise: {exc}")
            return
        self._take_command(msg, newest[1])

    def _take_command(self, msg, received_at: Optional[float] = None) -> None:
        if self._lockstep and self._use_stamped:
            stamp = cv.stamp_to_ns(msg.header.stamp)
            if not self.sim.answers_current_step(stamp):
                self.stale_commands += 1
                self._warn_command(
                    f"lockstep: ignoring cmd_vel stamped {stamp / 1e9:.9f} s; it does not answer "
                    f"the odometry of the current step ({self.sim.stamp_ns / 1e9:.9f} s)")
                return
        v, omega = cv.twist_values(msg)
        if self._lockstep:
            if not self.sim.lockstep_step(v, omega):
                self._warn_nonfinite(v, omega, "stopping the wheels for this step")
            self._waiting_for_command = False
            if not self._use_stamped:
                self._republish_timer.cancel()  # stamped: kept for the stall re-publication
            self._publish_step()
            return
        was_stale = self.sim.stale
        if not self.sim.set_command(v, omega, time.monotonic() if received_at is None
                                    else received_at):
            self._warn_nonfinite(v, omega, "keeping the previous command until cmd_timeout")
        elif was_stale:
            self.get_logger().info("cmd_vel resumed")

    def _warn_nonfinite(self, v, omega, consequence: str) -> None:
        self._warn_command(f"ignoring non-finite cmd_vel (v={v}, omega={omega}); {consequence}")

    def _tick_loop(self) -> None:
        """Real time: tick every period until the node is destroyed (never bursts to catch up)."""
        due = time.monotonic()
        while True:
            due += self.sim.period
            delay = due - time.monotonic()
            if delay < 0.0:  # late: the next tick integrates the elapsed time
                due, delay = time.monotonic(), 0.0
            if self._stop_ticks.wait(delay) or not self.context.ok():
                return
            try:
                with self._lock:
                    if self._stop_ticks.is_set():  # the node is being destroyed
                        return
                    self._on_tick()
            except Exception as exc:  # noqa: BLE001 - a fault never stops the ticks
                survive_fault(self, exc)

    def _on_tick(self) -> None:
        self._take_newest_command()
        now, stamp_ns = time.monotonic(), self.get_clock().now().nanoseconds  # one instant
        tick = self.sim.realtime_tick(now, stamp_ns)  # the pose is the one for its stamp
        if tick.late:
            self._warn_late(
                f"real-time tick {tick.elapsed * 1e3:.1f} ms after the previous one (period "
                f"{self.sim.period * 1e3:.1f} ms): "
                + (f"integrating max_time_step = {self.sim.max_time_step} s, the simulation falls "
                   f"{tick.lost:.3f} s behind the wall clock" if tick.lost > 0.0
                   else "the elapsed time is integrated")
                + f"; {self.sim.late_ticks} late tick(s) so far")
        if tick.clock_jump is not None:
            self._warn_late(
                f"real time: the odometry stamps moved {tick.clock_jump * 1e3:+.1f} ms against "
                f"the steady clock over one tick (the node clock was set, or is simulated "
                f"time): the steady clock's {tick.elapsed * 1e3:.1f} ms were integrated")
        if tick.went_stale:
            self.get_logger().warning(f"no cmd_vel for more than "
                                      f"cmd_timeout={self.sim.cmd_timeout} "
                                      "s: commands are stale, the robot stopped")
        self._publish_odom(stamp_ns, tick.u)

    def _republish(self) -> None:
        """Lockstep: re-publish the current step before the first command, or after a stall."""
        with self._lock:
            self._republish_step()

    def _republish_step(self) -> None:
        if self._last_step is None:
            return
        stalled = (self._use_stamped
                   and time.monotonic() - self._published_at >= STALL_REPUBLISH_PERIOD)
        if self._waiting_for_command or stalled:
            clock, odom = self._last_step
            self._clock_pub.publish(clock)
            self._odom_pub.publish(odom)
            self._published_at = time.monotonic()

    def _on_reset(self, request, response):
        with self._lock:
            return self._reset(response)

    def _reset(self, response):
        self.sim.reset()
        if self._lockstep:
            self._waiting_for_command = True
            self._publish_step()
            self._republish_timer.reset()
        response.success = True
        response.message = f"reset to initial pose {self.sim.initial_pose.tolist()}"
        self.get_logger().info(response.message)
        return response

    # ------------------------------------------------------------------ publishing

    def _publish_step(self) -> None:
        """Lockstep: ``/clock`` and the odometry at the simulated time ``k h``."""
        stamp_ns = self.sim.stamp_ns
        clock = ClockMsg(clock=cv.ns_to_stamp(stamp_ns))
        self._clock_pub.publish(clock)
        odom = self._publish_odom(stamp_ns, self.sim.u if self.sim.steps > 0 else (0.0, 0.0))
        self._last_step = (clock, odom)
        self._published_at = time.monotonic()

    def _publish_odom(self, stamp_ns: int, u) -> Odometry:
        """Publish the measured pose and the body twist applied with ``u``."""
        v, omega = wheels_to_twist(u, self.sim.robot)
        msg = cv.odometry_msg(self.sim.measured_pose(), stamp_ns, float(v), float(omega),
                              self._odom_frame, self._base_frame, self.sim.odom_noise)
        self._odom_pub.publish(msg)
        return msg


def main(args=None) -> int:
    """Entry point of the ``epuck_sim`` executable (exit code 2 on invalid parameters)."""
    return run_node(NODE_NAME, EpuckSimNode, args)


if __name__ == "__main__":
    sys.exit(main())
