"""The open-loop optimum J*: its exact gradient, replays of closed loops, bounds on controllers."""
from __future__ import annotations

import numpy as np
import pytest

import numpy_oracle as oracle
from ddmr_lti_controller import kanayama as bl
from ddmr_lti_controller import lower_bound as lb
from ddmr_lti_controller import model
from ddmr_lti_controller.rollout import Problem, cost, simulate
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.synthesis import lbfgs_synthesis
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


# --------------------------------------------------------------------------- open loop and J*

def test_open_loop_adjoint_gradient_matches_finite_differences(short_line):
    sc = short_line.with_changes(duration=4.0)  # N = 10
    pb = Problem.from_scenario(sc)
    rng = np.random.default_rng(3)
    U = rng.uniform(-0.8, 0.8, size=(pb.n_steps, 2)) * sc.robot.max_wheel_speed
    J, g, _ = lb.open_loop_value_and_grad(pb, U)
    eps = 1e-6
    fd = np.empty(U.size)
    for i in range(U.size):
        d = np.zeros(U.size)
        d[i] = eps
        Jp = lb.open_loop_value_and_grad(pb, (U.ravel() + d).reshape(U.shape))[0]
        Jm = lb.open_loop_value_and_grad(pb, (U.ravel() - d).reshape(U.shape))[0]
        fd[i] = (Jp[0] - Jm[0]) / (2 * eps)
    rel = np.linalg.norm(g.ravel() - fd) / np.linalg.norm(fd)
    assert rel < 1e-6, rel


def test_open_loop_replays_closed_loops(short_line):
    """
    Replaying a feedback law's (saturated) inputs open loop gives the same states and J.

    The inputs of any controller are feasible for the J* problem.
    """
    pb = Problem.from_scenario(short_line)
    kan = simulate(bl.kanayama_problem(pb), [bl.kanayama_gain_matrix(g, ROBOT) for g in
                                             ([0.3, 100.0, 50.0], [1.4, 450.0, 29.7])])
    rep = lb.simulate_open_loop(pb, kan.inputs)
    np.testing.assert_allclose(rep.states, kan.states, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rep.J, kan.J, rtol=1e-12)
    K = np.array([[-5.0, 5.0, -4.0], [-4.5, 4.4, -3.3]])
    lti = simulate(pb, K)
    rep = lb.simulate_open_loop(pb, lti.inputs[0])
    np.testing.assert_allclose(rep.states, lti.states, rtol=0, atol=1e-12)
    np.testing.assert_allclose(cost(pb, rep.states), cost(pb, lti.states), rtol=1e-12)


def test_lower_bound_from_a_cold_start_is_below_lti_and_kanayama_on_line(short_line):
    """
    J* is below the synthesised LTI law and the tuned Kanayama law.

    J* is started from the textbook Kanayama inputs (none of the controllers
    compared): no controller beats J*.
    """
    pb = Problem.from_scenario(short_line)
    lti = lbfgs_synthesis(pb, short_line.initial_gain(), n_starts=4, seed=0, max_iterations=100)
    kan = bl.tune_kanayama(pb, n_starts=4, seed=0, max_iterations=100)
    opt = lb.optimal_lower_bound(short_line, max_iterations=3000)  # default: textbook inputs
    print(f"\n20 s line: LTI J = {lti.J:.4f}, Kanayama J = {kan.J:.4f}, J* = {opt.J_star:.4f} "
          f"({opt.iterations} it, {opt.wall_s:.2f} s)")
    assert opt.initial_J[0] > min(lti.J, kan.J)  # the start itself is no better than them
    assert opt.J_star < 0.99 * min(lti.J, kan.J)  # the open loop does strictly better here
    assert np.max(np.abs(opt.inputs)) <= short_line.robot.max_wheel_speed
    np.testing.assert_allclose(cost(pb, opt.states[None])[0], opt.J_star, rtol=1e-14)


def test_lower_bound_from_a_cold_start_is_below_kanayama_on_circle(circle):
    kan = bl.tune_kanayama(Problem.from_scenario(circle), n_starts=4, seed=0, max_iterations=100)
    opt = lb.optimal_lower_bound(circle, max_iterations=3000)
    print(f"\ncircle: Kanayama {kan.gains} J = {kan.J:.4f} (textbook {kan.textbook_J:.4f}), "
          f"J* = {opt.J_star:.4f} ({opt.wall_s:.2f} s)")
    assert kan.J <= kan.textbook_J
    assert opt.J_star < kan.J
    assert np.max(np.abs(opt.inputs)) <= circle.robot.max_wheel_speed


