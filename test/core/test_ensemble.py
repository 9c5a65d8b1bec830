"""
Ensemble synthesis: plant mismatch in the model, members, risk objectives and their gradients.

Layers as elsewhere: closed forms first (a mismatched robot driving straight or turning
on the spot), then finite-difference checks of every objective's gradient with noise and
mismatch, then the synthesis end to end on a short scenario (held-out members, CLI).
"""
from dataclasses import replace

import numpy as np
import pytest
import yaml

from ddmr_lti_controller import model
from ddmr_lti_controller import step_model as sm
from ddmr_lti_controller.ensemble import (EnsembleObjective, draw_members, evaluate_members,
                                          held_out_report, member_problems, risk_weights)
from ddmr_lti_controller.features import Features
from ddmr_lti_controller.kernel import value_and_grad
from ddmr_lti_controller.rollout import Plant, Problem, cost, simulate
from ddmr_lti_controller.scenario import ScenarioError, load_scenario, loads_scenario
from ddmr_lti_controller.scenario_file import parse_ensemble
from ddmr_lti_controller.optim import batched_projected_lbfgs
from ddmr_lti_controller.synthesis import distinct_ends, synthesize
from ddmr_lti_controller.synthesis_result import SynthesisResult
from ddmr_lti_controller.tools import cli
from helpers import PAPER, SUITE

ROBOT = model.RobotParams()
K_PAPER = np.array([[-4.9757, 5.0329, -4.1441], [-4.4723, 4.4451, -3.2941]])
SPEC = {"members": 6, "wheel_radius_scale": [0.95, 1.05], "wheel_base_scale": [0.9, 1.1],
        "odometry_noise": [0.01, 0.0175], "initial_poses": [[-1.5, 0.0, 0.0], [-1.4, 0.1, 0.3]]}


def short_paper(duration=20.0, **changes):
    return load_scenario(PAPER).with_changes(duration=duration, **changes)


def move(q, u, T, h):
    """Return the pose after ``h`` [s] with the wheel speeds ``u`` held, on the robot ``T``."""
    v, omega = sm.wheels_to_twist_by(u[0], u[1], T[0, 0], T[0, 1], T[1, 0], T[1, 1])
    return np.array(sm.arc_step(q[0], q[1], q[2], v, omega, h)[:3])


# ------------------------------------------------------------------ the mismatched robot

def test_unit_scales_are_the_nominal_robot():
    np.testing.assert_array_equal(model.mismatched_wheel_to_twist(ROBOT), ROBOT.wheel_to_twist)


def test_equal_radius_scale_speeds_up_a_straight_run():
    # both wheels 5 % larger: the same wheel speeds drive 5 % farther, still straight
    T = model.mismatched_wheel_to_twist(ROBOT, (1.05, 1.05), 1.0)
    u = np.array([5.0, 5.0])
    q = move(np.zeros(3), u, T, 2.0)
    np.testing.assert_allclose(q, [1.05 * ROBOT.wheel_radius * 5.0 * 2.0, 0.0, 0.0], atol=1e-15)


def test_wider_base_turns_slower_on_the_spot():
    T = model.mismatched_wheel_to_twist(ROBOT, (1.0, 1.0), 1.1)
    u = np.array([3.0, -3.0])
    q = move(np.zeros(3), u, T, 1.0)
    omega_nominal = ROBOT.wheel_radius / ROBOT.wheel_base * 6.0
    np.testing.assert_allclose(q, [0.0, 0.0, omega_nominal / 1.1], atol=1e-15)


def test_unequal_wheels_drift_towards_the_smaller_one():
    # right wheel larger: equal wheel speeds make the robot turn left (omega > 0)
    T = model.mismatched_wheel_to_twist(ROBOT, (1.02, 0.98), 1.0)
    v, omega = sm.wheels_to_twist_by(4.0, 4.0, T[0, 0], T[0, 1], T[1, 0], T[1, 1])
    assert v == pytest.approx(ROBOT.wheel_radius * 4.0)
    assert omega == pytest.approx(ROBOT.wheel_radius / ROBOT.wheel_base * 0.04 * 4.0)


