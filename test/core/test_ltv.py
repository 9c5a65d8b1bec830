"""
WPILib's LTV unicycle law as one constant K of the scheduled features.

* closed forms: the speed schedule's hat functions; the decoupled x channel's scalar
  Riccati equation; the DARE's gain against the finite-horizon Riccati recursion run to
  its fixed point;
* the law: the K of ``tracking_error_scheduled`` gives, at a node, ``[v_r, omega_r] +
  K_LQR(v_j) e`` to round-off, and between nodes the linear interpolation of the two;
* the tuning: never above WPILib's default weights on the nominal J.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

from ddmr_lti_controller import ltv, model
from ddmr_lti_controller import step_model as sm
from ddmr_lti_controller.controller import ControllerCore
from ddmr_lti_controller.features import Features, schedule_speeds
from ddmr_lti_controller.reference import ScenarioReference
from ddmr_lti_controller.rollout import Problem, metrics
from ddmr_lti_controller.scenario import load_scenario
from helpers import SUITE

ROBOT = model.RobotParams()
NODES = schedule_speeds()


def test_the_schedule_spans_the_e_puck_both_ways_every_centimetre_per_second():
    assert NODES[0] == pytest.approx(-0.16) and NODES[-1] == pytest.approx(0.16)
    np.testing.assert_allclose(np.diff(NODES), 0.01, atol=1e-15)
    assert NODES[-1] > ROBOT.wheel_radius * ROBOT.max_wheel_speed  # 0.1435 m/s
    assert Features("tracking_error_scheduled").dim == 3 * len(NODES) == 99


@pytest.mark.parametrize("v, node, weight", [
    (0.055, 21, 0.5), (-1.0, 0, 0.0), (1.0, 31, 1.0), (float("nan"), 0, 0.0), (0.16, 31, 1.0)])
def test_the_hat_functions_of_the_schedule(v, node, weight):
    j, w = sm.schedule_node(v)
    assert j == node and w == pytest.approx(weight, abs=1e-9)


def test_the_x_channel_is_the_scalar_riccati_equation():
    """
    Solve the decoupled channel ``x_{k+1} = x_k + h dv`` in closed form.

    ``s = Q + s - (h s)^2 / (h^2 s + R)``, ``k = h s / (h^2 s + R)``.
    """
    for h in (0.4, 0.064):
        Q, R = 1.0 / ltv.DEFAULT_Q[0] ** 2, 1.0 / ltv.DEFAULT_R[0] ** 2
        s = (Q * h * h + np.sqrt((Q * h * h) ** 2 + 4.0 * h * h * Q * R)) / (2.0 * h * h)
        K = ltv.lqr_gain(0.05, h)
        assert K[0, 0] == pytest.approx(h * s / (h * h * s + R), rel=1e-10)
        # the x channel is decoupled from (y, theta), and steering does not see e_x
        assert abs(K[0, 1]) < 1e-9 and abs(K[0, 2]) < 1e-9 and abs(K[1, 0]) < 1e-9


@pytest.mark.parametrize("v", [-0.1, 0.0, 0.03, 0.12])
def test_the_gain_is_the_fixed_point_of_the_riccati_recursion(v):
    h = 0.064
    A, B = ltv.discretised_error_model(v, h)
    Q = np.diag(1.0 / np.square(ltv.DEFAULT_Q))
    R = np.diag(1.0 / np.square(ltv.DEFAULT_R))
    S = Q.copy()
    for _ in range(200_000):
        K = np.linalg.solve(B.T @ S @ B + R, B.T @ S @ A)
        S_next = Q + A.T @ S @ (A - B @ K)
        if np.max(np.abs(S_next - S)) < 1e-12 * np.max(np.abs(S)):
            break
        S = S_next
    np.testing.assert_allclose(ltv.lqr_gain(v, h), K, rtol=1e-6, atol=1e-9)
    # the closed loop of the model is stable
    assert np.max(np.abs(np.linalg.eigvals(A - B @ K))) < 1.0


def test_the_exact_discretisation_of_the_error_model():
    from scipy.linalg import expm

    v, h = 0.07, 0.4
    M = np.zeros((5, 5))
    M[1, 2] = v
    M[0, 3] = M[2, 4] = 1.0
    E = expm(M * h)
    A, B = ltv.discretised_error_model(v, h)
    np.testing.assert_allclose(A, E[:3, :3], atol=1e-15)
    np.testing.assert_allclose(B, E[:3, 3:], atol=1e-15)


def test_weights_must_be_positive():
    with pytest.raises(ValueError, match="positive"):
        ltv.lqr_gain(0.05, 0.4, q=(0.1, 0.0, 1.0))


@pytest.mark.parametrize("v_r", [0.05, 0.057, 0.1234, -0.08])
def test_the_scheduled_k_is_the_ltv_law(v_r):
    """
    Give WPILib's command ``[v_r, omega_r] + K_LQR(v) e``, with ``K_LQR`` interpolated.

    At a node the gain is the DARE's; between two it is their linear interpolation (the
    gain table), to round-off.
    """
    h = 0.4
    K = ltv.ltv_gain_matrix(h, ROBOT)
    rng = np.random.default_rng(2)
    j, w = sm.schedule_node(v_r)
    K_table = (1.0 - w) * ltv.lqr_gain(NODES[j], h) + w * ltv.lqr_gain(NODES[j + 1], h)
    for _ in range(5):
        q = rng.uniform(-0.1, 0.1, 3)
        row = np.r_[rng.uniform(-0.1, 0.1, 3), v_r, rng.uniform(-0.3, 0.3)]
        e = Features("tracking_error").value(q, row)
        u = np.linalg.solve(ROBOT.wheel_to_twist, row[3:5]) + K @ ltv.LTV_FEATURES.value(q, row)
        np.testing.assert_allclose(ROBOT.wheel_to_twist @ u, row[3:5] + K_table @ e,
                                   rtol=0, atol=1e-12)
    if abs(v_r / 0.01 - round(v_r / 0.01)) < 1e-9:  # at a node: the exact gain
        np.testing.assert_allclose(K_table, ltv.lqr_gain(v_r, h), atol=1e-9)


def test_the_controller_runs_the_ltv_law():
    """The controller core, on the line's reference, commands the LTV law (unsaturated)."""
    sc = load_scenario(os.path.join(SUITE, "line.yaml"))
    robot = model.RobotParams(ROBOT.wheel_radius, ROBOT.wheel_base, 1e3)
    K = ltv.ltv_gain_matrix(sc.control_period, robot)
    reference = ScenarioReference(sc.trajectory, sc.duration)
    core = ControllerCore(K, ltv.LTV_FEATURES, robot, "clip", 1e9, reference=reference,
                          feedforward="twist")
    stamp = 2 * 10 ** 9
    row = reference.row(stamp, 0, sc.control_period)
    core.first_stamp_ns = 0
    pose = row[:3] + np.array([-0.03, 0.02, 0.1])
    cmd = core.law(pose, stamp)
    j, w = sm.schedule_node(row[3])
    K_table = ((1.0 - w) * ltv.lqr_gain(NODES[j], sc.control_period)
               + w * ltv.lqr_gain(NODES[j + 1], sc.control_period))
    expected = row[3:5] + K_table @ Features("tracking_error").value(pose, row)
    np.testing.assert_allclose([cmd.v, cmd.omega], expected, rtol=0, atol=1e-12)


