"""
In-process tests of the ``epuck_sim`` node (``ddmr_sim.sim_node``) over DDS.

Each test runs in a fresh context with one executor holding the simulator and a probe
(the ``sim_harness`` fixture); every wait is bounded by a deadline. The plant itself
(steps, ticks, timeouts, noise) is tested without ROS in ``test/core/test_simulator.py``.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import Twist, TwistStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.exceptions import InvalidParameterValueException  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock as ClockMsg  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from ddmr_lti_controller import model  # noqa: E402
from ddmr_lti_controller import step_model as sm  # noqa: E402
from ddmr_sim.sim_node import EpuckSimNode  # noqa: E402
from ros_helpers import spin_until  # noqa: E402

ROBOT = model.RobotParams()          # e-puck defaults, same as the node's
INITIAL = np.array([-1.5, 0.0, 0.0])  # node default initial_pose [m, m, rad]
H = 0.4                               # node default control_period [s]
TOL = 1e-12
WAIT = 5.0                            # generous bound [s] for a single exchange


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def pose_of(msg) -> np.ndarray:
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    return np.array([p.x, p.y, model.yaw_from_quaternion(o.x, o.y, o.z, o.w)])


def twist(v: float, omega: float) -> Twist:
    msg = Twist()
    msg.linear.x = float(v)
    msg.angular.z = float(omega)
    return msg


def applied(v: float, omega: float, mode: str = "clip") -> np.ndarray:
    """Saturated wheel speeds the simulator should apply for a twist command."""
    uR, uL = sm.twist_to_wheels(v, omega, ROBOT.wheel_radius, ROBOT.wheel_base)
    return np.array(sm.saturate(uR, uL, ROBOT.max_wheel_speed, mode == "scale")[:2])


def arc(q, v: float, omega: float, dt: float) -> np.ndarray:
    """Pose after ``dt`` [s] on the model's exact arc with the twist ``(v, omega)`` held."""
    return np.array(sm.arc_step(float(q[0]), float(q[1]), float(q[2]), v, omega, dt)[:3])


def step(q, u, dt: float = H) -> np.ndarray:
    """Pose after ``dt`` [s] with the wheel speeds ``u`` [rad/s] held: twist of (1), then arc."""
    v, omega = sm.wheels_to_twist(float(u[0]), float(u[1]), ROBOT.wheel_radius, ROBOT.wheel_base)
    return arc(q, v, omega, dt)


