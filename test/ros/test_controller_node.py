"""
In-process tests of the ``lti_controller`` node over DDS.

Each test runs in a fresh context with one executor holding the controller and a probe
that publishes odometry and records ``cmd_vel`` and ``~/wheel_speeds`` (the ``harness``
fixture of ``conftest.py``); every wait is bounded by a deadline.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import Twist, TwistStamped  # noqa: E402
from nav_msgs.msg import Path  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from ddmr_lti_controller import model  # noqa: E402
from ddmr_lti_controller.features import Features  # noqa: E402
from ddmr_lti_controller.gains import Gains, write_gains  # noqa: E402
from helpers import kanayama_closed_form, write_scenario  # noqa: E402
from ros_helpers import (K_A, K_B, ROBOT, TOL, WAIT, expected_u, gains_params,  # noqa: E402
                         odom_msg, spin_until, twist_of)


def body_twist(u) -> tuple:
    """Return ``(v, omega) = ((r/2)(u_R + u_L), (r/l)(u_R - u_L))`` of wheel speeds."""
    r, base = ROBOT.wheel_radius, ROBOT.wheel_base
    return 0.5 * r * (u[0] + u[1]), r / base * (u[0] - u[1])


# ------------------------------------------------------------------------- the law

def test_command_is_saturated_law_and_twist_over_dds(harness):
    ctrl = harness.start(max_pose_jump=100.0, extra=gains_params(K_A))  # poses far apart
    np.testing.assert_array_equal(ctrl.K, K_A)
    # last saturates
    for k, q in enumerate([(0.3, -0.2, 0.5), (1.2, 0.4, -1.0), (-8.0, 3.0, 0.1)]):
        u, cmd = harness.exchange(odom_msg(*q, t=0.4 * k))
        expected = expected_u(K_A, q)
        np.testing.assert_allclose(u, expected, rtol=0, atol=TOL)
        v, w = body_twist(expected)
        assert twist_of(cmd) == pytest.approx((float(v), float(w)), abs=TOL)
        assert isinstance(cmd, Twist)
    assert np.max(np.abs(u)) == ROBOT.max_wheel_speed
    # exactly one command per odometry message: a sentinel odometry is answered fourth (the
    # messages of one publisher arrive in order, so an extra command would come before it)
    sentinel = (0.1, 0.0, 0.0)
    u, _ = harness.exchange(odom_msg(*sentinel, t=2.0))
    np.testing.assert_allclose(u, expected_u(K_A, sentinel), atol=TOL)
    assert len(harness.wheels) == 4 and len(harness.cmds) == 4


def test_use_stamped_publishes_twist_stamped(harness):
    harness.start(stamped=True, base_frame="base_footprint", extra=gains_params(K_A))
    q = (0.2, 0.1, 0.3)
    u, cmd = harness.exchange(odom_msg(*q))
    assert isinstance(cmd, TwistStamped)
    assert cmd.header.frame_id == "base_footprint"
    v, w = body_twist(expected_u(K_A, q))
    assert twist_of(cmd) == pytest.approx((float(v), float(w)), abs=TOL)


def test_heading_is_unwrapped_continuously(harness):
    ctrl = harness.start(extra=gains_params(K_A))
    # first yaw used as is; then the yaw crosses +pi -> continuous heading beyond pi
    headings = [3.0, 3.3, 3.6, 4.5, 5.5, 2 * math.pi + 0.5]  # steps < pi
    for k, theta in enumerate(headings):
        q = (0.1, 0.0, theta)
        u, _ = harness.exchange(odom_msg(*q, t=0.4 * k))
        np.testing.assert_allclose(u, expected_u(K_A, q), atol=1e-9)
    assert ctrl.core.heading == pytest.approx(headings[-1], abs=1e-12)


def test_partial_observation_affine_features_from_parameters(harness):
    feats = Features("pose_affine", ("x", "theta"))
    K = np.array([[-1.0, 0.5, 0.2], [-0.5, -0.7, 0.1]])  # columns x, theta, 1
    ctrl = harness.start(features="pose_affine", observed=["theta", "x"], extra=gains_params(K))
    assert ctrl.core.features == feats
    q = (0.4, -3.0, 0.25)
    u, _ = harness.exchange(odom_msg(*q))
    np.testing.assert_allclose(u, expected_u(K, q, feats), atol=TOL)


def test_gains_file_overrides_parameters(harness, tmp_path):
    path = str(tmp_path / "gains.yaml")
    feats = Features("pose_affine")
    K = np.array([[-10.0, 5.0, 2.0, 3.0], [-5.0, -7.0, 1.0, -2.0]])
    write_gains(path, Gains(K, feats, "scale", model.RobotParams(0.0205, 0.052, 5.0), 0.4))
    ctrl = harness.start(gains_file=path, max_wheel_speed=5.0, saturation="clip",
                         extra=gains_params(K_A))
    np.testing.assert_array_equal(ctrl.K, K)
    assert ctrl.get_parameter("features").value == "pose_affine"
    assert ctrl.get_parameter("saturation").value == "scale"
    assert ctrl.get_parameter("max_wheel_speed").value == 5.0
    assert list(ctrl.get_parameter("gain_matrix").value) == list(np.ravel(K))
    q = (1.0, -1.0, 0.5)  # saturates: the scale mode keeps the ratio of the wheels
    u, _ = harness.exchange(odom_msg(*q))
    np.testing.assert_allclose(u, expected_u(K, q, feats, 5.0, "scale"), atol=TOL)
    assert np.max(np.abs(u)) == pytest.approx(5.0)


@pytest.mark.parametrize("name, given", [("max_wheel_speed", 6.28), ("wheel_base", 0.05694),
                                         ("wheel_radius", 0.02)])
def test_a_gains_file_for_another_robot_is_refused_at_start(harness, tmp_path, name, given):
    """The robot K was synthesised for is no default to override: both values are named."""
    from rclpy.exceptions import InvalidParameterValueException

    path = str(tmp_path / "gains.yaml")
    write_gains(path, Gains(K_A, Features(), "clip", ROBOT, 0.4))
    with pytest.raises(InvalidParameterValueException) as err:
        harness.start(gains_file=path, **{name: given})
    text = str(err.value)
    assert f"{name} = {getattr(ROBOT, name)!r}" in text and f"{name} = {given!r}" in text, text
    # the robot's own values are accepted
    ctrl = harness.start(gains_file=path, node_name="matching", **{name: getattr(ROBOT, name)})
    assert ctrl.get_parameter(name).value == getattr(ROBOT, name)


def test_without_robot_parameters_the_gains_files_robot_is_taken(harness, tmp_path):
    path = str(tmp_path / "gains.yaml")
    robot = model.RobotParams(0.02, 0.05685, 7.53)  # the e-puck2's, not the defaults
    write_gains(path, Gains(K_A, Features(), "clip", robot, 0.064))
    ctrl = harness.start(gains_file=path)
    for name in ("wheel_radius", "wheel_base", "max_wheel_speed"):
        assert ctrl.get_parameter(name).value == getattr(robot, name)
    assert ctrl.core.robot == robot


# ------------------------------------------------------------------------- gain changes

def test_reload_gains_service_applies_good_file_and_rejects_bad_ones(harness, tmp_path):
    path = tmp_path / "gains.yaml"
    write_gains(str(path), Gains(K_A, Features(), "clip", ROBOT, 0.4))
    ctrl = harness.start(gains_file=str(path))
    np.testing.assert_array_equal(ctrl.K, K_A)
    service = "/lti_controller/reload_gains"

    write_gains(str(path), Gains(K_B, Features(), "clip", ROBOT, 0.4))
    reply = harness.call(Trigger, service, Trigger.Request())
    assert reply.success, reply.message
    np.testing.assert_array_equal(ctrl.K, K_B)
    q = (0.3, 0.2, -0.4)
    u, _ = harness.exchange(odom_msg(*q))
    np.testing.assert_allclose(u, expected_u(K_B, q), atol=TOL)

    good = path.read_text()
    bad_files = {
        "malformed": ("lti_controller: {ros__parameters: [unclosed", "malformed YAML"),
        "missing": ("lti_controller:\n  ros__parameters:\n    features: pose\n", "missing key"),
        "size": (good.replace("gain_matrix: [", "gain_matrix: [1.0, "), "need 6"),
        "nan": ("lti_controller:\n  ros__parameters:\n    features: pose\n"
                "    gain_matrix: [1.0, .nan, 0.0, 0.0, 0.0, 0.0]\n", "finite"),
        "features": (good.replace('features: "pose"', 'features: "pose_affine"'), "features"),
    }
    for label, (text, fragment) in bad_files.items():
        path.write_text(text)
        reply = harness.call(Trigger, service, Trigger.Request())
        assert not reply.success, label
        assert fragment in reply.message, (label, reply.message)
        np.testing.assert_array_equal(ctrl.K, K_B)
    path.unlink()
    reply = harness.call(Trigger, service, Trigger.Request())
    assert not reply.success and "cannot read" in reply.message
    u, _ = harness.exchange(odom_msg(*q, t=0.4))
    np.testing.assert_allclose(u, expected_u(K_B, q), atol=TOL)


def test_bad_gain_matrix_rejected_with_reason_old_K_stays(harness):
    ctrl = harness.start(extra=gains_params(K_A))
    cases = [([1.0, 2.0, 3.0], "need 6"), ([1.0] * 8, "need 6"),
             ([0.0, 1.0, float("nan"), 0.0, 0.0, 0.0], "gain_matrix[2] is nan"),
             ([0.0, 1.0, 0.0, float("inf"), 0.0, 0.0], "finite")]
    for values, fragment in cases:
        result = ctrl.set_parameters([Parameter("gain_matrix", value=values)])[0]
        assert not result.successful
        assert fragment in result.reason, result.reason
        np.testing.assert_array_equal(ctrl.K, K_A)
        assert list(ctrl.get_parameter("gain_matrix").value) == list(np.ravel(K_A))
    # the same through the node's parameter service over DDS
    request = SetParameters.Request(parameters=[
        Parameter("gain_matrix",
                  value=[1.0, float("nan"), 0.0, 0.0, 0.0, 0.0]).to_parameter_msg()])
    reply = harness.call(SetParameters, "/lti_controller/set_parameters", request)
    assert not reply.results[0].successful and "nan" in reply.results[0].reason
    np.testing.assert_array_equal(ctrl.K, K_A)
    q = (0.5, -0.5, 0.2)
    u, _ = harness.exchange(odom_msg(*q))
    np.testing.assert_allclose(u, expected_u(K_A, q), atol=TOL)
    # a valid runtime change is applied to the very next command
    assert ctrl.set_parameters(gains_params(K_B))[0].successful
    u, _ = harness.exchange(odom_msg(*q, t=0.4))
    np.testing.assert_allclose(u, expected_u(K_B, q), atol=TOL)


# ------------------------------------------------------------------------- triggers, outputs

def test_timer_trigger_commands_the_latest_odometry_and_keeps_it_alive(harness):
    """
    Trigger timer: a command every control_period from the latest odometry.

    The command in force is re-published every cmd_keepalive_period in between
    (cmd_vel only).
    """
    h = 0.2  # [s]
    ctrl = harness.start(trigger="timer", control_period=h, cmd_keepalive_period=0.05,
                         extra=gains_params(K_A))
    q = [0.2, 0.1, 0.0]
    timer = harness.probe.create_timer(0.02, lambda: harness.odom_pub.publish(odom_msg(*q)))
    assert spin_until(harness.executor, lambda: len(harness.wheels) >= 4
                      and ctrl.output.keepalive_count >= 4, 10 * WAIT)
    harness.probe.destroy_timer(timer)
    for u in harness.wheels:  # every control update is the law on the latest pose
        np.testing.assert_allclose(u, expected_u(K_A, q), atol=TOL)
    v, w = body_twist(expected_u(K_A, q))
    for cmd in harness.cmds:  # control updates and keep-alives: the same command
        assert twist_of(cmd) == pytest.approx((float(v), float(w)), abs=TOL)
    # every cmd_vel message is one of the two (wheel_speeds carry the control updates only)
    assert spin_until(harness.executor, lambda: len(harness.cmds)
                      == ctrl.output.command_count + ctrl.output.keepalive_count, WAIT)
    assert len(harness.wheels) <= ctrl.output.command_count


@pytest.mark.parametrize("trigger, period, keepalive, runs, says", [
    ("timer", 0.2, 0.05, True, "keep-alive every 0.05 s"),
    ("timer", 0.064, 0.1, False, "is not below control_period = 0.064 s, so every control "
     "update re-publishes the command, every 0.064 s"),
    ("odom", 0.064, 0.1, False, "applies to trigger timer only"),
    ("timer", 0.064, 0.0, False, "keep-alive off")])
def test_the_keepalive_is_never_off_silently(harness, trigger, period, keepalive, runs, says):
    """With the shipped 0.1 s at h = 0.064 s no keep-alive runs, and the start says why."""
    ctrl = harness.start(trigger=trigger, control_period=period,
                         cmd_keepalive_period=keepalive, extra=gains_params(K_A))
    assert (ctrl._keepalive_timer is not None) == runs
    assert says in ctrl.keepalive_note, ctrl.keepalive_note


@pytest.mark.parametrize("stamped", [False, True], ids=["twist", "twist_stamped"])
@pytest.mark.parametrize("trigger", ["odom", "timer"])
def test_a_cmd_vel_subscriber_of_the_other_type_is_named_once(harness, stamped, trigger):
    """A receiver that wants the other Twist type gets a warning naming use_stamped."""
    ctrl = harness.start(stamped=stamped, trigger=trigger, extra=gains_params(K_A))
    # a participant of its own, as a driver is (one participant cannot hold one topic name
    # with two types)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    receiver = rclpy.create_node("wrong_receiver", context=ctx, start_parameter_services=False)
    try:
        receiver.create_subscription(Twist if stamped else TwistStamped, "cmd_vel",
                                     lambda m: None, 1)
        wanted = "geometry_msgs/msg/" + ("Twist" if stamped else "TwistStamped")
        assert spin_until(harness.executor, lambda: ctrl.type_mismatches, 10 * WAIT), \
            "no mismatch found"
        assert set(ctrl.type_mismatches) == {("/wrong_receiver", wanted)}
        text = ctrl.type_mismatches[("/wrong_receiver", wanted)]
        assert f"use_stamped: {'false' if stamped else 'true'}" in text, text
        # the probe's own subscriber has the controller's type and is not reported
        assert ctrl.output.other_type_subscribers() == [("/wrong_receiver", wanted)]
        ticks = ctrl.watchdog_ticks  # two more graph checks (1 s each; the watchdog 50 ms)
        spin_until(harness.executor, lambda: ctrl.watchdog_ticks > ticks + 50, 20 * WAIT)
        assert len(ctrl.type_mismatches) == 1  # named once
    finally:
        receiver.destroy_node()
        rclpy.shutdown(context=ctx)


def test_a_cmd_vel_subscriber_of_no_command_type_gets_no_use_stamped_advice(harness):
    from std_msgs.msg import String

    ctrl = harness.start(extra=gains_params(K_A))
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    receiver = rclpy.create_node("odd_receiver", context=ctx, start_parameter_services=False)
    try:
        receiver.create_subscription(String, "cmd_vel", lambda m: None, 1)
        assert spin_until(harness.executor, lambda: ctrl.type_mismatches, 10 * WAIT)
        (text,) = ctrl.type_mismatches.values()
        assert "'std_msgs/msg/String', which is no command type" in text, text
        assert "use_stamped: " not in text
    finally:
        receiver.destroy_node()
        rclpy.shutdown(context=ctx)


@pytest.mark.parametrize("odometry", [False, True], ids=["none", "some"])
def test_no_odometry_at_all_is_said_once(harness, odometry):
    from ddmr_lti_controller.ros.controller_node import NO_ODOMETRY_WARNING

    ctrl = harness.start(extra=gains_params(K_A))
    if odometry:
        harness.exchange(odom_msg(0.1, 0.0, 0.0))
    ctrl._started_wall -= NO_ODOMETRY_WARNING  # as if the start were that long ago
    checks = ctrl.watchdog_ticks
    # the graph check runs every second: wait for two of them (the watchdog counts 50 ms)
    assert spin_until(harness.executor, lambda: ctrl.no_odometry_said
                      or ctrl.watchdog_ticks > checks + 50, 20 * WAIT)
    assert ctrl.no_odometry_said == (not odometry)


def test_odometry_in_other_frames_is_named_once_and_still_used(harness):
    ctrl = harness.start(extra=gains_params(K_A))
    q = (0.2, 0.1, 0.3)
    harness.exchange(odom_msg(*q))
    assert ctrl.frame_mismatch is None  # odom -> base_link, the defaults
    msg = odom_msg(*q, t=0.4)
    msg.header.frame_id, msg.child_frame_id = "world", "b" * 10_000
    u, _ = harness.exchange(msg)
    np.testing.assert_allclose(u, expected_u(K_A, q), atol=TOL)  # the pose is used
    assert ctrl.frame_mismatch == ("'world'", "'" + "b" * 64 + "'...")  # bounded in the log
    msg = odom_msg(*q, t=0.8)
    msg.header.frame_id = "map"
    harness.exchange(msg)
    assert ctrl.frame_mismatch[0] == "'world'"  # said once: the first stays


def test_scenario_file_publishes_paths_and_tracking_error(harness, tmp_path):
    from ddmr_lti_controller.scenario import load_scenario

    scenario_file = write_scenario(tmp_path, duration=4.0)
    scenario = load_scenario(scenario_file)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    desired, driven, errors = [], [], []
    harness.probe.create_subscription(Path, "/lti_controller/desired_path", desired.append,
                                      latched)
    harness.probe.create_subscription(Path, "/lti_controller/driven_path", driven.append,
                                      harness.qos)
    harness.probe.create_subscription(Float64, "/lti_controller/tracking_error",
                                      lambda m: errors.append(m.data), harness.qos)
    ctrl = harness.start(scenario_file=scenario_file, extra=gains_params(K_A))
    assert spin_until(harness.executor,
                      lambda: ctrl._tracking._error_pub.get_subscription_count() > 0
                      and ctrl._tracking._driven_pub.get_subscription_count() > 0, WAIT)
    t_first = 100.0  # [s] reference time is measured from the first odometry stamp
    poses = [(-1.5, 0.0, 0.0), (-1.45, 0.02, 0.1), (-1.4, 0.05, 0.2)]
    for k, q in enumerate(poses):
        harness.exchange(odom_msg(*q, t=t_first + 0.4 * k))
    assert spin_until(harness.executor, lambda: len(errors) == 3 and len(driven) == 3
                      and len(desired) == 1, WAIT)
    ref = scenario.trajectory.pose(np.array([0.0, 0.4, 0.8]))
    expected = [math.hypot(q[0] - r[0], q[1] - r[1]) for q, r in zip(poses, ref)]
    assert errors == pytest.approx(expected, abs=1e-12)
    path = desired[0]
    assert path.header.frame_id == "odom" and len(path.poses) == scenario.n_steps + 1
    last = path.poses[-1]
    assert last.pose.position.x == pytest.approx(scenario.reference()[-1, 0])
    assert last.header.stamp.sec == int(t_first + scenario.duration)
    assert [len(p.poses) for p in driven] == [1, 2, 3]
    assert [p.pose.position.x for p in driven[-1].poses] == pytest.approx([q[0] for q in poses])


def test_kanayama_mode_uses_reference_at_odometry_time(harness, tmp_path):
    """``controller_mode: kanayama`` over DDS: Kanayama's formula on the reference at the stamp."""
    from ddmr_lti_controller.scenario import load_scenario

    scenario_file = write_scenario(tmp_path, duration=4.0)
    traj = load_scenario(scenario_file).trajectory  # a line: its twist is its arc's
    gains = [1.4, 450.0, 29.7]
    harness.start(controller_mode="kanayama", scenario_file=scenario_file, kanayama_gains=gains)
    unsaturated = 0
    for k, offset in enumerate([(-0.5, 0.0, -0.785), (-0.45, 0.02, -0.485),
                                (0.001, -0.0005, 0.01)]):
        t = 0.4 * k
        q_ref = traj.pose(np.array([t]))[0]
        q = tuple(q_ref + offset)
        u, _ = harness.exchange(odom_msg(*q, t=5.0 + t))
        v_r, w_r = traj.twist(np.array([t]))
        expected = kanayama_closed_form(q, [*q_ref, v_r[0], w_r[0]], gains, ROBOT)[0]
        np.testing.assert_allclose(u, expected, rtol=0, atol=TOL)
        unsaturated += np.max(np.abs(u)) < ROBOT.max_wheel_speed
    assert np.any(u != 0.0) and unsaturated >= 1
