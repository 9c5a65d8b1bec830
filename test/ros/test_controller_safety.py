"""
Safety behaviour of the ``lti_controller`` node, faults injected through a real DDS publisher.

* odometry timeout -> one zero command, hold (nothing published), resume;
* non-finite odometry, zero-norm quaternion, position jump -> ignored, zero command;
* non-unit quaternion -> normalised and used;
* no command that is non-finite or beyond +-max_wheel_speed leaves the node (a DDS round
  of faulty messages; the property test over all inputs is ``test/core/test_controller.py``);
* invalid parameter values: at start the node fails naming the parameter, at runtime
  they are rejected with a reason and the old value stays.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.exceptions import (InvalidParameterTypeException,  # noqa: E402
                              InvalidParameterValueException)
from rclpy.parameter import Parameter  # noqa: E402

from ddmr_lti_controller import model  # noqa: E402
from ddmr_lti_controller import step_model as sm  # noqa: E402
from ddmr_lti_controller.ros import conversions as cv  # noqa: E402
from ddmr_lti_controller.ros.controller_node import LtiControllerNode  # noqa: E402
from helpers import PAPER  # noqa: E402
from ros_helpers import (K_A, ROBOT, WAIT, expected_u, gains_params, odom_msg,  # noqa: E402
                         spin_until)

NAN, INF = float("nan"), float("inf")


def assert_zero(u, cmd):
    assert np.all(u == 0.0), u
    assert cmd.linear.x == 0.0 and cmd.angular.z == 0.0


def assert_safe(u, v, w, umax):
    """Assert a command may leave the controller: finite and within +-umax (also via the twist)."""
    u = np.asarray(u, dtype=float)
    assert u.shape == (2,)
    assert np.all(np.isfinite(u)), u
    assert np.all(np.abs(u) <= umax), (u, umax)
    assert math.isfinite(v) and math.isfinite(w), (v, w)
    back = np.array(sm.twist_to_wheels(v, w, ROBOT.wheel_radius, ROBOT.wheel_base))  # [rad/s]
    assert np.all(np.abs(back) <= umax * (1.0 + 1e-12)), (back, umax)


# ------------------------------------------------------------------------- timeout

def wait_watchdog_runs(harness, ctrl, runs: int) -> None:
    """
    Wait until the controller's watchdog ran ``runs`` more times.

    It had every chance to publish then; this replaces waiting a wall-clock time
    that proves nothing on a stalled machine.
    """
    target = ctrl.watchdog_ticks + runs
    assert spin_until(harness.executor, lambda: ctrl.watchdog_ticks >= target, 10 * WAIT)


def test_odometry_timeout_publishes_one_zero_then_holds_and_resumes(harness):
    timeout = 0.3  # [s]
    ctrl = harness.start(odom_timeout=timeout, extra=gains_params(K_A))
    q = (0.3, -0.2, 0.4)
    for k in range(2):
        u, _ = harness.exchange(odom_msg(*q, t=0.4 * k))
        np.testing.assert_allclose(u, expected_u(K_A, q), atol=1e-12)
    n = len(harness.wheels)
    # silence: exactly one zero command after odom_timeout, then nothing (hold)
    assert spin_until(harness.executor, lambda: len(harness.wheels) > n, timeout + WAIT)
    assert ctrl.holding
    assert_zero(harness.wheels[-1], harness.cmds[-1])
    wait_watchdog_runs(harness, ctrl, 20)  # 1 s of watchdog periods while holding
    # odometry returns: its answer is the very next message after the zero (anything the
    # controller had published while holding would have arrived before it)
    q2 = (0.32, -0.18, 0.45)
    u, _ = harness.exchange(odom_msg(*q2, t=2.0))
    np.testing.assert_allclose(u, expected_u(K_A, q2), atol=1e-12)
    assert len(harness.wheels) == n + 2 and len(harness.cmds) == n + 2
    assert not ctrl.holding


def test_odometry_timeout_in_timer_mode_holds(harness):
    ctrl = harness.start(trigger="timer", control_period=0.05, odom_timeout=0.2,
                         extra=gains_params(K_A))
    q = (0.3, -0.2, 0.4)
    harness.odom_pub.publish(odom_msg(*q))
    assert spin_until(harness.executor, lambda: ctrl.holding and harness.wheels
                      and np.all(harness.wheels[-1] == 0.0), WAIT)
    n = len(harness.wheels)
    assert n >= 2
    np.testing.assert_allclose(harness.wheels[0], expected_u(K_A, q), atol=1e-12)
    wait_watchdog_runs(harness, ctrl, 10)  # the control timer ran as often: it held
    q2 = (0.31, -0.19, 0.41)
    harness.odom_pub.publish(odom_msg(*q2, t=1.0))
    assert spin_until(harness.executor, lambda: len(harness.wheels) > n, WAIT)
    # the first command after the zero is the law on the returned odometry: nothing came between
    np.testing.assert_allclose(harness.wheels[n], expected_u(K_A, q2), atol=1e-12)


# ------------------------------------------------------------------------- bad odometry

@pytest.mark.parametrize("field,value", [
    ("pose.pose.position.x", NAN), ("pose.pose.position.y", INF), ("pose.pose.position.z", -INF),
    ("pose.pose.orientation.z", NAN), ("pose.pose.orientation.w", INF),
    ("twist.twist.linear.x", NAN), ("twist.twist.angular.z", -INF), ("twist.twist.linear.y", INF),
])
def test_non_finite_odometry_ignored_with_zero_command(harness, field, value):
    ctrl = harness.start(extra=gains_params(K_A))
    q = (0.3, -0.2, 0.4)
    u_good, _ = harness.exchange(odom_msg(*q))
    bad = odom_msg(*q, t=0.4)
    *path, last = field.split(".")
    obj = bad
    for name in path:
        obj = getattr(obj, name)
    setattr(obj, last, value)
    u, cmd = harness.exchange(bad)
    assert_zero(u, cmd)
    reason = ctrl.output.last_command.reason
    assert "non-finite" in reason and last in reason
    u, _ = harness.exchange(odom_msg(*q, t=0.8))
    np.testing.assert_allclose(u, u_good, atol=1e-12)


def test_zero_norm_quaternion_ignored(harness):
    ctrl = harness.start(extra=gains_params(K_A))
    q = (0.3, -0.2, 0.4)
    u_good, _ = harness.exchange(odom_msg(*q))
    for quat in [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1e-300, 0.0)]:
        u, cmd = harness.exchange(odom_msg(*q, quaternion=quat))
        assert_zero(u, cmd)
        assert "zero-norm" in ctrl.output.last_command.reason
    u, _ = harness.exchange(odom_msg(*q))
    np.testing.assert_allclose(u, u_good, atol=1e-12)


def test_non_unit_quaternion_is_normalised_and_used(harness):
    harness.start(extra=gains_params(K_A))
    q = (0.3, -0.2, 0.7)
    unit = np.array(model.quaternion_from_yaw(q[2]))
    for scale in (2.5, 0.01, 1e5):
        u, _ = harness.exchange(odom_msg(*q, quaternion=tuple(scale * unit)))
        np.testing.assert_allclose(u, expected_u(K_A, q), atol=1e-12)


def test_position_jump_ignored_with_zero_command(harness):
    ctrl = harness.start(max_pose_jump=0.2, extra=gains_params(K_A))
    q = (0.3, -0.2, 0.4)
    u_good, _ = harness.exchange(odom_msg(*q))
    for jump in [(0.3 + 0.25, -0.2), (0.3, 5.0), (-1e6, 1e6)]:
        u, cmd = harness.exchange(odom_msg(jump[0], jump[1], q[2]))
        assert_zero(u, cmd)
        assert "max_pose_jump" in ctrl.output.last_command.reason
    q2 = (0.45, -0.1, 0.4)  # 0.18 m from the last accepted position
    u, _ = harness.exchange(odom_msg(*q2))
    np.testing.assert_allclose(u, expected_u(K_A, q2), atol=1e-12)


# ------------------------------------------------------------------------- faulty messages

def _faulty_messages(seed: int = 7, count: int = 10) -> list:
    """
    Return a handful of odometry messages.

    They mix sane poses with NaN, inf, huge values, odd quaternions.
    """
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        msg = odom_msg(*rng.uniform(-1.0, 1.0, 2), rng.uniform(-4.0, 4.0), t=0.4 * i,
                       quaternion=tuple(rng.normal(size=4) * 10.0 ** rng.integers(-3, 3)))
        kind = i % 5
        if kind == 1:
            msg.pose.pose.position.x = NAN
        elif kind == 2:
            msg.pose.pose.position.y = 1e308 * rng.choice([-1, 1])
        elif kind == 3:
            msg.twist.twist.angular.z = INF
        elif kind == 4:
            msg.pose.pose.orientation.x = msg.pose.pose.orientation.y = 0.0
            msg.pose.pose.orientation.z = msg.pose.pose.orientation.w = 0.0
        out.append(msg)
    return out


def test_dds_round_faulty_messages_never_give_unsafe_commands(harness):
    umax = 3.0  # [rad/s]
    ctrl = harness.start(max_wheel_speed=umax, max_pose_jump=1e6,
                         extra=gains_params(np.array([[-40.0, 30.0, -20.0], [25.0, -35.0, 15.0]])))
    for msg in _faulty_messages():
        u, cmd = harness.exchange(msg)
        assert_safe(u, cmd.linear.x, cmd.angular.z, umax)
        v, w = sm.wheels_to_twist(u[0], u[1], ROBOT.wheel_radius, ROBOT.wheel_base)
        assert (cmd.linear.x, cmd.angular.z) == pytest.approx((float(v), float(w)), abs=1e-12)
    assert ctrl.output.command_count == 10
    reasons = [ctrl.core.command(cv.odometry_values(m), cv.stamp_to_ns(m.header.stamp)).reason
               for m in _faulty_messages()[1:5]]
    assert all(r is not None for r in reasons)


# ------------------------------------------------------------------------- parameters

@pytest.mark.parametrize("name,value", [
    ("gain_matrix", [1.0, 2.0, 3.0]),
    ("gain_matrix", [0.0, 0.0, float("nan"), 0.0, 0.0, 0.0]),
    ("features", "quadratic"),
    ("observed", ["x", "z"]),
    ("observed", []),
    ("saturation", "bogus"),
    ("trigger", "sometimes"),
    ("controller_mode", "pid"),
    ("wheel_radius", 0.0),
    ("max_wheel_speed", -1.0),
    ("control_period", 0.0),
    ("odom_timeout", float("inf")),
    ("max_pose_jump", 0.0),
    ("odom_frame", ""),
    ("kanayama_gains", [1.0, 2.0]),
    ("gains_file", "/nonexistent/gains.yaml"),
    ("scenario_file", "/nonexistent/scenario.yaml"),
])
def test_invalid_parameter_at_start_fails_naming_it(ros_context, name, value):
    overrides = [Parameter(name, value=value)]
    if name != "gain_matrix":  # valid gains, so that the one invalid value is what fails
        overrides += gains_params(K_A)
    with pytest.raises((InvalidParameterValueException, InvalidParameterTypeException)) as info:
        LtiControllerNode(context=ros_context, parameter_overrides=overrides)
    assert name in str(info.value)


@pytest.mark.parametrize("features", [[], [Parameter("features", value="pose_affine")]])
def test_no_gains_at_start_fails_naming_both_sources(ros_context, features):
    """
    Neither gains_file nor gain_matrix: the controller refuses to start.

    It would drive with K = 0; the message names both ways to give it a gain.
    """
    with pytest.raises(InvalidParameterValueException) as info:
        LtiControllerNode(context=ros_context, parameter_overrides=features)
    text = str(info.value)
    assert "gains_file" in text and "gain_matrix" in text and "no gains" in text, text
    assert ("2 x 4" if features else "2 x 3") in text
    # the Kanayama baseline needs no K
    node = LtiControllerNode(context=ros_context, parameter_overrides=features + [
        Parameter("controller_mode", value="kanayama"),
        Parameter("scenario_file", value=PAPER)])
    node.destroy_node()


def test_invalid_parameter_at_runtime_rejected_old_value_kept(harness):
    ctrl = harness.start(extra=gains_params(K_A))
    cases = [
        ("gain_matrix", [1.0], "need 6"),
        ("saturation", "bogus", "saturation"),
        ("max_wheel_speed", -2.0, "max_wheel_speed"),
        ("odom_timeout", 0.0, "odom_timeout"),
        ("max_pose_jump", -1.0, "max_pose_jump"),
        ("kanayama_gains", [1.0, float("nan"), 2.0], "kanayama_gains"),
        ("odom_frame", "my frame", "odom_frame"),
        ("features", "pose_affine", "read-only"),
        ("trigger", "timer", "read-only"),
        ("wheel_base", 0.1, "read-only"),
        ("control_period", 0.1, "read-only"),
    ]
    for name, value, fragment in cases:
        old = ctrl.get_parameter(name).value
        result = ctrl.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, name
        assert fragment in result.reason, (name, result.reason)
        new = ctrl.get_parameter(name).value
        assert (list(new) == list(old)) if not isinstance(old, (str, float, bool)) else new == old
    assert ctrl.core.robot.max_wheel_speed == 7.0 and ctrl.core.saturation == "clip"
    np.testing.assert_array_equal(ctrl.K, K_A)
    # a valid runtime change of the limit bounds the very next command
    assert ctrl.set_parameters([Parameter("max_wheel_speed", value=0.5)])[0].successful
    u, _ = harness.exchange(odom_msg(2.0, -1.0, 0.3))
    assert np.max(np.abs(u)) == 0.5


def test_executable_fails_with_clear_message_naming_the_parameter():
    """``python -m ddmr_lti_controller.ros.controller_node`` (the ``lti_controller`` script)."""
    env = dict(os.environ, RCUTILS_LOGGING_BUFFERED_STREAM="0", PYTHONUNBUFFERED="1")
    proc = subprocess.run(
        [sys.executable, "-m", "ddmr_lti_controller.ros.controller_node", "--ros-args",
         "-p", "trigger:=sometimes", "-r", "__node:=lti_controller_bad"],
        capture_output=True, text=True, env=env, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "trigger" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
