"""
The odometry prediction: the law runs at the pose predicted to the instant of the command.

A real driver's odometry arrives late and with jitter, and a timer law uses the latest one
whenever it fires. :meth:`ControllerCore.predict_to` carries the measured pose from its
stamp to "now" by the exact arcs of the commands this core issued; checked against the
closed-form arc, against piecewise integration, with and without a latency of the
commands, and on what it must leave alone (old odometry, a stamp ahead, a lockstep run).
"""
from __future__ import annotations

import numpy as np
import pytest

from ddmr_lti_controller import model
from ddmr_lti_controller import step_model as sm
from ddmr_lti_controller.constants import NS_PER_S
from ddmr_lti_controller.controller import ISSUED_KEPT, ControllerCore
from ddmr_lti_controller.features import Features
from ddmr_lti_controller.feedforward import row_feedforward
from ddmr_lti_controller.reference import ScenarioReference
from ddmr_lti_controller.scenario import load_scenario
from helpers import PAPER

ROBOT = model.RobotParams()
MS = 1_000_000  # [ns]


def core(max_prediction=0.5, latency_compensation=0.0, **kw):
    K = np.array([[-1.0, 0.5, -0.3], [-0.8, 0.4, 0.6]])
    return ControllerCore(K, Features(), ROBOT, max_prediction=max_prediction,
                          latency_compensation=latency_compensation, control_period=0.4, **kw)


def exact_arc(pose, u, seconds):
    """Return the unicycle's closed-form arc for wheel speeds ``u`` held ``seconds`` (eq. 1)."""
    v = ROBOT.wheel_radius * (u[0] + u[1]) / 2.0
    w = ROBOT.wheel_radius * (u[0] - u[1]) / ROBOT.wheel_base
    x, y, th = pose
    if abs(w) < 1e-12:
        return np.array([x + v * seconds * np.cos(th), y + v * seconds * np.sin(th), th])
    return np.array([x + v / w * (np.sin(th + w * seconds) - np.sin(th)),
                     y - v / w * (np.cos(th + w * seconds) - np.cos(th)), th + w * seconds])


def test_one_command_in_force_gives_the_closed_form_arc():
    c = core()
    u = np.array([3.0, 1.0])
    c.issued.append((1_000 * MS, u))
    pose = np.array([0.2, -0.1, 0.7])
    got = c.predict_to(pose, 1_010 * MS, 1_060 * MS)  # odometry 50 ms old
    np.testing.assert_allclose(got, exact_arc(pose, u, 0.05), rtol=0, atol=1e-15)


def test_commands_issued_after_the_stamp_act_from_their_issue_time():
    c = core()
    u1, u2, u3 = np.array([3.0, 1.0]), np.array([-2.0, 4.0]), np.array([5.0, 5.0])
    for at, u in ((900, u1), (1_020, u2), (1_045, u3)):
        c.issued.append((at * MS, u))
    pose = np.array([0.0, 0.0, 0.3])
    got = c.predict_to(pose, 1_000 * MS, 1_070 * MS)
    want = exact_arc(exact_arc(exact_arc(pose, u1, 0.020), u2, 0.025), u3, 0.025)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    # told of a latency, each command acts that much later: u2 from 1045 ms, u3 at now
    late = core(latency_compensation=0.025)
    late.issued.extend(c.issued)
    want = exact_arc(exact_arc(pose, u1, 0.045), u2, 0.025)
    np.testing.assert_allclose(late.predict_to(pose, 1_000 * MS, 1_070 * MS), want,
                               rtol=0, atol=1e-15)


