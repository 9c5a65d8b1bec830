"""
Kanayama's tracking law as one K: the formula, exact tracking, the gradient, tuning.

Kanayama's law is the LTI law with ``K = kanayama_gain_matrix(k, robot)`` on the features
``tracking_error_kanayama`` and the ``twist`` feed-forward (:func:`kanayama.kanayama_problem`).
The tests hold that law to Kanayama's closed-form formula, written out here, and its
gradient with respect to ``(k_x, k_y, k_theta)`` to central differences of J.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import numpy_oracle as oracle
from ddmr_lti_controller import kanayama as bl
from ddmr_lti_controller import lower_bound as lb
from ddmr_lti_controller import model
from ddmr_lti_controller.features import Features
from ddmr_lti_controller.kernel import value_and_grad
from ddmr_lti_controller.rollout import Problem, closed_loop_step, cost, simulate
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.trajectory import Circle
from helpers import PAPER, kanayama_closed_form

LINE_YAML = PAPER
ROBOT = model.RobotParams()
GAINS = np.array([[0.3, 100.0, 50.0], [1.4, 450.0, 29.7]])


@pytest.fixture(scope="module")
def line():
    return load_scenario(LINE_YAML)


@pytest.fixture(scope="module")
def short_line(line):
    """Return the paper's line, 20 s (N = 50)."""
    return line.with_changes(duration=20.0)


@pytest.fixture(scope="module")
def circle(line):
    """
    Return a circle of radius 0.3 m at 0.1 rad/s (v_r = 0.03 m/s), 20 s.

    The robot starts 10 cm outside it.
    """
    return line.with_changes(trajectory=Circle((0.0, 0.0), 0.3, 0.1),
                             initial_pose=np.array([0.4, 0.0, 1.2]), duration=20.0)


# --------------------------------------------------------------------------- Kanayama's K

def test_kanayama_problem_is_the_twist_law_on_the_kanayama_features(circle):
    pb = Problem.from_scenario(circle)
    kpb = bl.kanayama_problem(pb)
    assert kpb.features == bl.KANAYAMA_FEATURES == Features("tracking_error_kanayama")
    assert kpb.feedforward == "twist" and pb.features.kind == "pose"
    # the twist at t_k is the reference rows' (on a circle: R omega, omega; zero at t_N,
    # where the reference ends), fed forward as the wheel speeds T^-1 [v_r, omega_r]
    rows = kpb.reference_rows
    np.testing.assert_allclose(rows[:-1, 3:5], np.broadcast_to([0.03, 0.1], (pb.n_steps, 2)),
                               rtol=1e-12)
    np.testing.assert_array_equal(rows[-1, 3:5], 0.0)
    v, w = rows[:-1, 3], rows[:-1, 4]
    r, base = ROBOT.wheel_radius, ROBOT.wheel_base
    np.testing.assert_allclose(kpb.u_ff, np.column_stack(
        [(v + 0.5 * base * w) / r, (v - 0.5 * base * w) / r]), rtol=1e-14)