def test_lower_bound_default_start_and_shapes(short_line):
    sc = short_line.with_changes(duration=4.0)
    opt = lb.optimal_lower_bound(sc, max_iterations=200)
    assert opt.inputs.shape == (sc.n_steps, 2) and opt.states.shape == (sc.n_steps + 1, 3)
    assert opt.J_star <= opt.initial_J[0]
    with pytest.raises(ValueError):
        lb.simulate_open_loop(Problem.from_scenario(sc), np.zeros((sc.n_steps + 1, 2)))
    # coarse-to-fine warm start: a sequence for a 5x longer period is held over 5 periods
    fine = sc.with_changes(control_period=sc.control_period / 5)
    opt_fine = lb.optimal_lower_bound(fine, U0=opt.inputs, max_iterations=50)
    U_held = np.repeat(opt.inputs, 5, axis=0)
    pb_fine = Problem.from_scenario(fine)
    assert opt_fine.initial_J[0] == pytest.approx(
        cost(pb_fine, lb.simulate_open_loop(pb_fine, U_held).states)[0])
    assert opt_fine.J_star <= opt_fine.initial_J[0]
    with pytest.raises(ValueError):
        lb.optimal_lower_bound(fine, U0=np.zeros((7, 2)))


# --------------------------------------------------------------------------- loop analysis

def linearised_radius_by_jacobians(problem, K, k):
    """
    Spectral radius of the loop linearised on the reference at step k, from Jacobians.

    ``M = A_k + B_k T S_k K D_k`` at ``q = q^d(t_k)`` (the NumPy oracle's arc and feature
    Jacobians), in the reference's frame: eigenvalues of ``R_{k+1} R_k^T M``.
    """
    ref, row = problem.reference[k], problem.reference_rows[k]
    phi, D = oracle.feature_value_and_jacobian(problem.features, ref, row)
    z = problem.u_ff[k] + K @ phi
    u, S = oracle.saturate_with_jacobian(z, problem.robot.max_wheel_speed, problem.saturation)
    T = problem.robot.wheel_to_twist
    vw = T @ u
    _, A, B = oracle.arc_step_with_jacobians(ref, vw[0], vw[1], problem.h)
    M = A + B @ T @ S @ K @ D
    turn = problem.reference[k + 1, 2] - ref[2]
    c, s = np.cos(turn), np.sin(turn)
    frame = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    return float(np.max(np.abs(np.linalg.eigvals(frame @ M))))


def test_linearised_spectral_radius_of_a_gain_equals_the_jacobians(circle):
    """
    The radius of a gain K: central differences of one period equal the loop's Jacobians.

    Kanayama's K on :func:`kanayama.kanayama_problem` (a circle: the same radius at every
    step, the error dynamics being time-invariant there) and an LTI K on the pose.
    """
    pb = Problem.from_scenario(circle)
    kpb = bl.kanayama_problem(pb)
    radii = {}
    for name, gains in (("textbook", bl.textbook_gains_of(pb)), ("high", [20.0, 4000.0, 400.0])):
        K = bl.kanayama_gain_matrix(gains, ROBOT)
        rho = [lb.linearised_spectral_radius(kpb, K, k=k) for k in (0, 10, 30)]
        for k, value in zip((0, 10, 30), rho):
            assert value == pytest.approx(linearised_radius_by_jacobians(kpb, K, k), abs=1e-7)
        np.testing.assert_allclose(rho, rho[0], rtol=0, atol=1e-6)
        assert lb.largest_linearised_spectral_radius(kpb, K, samples=5) == pytest.approx(
            max(lb.linearised_spectral_radius(kpb, K, k=k) for k in (0, 12, 24, 37, 49)),
            abs=1e-12)
        radii[name] = rho[0]
    assert radii["textbook"] < 1.0 < radii["high"], radii  # k_x h = 8: beyond the sampled limit
    K = np.array([[-5.0, 5.0, -4.0], [-4.5, 4.4, -3.3]])
    assert lb.linearised_spectral_radius(pb, K, k=5) == pytest.approx(
        linearised_radius_by_jacobians(pb, K, 5), abs=1e-7)
    with pytest.raises(ValueError):
        lb.linearised_spectral_radius(kpb, np.zeros((2, 3)), k=0)