def test_the_rollout_moves_the_robot_of_the_plant():
    """A constant input (pose_affine, bias only) on wider wheels: 5 % farther, straight."""
    pb = Problem.from_scenario(short_paper(features=Features("pose_affine"),
                                           synthesis={"initial_gain": None}))
    K = np.zeros((2, 4))
    K[:, 3] = 5.0  # [rad/s] on both wheels, whatever the pose
    T = model.mismatched_wheel_to_twist(ROBOT, (1.05, 1.05), 1.0)
    ro = simulate(pb, K, plant=Plant(q0=np.zeros((1, 3)), wheel_to_twist=T[None]))
    distance = 1.05 * ROBOT.wheel_radius * 5.0 * pb.h * np.arange(pb.n_steps + 1)
    np.testing.assert_allclose(ro.states[0], np.column_stack(
        [distance, np.zeros((pb.n_steps + 1, 2))]), rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("scales", [((0.0, 1.0), 1.0), ((1.0, 1.0), -1.0),
                                    ((np.nan, 1.0), 1.0)])
def test_non_positive_scales_are_refused(scales):
    with pytest.raises(ValueError, match="scale"):
        model.mismatched_wheel_to_twist(ROBOT, *scales)


# ------------------------------------------------------------------ plant in the rollout

def test_nominal_plant_gives_the_nominal_rollout():
    pb = Problem.from_scenario(short_paper())
    B = 3
    plant = Plant(q0=np.tile(pb.q0, (B, 1)),
                  wheel_to_twist=np.tile(ROBOT.wheel_to_twist, (B, 1, 1)))
    K = np.tile(K_PAPER, (B, 1, 1))
    np.testing.assert_allclose(simulate(pb, K, plant=plant).states, simulate(pb, K).states,
                               rtol=0, atol=1e-12)


def test_plant_rows_are_independent_rollouts():
    pb = Problem.from_scenario(short_paper())
    members = draw_members(parse_ensemble(SPEC), pb, 4)
    both = simulate(pb, np.tile(K_PAPER, (4, 1, 1)), plant=members.plant())
    for i in range(4):
        alone = simulate(pb, K_PAPER, measurement_noise=members.noise[i],
                         plant=Plant(q0=members.q0[i:i + 1],
                                     wheel_to_twist=members.wheel_to_twist[i:i + 1]))
        np.testing.assert_allclose(both.states[i], alone.states[0], rtol=0, atol=1e-12)


def test_plant_batch_size_must_match():
    pb = Problem.from_scenario(short_paper())
    with pytest.raises(ValueError, match="plant has 2 rollouts"):
        simulate(pb, np.tile(K_PAPER, (3, 1, 1)), plant=Plant(q0=np.zeros((2, 3))))


def central_differences(f, K, eps=1e-6):
    fd = np.zeros(K.size)
    for i in range(K.size):
        E = np.zeros(K.size)
        E[i] = eps
        E = E.reshape(K.shape)
        fd[i] = (f((K + E)[None])[0][0] - f((K - E)[None])[0][0]) / (2 * eps)
    return fd.reshape(K.shape)


@pytest.mark.parametrize("features", [Features("pose"), Features("tracking_error_kanayama")])
def test_adjoint_with_mismatch_and_noise_matches_finite_differences(features):
    sc = short_paper(features=features, synthesis={"initial_gain": None})
    pb = Problem.from_scenario(sc)
    members = draw_members(parse_ensemble(SPEC), pb, 5)
    K = (K_PAPER if features.kind == "pose"
         else np.random.default_rng(3).uniform(-2.0, 2.0, (2, features.dim)))
    plant = members.plant()
    Kb = np.tile(K, (5, 1, 1))
    J, G = value_and_grad(pb, Kb, plant=plant)
    assert np.all(np.isfinite(J))
    for i in range(5):
        one = Plant(q0=plant.q0[i:i + 1], wheel_to_twist=plant.wheel_to_twist[i:i + 1],
                    measurement_noise=plant.measurement_noise[i:i + 1])
        fd = central_differences(lambda k, one=one: value_and_grad(pb, k, plant=one), K)
        rel = np.max(np.abs(G[i] - fd)) / np.max(np.abs(fd))
        assert rel < 1e-6, (i, rel)


@pytest.mark.parametrize("objective,alpha", [("mean", 0.2), ("cvar", 0.4), ("max", 0.2)])
def test_every_objective_gradient_matches_finite_differences(objective, alpha):
    pb = Problem.from_scenario(short_paper())
    spec = replace(parse_ensemble(SPEC), objective=objective, alpha=alpha)
    f = EnsembleObjective(pb, spec)
    value, G = f(K_PAPER[None])
    J, _ = f.member_costs(K_PAPER[None])
    assert len(set(np.round(J[0], 6))) == spec.members  # no ties: differentiable here
    fd = central_differences(f, K_PAPER)
    assert np.max(np.abs(G[0] - fd)) / np.max(np.abs(fd)) < 1e-6
    # and the value is the risk measure it names
    worst_first = np.sort(J[0])[::-1]
    expected = {"mean": np.mean(J[0]), "max": worst_first[0],
                "cvar": (worst_first[0] + worst_first[1] + 0.4 * worst_first[2]) / 2.4}[objective]
    assert value[0] == pytest.approx(expected, rel=1e-12)


def test_risk_weights_closed_forms():
    J = np.array([[1.0, 4.0, 2.0, 3.0]])
    np.testing.assert_allclose(risk_weights(J, "mean"), [[0.25] * 4])
    np.testing.assert_allclose(risk_weights(J, "max"), [[0, 1, 0, 0]])
    np.testing.assert_allclose(risk_weights(J, "cvar", 1.0), risk_weights(J, "mean"))
    np.testing.assert_allclose(risk_weights(J, "cvar", 0.25), risk_weights(J, "max"))
    # alpha M = 1.5: the worst member fully, the second worst by half, divided by 1.5
    c = risk_weights(J, "cvar", 0.375)
    np.testing.assert_allclose(c, [[0, 1 / 1.5, 0, 0.5 / 1.5]])
    assert float(np.sum(c * J)) == pytest.approx((4.0 + 0.5 * 3.0) / 1.5)
    with pytest.raises(ValueError, match="alpha"):
        risk_weights(J, "cvar", 0.0)


def test_single_nominal_member_is_the_nominal_synthesis_objective():
    pb = Problem.from_scenario(short_paper())
    spec = replace(parse_ensemble(SPEC), members=1)
    f, G = EnsembleObjective(pb, spec)(K_PAPER[None])
    J, G0 = value_and_grad(pb, K_PAPER)
    np.testing.assert_allclose(f, J, rtol=1e-12)
    np.testing.assert_allclose(G, G0, rtol=1e-10, atol=1e-9)


def test_members_are_seeded_and_held_out_ones_differ():
    pb = Problem.from_scenario(short_paper())
    spec = parse_ensemble(SPEC)
    a, b = draw_members(spec, pb, 6), draw_members(spec, pb, 6)
    np.testing.assert_array_equal(a.wheel_to_twist, b.wheel_to_twist)
    np.testing.assert_array_equal(a.noise, b.noise)
    held = draw_members(spec, pb, 6, stream=1)
    assert not np.any(np.isclose(held.wheel_base_scale, a.wheel_base_scale[1:, None]))
    # member 0 of the synthesis stream is the nominal robot, noise-free, from the scenario pose
    np.testing.assert_array_equal(a.q0[0], pb.q0)
    np.testing.assert_array_equal(a.wheel_to_twist[0], ROBOT.wheel_to_twist)
    assert not np.any(a.noise[0])
    # the listed poses are taken in turn by the other members
    np.testing.assert_array_equal(a.q0[1:3], [[-1.5, 0.0, 0.0], [-1.4, 0.1, 0.3]])
    # the draws respect their ranges
    assert np.all((a.wheel_radius_scale >= 0.95) & (a.wheel_radius_scale <= 1.05))
    assert np.all((held.wheel_base_scale >= 0.9) & (held.wheel_base_scale <= 1.1))


def test_pose_box_draws_that_many_poses_inside_it():
    pb = Problem.from_scenario(short_paper())
    spec = parse_ensemble({"members": 12, "include_nominal": False,
                           "initial_poses": {"low": [-1.6, -0.1, -0.2], "high": [-1.4, 0.1, 0.2],
                                             "count": 3}})
    m = draw_members(spec, pb, 12)
    assert len({tuple(q) for q in m.q0}) == 3
    assert np.all((m.q0 >= [-1.6, -0.1, -0.2]) & (m.q0 <= [-1.4, 0.1, 0.2]))
    assert m.noise is None


# ------------------------------------------------------------------ synthesis end to end

@pytest.fixture(scope="module")
def robust_and_nominal():
    """Synthesise a tracking-error K nominally and over an ensemble, on a short circle."""
    doc = yaml.safe_load(open(f"{SUITE}/circle.yaml", encoding="utf-8"))
    doc.update(duration=20.0, initial_pose=[-0.45, -0.5, 0.2],
               feedback={"features": "tracking_error_kanayama"})
    doc["synthesis"] = {"method": "lbfgs", "n_starts": 8, "max_iterations": 150,
                        "ensemble": "none"}
    nominal_sc = loads_scenario(yaml.safe_dump(doc))
    ensemble = {"members": 24, "seed": 3, "wheel_radius_scale": [0.95, 1.05],
                "wheel_base_scale": [0.9, 1.1], "odometry_noise": [0.01, 0.0175],
                "held_out": 100}
    doc["synthesis"]["ensemble"] = ensemble
    robust_sc = loads_scenario(yaml.safe_dump(doc))
    nominal = synthesize(nominal_sc)
    pb = nominal.problem
    robust = synthesize(robust_sc)
    return pb, robust_sc.synthesis.ensemble, nominal, robust


def test_ensemble_result_reports_held_out_members(robust_and_nominal):
    pb, spec, nominal, robust = robust_and_nominal
    report = robust.ensemble["held_out"]
    assert report["members"] == 100 and report["stream"] == 1
    assert report["nominal_J"] == pytest.approx(cost(pb, simulate(pb, robust.K).states)[0])
    assert report["mean_J"] <= report["p95_J"] <= report["worst_J"]
    # the same numbers as judging the K by hand on the held-out stream
    again = evaluate_members(pb, robust.K, draw_members(spec, pb, 100, stream=1))
    assert report["mean_J"] == pytest.approx(float(np.mean(again["J"])), rel=1e-12)
    assert robust.ensemble["members"] == 24 and robust.ensemble["objective"] == "mean"
    assert 0.0 < report["spectral_radius"] < 1.0


def test_robust_k_is_better_on_held_out_members_than_the_nominal_k(robust_and_nominal):
    pb, spec, nominal, robust = robust_and_nominal
    on_nominal = held_out_report(pb, nominal.K, spec)
    on_robust = robust.ensemble["held_out"]
    # the nominal K is the best there is on the nominal robot...
    assert on_nominal["nominal_J"] <= on_robust["nominal_J"] * (1 + 1e-9)
    # ...and the robust one is better where it was not fitted: on other robots and noise
    assert on_robust["mean_J"] < on_nominal["mean_J"]


# ------------------------------------------------------------------ validation and CLI

@pytest.mark.parametrize("block,key", [
    ({"members": 0}, "synthesis.ensemble.members"),
    ({"initial_poses": []}, "synthesis.ensemble.initial_poses"),
    ({"odometry_noise": [-0.01, 0.0]}, "synthesis.ensemble.odometry_noise[0]"),
    ({"wheel_base_scale": [0.0, 1.1]}, "synthesis.ensemble.wheel_base_scale[0]"),
    ({"wheel_radius_scale": [1.1, 0.9]}, "synthesis.ensemble.wheel_radius_scale"),
    ({"objective": "cvar", "alpha": 1.5}, "synthesis.ensemble.alpha"),
    ({"objective": "cvar", "alpha": 0.0}, "synthesis.ensemble.alpha"),
    ({"objective": "median"}, "synthesis.ensemble.objective"),
    ({"screen_members": -1}, "synthesis.ensemble.screen_members"),
    ({"screen_members": 1.5}, "synthesis.ensemble.screen_members"),
    ({"members": 4, "sigma": 1}, "synthesis.ensemble"),
    ({"initial_poses": {"low": [0, 0, 0], "high": [1, 1, 1]}}, "synthesis.ensemble.initial_poses"),
])
def test_bad_ensemble_is_refused_naming_the_key(block, key):
    doc = yaml.safe_load(open(PAPER, encoding="utf-8"))
    doc["synthesis"] = {"method": "lbfgs", "ensemble": block}
    with pytest.raises(ScenarioError) as err:
        loads_scenario(yaml.safe_dump(doc))
    assert str(err.value).startswith(key), str(err.value)


def test_ensemble_needs_lbfgs():
    doc = yaml.safe_load(open(PAPER, encoding="utf-8"))
    doc["synthesis"] = {"method": "paper_gd", "ensemble": {"members": 4}}
    with pytest.raises(ScenarioError, match="synthesis.ensemble: needs method lbfgs"):
        loads_scenario(yaml.safe_dump(doc))


def test_cli_exits_2_on_a_bad_ensemble_and_writes_nothing(tmp_path, capsys):
    doc = yaml.safe_load(open(PAPER, encoding="utf-8"))
    doc["synthesis"] = {"method": "lbfgs", "ensemble": {"wheel_base_scale": [-1.0, 1.0]}}
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    out = tmp_path / "gains.yaml"
    assert cli.synthesize_main([str(bad), "-o", str(out), "--quiet"]) == 2
    assert "synthesis.ensemble.wheel_base_scale[0]" in capsys.readouterr().err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"]


def test_cli_writes_one_k_and_prints_the_held_out_report(tmp_path, capsys):
    doc = yaml.safe_load(open(PAPER, encoding="utf-8"))
    doc.update(duration=12.0)
    doc["synthesis"] = {"method": "lbfgs", "n_starts": 4, "max_iterations": 30,
                        "ensemble": {"members": 4, "wheel_base_scale": [0.9, 1.1],
                                     "held_out": 10}}
    path = tmp_path / "robust.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "gains.yaml"
    assert cli.synthesize_main([str(path), "-o", str(out), "--json", "--quiet"]) == 0
    import json
    summary = json.loads(capsys.readouterr().out)
    assert summary["ensemble"]["held_out"]["members"] == 10
    gains = yaml.safe_load(out.read_text())
    params = next(iter(gains.values()))["ros__parameters"]
    assert len(params["gain_matrix"]) == 6  # one K, as for a nominal synthesis


# ------------------------------------------------------------------ several trajectories

TWO_LINES = dict(SPEC, members=6, trajectories=[
    {"type": "line", "start": [-1.0, 0.2], "velocity": [0.04, 0.0]}])


def two_line_objective(objective="mean"):
    sc = short_paper()
    doc_spec = parse_ensemble(dict(TWO_LINES, objective=objective, alpha=0.5))
    sc = sc.with_changes(synthesis={"ensemble": doc_spec})
    pb = Problem.from_scenario(sc)
    problems = member_problems(sc, pb)
    return pb, problems, EnsembleObjective(pb, doc_spec, problems=problems)


def test_members_are_dealt_to_the_trajectories_with_their_offset():
    pb, problems, f = two_line_objective()
    m = f.members
    assert len(problems) == 2
    np.testing.assert_array_equal(m.trajectory, [0, 1, 0, 1, 0, 1])
    # member 1 (first listed pose) is on the second line, with its offset from the start
    np.testing.assert_allclose(m.q0[1] - problems[1].reference[0],
                               np.asarray(SPEC["initial_poses"][0]) - pb.reference[0])
    np.testing.assert_array_equal(m.q0[0], pb.q0)  # the nominal member stays put


@pytest.mark.parametrize("objective", ["mean", "cvar"])
def test_gradient_over_two_trajectories_matches_finite_differences(objective):
    _, _, f = two_line_objective(objective)
    J, _ = f.member_costs(K_PAPER[None])
    assert len(set(np.round(J[0], 6))) == J.shape[1]
    _, G = f(K_PAPER[None])
    fd = central_differences(f, K_PAPER)
    assert np.max(np.abs(G[0] - fd)) / np.max(np.abs(fd)) < 1e-6


def test_a_member_on_the_second_trajectory_is_that_trajectorys_rollout():
    pb, problems, f = two_line_objective()
    J, _ = f.member_costs(K_PAPER[None])
    one = f.members.subset(np.array([1]))
    alone = cost(problems[1], simulate(problems[1], K_PAPER, plant=one.plant()).states)[0]
    assert J[0, 1] == pytest.approx(alone, rel=1e-12)


def test_trajectories_must_be_a_list_of_valid_trajectories():
    doc = yaml.safe_load(open(PAPER, encoding="utf-8"))
    for bad, key in (([], "synthesis.ensemble.trajectories"),
                     ([{"type": "circle", "center": [0, 0], "radius": -1.0, "angular_rate": 0.1}],
                      "synthesis.ensemble.trajectories[0].radius")):
        doc["synthesis"] = {"method": "lbfgs", "ensemble": {"trajectories": bad}}
        with pytest.raises(ScenarioError) as err:
            loads_scenario(yaml.safe_dump(doc))
        assert str(err.value).startswith(key), str(err.value)


def test_synthesis_over_two_trajectories_reports_them(tmp_path):
    doc = yaml.safe_load(open(PAPER, encoding="utf-8"))
    doc.update(duration=12.0)
    doc["synthesis"] = {"method": "lbfgs", "n_starts": 4, "max_iterations": 30,
                        "ensemble": {"members": 4, "held_out": 6, "trajectories": [
                            {"type": "line", "start": [-1.0, 0.2], "velocity": [0.04, 0.0]}]}}
    res = synthesize(loads_scenario(yaml.safe_dump(doc)))
    assert res.ensemble["held_out"]["trajectories"] == 2
    assert res.ensemble["held_out"]["members"] == 6


# ------------------------------------------------------------------ screened search

def test_the_screen_is_the_first_members_with_one_per_trajectory():
    sc = short_paper(12.0)
    pb = Problem.from_scenario(sc)
    line = {"type": "line", "start": [-1.0, 0.2], "velocity": [0.04, 0.0]}
    spec = parse_ensemble(dict(SPEC, members=8, screen_members=2))
    full = EnsembleObjective(pb, spec)
    screen = full.screen()
    assert screen.members.count == 2
    np.testing.assert_array_equal(screen.members.q0, full.members.q0[:2])
    assert parse_ensemble(dict(SPEC, members=8)).screen_members == 0  # off unless asked
    assert EnsembleObjective(pb, parse_ensemble(dict(SPEC, members=8))).screen() is None
    assert EnsembleObjective(pb, parse_ensemble(dict(SPEC, members=2, screen_members=2))
                             ).screen() is None  # all of them: nothing to screen
    # three trajectories: the screen holds one member of each, however few were asked
    doc = yaml.safe_load(open(PAPER, encoding="utf-8"))
    doc.update(duration=12.0)
    doc["synthesis"] = {"method": "lbfgs", "ensemble": dict(
        SPEC, members=9, screen_members=1, trajectories=[line, dict(line, start=[-1.0, -0.2])])}
    sc3 = loads_scenario(yaml.safe_dump(doc))
    full3 = EnsembleObjective(pb, sc3.synthesis.ensemble, problems=member_problems(sc3, pb))
    screen3 = full3.screen()
    assert screen3.members.count == 3
    assert sorted(screen3.members.trajectory.tolist()) == [0, 1, 2]


def test_distinct_ends_are_the_best_finite_ones_without_repeats():
    K = [np.full((2, 3), v) for v in (1.0, 2.0, 1.0 + 1e-9, 3.0, 4.0)]
    res = SynthesisResult(K=K[0], J=1.0, initial_J=9.0, method="lbfgs", iterations=1,
                          rollouts=1, wall_s=0.0, converged=True,
                          start_costs=[5.0, 2.0, 1.0, float("nan"), 3.0], start_gains=K)
    # best first: K[2] (1.0 + 1e-9, J = 1), K[1] (J = 2), K[4] (J = 3)
    assert [float(E[0, 0]) for E in distinct_ends(res, 3)] == [1.0 + 1e-9, 2.0, 4.0]
    # and no more: K[0] (J = 5) is K[2] again, K[3] has no finite J
    assert [float(E[0, 0]) for E in distinct_ends(res, 10)] == [1.0 + 1e-9, 2.0, 4.0]


def test_a_screened_synthesis_ends_at_a_stationary_point_of_all_members():
    """The basin is chosen on the screen; K is optimal for the whole ensemble."""
    doc = yaml.safe_load(open(PAPER, encoding="utf-8"))
    doc.update(duration=12.0)
    doc["synthesis"] = {"method": "lbfgs", "n_starts": 6, "max_iterations": 200,
                        "ensemble": dict(SPEC, members=8, screen_members=2, held_out=6)}
    sc = loads_scenario(yaml.safe_dump(doc))
    res = synthesize(sc)
    assert res.message.startswith("screened on 2 of 8 members")
    full = EnsembleObjective(res.problem, sc.synthesis.ensemble)
    J, G = full(np.asarray(res.K)[None])
    assert res.J == pytest.approx(float(J[0]), rel=1e-12)  # the objective of all 8
    # what is recorded is of all 8 too: K0's J, and no start better on them than the K
    assert res.initial_J == pytest.approx(float(full(sc.initial_gain()[None])[0][0]),
                                          rel=1e-12)
    assert res.cost_history[0] == res.initial_J and res.cost_history[-1] == res.J
    assert res.J <= min(res.start_initial_costs)
    # no descent left on all 8 members: a search on them from this K does not move it

    def on_all(X):
        Jx, Gx = full(X.reshape((-1, 2, 3)))
        return Jx, Gx.reshape(X.shape[0], -1)
    again = batched_projected_lbfgs(on_all, np.ravel(res.K)[None], bound=sc.gain_bound,
                                    max_iterations=50)
    assert float(again.f[0]) >= res.J * (1 - 1e-4)