def test_kanayama_gain_matrix_is_affine_in_the_gains_with_basis_E():
    """``K(k) = sum_i k_i E_i + K(0)``, ``E = dK/dk`` (3, 2, 6), by its columns of T^-1."""
    E = bl.gain_matrix_basis(ROBOT)
    assert E.shape == (3, 2, 6)
    Tinv = np.linalg.inv(ROBOT.wheel_to_twist)
    K0 = bl.kanayama_gain_matrix(np.zeros(3), ROBOT)
    expected0 = np.zeros((2, 6))
    expected0[:, 5] = Tinv[:, 0]  # v_r (cos e_theta - 1) goes to v
    np.testing.assert_allclose(K0, expected0, rtol=1e-15)
    for i, column in enumerate((0, 3, 4)):  # k_x e_x -> v; k_y, k_theta terms -> omega
        expected = np.zeros((2, 6))
        expected[:, column] = Tinv[:, 0 if i == 0 else 1]
        np.testing.assert_allclose(E[i], expected, rtol=1e-15)
        np.testing.assert_allclose(bl.kanayama_gain_matrix(np.eye(3)[i], ROBOT) - K0, E[i],
                                   rtol=1e-14, atol=1e-12)
    rng = np.random.default_rng(5)
    k1, k2 = rng.uniform(0.0, 100.0, (2, 3))
    for a in (0.3, -1.7, 2.5):
        np.testing.assert_allclose(bl.kanayama_gain_matrix(a * k1 + (1 - a) * k2, ROBOT),
                                   a * bl.kanayama_gain_matrix(k1, ROBOT)
                                   + (1 - a) * bl.kanayama_gain_matrix(k2, ROBOT),
                                   rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(bl.kanayama_gain_matrix(k1, ROBOT),
                                   np.tensordot(k1, E, axes=1) + K0, rtol=1e-14)
    np.testing.assert_allclose(bl.kanayama_gains_from_matrix(
        bl.kanayama_gain_matrix(k1, ROBOT), ROBOT), k1, rtol=1e-12)


@pytest.mark.parametrize("saturation", model.SATURATION_MODES)
def test_kanayama_K_law_equals_the_closed_form_formula(circle, saturation):
    """
    One period of ``sat(u_ff + K phi)`` is Kanayama's formula, to round-off.

    From poses off the reference, with and without saturation, and whatever the number of
    turns of the heading.
    """
    pb = bl.kanayama_problem(Problem.from_scenario(circle.with_changes(saturation=saturation)))
    rows = pb.reference_rows
    rng = np.random.default_rng(2)
    saturated = 0
    for gains in ([0.5, 20.0, 4.0], [1.4, 450.0, 29.7], [100.0, 0.0, 0.0]):
        K = bl.kanayama_gain_matrix(gains, ROBOT)
        for k in (0, 7, pb.n_steps - 1):
            q = rows[k, :3] + rng.uniform(-0.3, 0.3, 3) * [1.0, 1.0, 5.0]
            expected = kanayama_closed_form(q, rows[k], gains, ROBOT, saturation)[0]
            q_next, u = closed_loop_step(pb, K, k, q)
            np.testing.assert_allclose(u, expected, rtol=0, atol=1e-12)
            assert np.max(np.abs(u)) <= ROBOT.max_wheel_speed
            saturated += np.max(np.abs(u)) == ROBOT.max_wheel_speed
            vw = ROBOT.wheel_to_twist @ u
            np.testing.assert_allclose(q_next, oracle.arc_step(q, vw[0], vw[1], pb.h),
                                       rtol=0, atol=1e-15)
            # two turns of the robot change nothing: the heading error is wrapped
            _, u_turned = closed_loop_step(pb, K, k, q + [0.0, 0.0, 4.0 * np.pi])
            np.testing.assert_allclose(u_turned, u, rtol=0, atol=1e-12)
            # the features' K phi: T^-1 [k_x e_x + v_r (cos e_th - 1), v_r (k_y e_y + k_th sin)]
            phi = bl.KANAYAMA_FEATURES.value(q, rows[k])
            e_x, e_y, e_th = phi[:3]
            v_r = rows[k, 3]
            np.testing.assert_allclose(
                ROBOT.wheel_to_twist @ (K @ phi),
                [gains[0] * e_x + v_r * (np.cos(e_th) - 1.0),
                 v_r * (gains[1] * e_y + gains[2] * np.sin(e_th))], rtol=1e-12, atol=1e-12)
    assert saturated >= 3  # [100, 0, 0] saturates


@pytest.mark.parametrize("which", ["line", "circle"])
def test_kanayama_zero_error_start_stays_on_trajectory(line, circle, which):
    """
    Started exactly on the trajectory, the robot stays on it.

    e = 0 gives v = v_r, omega = omega_r (0 on the line), and the exact arc with
    the held twist follows the trajectory exactly.
    """
    sc = line if which == "line" else circle
    q0 = sc.trajectory.pose(0.0)[0]
    pb = bl.kanayama_problem(Problem.from_scenario(sc.with_changes(initial_pose=q0)))
    # stable sampled loops: round-off of 1e-16 would grow under gains beyond the sampled
    # stability limit, e.g. k_x h > 2
    ro = simulate(pb, np.stack([bl.kanayama_gain_matrix(g, ROBOT) for g in GAINS]))
    err = ro.states - pb.reference[None]
    assert np.max(np.abs(err)) < 1e-12
    vw = np.einsum("ij,bkj->bki", ROBOT.wheel_to_twist, ro.inputs)
    np.testing.assert_allclose(vw, np.broadcast_to(pb.reference_rows[:-1, 3:5], vw.shape),
                               rtol=0, atol=1e-12)
    if which == "line":
        assert np.max(np.abs(vw[..., 1])) < 1e-12
    assert np.max(ro.J) < 1e-20
    assert np.max(cost(pb, ro.states)) < 1e-20


def test_kanayama_measurement_noise_is_seen_by_the_law_only(short_line):
    pb = bl.kanayama_problem(Problem.from_scenario(short_line))
    gains = np.array([0.3, 100.0, 50.0])
    noise = np.random.default_rng(0).normal(0.0, 0.01, size=(pb.n_steps, 3))
    ro = simulate(pb, bl.kanayama_gain_matrix(gains, ROBOT), measurement_noise=noise)
    expected = kanayama_closed_form(ro.states[0, :-1] + noise, pb.reference_rows[:-1], gains,
                                    pb.robot, pb.saturation)[0]
    np.testing.assert_allclose(ro.inputs[0], expected, rtol=0, atol=1e-12)
    # the robot itself moves from the true pose: the open-loop replay of the inputs
    np.testing.assert_allclose(lb.simulate_open_loop(pb, ro.inputs).states, ro.states, rtol=0,
                               atol=1e-12)
    quiet = simulate(pb, bl.kanayama_gain_matrix(gains, ROBOT))
    assert np.max(np.abs(quiet.states - ro.states)) > 1e-3  # the noise did change the run


# --------------------------------------------------------------------------- the gradient

def test_kanayama_gradient_matches_central_differences_of_J(short_line):
    """
    ``kanayama_value_and_grad``'s dJ/dk equals central differences of J over (k_x, k_y, k_th).

    J by :func:`rollout.simulate` on :func:`kanayama.kanayama_problem`, steps ``1e-6 |k_i|``.
    """
    pb = Problem.from_scenario(short_line)
    kpb = bl.kanayama_problem(pb)
    J, g = bl.kanayama_value_and_grad(pb, GAINS)
    assert J.shape == (2,) and g.shape == (2, 3)
    J_sim = simulate(kpb, np.stack([bl.kanayama_gain_matrix(k, ROBOT) for k in GAINS])).J
    np.testing.assert_allclose(J, J_sim, rtol=1e-14)
    for b, gains in enumerate(GAINS):
        fd = np.empty(3)
        for i in range(3):
            delta = 1e-6 * abs(gains[i])
            plus, minus = gains.copy(), gains.copy()
            plus[i] += delta
            minus[i] -= delta
            Jpm = simulate(kpb, np.stack([bl.kanayama_gain_matrix(plus, ROBOT),
                                          bl.kanayama_gain_matrix(minus, ROBOT)])).J
            fd[i] = (Jpm[0] - Jpm[1]) / (2.0 * delta)
        rel = np.max(np.abs(g[b] - fd)) / np.max(np.abs(g[b]))
        assert rel < 1e-5, (gains, g[b], fd, rel)


def test_kanayama_gradient_is_the_chain_rule_of_dJ_dK(short_line):
    """
    ``dJ/dk_i = <dJ/dK, E_i>`` with ``E = gain_matrix_basis``, ``dJ/dK`` from the NumPy oracle.

    The oracle's adjoint is a second derivation of ``dJ/dK``; the kernel's agrees with it.
    """
    pb = Problem.from_scenario(short_line)
    kpb = bl.kanayama_problem(pb)
    E = bl.gain_matrix_basis(ROBOT)
    K = np.stack([bl.kanayama_gain_matrix(k, ROBOT) for k in GAINS])
    J_or, dK_or = oracle.numpy_value_and_grad(kpb, K)
    J_ker, dK_ker = value_and_grad(kpb, K)
    np.testing.assert_allclose(dK_ker, dK_or, rtol=1e-10, atol=1e-12 * np.max(np.abs(dK_or)))
    J, g = bl.kanayama_value_and_grad(pb, GAINS)
    np.testing.assert_allclose(J, J_or, rtol=1e-12)
    chain = np.array([[np.sum(dK_or[b] * E[i]) for i in range(3)] for b in range(len(GAINS))])
    np.testing.assert_allclose(g, chain, rtol=1e-10, atol=1e-12 * np.max(np.abs(chain)))
    # dJ/dK is not confined to the span of E: the chain rule is a projection, not the identity
    assert np.max(np.abs(dK_or[:, :, (1, 2, 5)])) > 1e-6 * np.max(np.abs(dK_or))


def test_kanayama_batch_equals_single_rollouts(short_line):
    pb = bl.kanayama_problem(Problem.from_scenario(short_line))
    G = np.vstack([GAINS, np.zeros(3)])
    batch = simulate(pb, np.stack([bl.kanayama_gain_matrix(g, ROBOT) for g in G]))
    for i in range(3):
        single = simulate(pb, bl.kanayama_gain_matrix(G[i], ROBOT))
        # each rollout of the batch runs alone in the kernel's loop: the same numbers
        np.testing.assert_array_equal(batch.states[i], single.states[0])
        assert batch.J[i] == single.J[0]


def test_kanayama_metrics_are_the_rollout_of_its_K(short_line):
    pb = Problem.from_scenario(short_line)
    m = bl.kanayama_metrics(pb, GAINS[1])
    ro = simulate(bl.kanayama_problem(pb), bl.kanayama_gain_matrix(GAINS[1], ROBOT))
    assert m["J"] == float(ro.J[0])
    np.testing.assert_array_equal(m["states"], ro.states[0])
    assert m["final_position_error"] == pytest.approx(
        float(np.linalg.norm(ro.states[0, -1, :2] - pb.reference[-1, :2])), rel=1e-14)


# --------------------------------------------------------------------------- tuning

def test_default_gain_upper_and_textbook_gains_of_the_paper_line(line):
    """
    The box of :func:`default_gain_upper` and the textbook gains on the paper's line.

    ``k_x h <= 4``, ``v_r k_theta h <= 4``, ``v_r^2 k_y h^2 <= 16``; textbook (zeta 0.7,
    a = 1 rad/s, omega_r = 0): ``(1.4, 1 / v_r^2, 1.4 / v_r)``, at the mean row speed of
    the N rows a command is computed from (the row at t_N, the end, has no twist).
    """
    pb = Problem.from_scenario(line)
    v_bar = float(np.mean(pb.reference_rows[:-1, 3]))
    assert v_bar == pytest.approx(np.sqrt(2.0) / 30.0, rel=1e-12)  # the line's 0.0471 m/s
    h = pb.h
    np.testing.assert_allclose(bl.default_gain_upper(pb),
                               [4.0 / h, 16.0 / (v_bar * h) ** 2, 4.0 / (v_bar * h)], rtol=1e-12)
    np.testing.assert_allclose(bl.textbook_gains_of(pb),
                               [1.4, 1.0 / v_bar ** 2, 1.4 / v_bar], rtol=1e-12)
    point = dataclasses.replace(pb, reference=np.broadcast_to(pb.reference[0],
                                                              pb.reference.shape).copy())
    np.testing.assert_array_equal(point.reference_rows[:, 3:5], 0.0)
    np.testing.assert_array_equal(bl.textbook_gains_of(point, standstill=True), [1.4, 0.0, 0.0])
    with pytest.raises(ValueError, match="v_r > 0"):
        bl.textbook_gains_of(point)


def test_kanayama_tracks_paper_line(line):
    """
    Tuned on the paper's 60 s line, Kanayama tracks it.

    Final position error < 2 cm, and J below 1 % of the LTI law's initial J
    (K0 = 1e-6) and below the textbook gains' J.
    """
    pb = Problem.from_scenario(line)
    res = bl.tune_kanayama(pb, n_starts=8, seed=0)
    J_lti0 = float(cost(pb, simulate(pb, line.initial_gain()).states)[0])
    print(f"\ntuned Kanayama {res.gains} J = {res.J:.4f}, textbook {res.textbook_gains} "
          f"J = {res.textbook_J:.4f}, LTI J(K0) = {J_lti0:.1f}, "
          f"final error {res.final_position_error:.4f} m, "
          f"{res.wall_s:.2f} s")
    assert res.gradient == "adjoint"
    assert np.all(res.gains >= 0) and np.all(res.gains <= res.gain_upper)
    assert res.final_position_error < 0.02
    assert res.J < 0.01 * J_lti0
    assert res.J <= res.textbook_J
    assert res.J == pytest.approx(bl.kanayama_metrics(pb, res.gains)["J"], rel=1e-14)
    assert np.max(np.abs(res.inputs)) <= line.robot.max_wheel_speed
