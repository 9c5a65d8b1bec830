"""
The tracking benchmark suite (config/scenarios/suite/suite.yaml) and the lower bound J*.

Fast (a few seconds): every suite scenario loads and compiles from every initial
pose; on a 12 s circle (30 steps) the open-loop optimum J*, warm-started from the
best controller's inputs, is below the J of every LTI feature map and of the tuned
Kanayama law.
"""
from __future__ import annotations

import os

import numpy as np
import pytest
import yaml

from ddmr_lti_controller import kanayama as bl
from ddmr_lti_controller import lower_bound as lb
from ddmr_lti_controller.features import Features
from ddmr_lti_controller.rollout import Problem, cost, simulate
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.synthesis import synthesize
from helpers import SUITE as SUITE_DIR

BENCH = SUITE_DIR
SUITE = os.path.join(BENCH, "suite.yaml")
POSES = ("offset", "on_track", "heading_90")


@pytest.fixture(scope="module")
def suite():
    with open(SUITE, encoding="utf-8") as fh:
        return yaml.safe_load(fh)


def test_every_suite_scenario_loads_from_every_initial_pose(suite):
    assert set(suite["cases"]) == {"line", "circle", "figure_eight", "sinusoid", "point"}
    for name, spec in suite["cases"].items():
        sc = load_scenario(os.path.join(BENCH, spec["scenario"]))
        assert set(spec["initial_poses"]) == set(POSES), name
        for pose_name, pose in spec["initial_poses"].items():
            pose = np.asarray(pose, float)
            assert pose.shape == (3,) and np.all(np.isfinite(pose)), (name, pose_name)
            pb = Problem.from_scenario(sc.with_changes(initial_pose=pose))
            assert pb.n_steps == sc.n_steps >= 1
            assert np.all(np.isfinite(pb.reference))
            np.testing.assert_array_equal(pb.q0, pose)
            if pose_name == "on_track":  # starts on the reference position
                np.testing.assert_allclose(pose[:2], pb.reference[0, :2], atol=1e-9)
        twist = Problem.from_scenario(sc).reference_rows[:, 3:5]  # (v_r, omega_r) at t_k
        assert twist.shape == (sc.n_steps + 1, 2) and np.all(np.isfinite(twist))
    noise = suite["noise"]
    load_scenario(os.path.join(BENCH, noise["scenario"]))
    sigma = np.asarray(noise["odom_noise"], float)
    assert sigma.shape == (2,) and np.all(sigma > 0)
    assert int(noise["realisations"]) >= 2


def test_lower_bound_is_below_every_controller_on_a_short_circle(suite):
    spec = suite["cases"]["circle"]
    sc = load_scenario(os.path.join(BENCH, spec["scenario"])).with_changes(
        duration=12.0, initial_pose=np.asarray(spec["initial_poses"]["offset"], float))
    J = {}
    for name, kind, observed in (("lti_pose", "pose", ("x", "y", "theta")),
                                 ("lti_affine", "pose_affine", ("x", "y", "theta")),
                                 ("lti_partial_xy", "pose", ("x", "y"))):
        s = sc.with_changes(features=Features(kind, observed), synthesis={"initial_gain": None})
        res = synthesize(s, n_starts=4, max_iterations=60)
        pb = res.problem
        ro = simulate(pb, res.K)
        J[name] = float(cost(pb, ro.states)[0])
        assert J[name] == pytest.approx(res.J, rel=1e-12)
    tune = bl.tune_kanayama(Problem.from_scenario(sc), n_starts=4, max_iterations=60)
    J["kanayama"] = tune.J
    # J* from its own cold start (the textbook Kanayama inputs), not from any controller
    # compared here, so that "no controller beats J*" is a claim that can fail
    opt = lb.optimal_lower_bound(sc, max_iterations=1000)
    assert np.all(np.abs(opt.inputs) <= sc.robot.max_wheel_speed)
    pb = Problem.from_scenario(sc)
    assert opt.J_star == pytest.approx(float(cost(pb, opt.states[None])[0]), rel=1e-12)
    assert opt.initial_J[0] > max(J.values())  # the start is worse than every controller
    for name, value in J.items():
        assert 0.0 < opt.J_star < value, (name, opt.J_star, value)
