"""
The ``epuck_sim`` node: a kinematic e-puck that closes the loop over DDS.

Subscribes ``cmd_vel`` (Twist, or TwistStamped with ``use_stamped``; ``linear.x``
[m/s] and ``angular.z`` [rad/s]), steps :class:`ddmr_sim.simulator.Simulator` (whose
docstring gives the two modes) and publishes ``odom`` (nav_msgs/Odometry, ``odom`` ->
``base_link``, the applied body twist, the noise's covariance); in lockstep also
``/clock``. Service ``~/reset`` (std_srvs/Trigger). Parameters:
:data:`ddmr_lti_controller.ros.params.SIMULATOR`.

In real time the ticks run on a thread of their own and ``cmd_vel`` keeps only the
newest command (:mod:`ddmr_sim.realtime`), so a flood of commands cannot delay the
odometry. As a double of a real driver, ``odom_period_jitter`` moves each tick by up to
that much, and ``odom_delay`` publishes each odometry message that long after its stamp
(from a thread of its own, in order). In lockstep each command is a step; until the
first command the initial odometry is re-published every
:data:`INITIAL_REPUBLISH_PERIOD`, and with
``use_stamped`` a step no command answered for :data:`STALL_REPUBLISH_PERIOD` is
re-published too, so a restarted controller picks the loop up.
"""
from __future__ import annotations

import sys
import threading
import time
from typing import Optional

import numpy as np

from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import Trigger

from ddmr_lti_controller.constants import NS_PER_S
from ddmr_lti_controller.gains import atomic_write_text
from ddmr_lti_controller.ros import conversions as cv
from ddmr_lti_controller.ros.fleet import run_fleet
from ddmr_lti_controller.ros.params import SIMULATOR, simulator_rule
from ddmr_lti_controller.ros.qos import reliable_qos
from ddmr_lti_controller.ros.run import GuardedNode, run_node, survive_fault
from ddmr_lti_controller.ros.throttle import Throttled

