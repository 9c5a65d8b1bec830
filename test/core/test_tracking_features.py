"""
Features on the tracking error, the feed-forward, and Kanayama's law as one constant K.

* closed forms: the error in the robot frame, an on-reference start that stays on the
  reference exactly (arc feed-forward on a line and a circle, any K), Kanayama's law as
  the K of ``tracking_error_kanayama`` reproducing his closed-form formula to round-off;
* the exact adjoint against central differences for every map and feed-forward, with and
  without active saturation; the paper's costate (16)/(18) generalised to these maps;
* the synthesis: never above its principled starts, the tuned Kanayama law among them;
* the timed reference of the ``~/reference`` topic.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

from ddmr_lti_controller import kanayama as kan
from ddmr_lti_controller import model
from ddmr_lti_controller import step_model as sm
from ddmr_lti_controller.costate import costate_gradient
from ddmr_lti_controller.features import FEATURE_KINDS, MAPS, Features
from ddmr_lti_controller.feedforward import FEEDFORWARD_MODES, feedforward
from ddmr_lti_controller.kernel import value_and_grad
from ddmr_lti_controller.reference import ReferenceError, ScenarioReference, TimedReference
from ddmr_lti_controller.rollout import Problem, cost, simulate
from ddmr_lti_controller.scenario import ScenarioError, load_scenario, parse_scenario
from ddmr_lti_controller.synthesis import synthesize
from ddmr_lti_controller.trajectory import Samples
from helpers import PAPER, SUITE, kanayama_closed_form

ROBOT = model.RobotParams()
ERROR_MAPS = ("tracking_error", "tracking_error_kanayama", "tracking_error_scheduled")


def error_map_gain(kind, gains, v_r):
    """
    Return Kanayama's law ``(k_x, k_y, k_theta)`` as a K of the error map ``kind``.

    Exact on ``tracking_error_kanayama``; linearised at ``v_r`` [m/s] on the plain error,
    and on the scheduled error the same 2x3 gain at every node (the hat functions sum to 1,
    so that K is the plain map's law).
    """
    if kind == "tracking_error_kanayama":
        return kan.kanayama_gain_matrix(gains, ROBOT)
    K = kan.linearised_kanayama_matrix(gains, v_r, ROBOT)
    return np.tile(K, sm.SCHEDULE_NODES) if kind == "tracking_error_scheduled" else K


def scenario(name: str, **changes):
    return load_scenario(os.path.join(SUITE, f"{name}.yaml")).with_changes(**changes)


def central_differences(problem, K, eps):
    """dJ/dK by central differences, all 2 * 2m perturbed gains in one batched rollout."""
    n = K.size
    E = np.eye(n).reshape(n, *K.shape) * eps
    J = cost(problem, simulate(problem, np.concatenate([K[None] + E, K[None] - E])).states)
    return ((J[:n] - J[n:]) / (2 * eps)).reshape(K.shape)


def mean_speed(sc) -> float:
    """Return the mean reference speed ``v_r`` [m/s] at the sample times ``t_k``."""
    return float(np.mean(Problem.from_scenario(sc).reference_rows[:, 3]))


# ------------------------------------------------------------------------- the maps

def test_tracking_error_is_the_reference_in_the_robot_frame():
    q = np.array([1.0, 2.0, np.pi / 2])  # facing +y
    ref = np.array([1.0, 2.5, np.pi / 2 + 0.3, 0.05, 0.0])  # 0.5 m ahead
    e_x, e_y, e_th = Features("tracking_error").value(q, ref)
    assert (e_x, e_y, e_th) == pytest.approx((0.5, 0.0, 0.3), abs=1e-15)
    ref_left = np.array([0.8, 2.0, np.pi / 2 - 2 * np.pi, 0.05, 0.0])  # 0.2 m to -x: left
    e = Features("tracking_error").value(q, ref_left)
    np.testing.assert_allclose(e, [0.0, 0.2, 0.0], atol=1e-15)  # heading error wrapped
    phi = Features("tracking_error_kanayama").value(q, ref)
    np.testing.assert_allclose(phi, [0.5, 0.0, 0.3, 0.0, 0.05 * np.sin(0.3),
                                     0.05 * (np.cos(0.3) - 1.0)], atol=1e-15)
    assert Features("tracking_error_kanayama").labels[3:] == [
        "v_r e_y", "v_r sin e_theta", "v_r (cos e_theta - 1)"]


@pytest.mark.parametrize("kind", FEATURE_KINDS)
def test_feature_jacobians_match_finite_differences(kind):
    rng = np.random.default_rng(4)
    f = Features(kind)
    q = rng.uniform(-1.0, 1.0, (20, 3))
    ref = np.column_stack([rng.uniform(-1.0, 1.0, (20, 3)), rng.uniform(0.0, 0.1, (20, 2))])
    ref[:, 2] = q[:, 2] + rng.uniform(-2.5, 2.5, 20)  # heading errors away from the wrap at pi
    J = f.jacobian(q, ref)
    eps = 1e-7
    for j in range(3):
        d = np.zeros(3)
        d[j] = eps
        fd = (f.value(q + d, ref) - f.value(q - d, ref)) / (2 * eps)
        np.testing.assert_allclose(J[..., j], fd, rtol=0, atol=1e-8)


def test_error_maps_need_the_whole_pose_and_a_reference():
    for kind in ERROR_MAPS:
        with pytest.raises(ValueError, match="need the whole pose"):
            Features(kind, ("x", "y"))
        with pytest.raises(ValueError, match="need the reference"):
            Features(kind).value(np.zeros(3))
        assert MAPS[kind].uses_reference and Features(kind).default_feedforward == "arc"
    assert Features("pose").default_feedforward == "none"
    doc = {"trajectory": {"type": "circle", "center": [0, 0], "radius": 0.5,
                          "angular_rate": 0.1}, "initial_pose": [0.5, 0, 1.57], "duration": 4,
           "control_period": 0.4, "weights": {"P": [1, 1, 1], "Q": [1, 1, 1]},
           "feedback": {"features": "tracking_error", "observed": ["x", "theta"]}}
    with pytest.raises(ScenarioError, match="feedback.observed: features tracking_error need"):
        parse_scenario(doc)
    doc["feedback"] = {"features": "tracking_error", "feedforward": "sideways"}
    with pytest.raises(ScenarioError, match="feedback.feedforward: expected one of"):
        parse_scenario(doc)
    doc["feedback"] = {"features": "tracking_error_kanayama"}
    sc = parse_scenario(doc)
    assert sc.feedforward_mode == "arc" and sc.features.dim == 6
    assert sc.gain_bound == 1e5 and load_scenario(PAPER).gain_bound == 50.0


# ------------------------------------------------------------------------- feed-forward

@pytest.mark.parametrize("name", ["line", "circle", "point"])
@pytest.mark.parametrize("kind", ERROR_MAPS)
def test_arc_feedforward_keeps_a_robot_on_an_arc_reference_exactly(name, kind):
    """
    Start on an arc reference and stay on it to round-off, whatever K.

    On the reference the error is zero, so u = u_ff whatever K; the arc of u_ff goes from
    q_d(t_k) to q_d(t_k+1) exactly where the reference is an arc over each period.
    """
    sc = scenario(name)
    sc = sc.with_changes(features=Features(kind), initial_pose=sc.reference()[0])
    pb = Problem.from_scenario(sc)
    # stabilising gains (Kanayama's, as K of the map), scaled: under an unstable K the
    # round-off of the arc would grow, however exact the feed-forward
    K = error_map_gain(kind, [1.4, 450.0, 29.7], 0.05)
    ro = simulate(pb, np.stack([0.5 * K, K, 2.0 * K]))
    np.testing.assert_allclose(ro.states, np.broadcast_to(pb.reference, ro.states.shape),
                               rtol=0, atol=1e-12)


def test_row_twist_is_the_arc_and_beats_the_instantaneous_twist_on_a_curved_reference():
    """
    Land nearer the next reference pose with the arc than with the instantaneous twist.

    The row's ``(v_r, omega_r)`` is the arc's twist, so ``twist`` and ``arc`` feed forward
    the same wheel speeds. The figure-eight is no arc per period: the arc's chord still
    ends nearer q_d(t_k+1) than the trajectory's own twist at t_k does.
    """
    sc = scenario("figure_eight", features=Features("tracking_error"))
    pb = Problem.from_scenario(sc)
    rows = pb.reference_rows
    np.testing.assert_array_equal(feedforward("twist", rows, ROBOT),
                                  feedforward("arc", rows, ROBOT))
    np.testing.assert_array_equal(rows[-1, 3:5], 0.0)  # the reference ends at t_N
    instantaneous = np.column_stack(sc.trajectory.twist(sc.times))[:-1]
    ends = {}
    for mode, vw in (("instantaneous", instantaneous),
                     ("arc", feedforward("arc", rows, ROBOT) @ ROBOT.wheel_to_twist.T)):
        nxt = np.array([sm.arc_step(*rows[k, :3], vw[k, 0], vw[k, 1], pb.h)[:3]
                        for k in range(pb.n_steps)])
        ends[mode] = np.max(np.linalg.norm(nxt[:, :2] - rows[1:, :2], axis=1))
    assert ends["arc"] < 0.1 * ends["instantaneous"], ends
    w = [sm.arc_twist(*rows[k, :3], *rows[k + 1, :3], pb.h)[1] for k in range(pb.n_steps)]
    np.testing.assert_allclose(w, np.diff(rows[:, 2]) / pb.h)
    np.testing.assert_array_equal(feedforward("none", rows, ROBOT), 0.0)
    with pytest.raises(ValueError, match="feedforward must be one of"):
        feedforward("bogus", rows, ROBOT)


# ------------------------------------------------------------------------- Kanayama as a K

@pytest.mark.parametrize("name", ["line", "circle", "figure_eight"])
def test_kanayama_law_is_one_K_of_the_kanayama_features(name):
    """
    Reproduce Kanayama's law with one constant K.

    With the twist feed-forward, sat(u_ff + K phi) with K = T^-1 G is Kanayama's law: every
    input of the rollout is his formula at the state it was computed from, to round-off,
    from an offset start and with saturation; the states are the arcs of those inputs.
    """
    sc = scenario(name)
    sc = sc.with_changes(initial_pose=sc.reference()[0] + [-0.3, 0.2, 0.6], duration=30.0,
                         features=Features("tracking_error_kanayama"), feedforward="twist")
    pb = Problem.from_scenario(sc)
    kpb = kan.kanayama_problem(pb)
    assert (kpb.features, kpb.feedforward) == (pb.features, pb.feedforward)
    rows = pb.reference_rows[:-1]
    saturated = []
    for gains in ([1.4, 450.0, 29.7], [0.34, 127.6, 113.0], [1.0, 300.0, 20.0]):
        K = kan.kanayama_gain_matrix(gains, ROBOT)
        lti = simulate(pb, K)
        u, z = kanayama_closed_form(lti.states[0, :-1], rows, gains, ROBOT, pb.saturation)
        np.testing.assert_allclose(lti.inputs[0], u, rtol=0, atol=1e-11)
        np.testing.assert_allclose(lti.raw_inputs[0], z, rtol=1e-12, atol=1e-11)
        vw = lti.inputs[0] @ ROBOT.wheel_to_twist.T
        nxt = np.array([sm.arc_step(*lti.states[0, k], vw[k, 0], vw[k, 1], pb.h)[:3]
                        for k in range(pb.n_steps)])
        np.testing.assert_allclose(lti.states[0, 1:], nxt, rtol=0, atol=1e-15)
        np.testing.assert_allclose(kan.kanayama_gains_from_matrix(K, ROBOT), gains, rtol=1e-12)
        saturated.append(np.mean(np.abs(z) > ROBOT.max_wheel_speed))
    assert min(saturated) > 0.05  # the wheels saturate on 5 % of the steps or more
    with pytest.raises(ValueError, match="not Kanayama's law"):
        kan.kanayama_gains_from_matrix(K + 1e-3, ROBOT)


# ------------------------------------------------------------------------- gradients

def assert_adjoint_in_both_regimes(pb, gains):
    """Adjoint = central differences (rel. 1e-6) for each K; one K saturates, one does not."""
    regimes = set()
    for K in gains:
        _, G = value_and_grad(pb, K)
        fd = central_differences(pb, K, 1e-6 * max(1.0, np.max(np.abs(K))))
        rel = np.max(np.abs(G[0] - fd)) / np.max(np.abs(fd))
        assert rel < 1e-6, (np.max(np.abs(K)), rel)
        saturated = np.mean(np.abs(simulate(pb, K).raw_inputs) > ROBOT.max_wheel_speed)
        regimes.add("saturated" if saturated > 0.0 else "free")
    assert regimes == {"saturated", "free"}, regimes


@pytest.mark.parametrize("saturation", ["clip", "scale"])
@pytest.mark.parametrize("ff", FEEDFORWARD_MODES)
@pytest.mark.parametrize("kind", ERROR_MAPS)
def test_adjoint_matches_finite_differences_on_the_error_maps(kind, ff, saturation):
    """
    Check the adjoint of the error maps against central differences, with and without saturation.

    Gains around Kanayama's law (the region the synthesis explores), scaled so that the check
    covers both regimes. (Much larger gains make the sampled loop so sensitive, |dJ/dK| ~ 1e6,
    that central differences no longer resolve the derivative at any step size.)
    """
    sc = scenario("circle", features=Features(kind), feedforward=ff, saturation=saturation,
                  duration=20.0, initial_pose=np.array([-0.4, -0.5, 0.3]))
    pb = Problem.from_scenario(sc)
    v_bar = mean_speed(sc)
    base = error_map_gain(kind, [0.4, 50.0, 78.0], v_bar)
    rng = np.random.default_rng(7)
    assert_adjoint_in_both_regimes(pb, [
        scale * base * np.exp(rng.normal(0.0, 0.3, base.shape)) + rng.normal(0, 0.5, base.shape)
        for scale in (0.2, 1.0)])


@pytest.mark.parametrize("saturation", ["clip", "scale"])
@pytest.mark.parametrize("ff", ["twist", "arc"])
@pytest.mark.parametrize("kind", ["pose", "pose_affine"])
def test_adjoint_matches_finite_differences_on_the_pose_maps_with_feedforward(kind, ff,
                                                                              saturation):
    """Check the adjoint of the paper's maps with a feed-forward added, in both regimes."""
    sc = scenario("circle", features=Features(kind), feedforward=ff, saturation=saturation,
                  duration=20.0, initial_pose=np.array([-0.4, -0.5, 0.3]))
    pb = Problem.from_scenario(sc)
    rng = np.random.default_rng(11)
    assert_adjoint_in_both_regimes(pb, [scale * rng.normal(0.0, 1.0, (2, Features(kind).dim))
                                        for scale in (0.02, 5.0)])


@pytest.mark.parametrize("kind", ERROR_MAPS)
def test_paper_costate_generalises_to_the_error_maps(kind):
    """
    Approach the exact discrete gradient with the paper's costate as h shrinks.

    (r/2) M^T of (18) with phi(q, r(t)) in place of q is the continuous gradient.
    """
    base = scenario("circle", features=Features(kind), duration=12.0,
                    initial_pose=np.array([-0.3, -0.5, 0.2]))
    v_bar = mean_speed(base)
    K = error_map_gain(kind, [0.4, 30.0, 40.0], v_bar)
    errors = []
    for h in (0.4, 0.1, 0.025):
        pb = Problem.from_scenario(base.with_changes(control_period=h))
        _, MT, _ = costate_gradient(pb, K)
        _, G = value_and_grad(pb, K)
        errors.append(np.max(np.abs(0.5 * ROBOT.wheel_radius * MT[0] - G[0]))
                      / np.max(np.abs(G[0])))
    assert errors[0] > errors[1] > errors[2] and errors[2] < 0.1, errors


# ------------------------------------------------------------------------- synthesis

def test_synthesis_on_kanayama_features_is_never_worse_than_tuned_kanayama():
    """
    Synthesise a K on the Kanayama features no worse than tuned Kanayama.

    One start is the tuned Kanayama law (as a K); with the twist feed-forward that K is
    Kanayama's law, so the synthesised J is at most tuned Kanayama's.
    """
    sc = scenario("circle", features=Features("tracking_error_kanayama"), feedforward="twist",
                  duration=20.0, initial_pose=np.array([-0.5, -0.5, 0.0]),
                  synthesis={"n_starts": 6, "max_iterations": 40})
    pb = Problem.from_scenario(sc)
    tuned = kan.tune_kanayama(pb, textbook=kan.textbook_gains_of(pb, standstill=True))
    res = synthesize(sc)
    pb = res.problem
    assert "kanayama_tuned" in res.report["initial_J_of_starts"]
    tuned_start = res.start_labels.index("kanayama_tuned")
    assert res.start_initial_costs[tuned_start] == pytest.approx(tuned.J, rel=1e-9)
    assert res.J <= tuned.J
    assert res.J < 0.99 * tuned.J  # and here it does better
    assert res.J == pytest.approx(float(cost(pb, simulate(pb, res.K).states)[0]), rel=1e-12)


def test_synthesis_under_arc_is_never_worse_than_tuned_kanayama():
    """Under ``arc`` (the same wheel speeds as ``twist``) the tuned start is Kanayama's law."""
    sc = scenario("figure_eight", features=Features("tracking_error_kanayama"),
                  feedforward="arc", duration=20.0,
                  synthesis={"n_starts": 4, "max_iterations": 30})
    pb = Problem.from_scenario(sc)
    np.testing.assert_array_equal(pb.u_ff, kan.kanayama_problem(pb).u_ff)
    tuned = kan.tune_kanayama(pb, textbook=kan.textbook_gains_of(pb, standstill=True))
    res = synthesize(sc)
    assert res.report["kanayama_twist_J"] is None and not res.report["above_kanayama"]
    assert res.J <= tuned.J


def test_synthesis_without_feedforward_reports_tuned_kanayamas_own_law():
    """Without feed-forward the tuned start is not Kanayama's law: its own J is computed."""
    sc = scenario("figure_eight", features=Features("tracking_error_kanayama"),
                  feedforward="none", duration=20.0,
                  synthesis={"n_starts": 4, "max_iterations": 30})
    pb = Problem.from_scenario(sc)
    tuned = kan.tune_kanayama(pb, textbook=kan.textbook_gains_of(pb, standstill=True))
    res = synthesize(sc)
    assert res.report["kanayama_twist_J"] == pytest.approx(tuned.J, rel=1e-9)
    assert "tuned Kanayama's law (twist feed-forward) J = " in res.message
    twist = Problem.from_scenario(sc.with_changes(feedforward="twist"))
    ro = simulate(twist, kan.kanayama_gain_matrix(tuned.gains, ROBOT))
    J_kan = float(ro.J[0])  # the J the loop computes, as the synthesis reports it
    assert res.report["kanayama_twist_J"] == J_kan
    assert J_kan == pytest.approx(float(cost(twist, ro.states)[0]), rel=1e-12)
    assert res.report["above_kanayama"] == (res.J > J_kan) == ("WARNING" in res.message)


def test_explicit_gain_bound_that_clips_a_start_is_reported():
    sc = scenario("circle", features=Features("tracking_error_kanayama"), duration=8.0,
                  initial_pose=np.array([-0.5, -0.5, 0.0]),
                  synthesis={"n_starts": 2, "max_iterations": 5, "gain_bound": 10.0})
    res = synthesize(sc)
    assert res.report["gain_bound"] == 10.0 and not res.report["gain_bound_raised"]
    assert "kanayama_tuned" in res.report["clipped_starts"], res.report
    assert np.max(np.abs(res.K)) <= 10.0


def test_paper_method_runs_on_an_error_map():
    sc = scenario("circle", features=Features("tracking_error"), duration=12.0,
                  initial_pose=np.array([-0.5, -0.5, 0.0]),
                  synthesis={"method": "paper_gd", "max_iterations": 30})
    res = synthesize(sc)
    assert res.method == "paper_gd" and len(res.cost_history) == 31
    assert res.cost_history[-1] < res.cost_history[0]


# ------------------------------------------------------------------------- timed reference

def test_timed_reference_interpolates_holds_and_stabilises():
    t0 = 1_700_000_000_123_000_000  # absolute stamp [ns]
    stamps = [t0 + k * 500_000_000 for k in range(5)]
    poses = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.2], [0.2, 0.05, 0.4], [0.3, 0.1, 3.0],
                      [0.4, 0.2, -3.0]])  # a yaw crossing pi: unwrapped along the path
    ref = TimedReference(stamps, poses)
    h = 0.4
    assert ref.row(t0 - 1, 0, h) is None  # before the first stamp: no reference, hold still
    theta = np.unwrap(poses[:, 2])
    samples = Samples(tuple(np.arange(5) * 0.5), tuple(poses[:, 0]), tuple(poses[:, 1]),
                      tuple(theta))
    for dt_ns in (0, 123_456_789, 1_000_000_000, 1_750_000_000):  # the last one ends at 2 s
        q0 = samples.pose(dt_ns / 1e9)[0]
        q1 = samples.pose(min(dt_ns / 1e9 + h, 2.0))[0]  # the last pose after the last stamp
        v, w = sm.arc_twist(*q0, *q1, h)  # the twist of the arc from q_d(t) to q_d(t + h)
        row = ref.row(t0 + dt_ns, 0, h)
        np.testing.assert_allclose(row, [*q0, v, w], rtol=0, atol=1e-15)
        np.testing.assert_allclose(ref.feedforward("arc", t0 + dt_ns, 0, h, ROBOT),
                                   np.linalg.solve(ROBOT.wheel_to_twist, [v, w]), rtol=1e-14)
        np.testing.assert_array_equal(ref.feedforward("twist", t0 + dt_ns, 0, h, ROBOT),
                                      ref.feedforward("arc", t0 + dt_ns, 0, h, ROBOT))
    np.testing.assert_allclose(ref.row(stamps[-1] + 10**10, 0, h),
                               [0.4, 0.2, theta[-1], 0.0, 0.0])  # a point to stabilise at
    np.testing.assert_array_equal(ref.feedforward("arc", stamps[-1], 0, h, ROBOT), 0.0)
    assert ref.ends_before(stamps[-1] + 1) and not ref.ends_before(stamps[-1])
    for stamps_, poses_, match in (([t0], poses[:1], "at least 2"),
                                   ([t0, t0], poses[:2], "stamps must increase"),
                                   ([t0, t0 + 1], [[0, 0, 0], [np.nan, 0, 0]], "not finite")):
        with pytest.raises(ReferenceError, match=match):
            TimedReference(stamps_, poses_)


