"""The exact discrete adjoint against central finite differences, and the paper's costate."""
import numpy as np
import pytest

from ddmr_lti_controller.costate import costate_gradient
from ddmr_lti_controller.features import Features
from ddmr_lti_controller.kernel import value_and_grad
from ddmr_lti_controller.rollout import Problem, cost, simulate
from ddmr_lti_controller.scenario import load_scenario
from helpers import PAPER
from numpy_oracle import numpy_value_and_grad

CONFIG = PAPER


def paper_problem(**changes):
    sc = load_scenario(CONFIG)
    if changes:
        sc = sc.with_changes(**changes)
    return Problem.from_scenario(sc)


def central_differences(problem, K, eps=1e-6):
    """dJ/dK by central differences, all 2 * 2m perturbed gains in one batched rollout."""
    n = K.size
    E = np.eye(n).reshape(n, *K.shape) * eps
    batch = np.concatenate([K[None] + E, K[None] - E])
    J = cost(problem, simulate(problem, batch).states)
    return ((J[:n] - J[n:]) / (2 * eps)).reshape(K.shape)


def _saturated_fraction(problem, K):
    ro = simulate(problem, K)
    return float(np.mean(np.abs(ro.raw_inputs) > problem.robot.max_wheel_speed))


#: the compiled evaluation the synthesis runs on, and the NumPy oracle of the tests
IMPLEMENTATIONS = pytest.mark.parametrize("evaluate", [value_and_grad, numpy_value_and_grad],
                                          ids=["compiled", "numpy"])


@IMPLEMENTATIONS
@pytest.mark.parametrize("saturation", ["clip", "scale"])
@pytest.mark.parametrize("features", [Features("pose"), Features("pose_affine"),
                                      Features("pose", ("x", "y"))])
def test_adjoint_matches_finite_differences_random_gains(saturation, features, evaluate):
    problem = paper_problem(saturation=saturation, features=features)
    rng = np.random.default_rng(11)
    seen_saturation = seen_free = False
    for scale in (0.05, 2.0, 6.0):
        K = rng.uniform(-scale, scale, (2, features.dim))
        J, G = evaluate(problem, K)
        fd = central_differences(problem, K)
        rel = np.max(np.abs(G[0] - fd)) / np.max(np.abs(fd))
        assert rel < 1e-6, (scale, rel)
        frac = _saturated_fraction(problem, K)
        seen_saturation |= frac > 0.2
        seen_free |= frac == 0.0
    # the check covered both regimes: with and without active saturation
    assert seen_saturation and seen_free


@IMPLEMENTATIONS
def test_adjoint_at_paper_start_and_at_optimum(evaluate):
    problem = paper_problem()
    for K in (np.full((2, 3), 1e-6),
              np.array([[-4.9757, 5.0329, -4.1441], [-4.4723, 4.4451, -3.2941]])):
        J, G = evaluate(problem, K)
        fd = central_differences(problem, K)
        assert np.max(np.abs(G[0] - fd)) / np.max(np.abs(fd)) < 1e-6


def test_batched_gradient_equals_one_by_one():
    """
    A gain's J and gradient are the same numbers in any batch (the kernel's rollouts).

    The synthesis compares starts evaluated in different batches; the NumPy oracle's
    einsums make no such promise (its last bit may depend on the batch).
    """
    problem = paper_problem()
    K = np.random.default_rng(2).uniform(-3, 3, (5, 2, 3))
    J, G = value_and_grad(problem, K)
    for b in range(5):
        Jb, Gb = value_and_grad(problem, K[b])
        np.testing.assert_array_equal(Jb[0], J[b])
        np.testing.assert_array_equal(Gb[0], G[b])


@pytest.mark.parametrize("features", ["pose", "tracking_error_kanayama"])
def test_cost_of_the_loop_is_the_cost_of_its_states(features):
    """The J the kernel sums in its loop is :func:`rollout.cost` of the states it returns."""
    problem = paper_problem(features=Features(features), control_period=0.8)
    K = np.random.default_rng(5).uniform(-3, 3, (3, 2, problem.features.dim))
    ro = simulate(problem, K)
    J, _ = value_and_grad(problem, K)
    np.testing.assert_array_equal(ro.J, J)
    np.testing.assert_allclose(ro.J, cost(problem, ro.states), rtol=1e-13)


def test_paper_costate_approaches_exact_gradient_as_h_shrinks():
    """
    (r/2) M^T of (18) is the continuous-time gradient.

    On the grid it is an approximation whose error falls with the control period.
    """
    K = np.array([[-2.0, 2.0, -1.5], [-1.8, 1.7, -1.2]])
    errors = []
    for h in (0.4, 0.1, 0.025):
        problem = paper_problem(control_period=h)
        _, MT, _ = costate_gradient(problem, K)
        _, G = value_and_grad(problem, K)
        errors.append(np.max(np.abs(0.5 * problem.robot.wheel_radius * MT[0] - G[0]))
                      / np.max(np.abs(G[0])))
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 0.05


def test_costate_terminal_condition():
    problem = paper_problem()
    K = np.full((2, 3), 0.5)
    _, _, psi = costate_gradient(problem, K)
    ro = simulate(problem, K)
    e = ro.states[0, -1] - problem.reference[-1]
    np.testing.assert_allclose(psi[0, -1], problem.P * e)  # (16): psi(t_f) = d phi / d q


def test_measurement_noise_enters_only_the_feedback():
    problem = paper_problem()
    K = np.array([[-2.0, 2.0, -1.5], [-1.8, 1.7, -1.2]])
    clean = simulate(problem, K)
    zero = simulate(problem, K, measurement_noise=np.zeros((problem.n_steps, 3)))
    np.testing.assert_array_equal(clean.states, zero.states)
    noise = np.random.default_rng(0).normal(0, 0.01, (problem.n_steps, 3))
    noisy = simulate(problem, K, measurement_noise=noise)
    # the first step still starts from the true initial pose, and the input differs by K phi(n_0)
    np.testing.assert_array_equal(noisy.states[0, 0], problem.q0)
    np.testing.assert_allclose(noisy.raw_inputs[0, 0] - clean.raw_inputs[0, 0], K @ noise[0],
                               atol=1e-12)
