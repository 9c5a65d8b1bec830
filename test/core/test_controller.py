"""The controller core without ROS: measurement guards, the laws, settings, and a property test."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ddmr_lti_controller import model
from ddmr_lti_controller.controller import (CONTROL_LAWS, SPEED_ANCHOR_SPAN, ControllerCore,
                                            SettingError)
from ddmr_lti_controller.features import FEATURE_KINDS, Features
from ddmr_lti_controller.feedforward import FEEDFORWARD_MODES
from ddmr_lti_controller.odometry import ODOMETRY_FIELDS, planar_pose
from ddmr_lti_controller.reference import ScenarioReference, TimedReference
from ddmr_lti_controller.trajectory import Line
from helpers import kanayama_closed_form

ROBOT = model.RobotParams()
K_A = np.array([[-1.0, 0.5, -0.3], [-0.8, 0.4, 0.6]])
NAN, INF = float("nan"), float("inf")
LINE = Line((-1.0, 0.0), (1 / 30, 1 / 30))


def saturate(z, umax, saturation="clip"):
    """Return ``sat(z)``: each wheel clipped, or both scaled by ``max(1, max |z_i| / umax)``."""
    z = np.asarray(z, float)
    if saturation == "clip":
        return np.clip(z, -umax, umax)
    return z / max(1.0, float(np.max(np.abs(z))) / umax)


def twist_of(u, robot=ROBOT):
    """Return ``(v, omega) = ((r/2)(u_R + u_L), (r/l)(u_R - u_L))`` of wheel speeds."""
    r, base = robot.wheel_radius, robot.wheel_base
    return 0.5 * r * (u[0] + u[1]), r / base * (u[0] - u[1])


def wheels_of(v, w, robot=ROBOT):
    """Return the wheel speeds ``((v + w l/2) / r, (v - w l/2) / r)`` of a twist."""
    r, base = robot.wheel_radius, robot.wheel_base
    return np.array([(v + 0.5 * base * w) / r, (v - 0.5 * base * w) / r])


def values(x, y, yaw, quaternion=None, v=0.0, w=0.0) -> np.ndarray:
    """Return the 13 odometry numbers of a planar pose and twist."""
    q = model.quaternion_from_yaw(yaw) if quaternion is None else quaternion
    return np.array([x, y, 0.0, *q, v, 0.0, 0.0, 0.0, 0.0, w], dtype=float)


def core(**kw) -> ControllerCore:
    args = dict(K=K_A, features=Features(), robot=ROBOT)
    args.update(kw)
    return ControllerCore(**args)


def test_law_is_the_saturated_feature_map():
    c = core()
    for q in [(0.3, -0.2, 0.5), (1.2, 0.4, -1.0), (-8.0, 3.0, 0.1)]:
        cmd = c.command(values(*q), 0)
        expected = saturate(K_A @ np.array(q), ROBOT.max_wheel_speed, "clip")
        np.testing.assert_allclose(cmd.u, expected, rtol=0, atol=1e-12)
        v, w = twist_of(expected)
        assert (cmd.v, cmd.omega) == pytest.approx((float(v), float(w)), abs=1e-12)
        c.clear_jump_reference()
    assert np.max(np.abs(cmd.u)) == ROBOT.max_wheel_speed  # the last one saturates


def test_heading_is_unwrapped_and_time_runs_from_the_first_stamp():
    c = core(max_pose_jump=10.0, reference=ScenarioReference(LINE))
    for k, theta in enumerate([3.0, 3.3, 3.6, 4.5, 5.5, 2 * math.pi + 0.5]):
        pose, reason = c.measure(values(0.1, 0.0, theta), 7_000_000_000 + k * 400_000_000)
        assert reason is None
        assert pose[2] == pytest.approx(theta, abs=1e-12)  # continuous beyond pi
        t = c.reference.time(7_000_000_000 + k * 400_000_000, c.first_stamp_ns)
        assert t == pytest.approx(0.4 * k, abs=1e-12)


@pytest.mark.parametrize("index", range(13))
def test_any_non_finite_number_is_rejected_by_name(index):
    c = core()
    bad = values(0.3, -0.2, 0.4)
    bad[index] = NAN if index % 2 else -INF
    pose, reason = c.measure(bad, 0)
    assert pose is None and ODOMETRY_FIELDS[index] in reason and "non-finite" in reason
    cmd = c.command(bad, 0)
    assert not cmd.valid and np.all(cmd.u == 0.0)


def test_quaternions_zero_norm_rejected_non_unit_normalised():
    for quat in [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1e-300, 0.0)]:
        pose, reason = planar_pose(values(0.0, 0.0, 0.0, quaternion=quat))
        assert pose is None and "zero-norm" in reason
    unit = np.array(model.quaternion_from_yaw(0.7))
    for scale in (2.5, 0.01, 1e5, 1e200):
        pose, reason = planar_pose(values(0.3, -0.2, 0.0, quaternion=tuple(scale * unit)))
        assert reason is None and pose[2] == pytest.approx(0.7, abs=1e-12)


def test_position_jumps_are_rejected_until_the_reference_is_cleared():
    c = core(max_pose_jump=0.2)
    assert c.measure(values(0.3, -0.2, 0.4), 0)[1] is None
    for jump in [(0.55, -0.2), (0.3, 5.0), (-1e308, 1e308)]:
        pose, reason = c.measure(values(*jump, 0.4), 0)
        assert pose is None and "max_pose_jump" in reason
    assert c.measure(values(0.45, -0.1, 0.4), 0)[1] is None  # 0.18 m: accepted
    c.clear_jump_reference()  # after an odometry timeout
    assert c.measure(values(5.0, 5.0, 0.4), 0)[1] is None


NS = 1_000_000_000
V_LIM = 1.5 * ROBOT.wheel_radius * ROBOT.max_wheel_speed  # [m/s] the node's default guard


def test_odometry_faster_than_the_robot_is_refused_step_by_step_and_over_a_span():
    """
    Forged odometry 0.49 m apart: each step is under max_pose_jump, none is plausible.

    Twenty such messages in 0.6 s moved the believed pose 9.8 m before the speed guard.
    """
    c = core(speed_limit=V_LIM, position_noise=0.05)
    t0 = 100 * NS
    assert c.measure(values(0.0, 0.0, 0.0), t0)[1] is None
    accepted = [0.0]
    for k in range(1, 21):
        pose, reason = c.measure(values(0.49 * k, 0.0, 0.0), t0 + k * 30_000_000)
        if pose is not None:
            accepted.append(pose[0])
        elif k == 1:  # 0.49 m in 30 ms: within max_pose_jump, far beyond the robot's speed
            assert "more than the robot can" in reason and "m/s" in reason, reason
    assert max(accepted) == 0.0  # not one of them
    # creeping: every step just within the step bound, but not over the anchor's span
    c = core(speed_limit=V_LIM, position_noise=0.05)
    x, t, believed = 0.0, t0, []
    assert c.measure(values(x, 0.0, 0.0), t)[1] is None
    for _ in range(200):  # 4 s at 50 Hz, each step V_LIM * 0.02 + 0.049 m (2.2 m/s)
        x, t = x + V_LIM * 0.02 + 0.049, t + 20_000_000
        pose, _ = c.measure(values(x, 0.0, 0.0), t)
        if pose is not None:
            believed.append(pose[0])
    # what forged odometry can move the believed pose: v_lim + delta / span per second
    assert max(believed) <= (V_LIM + 0.05 / SPEED_ANCHOR_SPAN) * 4.0 + 0.05 + 1e-12
    # a real robot at its top speed, with position noise within delta, is never refused
    c = core(speed_limit=V_LIM, position_noise=0.05)
    rng = np.random.default_rng(3)
    v_top = ROBOT.wheel_radius * ROBOT.max_wheel_speed
    for k in range(500):
        noise = rng.uniform(-0.015, 0.015, 2)
        pose, reason = c.measure(values(v_top * 0.02 * k + noise[0], noise[1], 0.0),
                                 t0 + k * 20_000_000)
        assert reason is None, (k, reason)


def test_stamps_ahead_of_the_clock_are_refused_and_do_not_become_the_time_base():
    """One odometry stamped in 2038 no longer makes a valid Path "in the past"."""
    c = core(stamp_lead=1.4)
    now = 1_766_000_000 * NS  # the node's clock [ns]
    assert c.measure(values(0.0, 0.0, 0.0), now - 5_000_000, clock_ns=now)[1] is None
    pose, reason = c.measure(values(0.0, 0.0, 0.0), 2_147_000_000 * NS, clock_ns=now + NS)
    assert pose is None and "ahead of the node's clock" in reason and "1.4 s" in reason
    assert c.last_stamp_ns == now - 5_000_000
    assert c.measure(values(0.0, 0.0, 0.0), now + NS + 1_300_000_000,
                     clock_ns=now + NS)[1] is None  # within the lead
    # a plausible message stamped just within the lead does not make the real ones "older"
    c = core(stamp_lead=1.4, speed_limit=V_LIM, position_noise=0.05)
    v_top = ROBOT.wheel_radius * ROBOT.max_wheel_speed
    for k in range(150):  # the robot at top speed, 50 Hz, stamps 2 ms behind the clock
        clock = now + k * 20_000_000
        if k == 25:  # the forgery: the robot's own position, stamped 1.3 s ahead
            assert c.measure(values(v_top * 0.02 * k, 0.0, 0.0), clock + 1_300_000_000,
                             clock_ns=clock)[1] is None
        pose, reason = c.measure(values(v_top * 0.02 * k, 0.0, 0.0), clock - 2_000_000,
                                 clock_ns=clock)
        assert reason is None, (k, reason)
    # lockstep stamps (simulated time, far behind the clock) are not limited by it
    c = core(stamp_lead=1.4)
    assert c.measure(values(0.0, 0.0, 0.0), 400_000_000, clock_ns=now)[1] is None
    # from settings: max_stamp_lead + control_period
    settings = dict(controller_mode="lti", gain_matrix=np.ravel(K_A), wheel_radius=0.0205,
                    wheel_base=0.052, max_wheel_speed=7.0, saturation="clip",
                    max_pose_jump=0.5, kanayama_gains=[1, 1, 1], control_period=0.4,
                    speed_margin=1.5, max_position_noise=0.05, max_stamp_lead=1.0)
    c = ControllerCore.from_settings(settings, Features())
    assert c.stamp_lead_ns == 1_400_000_000
    assert c.speed_limit == pytest.approx(V_LIM, rel=1e-15)
    assert ControllerCore.from_settings(dict(settings, speed_margin=0.0),
                                        Features()).speed_limit is None


@pytest.mark.parametrize("saturation", model.SATURATION_MODES)
def test_kanayama_law_uses_the_reference_at_the_odometry_time(saturation):
    """
    ``controller_mode: kanayama`` is Kanayama's closed-form law on the reference at the stamp.

    The core runs the LTI law with Kanayama's K (``law_in_force``); each command equals his
    formula to round-off, unsaturated and saturated.
    """
    gains = (1.4, 450.0, 29.7)
    c = core(mode="kanayama", reference=ScenarioReference(LINE), kanayama_gains=gains,
             saturation=saturation)
    K, feats, ff = c.law_in_force()
    assert (feats.kind, ff) == ("tracking_error_kanayama", "twist") and K.shape == (2, 6)
    saturated = 0
    offsets = [(-0.5, 0.0, -0.785), (-0.45, 0.02, -0.485), (0.001, -0.0005, 0.01),
               (0.0, 0.0005, -0.02 + 4 * math.pi), (0.2, -0.3, 2.5)]  # from the reference
    for k, offset in enumerate(offsets):
        q_ref, v_r, w_r = LINE.at(0.4 * k)  # a line: its twist is the arc's of one period
        q = tuple(np.asarray(q_ref) + offset)
        cmd = c.command(values(*q), 5_000_000_000 + k * 400_000_000)
        expected = kanayama_closed_form(q, [*q_ref, v_r, w_r], gains, ROBOT, saturation)[0]
        np.testing.assert_allclose(cmd.u, expected, rtol=0, atol=1e-12)
        assert cmd.valid and (cmd.v, cmd.omega) == pytest.approx(twist_of(cmd.u), abs=1e-12)
        saturated += np.max(np.abs(cmd.u)) == ROBOT.max_wheel_speed
        c.clear_jump_reference()
    assert 1 <= saturated < 5  # some commands saturate, some do not
    # a runtime change of the gains changes Kanayama's K of the next command
    c.update(kanayama_gains=[0.5, 20.0, 4.0])
    q = (-0.3, 0.05, 0.4)
    cmd = c.command(values(*q), 7_400_000_000)
    q_ref, v_r, w_r = LINE.at(2.4)
    np.testing.assert_allclose(cmd.u, kanayama_closed_form(q, [*q_ref, v_r, w_r],
                                                           [0.5, 20.0, 4.0], ROBOT, saturation)[0],
                               rtol=0, atol=1e-12)


def test_a_robot_farther_than_max_tracking_error_is_stopped_until_a_new_reference():
    """The divergence guard: zero with its reason from then on, a new reference releases it."""
    c = core(mode="kanayama", reference=ScenarioReference(LINE), max_tracking_error=0.3,
             max_pose_jump=10.0, speed_limit=None)
    q_ref = LINE.at(0.0)[0]
    assert c.command(values(q_ref[0], q_ref[1] + 0.29, 0.0), 1_000_000_000).valid
    cmd = c.command(values(q_ref[0], q_ref[1] + 0.31, 0.0), 1_000_000_000)
    assert not cmd.valid and np.all(cmd.u == 0.0) and "0.310 m from its reference" in cmd.reason
    assert "max_tracking_error = 0.3 m" in c.stopped
    back = c.command(values(*q_ref), 1_000_000_000)  # on the reference again: still stopped
    assert back.reason == c.stopped and np.all(back.u == 0.0)
    c.set_reference(c.reference)  # the same reference delivered again: still stopped
    assert c.stopped is not None
    c.set_reference(ScenarioReference(LINE))  # a new reference drives it again
    assert c.stopped is None and c.command(values(*q_ref), 1_000_000_000).valid
    # a timed reference re-sent with the same stamps and poses is the same reference
    stamps, poses = [0, 10**9, 2 * 10**9], [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, 0.0]]
    timed = TimedReference(stamps, poses)
    assert timed.same_as(TimedReference(stamps, poses))
    assert not timed.same_as(TimedReference(stamps, [[0.0, 0.0, 0.0]] * 3))
    # 0, the default, turns the guard off
    assert core(mode="kanayama", reference=ScenarioReference(LINE)).command(
        values(q_ref[0] + 5.0, q_ref[1], 0.0), 1_000_000_000).valid


def test_runtime_updates_by_name():
    c = core()
    c.update(gain_matrix=np.ravel(2 * K_A), saturation="scale", max_wheel_speed=0.5,
             max_pose_jump=3.0, kanayama_gains=[1.0, 2.0, 3.0])
    np.testing.assert_array_equal(c.K, 2 * K_A)
    assert (c.saturation, c.robot.max_wheel_speed, c.max_pose_jump) == ("scale", 0.5, 3.0)
    assert c.kanayama_gains == (1.0, 2.0, 3.0)
    assert np.max(np.abs(c.command(values(2.0, -1.0, 0.3), 0).u)) == 0.5
    with pytest.raises(ValueError, match="need 6"):
        c.update(gain_matrix=[1.0, 2.0])
    np.testing.assert_array_equal(c.K, 2 * K_A)  # a refused K leaves the old one
    with pytest.raises(KeyError, match="wheel_base"):
        c.update(wheel_base=0.1)


SETTINGS = dict(controller_mode="lti", gain_matrix=None, wheel_radius=0.0205, wheel_base=0.052,
                max_wheel_speed=7.0, saturation="clip", max_pose_jump=0.5,
                kanayama_gains=[1.4, 450.0, 29.7], feedforward="none", control_period=0.4)


@pytest.mark.parametrize("features", [Features(), Features("pose_affine", ["x", "y"])])
def test_no_gains_is_refused_naming_both_sources(features):
    with pytest.raises(SettingError) as info:
        ControllerCore.from_settings(SETTINGS, features)
    assert info.value.name == "gain_matrix"
    text = str(info.value)
    assert "gains_file" in text and "gain_matrix" in text and f"2 x {features.dim}" in text
    kanayama = ControllerCore.from_settings(dict(SETTINGS, controller_mode="kanayama"), features,
                                            reference=ScenarioReference(LINE))
    assert kanayama.mode == "kanayama"  # needs no K
    with pytest.raises(SettingError) as info:
        ControllerCore.from_settings(dict(SETTINGS, controller_mode="kanayama"), features)
    assert info.value.name == "controller_mode" and "scenario_file" in str(info.value)
    with pytest.raises(SettingError) as info:  # a tracking-error map needs a reference too
        ControllerCore.from_settings(dict(SETTINGS, gain_matrix=[0.0] * 6),
                                     Features("tracking_error"))
    assert info.value.name == "features" and "reference" in str(info.value)


# ------------------------------------------------------------------------- property

_SPECIAL = [0.0, -0.0, NAN, INF, -INF, 1e308, -1e308, 1e-310, 1e154, 3.0e-200]
_component = st.one_of(st.floats(-5.0, 5.0), st.floats(allow_nan=True, allow_infinity=True),
                       st.sampled_from(_SPECIAL))


@st.composite
def odometry_numbers(draw):
    vals = [draw(_component) for _ in range(13)]
    if draw(st.booleans()):  # often a sane orientation, sometimes scaled
        yaw = draw(st.floats(-10.0, 10.0))
        scale = draw(st.sampled_from([1.0, 1.0, 3.0, 1e-6, 1e200]))
        vals[3:7] = [scale * c for c in model.quaternion_from_yaw(yaw)]
    return np.array(vals), draw(st.integers(0, 10**15))


_gain = st.one_of(st.floats(-50.0, 50.0), st.sampled_from([0.0, 1e6, -1e6, 1e300, -1e300]))


def assert_safe(cmd, umax):
    """Assert a command may leave the controller: finite and within +-umax (also via the twist)."""
    assert cmd.u.shape == (2,)
    assert np.all(np.isfinite(cmd.u)) and np.all(np.abs(cmd.u) <= umax), (cmd.u, umax)
    assert math.isfinite(cmd.v) and math.isfinite(cmd.omega)
    back = wheels_of(cmd.v, cmd.omega)  # what a receiver reconstructs
    assert np.all(np.abs(back) <= umax * (1.0 + 1e-12)), (back, umax)
    if not cmd.valid:
        assert np.all(cmd.u == 0.0)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(messages=st.lists(odometry_numbers(), min_size=1, max_size=8),
       kind=st.sampled_from(FEATURE_KINDS), mode=st.sampled_from(["clip", "scale"]),
       feedforward=st.sampled_from(FEEDFORWARD_MODES),
       umax=st.floats(1e-3, 1e4), gains=st.lists(_gain, min_size=12, max_size=12),
       law=st.sampled_from(CONTROL_LAWS), jump=st.floats(1e-6, 1e6))
def test_property_no_unsafe_command_from_any_odometry(messages, kind, mode, feedforward, umax,
                                                      gains, law, jump):
    """
    No command that is non-finite or beyond +-u_max leaves the controller.

    This holds whatever the odometry numbers, gains, limits and law.
    """
    features = Features(kind)
    robot = model.RobotParams(ROBOT.wheel_radius, ROBOT.wheel_base, umax)
    K = np.resize(np.array(gains), 2 * features.dim).reshape(2, features.dim)
    c = ControllerCore(K, features, robot, mode, jump, reference=ScenarioReference(LINE),
                       mode=law, kanayama_gains=[abs(g) % 1e3 for g in gains[:3]],
                       feedforward=feedforward)
    for numbers, stamp in messages:
        assert_safe(c.command(numbers, stamp), umax)
        if c.heading is not None:
            assert math.isfinite(c.heading)