def test_before_any_command_the_robot_is_at_rest():
    c = core()
    pose = np.array([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(c.predict_to(pose, 0, 100 * MS), pose)


def issue(c, at_ns, u):
    """Issue ``u`` at ``at_ns`` as the law does (the command in force, kept with its time)."""
    c.in_force = np.asarray(u, float)
    c.mark_issued(at_ns)


def test_a_history_that_pushed_commands_out_starts_from_the_last_pushed_out():
    c = core(max_prediction=10.0)
    u_old, u = np.array([1.0, -1.0]), np.array([2.0, 2.0])
    issue(c, 900 * MS, u_old)
    for k in range(ISSUED_KEPT):  # exactly full: u_old is pushed out, and was in force
        issue(c, (1_000 + 10 * k) * MS, u)
    pose = np.zeros(3)
    got = c.predict_to(pose, 950 * MS, 1_000 * MS)  # older than the oldest kept
    np.testing.assert_allclose(got, exact_arc(pose, u_old, 0.05), rtol=0, atol=1e-15)
    fresh = core(max_prediction=10.0)
    for k in range(ISSUED_KEPT):  # exactly full, nothing pushed out: at rest before them
        issue(fresh, (1_000 + 10 * k) * MS, u)
    np.testing.assert_array_equal(fresh.predict_to(pose, 950 * MS, 1_000 * MS), pose)


def test_a_clock_that_goes_back_empties_the_history():
    c = core()
    issue(c, 5_000 * MS, np.array([3.0, 3.0]))
    issue(c, 100 * MS, np.array([1.0, 0.0]))  # a simulator reset its clock
    assert len(c.issued) == 1
    pose = np.zeros(3)
    got = c.predict_to(pose, 50 * MS, 150 * MS)
    want = exact_arc(pose, np.array([1.0, 0.0]), 0.05)  # at rest, then the new command
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)


def test_with_compensation_the_prediction_runs_on_to_now_plus_tau_c():
    """A command issued less than tau_c before now still acts only from its own time."""
    scenario = load_scenario(PAPER)
    ref = ScenarioReference.from_scenario(scenario)
    feats = Features("tracking_error_kanayama")
    K = np.arange(12.0).reshape(2, 6) * 0.1
    tau = 0.03
    c = ControllerCore(K, feats, ROBOT, reference=ref, feedforward="arc", max_prediction=0.5,
                       latency_compensation=tau)
    plain = ControllerCore(K, feats, ROBOT, reference=ref, feedforward="arc")
    first = 10 * NS_PER_S
    values = [-1.5, 0.05, 0, 0, 0, np.sin(0.05), np.cos(0.05), 0, 0, 0, 0, 0, 0]
    for core_ in (c, plain):
        core_.measure(values, first)
    pose = np.array([-1.5, 0.05, 0.1])
    u_a, u_b = np.array([4.0, 2.0]), np.array([0.0, 0.0])
    issue(c, first, u_a)
    issue(c, first + 790 * MS, u_b)  # a zero 10 ms before now, acting from 820 ms
    stamp, now = first + 780 * MS, first + 800 * MS
    got = c.law(pose, stamp, now).u
    # u_a until 820 ms (790 + 30), u_b from then to now + tau = 830 ms
    ahead = exact_arc(exact_arc(pose, u_a, 0.040), u_b, 0.010)
    row = ref.row(now, first, 0.4)
    law_row = np.empty(5)
    sm.row_ahead(row, tau, law_row)
    phi, D = np.empty(feats.dim), np.empty((feats.dim, 3))
    feats.map.function(*ahead, law_row, feats.observed_index, phi, D)
    z = sm.law_input(K, phi, *row_feedforward("arc", row, ROBOT))
    want = np.array(sm.saturate(z[0], z[1], ROBOT.max_wheel_speed, False)[:2])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert plain.law(pose, stamp).u.tolist() != got.tolist()


@pytest.mark.parametrize("stamp_ms,now_ms", [(0, 600), (1_000, 999)])
def test_odometry_too_old_or_stamped_ahead_is_not_predicted(stamp_ms, now_ms):
    c = core(max_prediction=0.5)
    c.issued.append((0, np.array([3.0, 1.0])))
    assert c.predict_to(np.zeros(3), stamp_ms * MS, now_ms * MS) is None
    assert core(max_prediction=0.0).predict_to(np.zeros(3), 0, 10 * MS) is None


def test_the_law_runs_at_the_predicted_pose_against_the_reference_at_now():
    scenario = load_scenario(PAPER)
    ref = ScenarioReference.from_scenario(scenario)
    feats = Features("tracking_error_kanayama")
    K = np.arange(12.0).reshape(2, 6) * 0.1
    with_prediction = ControllerCore(K, feats, ROBOT, reference=ref, feedforward="arc",
                                     max_prediction=0.5)
    plain = ControllerCore(K, feats, ROBOT, reference=ref, feedforward="arc")
    pose = np.array([-1.5, 0.05, 0.1])
    first = 10 * NS_PER_S
    for c in (with_prediction, plain):
        c.measure([pose[0], pose[1], 0, 0, 0, np.sin(0.05), np.cos(0.05), 0, 0, 0, 0, 0, 0],
                  first)
    u0 = with_prediction.law(pose, first, first).u  # now == stamp: nothing to predict
    np.testing.assert_array_equal(u0, plain.law(pose, first).u)
    stamp, now = first + 800 * MS, first + 830 * MS
    got = with_prediction.law(pose, stamp, now).u
    ahead = exact_arc(pose, u0, 0.030)  # u0 issued at `first`, in force since
    want = plain.law(ahead, now).u  # the law at the predicted pose, reference at now
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert with_prediction.predicted == 2 and with_prediction.unpredicted == 0
    # a lockstep simulator's stamps (simulated time) against a wall clock: used as they are
    lockstep = ControllerCore(K, feats, ROBOT, reference=ref, feedforward="arc",
                              max_prediction=0.5)
    lockstep.measure([pose[0], pose[1], 0, 0, 0, np.sin(0.05), np.cos(0.05), 0, 0, 0, 0, 0, 0],
                     0)
    wall = 1_797_000_000 * NS_PER_S
    np.testing.assert_array_equal(lockstep.law(pose, 0, wall).u, plain.law(pose, first).u)
    assert lockstep.unpredicted == 1


def test_the_prediction_is_the_step_model_s_arc():
    """The one model: predict_to is step_model.predict_pose, piece by piece."""
    c = core()
    u = np.array([6.0, -1.5])
    c.issued.append((0, u))
    pose = np.array([0.4, 0.3, -2.0])
    got = c.predict_to(pose, 10 * MS, 47 * MS)
    want = sm.predict_pose(*pose, *u, ROBOT.wheel_radius, ROBOT.wheel_base, 0.037)[:3]
    np.testing.assert_array_equal(got, np.array(want))
