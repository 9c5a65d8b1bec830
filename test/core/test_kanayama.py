"""Kanayama's tracking law: the formula, exact tracking from the reference, the adjoint, tuning."""
from __future__ import annotations

import numpy as np
import pytest

from ddmr_lti_controller import kanayama as bl
from ddmr_lti_controller import lower_bound as lb
from ddmr_lti_controller import model
from ddmr_lti_controller.rollout import Problem, cost, simulate
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.trajectory import Circle
from helpers import PAPER

LINE_YAML = PAPER
ROBOT = model.RobotParams()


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


# --------------------------------------------------------------------------- Kanayama law

def test_kanayama_twist_formula_and_shapes():
    q = np.array([0.1, -0.2, 0.3])
    q_ref = np.array([0.4, 0.1, 1.0])
    k = np.array([0.5, 20.0, 4.0])
    dx, dy = 0.3, 0.3
    e_x = np.cos(0.3) * dx + np.sin(0.3) * dy
    e_y = -np.sin(0.3) * dx + np.cos(0.3) * dy
    e_th = 0.7
    v, w = bl.kanayama_twist(q, q_ref, 0.05, 0.2, k)
    assert v == pytest.approx(0.05 * np.cos(e_th) + 0.5 * e_x, abs=1e-15)
    assert w == pytest.approx(0.2 + 0.05 * (20.0 * e_y + 4.0 * np.sin(e_th)), abs=1e-15)
    # the heading error is wrapped: 2 pi turns of the robot change nothing
    v2, w2 = bl.kanayama_twist(q + [0, 0, 4 * np.pi], q_ref, 0.05, 0.2, k)
    assert v2 == pytest.approx(v, abs=1e-12) and w2 == pytest.approx(w, abs=1e-12)
    # vectorised over leading dims, scalar call for the ROS node gives (2,)
    small = np.array([0.05, 2.0, 0.4])  # no wheel saturates
    u = bl.kanayama_wheels(q, q_ref, 0.05, 0.2, small, ROBOT, "clip")
    assert u.shape == (2,) and np.max(np.abs(u)) < ROBOT.max_wheel_speed
    np.testing.assert_allclose(
        u, model.twist_to_wheels(*bl.kanayama_twist(q, q_ref, 0.05, 0.2, small), ROBOT),
        rtol=1e-14)
    Q = np.broadcast_to(q, (4, 5, 3))
    assert bl.kanayama_wheels(Q, q_ref, 0.05, 0.2, k, ROBOT).shape == (4, 5, 2)
    # saturation of the scenario's mode
    big = np.array([100.0, 0.0, 0.0])
    for mode in model.SATURATION_MODES:
        u = bl.kanayama_wheels(q, q_ref, 0.05, 0.2, big, ROBOT, mode)
        raw = model.twist_to_wheels(*bl.kanayama_twist(q, q_ref, 0.05, 0.2, big), ROBOT)
        np.testing.assert_array_equal(u, model.saturate(raw, ROBOT.max_wheel_speed, mode))
        assert np.max(np.abs(u)) <= ROBOT.max_wheel_speed


@pytest.mark.parametrize("which", ["line", "circle"])
def test_kanayama_zero_error_start_stays_on_trajectory(line, circle, which):
    """
    Started exactly on the trajectory, the robot stays on it.

    e = 0 gives v = v_r, omega = omega_r (0 on the line), and the exact arc with
    the held twist follows the trajectory exactly.
    """
    sc = line if which == "line" else circle
    q0 = sc.trajectory.pose(0.0)[0]
    sc = sc.with_changes(initial_pose=q0)
    pb = Problem.from_scenario(sc)
    v_r, w_r = bl.reference_twist(sc)
    gains = np.array([[0.3, 100.0, 50.0], [1.4, 450.0, 29.7]])  # (stable sampled loops: round-off
    # of 1e-16 would grow under gains beyond the sampled stability limit, e.g. k_x h > 2)
    ro = bl.simulate_kanayama(pb, v_r, w_r, gains)
    err = ro.states - pb.reference[None]
    assert np.max(np.abs(err)) < 1e-12
    v, w = bl.kanayama_twist(ro.states[:, :-1], pb.reference[None, :-1], v_r[:-1], w_r[:-1],
                             gains[:, None])
    np.testing.assert_allclose(v, np.broadcast_to(v_r[:-1], v.shape), rtol=0, atol=1e-12)
    np.testing.assert_allclose(w, np.broadcast_to(w_r[:-1], w.shape), rtol=0, atol=1e-12)
    if which == "line":
        assert np.max(np.abs(w)) < 1e-12
    assert np.max(cost(pb, ro.states)) < 1e-20