def test_scenario_reference_runs_from_the_first_odometry():
    sc = scenario("circle")
    ref = ScenarioReference(sc.trajectory)
    first = 5_000_000_000
    q, v, w = sc.trajectory.at(2.0)  # a circle is an arc: the arc's twist is its own
    np.testing.assert_allclose(ref.row(first + 2_000_000_000, first, 0.4), [*q, v, w],
                               rtol=0, atol=1e-15)
    u_ff = ref.feedforward("arc", first, first, 0.4, ROBOT)
    np.testing.assert_allclose(u_ff, Problem.from_scenario(sc.with_changes(
        features=Features("tracking_error"))).u_ff[0], rtol=0, atol=1e-12)


def test_scenario_reference_stabilises_at_its_end_pose_after_the_duration():
    sc = scenario("circle")
    ref = ScenarioReference.from_scenario(sc)
    first = 1_000_000_000
    end = sc.trajectory.pose(np.array([sc.duration]))[0]
    for after in (0.001, 30.0):
        row = ref.row(first + round((sc.duration + after) * 1e9), first, 0.4)
        np.testing.assert_allclose(row, [*end, 0.0, 0.0], rtol=0, atol=1e-15)
    q, v, w = sc.trajectory.at(sc.duration - 1.0)  # before the end: the trajectory itself
    np.testing.assert_allclose(ref.row(first + round((sc.duration - 1.0) * 1e9), first, 0.4),
                               [*q, v, w], rtol=0, atol=1e-12)
    # the last period: from q_d(t) to the end pose, which the reference holds
    t = sc.duration - 0.1
    q0, q1 = sc.trajectory.pose(np.array([t, sc.duration]))
    np.testing.assert_allclose(ref.row(first + round(t * 1e9), first, 0.4),
                               [*q0, *sm.arc_twist(*q0, *q1, 0.4)], rtol=0, atol=1e-12)
    stamps, poses = ref.samples_ns(first)
    assert len(stamps) == sc.n_steps + 1 and stamps[0] == first
    np.testing.assert_allclose(poses, sc.reference(), rtol=0, atol=1e-15)