def test_the_table_is_near_the_exact_gain_on_the_e_puck_speeds():
    """The figures of :mod:`ddmr_lti_controller.ltv`'s docstring (0.02 to 0.15 m/s)."""
    speeds = np.linspace(0.02, 0.15, 131)
    assert ltv.interpolation_error(0.4, speeds) < 4.2e-3
    assert ltv.interpolation_error(0.064, speeds) < 1.4e-3


def test_tuning_never_ends_above_the_default_weights():
    sc = load_scenario(os.path.join(SUITE, "circle.yaml")).with_changes(
        features=Features("tracking_error_kanayama"), initial_pose=np.array([-0.5, -0.5, 0.0]))
    pb = Problem.from_scenario(sc)
    tuning = ltv.tune_ltv(pb, candidates=16, refined=1, max_evaluations=30)
    pl = ltv.ltv_problem(pb)
    assert tuning.J_default == pytest.approx(metrics(pl, ltv.ltv_gain_matrix(pb.h, pb.robot))["J"])
    J = metrics(pl, ltv.ltv_gain_matrix(pb.h, pb.robot, tuning.q, tuning.r))["J"]
    assert J == pytest.approx(tuning.J, rel=1e-12)
    assert J < tuning.J_default  # the offset circle: WPILib's defaults are far from its optimum
    assert tuning.r[0] == ltv.DEFAULT_R[0]


def test_only_the_nodes_the_reference_weights_matter():
    """Along the circle (0.052 m/s) the nodes 0.05, 0.06 m/s and 0 (the end) carry the law."""
    sc = load_scenario(os.path.join(SUITE, "circle.yaml")).with_changes(
        initial_pose=np.array([-0.5, -0.5, 0.0]))
    pl = ltv.ltv_problem(Problem.from_scenario(sc))
    nodes = ltv.active_nodes(pl)
    assert nodes == [16, 21, 22], nodes
    full = ltv.ltv_gain_matrix(pl.h, pl.robot)
    part = ltv.ltv_gain_matrix(pl.h, pl.robot, nodes=nodes)
    assert np.count_nonzero(part) < np.count_nonzero(full)
    assert metrics(pl, part)["J"] == metrics(pl, full)["J"]
