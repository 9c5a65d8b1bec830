"""Kinematic e-puck simulator node ``epuck_sim``.

The node integrates the differential-drive model of :mod:`ddmr_lti_controller.model`
(exact unicycle arc, zero-order hold on the wheel speeds) and talks to a controller
through the usual ROS 2 interfaces:

* subscribes ``cmd_vel`` (``geometry_msgs/Twist``, or ``TwistStamped`` when
  ``use_stamped`` is true); only ``linear.x`` [m/s] and ``angular.z`` [rad/s] are used,
* publishes ``odom`` (``nav_msgs/Odometry``) with the pose and the body twist that was
  actually applied after the wheel-speed saturation,
* offers ``~/reset`` (``std_srvs/Trigger``).

Two stepping modes exist:

real time (``lockstep: false``)
    A wall timer at ``rate`` [Hz] advances the state with the last command (zero when
    none arrived or when it is older than ``cmd_timeout`` [s]) by the time that
    actually elapsed since the previous tick (steady clock), at most
    ``max_time_step`` [s], and publishes one odometry message per tick, stamped with
    the node clock. A late tick therefore does not slow the simulated robot down; a
    tick later than ``max_time_step`` integrates only that much (the robot then lags
    the wall clock) and every tick later than two periods is reported in a throttled
    warning.
lockstep (``lockstep: true``)
    Every received command advances the state by exactly one ``control_period`` [s]
    and publishes exactly one odometry message stamped with the simulated time
    ``k * control_period`` (``k`` steps since start or reset), which is also published
    on ``/clock``. With ``use_stamped`` a command must carry the stamp of the current
    step's odometry (``lti_controller`` with ``trigger: odom`` does); any other is
    dropped, so an answer to a re-published initial odometry cannot add a step. Until the first command arrives the initial odometry is re-published
    every 0.1 s so that a controller that starts late still receives it. With
    ``use_stamped`` the current step's odometry is also re-published (the same
    message) when no command has answered it for
    :data:`LOCKSTEP_STALL_REPUBLISH_PERIOD` s, so that a controller restarted mid-run
    receives the current step and the loop goes on; without ``use_stamped`` this is
    not done, since a late second answer would add a step.

The true heading is kept continuous (never wrapped); only the published quaternion
folds it onto a rotation. Optional Gaussian noise is added to the *published* pose,
never to the true state.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time
from typing import Optional

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import Trigger

from ddmr_lti_controller import model
from ddmr_lti_controller.ros_common import (ParamSpec, check_frame, check_positive, constraints,
                                              declare_all, float_range, int_range, reliable_qos,
                                              robot_parameters, run_node, validate)

NODE_NAME = "epuck_sim"

#: Period [s] at which lockstep mode re-publishes the initial odometry until the first command.
INITIAL_ODOM_REPUBLISH_PERIOD = 0.1

#: Lockstep with use_stamped: the current step's odometry is re-published (unchanged) when
#: no command answered it for this long [s] (a restarted controller then picks the loop up).
LOCKSTEP_STALL_REPUBLISH_PERIOD = 1.0

#: Minimum interval [s] between two warnings about non-finite commands.
NONFINITE_WARN_THROTTLE = 1.0

#: Minimum interval [s] between two warnings about late real-time ticks.
LATE_WARN_THROTTLE = 5.0

_NS_PER_S = 1_000_000_000




def _time_msg_from_ns(ns: int) -> TimeMsg:
    return TimeMsg(sec=int(ns // _NS_PER_S), nanosec=int(ns % _NS_PER_S))



# ----------------------------------------------------------------------------------------
# Parameter validation. Each checker returns None when the value is acceptable, else the
# reason (a sentence) why it is not. Type and range are also enforced by the descriptors.
# ----------------------------------------------------------------------------------------


def _check_initial_pose(value) -> Optional[str]:
    values = list(value)
    if len(values) != 3:
        return f"must be [x, y, theta] (3 numbers), got {len(values)} value(s): {values}"
    if not all(math.isfinite(v) for v in values):
        return f"must contain finite numbers, got {values}"
    return None


def _check_odom_noise(value) -> Optional[str]:
    values = list(value)
    if len(values) != 2:
        return ("must be [sigma_position_m, sigma_heading_rad] (2 numbers), "
                f"got {len(values)} value(s): {values}")
    if not all(math.isfinite(v) and v >= 0.0 for v in values):
        return f"must contain finite numbers >= 0, got {values}"
    return None


def _check_seed(value) -> Optional[str]:
    if value < 0:
        return f"must be >= 0, got {value}"
    return None




# name -> (default, description, read_only, extra descriptor fields, checker)
_PARAMETERS = {
    **robot_parameters(),
    "initial_pose": ParamSpec(
        [-1.5, 0.0, 0.0], "Initial and reset pose [x m, y m, theta rad] in the odom frame "
        "(a runtime change takes effect at the next reset).",
        False, constraints("exactly 3 finite numbers"), _check_initial_pose),
    "rate": ParamSpec(
        50.0, "Simulation tick rate [Hz] in real-time mode (one odometry message per tick).", True,
        float_range(0.1, 1000.0), check_positive),
    "control_period": ParamSpec(
        0.4, "Step duration h [s] per received command in lockstep mode.", True,
        float_range(1e-3, 100.0), check_positive),
    "lockstep": ParamSpec(
        False, "If true, advance exactly one control_period per command (simulated time).",
        True, {}),
    "odom_noise": ParamSpec(
        [0.0, 0.0], "Std. dev. of Gaussian noise on the published pose "
        "[sigma_position m, sigma_heading rad]; the true state is noise-free.", False,
        constraints("exactly 2 finite numbers >= 0"), _check_odom_noise),
    "seed": ParamSpec(
        0, "Seed of the odometry noise generator (re-applied on reset).", True,
        int_range(0, 2 ** 31 - 1), _check_seed),
    "cmd_timeout": ParamSpec(
        0.5, "Real-time mode: a command older than this [s] is replaced by zero.", False,
        float_range(1e-3, 3600.0), check_positive),
    "max_time_step": ParamSpec(
        0.1, "Real-time mode: longest time [s] integrated at one tick; each tick integrates the "
        "time elapsed since the previous one, up to this (a later tick is reported).", True,
        float_range(1e-3, 10.0), check_positive),
    "use_stamped": ParamSpec(
        False, "Subscribe geometry_msgs/TwistStamped instead of Twist on cmd_vel.", True,
        {}),
    "odom_frame": ParamSpec(
        "odom", "header.frame_id of the published odometry.", False, {}, check_frame),
    "base_frame": ParamSpec(
        "base_link", "child_frame_id of the published odometry.", False, {}, check_frame),
}


class EpuckSimNode(Node):
    """ROS 2 node simulating the kinematics of an e-puck (differential drive).

    Parameters
    ----------
    **node_kwargs
        Passed to :class:`rclpy.node.Node`, e.g. ``context=`` and
        ``parameter_overrides=`` (tests create the node in a fresh context).
        ``node_name`` overrides the default name ``epuck_sim``.

    Raises
    ------
    rclpy.exceptions.InvalidParameterValueException
        If a parameter value is invalid; the message names the parameter and why.
    rclpy.exceptions.InvalidParameterTypeException
        If a parameter has the wrong type.
    """

    def __init__(self, **node_kwargs):
        node_name = node_kwargs.pop("node_name", NODE_NAME)
        super().__init__(node_name, **node_kwargs)
        # The validating callback is added before declaring, so start-up values and
        # runtime changes go through the same checks.
        self.add_on_set_parameters_callback(self._on_set_parameters)
        declare_all(self, _PARAMETERS)
        self._configured = False
        self.add_post_set_parameters_callback(self._on_parameters_set)

        # Start-up-only settings [m, m, rad/s, Hz, s, bool, bool].
        self._lockstep = bool(self._param("lockstep"))
        self._use_stamped = bool(self._param("use_stamped"))
        self._rate = float(self._param("rate"))
        self._max_time_step = float(self._param("max_time_step"))  # [s]
        self._control_period = float(self._param("control_period"))
        self._seed = int(self._param("seed"))
        self._robot = model.RobotParams(
            wheel_radius=float(self._param("wheel_radius")),
            wheel_base=float(self._param("wheel_base")),
            max_wheel_speed=float(self._param("max_wheel_speed")),
        )
        self._load_runtime_parameters()
        self._configured = True

        # State (set properly by _reset_state).
        self._q = np.zeros(3)          # true pose [x m, y m, theta rad], theta continuous
        self._u = np.zeros(2)          # last valid saturated command [u_R, u_L] rad/s
        self._cmd_wall_time = None     # time.monotonic() [s] of the last valid command
        self._stale_reported = False
        self._steps = 0                # lockstep: steps since start/reset
        self._waiting_for_command = True
        self._rng = np.random.default_rng(self._seed)
        self.stale_commands = 0        # lockstep + use_stamped: answers to stale odometry dropped
        self._last_tick = None         # real time: time.monotonic() [s] of the previous tick
        self.late_ticks = 0            # real time: ticks later than two periods
        self.lost_time = 0.0           # real time: elapsed time [s] not integrated (beyond the cap)
        self._last_lockstep = None     # lockstep: (ClockMsg, Odometry) of the current step
        self._lockstep_published_at = 0.0  # time.monotonic() [s] of its last (re-)publication
        self._reset_state()

        self._odom_pub = self.create_publisher(Odometry, "odom", reliable_qos(10))
        self._clock_pub = (self.create_publisher(ClockMsg, "/clock", reliable_qos(10))
                           if self._lockstep else None)
        msg_type = TwistStamped if self._use_stamped else Twist
        self._cmd_sub = self.create_subscription(
            msg_type, "cmd_vel", self._on_cmd_vel, reliable_qos(10))
        self._reset_srv = self.create_service(Trigger, "~/reset", self._on_reset)

        # Timers run on the steady clock so that they never depend on (our own) /clock.
        self._wall_clock = Clock(clock_type=ClockType.STEADY_TIME)
        if self._lockstep:
            self._step_timer = None
            self._republish_timer = self.create_timer(
                INITIAL_ODOM_REPUBLISH_PERIOD, self._republish_lockstep_odom,
                clock=self._wall_clock)
            self._publish_lockstep_odom()
        else:
            self._republish_timer = None
            self._step_timer = self.create_timer(
                1.0 / self._rate, self._on_realtime_tick, clock=self._wall_clock)

        mode = (f"lockstep, h={self._control_period} s" if self._lockstep
                else f"real time, {self._rate} Hz")
        self.get_logger().info(
            f"e-puck simulator ready ({mode}); r={self._robot.wheel_radius} m, "
            f"l={self._robot.wheel_base} m, u_max={self._robot.max_wheel_speed} rad/s, "
            f"saturation={self._saturation}, initial pose={self._initial_pose.tolist()}")

    # ------------------------------------------------------------------ parameters

    def _param(self, name: str):
        return self.get_parameter(name).value

    def _load_runtime_parameters(self) -> None:
        """Cache the parameters that may change while the node runs."""
        self._robot = dataclasses.replace(
            self._robot, max_wheel_speed=float(self._param("max_wheel_speed")))
        self._saturation = str(self._param("saturation"))
        self._initial_pose = np.array(self._param("initial_pose"), dtype=float)  # [m, m, rad]
        noise = np.array(self._param("odom_noise"), dtype=float)
        self._sigma_position = float(noise[0])  # [m]
        self._sigma_heading = float(noise[1])   # [rad]
        self._cmd_timeout = float(self._param("cmd_timeout"))  # [s]
        self._odom_frame = str(self._param("odom_frame"))
        self._base_frame = str(self._param("base_frame"))

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Reject any invalid value with a reason naming the parameter."""
        return validate(_PARAMETERS, params)

    def _on_parameters_set(self, params) -> None:
        if self._configured:
            self._load_runtime_parameters()

    # ------------------------------------------------------------------ state

    def _reset_state(self) -> None:
        self._last_tick = None
        self._q = self._initial_pose.copy()
        self._u = np.zeros(2)
        self._cmd_wall_time = None
        self._stale_reported = False
        self._steps = 0
        self._waiting_for_command = True
        self._rng = np.random.default_rng(self._seed)

    @property
    def pose(self) -> np.ndarray:
        """Copy of the true pose ``[x m, y m, theta rad]`` (continuous heading)."""
        return self._q.copy()

    @property
    def sim_time(self) -> float:
        """Lockstep simulated time [s], ``steps * control_period``."""
        return self._steps * self._control_period

    # ------------------------------------------------------------------ callbacks

    def _on_cmd_vel(self, msg) -> None:
        if self._lockstep and self._use_stamped:
            # strict lockstep: a command must answer the odometry of the current step
            expected = round(self._steps * self._control_period * _NS_PER_S)
            got = int(msg.header.stamp.sec) * _NS_PER_S + int(msg.header.stamp.nanosec)
            if got != expected:
                self.get_logger().warning(
                    f"lockstep: ignoring cmd_vel stamped {got / _NS_PER_S:.9f} s; it does not answer "
                    f"the odometry of the current step ({expected / _NS_PER_S:.9f} s)",
                    throttle_duration_sec=NONFINITE_WARN_THROTTLE)
                self.stale_commands += 1
                return
        twist = msg.twist if self._use_stamped else msg
        v, omega = float(twist.linear.x), float(twist.angular.z)  # [m/s], [rad/s]
        u_request = model.twist_to_wheels(v, omega, self._robot)  # [rad/s]
        if math.isfinite(v) and math.isfinite(omega) and np.all(np.isfinite(u_request)):
            self._u = model.saturate(u_request, self._robot.max_wheel_speed, self._saturation)
            self._cmd_wall_time = time.monotonic()
            if self._stale_reported:
                self.get_logger().info("cmd_vel resumed")
            self._stale_reported = False
        else:
            # real time: the previous command stays until cmd_timeout stops the robot;
            # lockstep has no clock to time out on, so this step is taken with the wheels stopped
            self.get_logger().warning(
                f"ignoring non-finite cmd_vel (v={v}, omega={omega}); "
                + ("stopping the wheels for this step" if self._lockstep else
                   "keeping the previous command until cmd_timeout"),
                throttle_duration_sec=NONFINITE_WARN_THROTTLE)
            if self._lockstep:
                self._u = np.zeros(2)
        if self._lockstep:
            self._waiting_for_command = False
            if self._republish_timer is not None and not self._use_stamped:
                self._republish_timer.cancel()  # stamped: kept for the stall re-publication
            self._q = model.step(self._q, self._u, self._robot, self._control_period)
            self._steps += 1
            self._publish_lockstep_odom()

    def _tick_duration(self) -> float:
        """Time [s] to integrate at this tick: the elapsed time since the previous tick, capped."""
        now = time.monotonic()
        period = 1.0 / self._rate
        elapsed = period if self._last_tick is None else now - self._last_tick
        self._last_tick = now
        if elapsed > 2.0 * period:
            self.late_ticks += 1
            lost = max(0.0, elapsed - self._max_time_step)
            self.lost_time += lost
            self.get_logger().warning(
                f"real-time tick {elapsed * 1e3:.1f} ms after the previous one (period "
                f"{period * 1e3:.1f} ms): "
                + (f"integrating max_time_step = {self._max_time_step} s, the simulation falls "
                   f"{lost:.3f} s behind the wall clock" if lost > 0.0
                   else "the elapsed time is integrated")
                + f"; {self.late_ticks} late tick(s) so far",
                throttle_duration_sec=LATE_WARN_THROTTLE)
        return min(elapsed, self._max_time_step)

    def _on_realtime_tick(self) -> None:
        dt = self._tick_duration()
        u = self._u
        if self._cmd_wall_time is None:
            u = np.zeros(2)
        elif time.monotonic() - self._cmd_wall_time > self._cmd_timeout:
            u = np.zeros(2)
            if not self._stale_reported:
                self.get_logger().warning(
                    f"no cmd_vel for more than cmd_timeout={self._cmd_timeout} s: "
                    "commands are stale, the robot stopped")
                self._stale_reported = True
        self._q = model.step(self._q, u, self._robot, dt)
        self._publish_odom(self.get_clock().now().to_msg(), u)

    def _republish_lockstep_odom(self) -> None:
        """Re-publish the current step's odometry: before the first command, or after a stall."""
        if self._last_lockstep is None:
            return
        stalled = (self._use_stamped and time.monotonic() - self._lockstep_published_at
                   >= LOCKSTEP_STALL_REPUBLISH_PERIOD)
        if self._waiting_for_command or stalled:
            clock, odom = self._last_lockstep
            self._clock_pub.publish(clock)
            self._odom_pub.publish(odom)
            self._lockstep_published_at = time.monotonic()

    def _on_reset(self, request, response):
        self._reset_state()
        if self._lockstep:
            self._publish_lockstep_odom()
            self._republish_timer.reset()
        response.success = True
        response.message = f"reset to initial pose {self._initial_pose.tolist()}"
        self.get_logger().info(response.message)
        return response

    # ------------------------------------------------------------------ publishing

    def _publish_lockstep_odom(self) -> None:
        """Publish ``/clock`` and the odometry at the simulated time ``k h``."""
        # k * h computed afresh each step (no accumulated rounding) [ns].
        stamp = _time_msg_from_ns(round(self._steps * self._control_period * _NS_PER_S))
        clock = ClockMsg(clock=stamp)
        self._clock_pub.publish(clock)
        odom = self._publish_odom(stamp, self._u if self._steps > 0 else np.zeros(2))
        self._last_lockstep = (clock, odom)
        self._lockstep_published_at = time.monotonic()

    def _publish_odom(self, stamp: TimeMsg, u: np.ndarray) -> Odometry:
        """Publish the (optionally noisy) pose and the body twist applied with ``u``."""
        x, y, theta = (float(c) for c in self._q)
        if self._sigma_position > 0.0 or self._sigma_heading > 0.0:
            noise = self._rng.standard_normal(3)
            x += self._sigma_position * float(noise[0])
            y += self._sigma_position * float(noise[1])
            theta += self._sigma_heading * float(noise[2])
        v, omega = model.wheels_to_twist(u, self._robot)  # [m/s], [rad/s]

        msg = Odometry()
        msg.header.stamp = stamp
        msg.header.frame_id = self._odom_frame
        msg.child_frame_id = self._base_frame
        msg.pose.pose.position.x = x
        msg.pose.pose.position.y = y
        qx, qy, qz, qw = model.quaternion_from_yaw(theta)
        msg.pose.pose.orientation.x = qx
        msg.pose.pose.orientation.y = qy
        msg.pose.pose.orientation.z = qz
        msg.pose.pose.orientation.w = qw
        cov = [0.0] * 36  # row-major (x, y, z, rot x, rot y, rot z)
        cov[0] = cov[7] = self._sigma_position ** 2  # [m^2]
        cov[35] = self._sigma_heading ** 2           # [rad^2]
        msg.pose.covariance = cov
        msg.twist.twist.linear.x = float(v)
        msg.twist.twist.angular.z = float(omega)
        self._odom_pub.publish(msg)
        return msg


def main(args=None) -> int:
    """Entry point of the ``epuck_sim`` executable (exit code 2 on invalid parameters)."""
    return run_node(NODE_NAME, EpuckSimNode, args)


if __name__ == "__main__":
    sys.exit(main())