def test_kanayama_measurement_noise_is_seen_by_the_law_only(short_line):
    pb = Problem.from_scenario(short_line)
    v_r, w_r = bl.reference_twist(short_line)
    gains = np.array([0.3, 100.0, 50.0])
    noise = np.random.default_rng(0).normal(0.0, 0.01, size=(pb.n_steps, 3))
    ro = bl.simulate_kanayama(pb, v_r, w_r, gains, measurement_noise=noise)
    k = 7
    u = bl.kanayama_wheels(ro.states[0, k] + noise[k], pb.reference[k], v_r[k], w_r[k], gains,
                           pb.robot, pb.saturation)
    np.testing.assert_allclose(ro.inputs[0, k], u, rtol=1e-14)
    np.testing.assert_allclose(lb.simulate_open_loop(pb, ro.inputs).states, ro.states, rtol=0,
                               atol=1e-12)
    with pytest.raises(ValueError):
        bl.simulate_kanayama(pb, v_r, w_r, gains, with_jacobians=True, measurement_noise=noise)


def test_kanayama_adjoint_gradient_matches_finite_differences(short_line):
    pb = Problem.from_scenario(short_line)
    v_r, w_r = bl.reference_twist(short_line)
    G = np.array([[0.3, 100.0, 50.0], [1.4, 450.0, 29.7]])
    J, g, _ = bl.kanayama_value_and_grad(pb, v_r, w_r, G)
    Jf, gf, _ = bl.kanayama_fd_value_and_grad(pb, v_r, w_r, G, rel_step=1e-6)
    np.testing.assert_array_equal(J, Jf)
    rel = np.max(np.abs(g - gf), axis=1) / np.max(np.abs(g), axis=1)
    assert np.all(rel < 1e-5), rel


def test_kanayama_batch_equals_single_rollouts(short_line):
    pb = Problem.from_scenario(short_line)
    v_r, w_r = bl.reference_twist(short_line)
    G = np.array([[0.3, 100.0, 50.0], [1.4, 450.0, 29.7], [0.0, 0.0, 0.0]])
    batch = bl.simulate_kanayama(pb, v_r, w_r, G)
    for i in range(3):
        single = bl.simulate_kanayama(pb, v_r, w_r, G[i])
        # equal up to round-off: u @ T^T may round differently for other batch sizes
        np.testing.assert_allclose(batch.states[i], single.states[0], rtol=0, atol=1e-13)


def test_kanayama_tracks_paper_line(line):
    """
    Tuned on the paper's 60 s line, Kanayama tracks it.

    Final position error < 2 cm, and J below 1 % of the LTI law's initial J
    (K0 = 1e-6) and below the textbook gains' J.
    """
    res = bl.tune_kanayama(line, n_starts=8, seed=0)
    pb = Problem.from_scenario(line)
    J_lti0 = float(cost(pb, simulate(pb, line.initial_gain()).states)[0])
    print(f"\ntuned Kanayama {res.gains} J = {res.J:.4f}, textbook {res.textbook_gains} "
          f"J = {res.textbook_J:.4f}, LTI J(K0) = {J_lti0:.1f}, "
          f"final error {res.final_position_error:.4f} m, "
          f"{res.wall_s:.2f} s")
    assert np.all(res.gains >= 0) and np.all(res.gains <= res.gain_upper)
    assert res.final_position_error < 0.02
    assert res.J < 0.01 * J_lti0
    assert res.J <= res.textbook_J
    assert np.max(np.abs(res.inputs)) <= line.robot.max_wheel_speed
