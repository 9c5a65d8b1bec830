"""
One definition of the reference row, for every source of the reference.

``(v_r, omega_r)`` of a row is the twist of the arc from ``q_d(t_k)`` to ``q_d(t_k + h)``:
a circle given by its scenario file, by a Path sampled every h and by one sampled every
h/2 gives the same commands, and the same rows as the synthesis' Problem.
"""
from __future__ import annotations

import numpy as np
import pytest

from ddmr_lti_controller import step_model as sm
from ddmr_lti_controller.controller import ControllerCore
from ddmr_lti_controller.features import Features
from ddmr_lti_controller.reference import ScenarioReference, TimedReference
from ddmr_lti_controller.rollout import Problem
from ddmr_lti_controller.scenario import load_scenario
from helpers import REPO

T0_NS = 10**12  # the first stamp [ns]
OFF = np.array([0.01, -0.02, 0.05])  # the pose the law sees, off the reference [m, m, rad]


def circle():
    return load_scenario(f"{REPO}/config/scenarios/epuck_circle.yaml")


def sources(sc):
    """Return the circle as a scenario reference and as Paths sampled every h and h / 2."""
    h = sc.control_period
    out = {"scenario_file": ScenarioReference.from_scenario(sc)}
    for name, sub in (("path_h", 1), ("path_h/2", 2)):
        times = np.arange(round(sc.duration / h * sub) + 1) * h / sub
        out[name] = TimedReference([T0_NS + round(t * 1e9) for t in times],
                                   sc.trajectory.pose(times))
    return out


def test_the_row_twist_is_r_omega_on_a_circle():
    sc = circle()
    pb = Problem.from_scenario(sc)
    v, w = sc.trajectory.twist(np.array([0.0]))  # the circle's own: v = R omega
    rows = pb.reference_rows[:-1]
    np.testing.assert_allclose(rows[:, 4], w[0], rtol=1e-12)
    np.testing.assert_allclose(rows[:, 3], v[0], rtol=1e-12)
    np.testing.assert_array_equal(pb.reference_rows[-1, 3:], 0.0)  # the end: a point


@pytest.mark.parametrize("kind,feedforward", [("tracking_error_kanayama", "twist"),
                                              ("tracking_error_kanayama", "arc"),
                                              ("tracking_error", "arc"),
                                              ("tracking_error", "twist")])
@pytest.mark.parametrize("path", ["epuck_circle.yaml", "suite/figure_eight.yaml"])
def test_every_source_gives_the_same_commands(kind, feedforward, path):
    sc = load_scenario(f"{REPO}/config/scenarios/{path}")
    sc = sc.with_changes(features=Features(kind), feedforward=feedforward,
                         synthesis={"initial_gain": None})
    h = sc.control_period
    pb = Problem.from_scenario(sc)
    K = np.random.default_rng(1).uniform(-2.0, 2.0, (2, sc.features.dim))
    cores = {}
    for name, ref in sources(sc).items():
        core = ControllerCore(K, sc.features, sc.robot, reference=ref, feedforward=feedforward,
                              control_period=h)
        core.first_stamp_ns = T0_NS
        cores[name] = core
    worst = {name: 0.0 for name in cores}
    for k in range(pb.n_steps + 3):  # past the end too
        q = pb.reference[min(k, pb.n_steps)] + OFF
        stamp = T0_NS + round(k * h * 1e9)
        u = {name: core.law(q, stamp).u for name, core in cores.items()}
        for name in cores:
            worst[name] = max(worst[name], float(np.max(np.abs(u[name] - u["scenario_file"]))))
        if k < pb.n_steps:  # the synthesis' row and feed-forward at t_k: the same law
            row = cores["path_h/2"].reference.row(stamp, T0_NS, h)
            np.testing.assert_allclose(row, pb.reference_rows[k], rtol=0, atol=1e-12)
    assert max(worst.values()) < 1e-12, worst  # [rad/s]


def test_a_path_sampled_finer_than_h_changes_no_row_on_the_grid():
    sc = circle()
    h = sc.control_period
    refs = sources(sc)
    for k in range(0, round(sc.duration / h), 7):
        stamp = T0_NS + round(k * h * 1e9)
        a = refs["path_h"].row(stamp, T0_NS, h)
        b = refs["path_h/2"].row(stamp, T0_NS, h)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-13)


@pytest.mark.parametrize("name", ["figure_eight", "sinusoid"])
def test_on_a_curve_every_source_gives_the_synthesis_rows(name):
    """
    Where the arc twist differs from the analytic one, every source still gives the same row.

    On a figure-eight or a sinusoid the curvature changes within a period, so the row's
    twist (the arc between two samples) is not the trajectory's analytic twist at ``t_k``:
    a source that fell back to the analytic twist would fail here. The heading is compared
    modulo 2 pi (a pose looked up alone is on its own branch; the law wraps e_theta).
    """
    sc = load_scenario(f"{REPO}/config/scenarios/suite/{name}.yaml")
    h = sc.control_period
    pb = Problem.from_scenario(sc)
    v, w = sc.trajectory.twist(pb.times[:-1])
    assert np.max(np.abs(pb.reference_rows[:-1, 3] - v)) > 1e-9  # they differ here
    refs = sources(sc)
    for k in range(pb.n_steps + 1):
        stamp = T0_NS + round(k * h * 1e9)
        for which in ("scenario_file", "path_h", "path_h/2"):
            row = refs[which].row(stamp, T0_NS, h)
            row[2] = pb.reference_rows[k, 2] + sm.wrap(row[2] - pb.reference_rows[k, 2])
            np.testing.assert_allclose(row, pb.reference_rows[k], rtol=0, atol=1e-12,
                                       err_msg=f"{which} at step {k}")
