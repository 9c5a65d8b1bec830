"""
Random feasible trajectories, and the trajectory ensembles built from them.

Each drawn trajectory stays within the robot's limits, the integrated kinds are the exact
integral of the twist they report, the streams of the synthesis and of the held-out report
never share a draw, and a scenario's ``random_trajectories`` / ``held_out_trajectories``
reach the synthesis and its report (which names the held-out ones).
"""
from __future__ import annotations

import numpy as np
import pytest

from ddmr_lti_controller import step_model as sm
from ddmr_lti_controller.ensemble import (draw_members, held_out_report, member_problems,
                                          member_trajectories)
from ddmr_lti_controller.model import RobotParams
from ddmr_lti_controller.rollout import Problem
from ddmr_lti_controller.scenario import ScenarioError, loads_scenario
from ddmr_lti_controller.trajectory_draws import (KINDS, SAMPLE_PERIOD, SPEED_FRACTION,
                                                  WHEEL_FRACTION, draw_trajectories,
                                                  integrate)

EPUCK2 = RobotParams(0.02, 0.05685, 7.53)


@pytest.mark.parametrize("robot", [EPUCK2, RobotParams(), RobotParams(0.02, 0.05694, 6.28)])
def test_every_drawn_trajectory_is_within_the_robot_s_limits(robot):
    drawn = draw_trajectories(25, 3, 0, robot, 32.0)
    assert [name.split()[1] for name, _ in drawn[:5]] == [
        "line", "arc", "figure-eight", "spline", "stop"]
    t = np.arange(0.0, 32.0, 0.02)
    top = robot.wheel_radius * robot.max_wheel_speed
    for name, tr in drawn:
        v, w = tr.twist(t)
        wheel = (np.abs(v) + np.abs(w) * robot.wheel_base / 2.0) / robot.wheel_radius
        assert np.max(wheel) <= WHEEL_FRACTION * robot.max_wheel_speed * (1 + 1e-9), name
        assert np.max(np.abs(v)) <= SPEED_FRACTION[1] * top * (1 + 1e-9), name
        assert np.all(np.isfinite(tr.pose(t))), name
        kind = name.split()[1]
        if kind == "stop":
            assert np.min(np.abs(v)) == 0.0  # it comes to rest
        if kind == "line":
            assert np.ptp(tr.pose(t)[:, 2]) == 0.0


def test_an_integrated_trajectory_is_the_exact_arc_of_its_twist():
    """The samples lie on the arcs of the twists: the reference rows recover them exactly."""
    rng = np.random.default_rng(2)
    v = rng.uniform(0.0, 0.07, 200)
    w = rng.uniform(-0.5, 0.5, 200)
    tr = integrate(v, w, heading=0.7)
    t = np.arange(201) * SAMPLE_PERIOD
    q = tr.pose(t)
    for k in (0, 17, 120, 199):
        got = sm.arc_twist(*q[k], *q[k + 1], SAMPLE_PERIOD)
        np.testing.assert_allclose(got, (v[k], w[k]), rtol=0, atol=1e-12)
        step = sm.arc_step(*q[k], v[k], w[k], SAMPLE_PERIOD)[:3]
        np.testing.assert_allclose(step, q[k + 1], rtol=0, atol=1e-15)


def test_the_draws_are_seeded_and_the_two_streams_differ():
    a = draw_trajectories(10, 0, 0, EPUCK2, 30.0)
    b = draw_trajectories(10, 0, 0, EPUCK2, 30.0)
    held = draw_trajectories(10, 0, 1, EPUCK2, 30.0)
    t = np.linspace(0.0, 30.0, 31)
    for (na, ta), (nb, tb), (_, th) in zip(a, b, held):
        assert na == nb
        np.testing.assert_array_equal(ta.pose(t), tb.pose(t))
        assert np.max(np.abs(ta.pose(t) - th.pose(t))) > 1e-3
    assert len(KINDS) == 5
    with pytest.raises(ValueError, match="count"):
        draw_trajectories(-1, 0, 0, EPUCK2, 30.0)


SCENARIO = """
name: drawn
robot: {wheel_radius: 0.02, wheel_base: 0.05685, max_wheel_speed: 7.53}
trajectory: {type: circle, center: [0.0, 0.0], radius: 0.4, angular_rate: 0.15,
             phase: -1.5707963267948966}
initial_pose: [-0.05, -0.45, 0.2]
duration: 6.4
weights: {P: [2, 2, 80], Q: [40, 40, 60]}
control_period: 0.064
feedback: {features: "tracking_error_kanayama", feedforward: "arc"}
synthesis:
  method: "lbfgs"
  ensemble: {members: 12, random_trajectories: 5, held_out_trajectories: 3, held_out: 9,
             wheel_base_scale: [0.9, 1.1]}
"""


def test_a_scenario_s_trajectory_ensemble_trains_on_its_draws_and_reports_others():
    sc = loads_scenario(SCENARIO)
    spec = sc.ensemble_for()
    assert (spec.random_trajectories, spec.held_out_trajectories) == (5, 3)
    trained = member_trajectories(sc)
    assert len(trained) == 6 and trained[0][1] is sc.trajectory
    held = member_trajectories(sc, held_out=True)
    assert len(held) == 3
    pb = Problem.from_scenario(sc)
    problems = member_problems(sc, pb)
    assert problems[0] is pb and len(problems) == 6
    members = draw_members(spec, pb, 12, problems=problems)
    offset = np.asarray(sc.initial_pose) - pb.reference[0]
    for i in (1, 7, 11):  # each member starts at the nominal offset from its own path's start
        g = members.trajectory[i]
        np.testing.assert_allclose(members.q0[i], problems[g].reference[0] + offset, atol=1e-12)
    held_problems = member_problems(sc, pb, held_out=True)
    held_members = draw_members(spec, pb, 9, stream=1, problems=held_problems)
    for i in range(9):  # none on the scenario's own path: each at the offset from its own
        g = held_members.trajectory[i]
        np.testing.assert_allclose(held_members.q0[i], held_problems[g].reference[0] + offset,
                                   atol=1e-12)
    K = np.array([[40.0, 0.0, 0.0, 5.0, 0.0, 0.0], [40.0, 0.0, 0.0, -5.0, 0.0, 0.0]])
    report = held_out_report(pb, K, spec, held_problems, [n for n, _ in held])
    assert report["held_out_trajectories"] == [n for n, _ in held]
    assert report["trajectories"] == 3 and report["members"] == 9


def test_a_negative_count_of_drawn_trajectories_is_refused_with_its_name():
    with pytest.raises(ScenarioError, match="random_trajectories"):
        loads_scenario(SCENARIO.replace("random_trajectories: 5", "random_trajectories: -2"))
    with pytest.raises(ScenarioError, match="held_out_trajectories"):
        loads_scenario(SCENARIO.replace("held_out_trajectories: 3",
                                        "held_out_trajectories: 1.5"))