def test_samples_speed_is_signed_for_a_path_driven_backwards():
    """Heading 0 while moving towards -x: v_r < 0, as the arc feed-forward says."""
    t = (0.0, 10.0, 20.0)
    backwards = Samples(t, (1.0, 0.5, 0.0), (0.0, 0.0, 0.0), theta=(0.0, 0.0, 0.0))
    v, w = backwards.twist(np.array([5.0, 15.0]))
    np.testing.assert_allclose(v, -0.05, rtol=0, atol=1e-15)
    np.testing.assert_allclose(w, 0.0, atol=1e-15)
    v_arc, _ = sm.arc_twist(*backwards.pose(np.array([5.0]))[0],
                            *backwards.pose(np.array([5.4]))[0], 0.4)
    np.testing.assert_allclose(v_arc, -0.05, rtol=0, atol=1e-12)
    forwards = Samples(t, (0.0, 0.5, 1.0), (0.0, 0.2, 0.0))  # headings from the segments
    assert np.all(forwards.twist(np.linspace(0.0, 20.0, 41))[0] > 0.0)


def test_reference_tool_samples_the_trajectory_up_to_its_duration():
    """``ddmr-reference`` samples: ``t_k = k h`` and a last sample at ``duration``."""
    from ddmr_lti_controller.tools.reference import sample_trajectory

    sc = scenario("line", duration=10.0)
    t, poses = sample_trajectory(sc, 0.8)  # 10 / 0.8 = 12.5: 13 steps, the last one shorter
    np.testing.assert_allclose(t, np.r_[0.8 * np.arange(13), 10.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(poses, sc.trajectory.pose(t), rtol=0, atol=0)
    t, _ = sample_trajectory(sc, 0.4)
    assert t.size == 26 and t[-1] == 10.0
    with pytest.raises(ValueError, match="--period"):
        sample_trajectory(sc, 0.0)