class SimHarness:
    """Simulator + probe node (cmd_vel publisher, odom and /clock recorder)."""

    def __init__(self, context):
        self.context = context
        self.executor = SingleThreadedExecutor(context=context)
        self.sim = None
        self.probe = rclpy.create_node("sim_probe", context=context)
        self.executor.add_node(self.probe)
        self.odom: list[Odometry] = []
        self.clock: list[ClockMsg] = []
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.probe.create_subscription(Odometry, "odom", self.odom.append, qos)
        self.probe.create_subscription(ClockMsg, "/clock", self.clock.append, qos)
        self.cmd_pub = None

    def start(self, stamped: bool = False, **params) -> EpuckSimNode:
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        if stamped:
            overrides.append(Parameter("use_stamped", value=True))
        self.sim = EpuckSimNode(context=self.context, parameter_overrides=overrides)
        self.executor.add_node(self.sim)
        self.cmd_pub = self.probe.create_publisher(
            TwistStamped if stamped else Twist, "cmd_vel",
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.stamped = stamped
        assert spin_until(self.executor, lambda: self.cmd_pub.get_subscription_count() > 0, WAIT)
        return self.sim

    def send(self, v: float, omega: float, stamp_ns: int = 0) -> None:
        msg = twist(v, omega)
        if self.stamped:
            stamped = TwistStamped()
            stamped.header.stamp.sec, stamped.header.stamp.nanosec = divmod(int(stamp_ns), 10**9)
            stamped.twist = msg
            msg = stamped
        self.cmd_pub.publish(msg)

    def moved(self) -> list[Odometry]:
        """Lockstep odometry after at least one step (simulated time > 0)."""
        return [m for m in self.odom if stamp_ns(m) > 0]

    def lockstep_send(self, v: float, omega: float, stamp_ns: int = 0) -> Odometry:
        """Send one command and wait for the one odometry message it produces."""
        before = len(self.moved())
        self.send(v, omega, stamp_ns)
        assert spin_until(self.executor, lambda: len(self.moved()) > before, WAIT)
        return self.moved()[-1]

    def close(self) -> None:
        for node in (self.sim, self.probe):
            if node is not None:
                self.executor.remove_node(node)
                node.destroy_node()
        self.executor.shutdown()


@pytest.fixture
def sim_harness(ros_context):
    h = SimHarness(ros_context)
    try:
        yield h
    finally:
        h.close()


def wait_initial_odom(h: SimHarness) -> Odometry:
    assert spin_until(h.executor, lambda: len(h.odom) > 0, WAIT), "no initial odometry"
    return h.odom[0]


# ------------------------------------------------------------------------- lockstep

def test_lockstep_publishes_initial_odometry_before_any_command(sim_harness):
    sim_harness.start(lockstep=True)
    first = wait_initial_odom(sim_harness)
    assert stamp_ns(first) == 0
    assert first.header.frame_id == "odom" and first.child_frame_id == "base_link"
    np.testing.assert_allclose(pose_of(first), INITIAL, atol=TOL)
    assert first.twist.twist.linear.x == 0.0 and first.twist.twist.angular.z == 0.0
    # Re-published for late joiners while no command has arrived.
    assert spin_until(sim_harness.executor, lambda: len(sim_harness.odom) >= 3, WAIT)
    assert all(stamp_ns(m) == 0 for m in sim_harness.odom)


def test_lockstep_one_odometry_per_command_matches_model(sim_harness):
    sim_harness.start(lockstep=True)
    wait_initial_odom(sim_harness)
    commands = [(0.05, 0.0), (0.05, 0.5), (0.02, -1.0), (0.0, 2.0), (-0.03, 0.1), (0.1, 0.0)]
    q = INITIAL.copy()
    for k, (v, w) in enumerate(commands, start=1):
        msg = sim_harness.lockstep_send(v, w)
        u = applied(v, w)
        q = step(q, u)
        assert stamp_ns(msg) == round(k * H * 1e9)
        p = msg.pose.pose
        np.testing.assert_allclose([p.position.x, p.position.y], q[:2], rtol=0, atol=TOL)
        qx, qy, qz, qw = model.quaternion_from_yaw(q[2])
        np.testing.assert_allclose(
            [p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w],
            [qx, qy, qz, qw], rtol=0, atol=TOL)
        v_app, w_app = ROBOT.wheel_to_twist @ u
        assert msg.twist.twist.linear.x == pytest.approx(float(v_app), abs=TOL)
        assert msg.twist.twist.angular.z == pytest.approx(float(w_app), abs=TOL)
    np.testing.assert_allclose(sim_harness.sim.pose, q, rtol=0, atol=TOL)
    # Exactly one message per command: a sentinel command's odometry is the next one
    sentinel = sim_harness.lockstep_send(0.0, 0.0)
    assert stamp_ns(sentinel) == round((len(commands) + 1) * H * 1e9)
    assert len(sim_harness.moved()) == len(commands) + 1
    sim_harness.odom.remove(sentinel)
    assert [stamp_ns(m) for m in sim_harness.moved()] == [
        round(k * H * 1e9) for k in range(1, len(commands) + 1)]
    # /clock carries the simulated time.
    assert spin_until(sim_harness.executor, lambda: sim_harness.clock and
                      sim_harness.clock[-1].clock.sec * 10**9 + sim_harness.clock[-1].clock.nanosec
                      == round((len(commands) + 1) * H * 1e9), WAIT)  # (the sentinel's step)


def test_lockstep_pure_rotation_quaternion(sim_harness):
    sim_harness.start(lockstep=True)
    wait_initial_odom(sim_harness)
    omega = 2.0  # [rad/s]; 5 steps of 0.4 s -> theta = 4 rad (beyond pi)
    for _ in range(5):
        msg = sim_harness.lockstep_send(0.0, omega)
    theta = 5 * H * omega
    np.testing.assert_allclose(sim_harness.sim.pose, [INITIAL[0], INITIAL[1], theta], atol=1e-12)
    o = msg.pose.pose.orientation
    expected = model.quaternion_from_yaw(theta)
    np.testing.assert_allclose([o.x, o.y, o.z, o.w], expected, atol=1e-12)
    assert o.x == 0.0 and o.y == 0.0
    assert math.isclose(o.z, math.sin(theta / 2), abs_tol=1e-12)
    assert math.isclose(model.yaw_from_quaternion(o.x, o.y, o.z, o.w),
                        sm.wrap(theta), abs_tol=1e-12)
    p = msg.pose.pose.position
    assert p.x == pytest.approx(INITIAL[0], abs=1e-12) and p.y == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("mode", ["clip", "scale"])
def test_lockstep_saturation_reflected_in_odom_twist(sim_harness, mode):
    sim_harness.start(lockstep=True, saturation=mode)
    wait_initial_odom(sim_harness)
    v, w = 0.2, 1.0  # [m/s], [rad/s]: wheels ~11.0 and ~8.5 rad/s > 7 rad/s
    wheels = sm.twist_to_wheels(v, w, ROBOT.wheel_radius, ROBOT.wheel_base)
    assert max(abs(wheels[0]), abs(wheels[1])) > ROBOT.max_wheel_speed
    msg = sim_harness.lockstep_send(v, w)
    u = applied(v, w, mode)
    assert np.max(np.abs(u)) == pytest.approx(ROBOT.max_wheel_speed)
    v_app, w_app = ROBOT.wheel_to_twist @ u
    assert msg.twist.twist.linear.x == pytest.approx(float(v_app), abs=TOL)
    assert msg.twist.twist.angular.z == pytest.approx(float(w_app), abs=TOL)
    assert msg.twist.twist.linear.x < v
    if mode == "scale":  # curvature kept
        assert msg.twist.twist.angular.z / msg.twist.twist.linear.x == pytest.approx(w / v)
    else:  # both wheels clipped to +u_max: straight line
        assert msg.twist.twist.angular.z == pytest.approx(0.0, abs=TOL)
    np.testing.assert_allclose(sim_harness.sim.pose, step(INITIAL, u), atol=TOL)


def test_lockstep_non_finite_command_is_ignored(sim_harness):
    """
    A non-finite command is never applied.

    In lockstep (no clock to time out on) its step is taken with the wheels
    stopped, so a NaN stream cannot keep an old command.
    """
    sim_harness.start(lockstep=True)
    wait_initial_odom(sim_harness)
    v, w = 0.05, 0.3
    sim_harness.lockstep_send(v, w)
    sim_harness.lockstep_send(float("nan"), 0.0)
    sim_harness.lockstep_send(0.01, float("inf"))
    last = sim_harness.lockstep_send(float("-inf"), float("nan"))
    q = step(INITIAL, applied(v, w))  # the only valid command moves it
    np.testing.assert_allclose(sim_harness.sim.pose, q, atol=TOL)
    np.testing.assert_allclose(pose_of(last), q, atol=TOL)
    assert last.twist.twist.linear.x == 0.0 and last.twist.twist.angular.z == 0.0
    after = sim_harness.lockstep_send(v, w)  # and a valid command afterwards applies again
    np.testing.assert_allclose(pose_of(after), step(q, applied(v, w)), atol=TOL)
    for msg in sim_harness.odom:
        values = [msg.pose.pose.position.x, msg.pose.pose.position.y,
                  msg.pose.pose.orientation.z, msg.pose.pose.orientation.w,
                  msg.twist.twist.linear.x, msg.twist.twist.angular.z]
        assert all(math.isfinite(x) for x in values)


def test_lockstep_twist_stamped_input(sim_harness):
    sim_harness.start(stamped=True, lockstep=True)
    wait_initial_odom(sim_harness)
    msg = sim_harness.lockstep_send(0.04, -0.7)
    np.testing.assert_allclose(pose_of(msg),
                               step(INITIAL, applied(0.04, -0.7)), atol=TOL)


def test_lockstep_stamped_drops_answers_to_stale_odometry(sim_harness):
    """
    A command must carry the stamp of the current step's odometry.

    A late answer to a re-published initial odometry (stamp 0 after the first
    step) adds no step.
    """
    sim_harness.start(stamped=True, lockstep=True)
    wait_initial_odom(sim_harness)
    first = sim_harness.lockstep_send(0.04, 0.3, stamp_ns=0)
    assert stamp_ns(first) == round(H * 1e9)
    n_moved = len(sim_harness.moved())
    sim_harness.send(0.04, 0.3, stamp_ns=0)  # stale: answers the odometry at t = 0
    assert spin_until(sim_harness.executor, lambda: sim_harness.sim.stale_commands == 1, WAIT)
    second = sim_harness.lockstep_send(0.04, 0.3, stamp_ns=round(H * 1e9))
    assert len(sim_harness.moved()) == n_moved + 1  # the stale answer added no step
    expected = step(step(INITIAL, applied(0.04, 0.3)), applied(0.04, 0.3))
    np.testing.assert_allclose(pose_of(second), expected, atol=TOL)


def test_reset_service_restores_initial_pose(sim_harness):
    sim_harness.start(lockstep=True, initial_pose=[0.3, -0.2, 1.0])
    initial = np.array([0.3, -0.2, 1.0])
    wait_initial_odom(sim_harness)
    sim_harness.lockstep_send(0.05, 0.4)
    sim_harness.lockstep_send(0.05, 0.4)
    assert not np.allclose(sim_harness.sim.pose, initial)

    client = sim_harness.probe.create_client(Trigger, "/epuck_sim/reset")
    assert spin_until(sim_harness.executor, client.service_is_ready, WAIT)
    n_before = len(sim_harness.odom)
    future = client.call_async(Trigger.Request())
    assert spin_until(sim_harness.executor, future.done, WAIT)
    assert future.result().success is True
    np.testing.assert_allclose(sim_harness.sim.pose, initial, atol=0)
    assert sim_harness.sim.sim.sim_time == 0.0

    # The initial odometry (time 0) is published again while waiting for a command.
    def republished():
        return [m for m in sim_harness.odom[n_before:] if stamp_ns(m) == 0]
    assert spin_until(sim_harness.executor, lambda: len(republished()) >= 2, WAIT)
    np.testing.assert_allclose(pose_of(republished()[0]), initial, atol=TOL)
    # Stepping restarts from the initial pose at simulated time h.
    sim_harness.odom.clear()
    msg = sim_harness.lockstep_send(0.0, 0.0)
    assert stamp_ns(msg) == round(H * 1e9)
    np.testing.assert_allclose(pose_of(msg), initial, atol=TOL)
    client.destroy()


def test_odom_noise_only_on_published_pose(sim_harness):
    sim_harness.start(lockstep=True, odom_noise=[0.01, 0.02], seed=7)
    first = wait_initial_odom(sim_harness)
    np.testing.assert_allclose(sim_harness.sim.pose, INITIAL, atol=0)
    assert not np.allclose(pose_of(first), INITIAL, atol=1e-9)
    assert np.all(np.abs(pose_of(first) - INITIAL) < 0.2)
    cov = first.pose.covariance
    assert cov[0] == pytest.approx(0.01 ** 2) and cov[7] == pytest.approx(0.01 ** 2)
    assert cov[35] == pytest.approx(0.02 ** 2)


# ------------------------------------------------------------------------- real time

def test_realtime_constant_command_moves_along_the_heading(sim_harness):
    """
    Real time over DDS: a constant command moves the robot straight along x.

    Every odometry message carries the applied twist, and the position never goes back.
    """
    sim_harness.start(rate=50.0)
    wait_initial_odom(sim_harness)
    v = 0.05  # [m/s], straight ahead from heading 0
    timer = sim_harness.probe.create_timer(0.1, lambda: sim_harness.send(v, 0.0))
    sim_harness.send(v, 0.0)

    def moving():
        return [m for m in sim_harness.odom if m.twist.twist.linear.x > 0.0]
    assert spin_until(sim_harness.executor, lambda: len(moving()) >= 10, WAIT)
    sim_harness.probe.destroy_timer(timer)
    xs = [m.pose.pose.position.x for m in moving()]
    assert all(b > a for a, b in zip(xs, xs[1:])), xs  # every moving tick advances
    for m in moving():
        assert m.pose.pose.position.y == pytest.approx(0.0, abs=1e-12)
        assert m.twist.twist.linear.x == pytest.approx(v, abs=TOL)


def test_realtime_odometry_is_the_pose_for_its_stamp(sim_harness):
    """
    Real time: each odometry pose is the exact arc from the previous one, over their stamps.

    The arc has the twist the message reports; to < 1e-9 m and < 1e-9 rad. The simulator
    integrates the time between the stamps it publishes, not a steady-clock interval read
    at another instant (1.5e-7 m apart at 5 cm/s when it did).
    """
    sim_harness.start(rate=50.0)
    wait_initial_odom(sim_harness)
    v, omega = 0.05, 0.8  # [m/s], [rad/s]: an arc
    timer = sim_harness.probe.create_timer(0.05, lambda: sim_harness.send(v, omega))
    sim_harness.send(v, omega)

    def moving():
        return [m for m in sim_harness.odom if m.twist.twist.angular.z > 0.0]
    assert spin_until(sim_harness.executor, lambda: len(moving()) >= 25, WAIT)
    sim_harness.probe.destroy_timer(timer)
    msgs = moving()
    checked = 0
    for a, b in zip(msgs, msgs[1:]):
        dt = (stamp_ns(b) - stamp_ns(a)) / 1e9
        predicted = arc(pose_of(a), b.twist.twist.linear.x, b.twist.twist.angular.z, dt)
        got = pose_of(b)
        assert np.hypot(*(got[:2] - predicted[:2])) < 1e-9, (dt, got, predicted)
        assert abs(sm.wrap(got[2] - predicted[2])) < 1e-9
        checked += 1
    assert checked >= 24


def test_realtime_stops_after_cmd_timeout(sim_harness):
    sim_harness.start(rate=50.0, cmd_timeout=0.2)
    wait_initial_odom(sim_harness)
    sim_harness.send(0.05, 0.5)
    assert spin_until(sim_harness.executor,
                      lambda: any(m.twist.twist.linear.x > 0 for m in sim_harness.odom), WAIT)
    # The command goes stale after 0.2 s: the simulator stops the robot
    assert spin_until(sim_harness.executor, lambda: sim_harness.sim.sim.stale, WAIT)
    n = len(sim_harness.odom)
    assert spin_until(sim_harness.executor, lambda: len(sim_harness.odom) >= n + 5, WAIT)
    tail = sim_harness.odom[-5:]
    for m in tail:
        assert m.twist.twist.linear.x == 0.0 and m.twist.twist.angular.z == 0.0
        np.testing.assert_array_equal(pose_of(m), pose_of(tail[0]))
    assert pose_of(tail[0])[0] > INITIAL[0]  # it did move before stopping


# ------------------------------------------------------------------------- parameters

@pytest.mark.parametrize("name,value", [
    ("rate", -1.0),
    ("initial_pose", [0.0, 0.0]),
    ("initial_pose", [0.0, float("nan"), 0.0]),
    ("saturation", "bogus"),
    ("odom_noise", [0.1, -0.1]),
    ("wheel_radius", 0.0),
    ("cmd_timeout", 0.0),
    ("actuation_latency", -0.1),
    ("actuation_latency", 0.5),  # beyond control_period (0.4 s): the rule between the two
    ("wheel_slip", [0.2, 0.1]),
    ("wheel_slip", [0.0, 1.0]),
    ("motor_time_constant", 0.001),  # below the lag model's least: the rule says why
    ("motor_time_constant", -0.1),
    ("encoder_resolution", -1),
])
def test_bad_parameter_at_start_raises_naming_it(ros_context, name, value):
    with pytest.raises(InvalidParameterValueException) as info:
        EpuckSimNode(context=ros_context, parameter_overrides=[Parameter(name, value=value)])
    assert name in str(info.value)


def test_runtime_invalid_values_rejected_and_old_value_kept(sim_harness):
    sim = sim_harness.start(lockstep=True)
    cases = [
        ("saturation", "bogus", "saturation"),
        ("odom_noise", [0.1], "odom_noise"),
        ("odom_noise", [-0.1, 0.0], "odom_noise"),
        ("initial_pose", [1.0, 2.0], "initial_pose"),
        ("max_wheel_speed", -1.0, "max_wheel_speed"),
        ("odom_frame", "", "odom_frame"),
        ("rate", 10.0, "read-only"),
        ("wheel_radius", 0.03, "read-only"),
        ("lockstep", False, "read-only"),
    ]
    for name, value, fragment in cases:
        old = sim.get_parameter(name).value
        result = sim.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, name
        assert fragment in result.reason, (name, result.reason)
        new = sim.get_parameter(name).value
        assert list(new) == list(old) if isinstance(old, (list, tuple)) or hasattr(
            old, "typecode") else new == old
    assert sim.sim.saturation == "clip"
    # A valid runtime change is applied.
    assert sim.set_parameters([Parameter("saturation", value="scale")])[0].successful
    assert sim.sim.saturation == "scale"
    assert sim.set_parameters([Parameter("max_wheel_speed", value=5.0)])[0].successful
    wait_initial_odom(sim_harness)
    msg = sim_harness.lockstep_send(0.2, 0.0)
    assert msg.twist.twist.linear.x == pytest.approx(ROBOT.wheel_radius * 5.0, abs=TOL)


# ------------------------------------------------------------------------- executable

def test_main_starts_and_exits_cleanly_on_sigint():
    """``python -m ddmr_sim.sim_node`` (what the ``epuck_sim`` script runs) handles Ctrl-C."""
    import os
    import selectors
    import signal
    import subprocess
    import sys

    env = dict(os.environ, RCUTILS_LOGGING_BUFFERED_STREAM="0", PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "ddmr_sim.sim_node", "--ros-args", "-p", "lockstep:=true",
         "-r", "__node:=epuck_sim_smoke"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    seen = []
    try:
        sel = selectors.DefaultSelector()
        sel.register(proc.stderr, selectors.EVENT_READ)
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and not any("simulator ready" in s for s in seen):
            if sel.select(timeout=0.2):
                line = proc.stderr.readline()
                if not line:
                    break
                seen.append(line)
        sel.close()
        assert any("simulator ready" in s for s in seen), "".join(seen)
        assert any("lockstep" in s for s in seen), "".join(seen)
        proc.send_signal(signal.SIGINT)
        _, rest = proc.communicate(timeout=15)
        assert proc.returncode == 0, "".join(seen) + rest
        assert "Traceback" not in rest, rest
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