from .realtime import DelayedPublisher, NewestBytes, RunLog, SteadyStamps, TickThread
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
        self._ticker, self._stamps = None, SteadyStamps()  # real time: ticks, their stamps
        self._warn_command = Throttled(self.get_logger(), WARN_THROTTLE)
        self._warn_late = Throttled(self.get_logger(), LATE_WARN_THROTTLE)
        self._delayed = self.run_log = None
        self.add_on_set_parameters_callback(lambda params: SIMULATOR.validate(
            params, special=lambda p: simulator_rule(self, p), start=self._start_limits))
        try:  # a node that does not start leaves nothing behind (a fleet process goes on)
            self._start()
        except Exception:
            self.destroy_node()
            raise

    def _start(self) -> None:
        """Declare the parameters, build the simulator, its topics, service and ticks."""
        SIMULATOR.declare(self)
        p = SIMULATOR.values(self)
        self._start_limits = {"max_wheel_speed": p["max_wheel_speed"]}
        self._lockstep, self._use_stamped = bool(p["lockstep"]), bool(p["use_stamped"])
        for name, attribute in NODE_RUNTIME.items():
            setattr(self, attribute, p[name])
        self.sim = Simulator.from_settings(p)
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
        self._summary_file = str(p["summary_file"])
        self.run_log = RunLog() if self._summary_file and not self._lockstep else None
        self._newest = NewestBytes()  # real time: the newest command, executor -> tick
        depth = int(p["cmd_queue_depth"])
        on_cmd, depth = ((self._on_cmd_vel, max(10, depth)) if self._lockstep
                         else (self._on_raw_command, depth))
        self._cmd_sub = self.create_subscription(self._cmd_type, "cmd_vel", on_cmd,
                                                 reliable_qos(depth), raw=not self._lockstep)
        self._reset_srv = self.create_service(Trigger, "~/reset", self._on_reset)
        wall = Clock(clock_type=ClockType.STEADY_TIME)  # never our own /clock
        if self._lockstep:
            self._republish_timer = self.create_timer(INITIAL_REPUBLISH_PERIOD, self._republish,
                                                      clock=wall)
            self._publish_step()
        else:
            self._republish_timer = None
            # a driver double: ticks with jitter, odometry that arrives late (seeded)
            self._timing = np.random.default_rng(np.random.SeedSequence([int(p["seed"]), 3]))
            self._jitter, self._delay = float(p["odom_period_jitter"]), tuple(p["odom_delay"])
            self._delayed = (DelayedPublisher(self._odom_pub.publish,
                                              lambda exc: survive_fault(self, exc),
                                              "epuck_sim_odometry")
                             if self._delay[1] > 0.0 else None)
            self._ticker = TickThread(self._tick_period, self._on_tick, self._lock,
                                      self.context.ok, lambda exc: survive_fault(self, exc),
                                      "epuck_sim_ticks")
            self._ticker.start()
        mode = (f"lockstep, h={self.sim.control_period} s" if self._lockstep
                else f"real time, {p['rate']} Hz")
        if not self._lockstep and (self._jitter > 0.0 or self._delay[1] > 0.0):
            mode += (f", a driver double: ticks +-{self._jitter * 1e3:g} ms, odometry "
                     f"{self._delay[0] * 1e3:g}-{self._delay[1] * 1e3:g} ms late")
        self.get_logger().info(f"e-puck simulator ready ({mode}); {self.sim.describe()}")

    def _on_parameters_set(self, params) -> None:
        changes = {p.name: p.value for p in params}
        with self._lock:
            self.sim.update(**{k: v for k, v in changes.items() if k in Simulator.RUNTIME})
            for name, attribute in NODE_RUNTIME.items():
                if name in changes:
                    setattr(self, attribute, changes[name])

    def fail_safe(self, reason: str) -> None:
        """After a fault in a callback: the wheels stop until the next valid command."""
        with self._lock:
            self.sim.stop()

    def destroy_node(self):
        if self._ticker is not None:  # a tick in progress ends first; none starts after this
            self._ticker.stop()
        if self._delayed is not None:
            self._delayed.stop()
        if self.run_log is not None:
            self._write_summary()
        return super().destroy_node()

    def _write_summary(self) -> None:
        """Write the run's summary to ``summary_file`` (once, when the node stops)."""
        log, self.run_log = self.run_log, None
        try:
            atomic_write_text(self._summary_file, log.to_json(
                node=self.get_fully_qualified_name(), namespace=self.get_namespace(),
                rate_hz=1.0 / self.sim.period, initial_pose=self.sim.initial_pose.tolist()))
        except OSError as exc:
            self.get_logger().error(f"summary_file {self._summary_file!r} not written: {exc}")

    def _tick_period(self) -> float:
        """Seconds to the next real-time tick: 1 / rate, with the drawn jitter."""
        if self._jitter > 0.0:
            return self.sim.period + float(self._timing.uniform(-self._jitter, self._jitter))
        return self.sim.period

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
        self._newest.put(data)
        log = self.run_log
        if log is not None:
            log.command(time.monotonic())

    def _take_newest_command(self) -> None:
        """Real time, tick thread: apply the newest command received since the last tick."""
        newest = self._newest.take()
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
                    f"lockstep: ignoring cmd_vel stamped {stamp / NS_PER_S:.9f} s; it does not "
                    f"answer the odometry of the step ({self.sim.stamp_ns / NS_PER_S:.9f} s)")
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

    def _on_tick(self) -> None:
        self._take_newest_command()
        now = time.monotonic()
        stamp_ns = self._stamps.stamp(now, self.get_clock().now().nanoseconds)
        tick = self.sim.realtime_tick(now, stamp_ns)  # the pose is the one for its stamp
        for text in self.sim.tick_warnings(tick):
            self._warn_late(text)
        log = self.run_log
        if log is not None:
            log.tick(stamp_ns, self.sim.q, tick.u, tick.late, tick.went_stale)
        if tick.went_stale:
            self.get_logger().warning(f"no cmd_vel for more than "
                                      f"cmd_timeout={self.sim.cmd_timeout} "
                                      "s: commands are stale, the robot stopped")
        if self._delayed is None:
            self._publish_odom(stamp_ns, tick.u)
        else:  # measured now, stamped now, published later
            delay = float(self._timing.uniform(*self._delay))
            self._delayed.put(now + delay, self._odom_message(stamp_ns, tick.u))

    def _republish(self) -> None:
        """Lockstep: re-publish the current step before the first command, or after a stall."""
        with self._lock:
            stalled = (self._use_stamped
                       and time.monotonic() - self._published_at >= STALL_REPUBLISH_PERIOD)
            if self._last_step is not None and (self._waiting_for_command or stalled):
                clock, odom = self._last_step
                self._clock_pub.publish(clock)
                self._odom_pub.publish(odom)
                self._published_at = time.monotonic()

    def _on_reset(self, request, response):
        with self._lock:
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

    def _odom_message(self, stamp_ns: int, u) -> Odometry:
        """Return the odometry of the measured pose and the body twist applied with ``u``."""
        v, omega = self.sim.reported_twist(u)
        return cv.odometry_msg(self.sim.measured_pose(), stamp_ns, float(v), float(omega),
                               self._odom_frame, self._base_frame, self.sim.odom_noise)

    def _publish_odom(self, stamp_ns: int, u) -> Odometry:
        """Publish :meth:`_odom_message` now and return it."""
        msg = self._odom_message(stamp_ns, u)
        self._odom_pub.publish(msg)
        return msg


def main(args=None) -> int:
    """Entry point of the ``epuck_sim`` executable (exit code 2 on invalid parameters)."""
    return run_node(NODE_NAME, EpuckSimNode, args)


def fleet_main(args=None) -> int:
    """Entry point of ``epuck_sim_fleet``: one simulated robot per namespace of ``robots``."""
    return run_fleet("epuck_sim_fleet", EpuckSimNode, NODE_NAME, args)


if __name__ == "__main__":
    sys.exit(main())
