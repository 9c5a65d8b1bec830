"""The compiled evaluation (kernel) against its NumPy reference, map by map."""
import dataclasses

import numpy as np
import pytest

from ddmr_lti_controller import kernel
from ddmr_lti_controller.adjoint import numpy_value_and_grad, value_and_grad
from ddmr_lti_controller.features import FEATURE_KINDS, MAPS, Features
from ddmr_lti_controller.model import mismatched_wheel_to_twist
from ddmr_lti_controller.rollout import Plant, Problem
from ddmr_lti_controller.scenario import load_scenario
from helpers import PAPER, SCENARIOS

CIRCLE = f"{SCENARIOS}/suite/circle.yaml"

FEATURE_CASES = [Features("pose"), Features("pose_affine"), Features("pose", ("x", "y")),
                 Features("pose", ("x", "theta")), Features("pose_affine", ("y",)),
                 Features("tracking_error"), Features("tracking_error_kanayama")]


def problem_for(features, saturation="clip", feedforward=None, path=CIRCLE, h=0.2):
    sc = load_scenario(path)
    changes = {"features": features, "saturation": saturation, "control_period": h}
    if feedforward is not None:
        changes["feedforward"] = feedforward
    sc = sc.with_changes(**changes)
    return Problem.from_scenario(sc)


def perturbed_plant(problem, B, seed=3):
    """Per-rollout initial poses, wheel radii and base, and odometry noise."""
    rng = np.random.default_rng(seed)
    q0 = problem.q0 + rng.normal(0.0, [0.05, 0.05, 0.2], (B, 3))
    T = mismatched_wheel_to_twist(problem.robot, rng.uniform(0.95, 1.05, (B, 2)),
                                  rng.uniform(0.9, 1.1, B))
    noise = rng.normal(0.0, [0.01, 0.01, np.radians(1.0)], (B, problem.n_steps, 3))
    return Plant(q0=q0, wheel_to_twist=T, measurement_noise=noise)


def gains(problem, B, scale, seed=0):
    return np.random.default_rng(seed).uniform(-scale, scale, (B, 2, problem.features.dim))


def assert_close(a, b, rel):
    """Equal to ``rel`` relative to the larger magnitude of each case."""
    a, b = np.asarray(a), np.asarray(b)
    flat_a, flat_b = a.reshape(a.shape[0], -1), b.reshape(b.shape[0], -1)
    size = np.maximum(np.max(np.abs(flat_b), axis=1), 1e-300)
    err = np.max(np.abs(flat_a - flat_b), axis=1) / size
    assert np.all(err < rel), err


def test_every_feature_map_has_a_kernel_branch():
    assert set(kernel.KIND_CODES) == set(FEATURE_KINDS) == set(MAPS)


def assert_gradient_close(G, G_ref, G_ulp, rel=1e-10, ulps=10.0):
    """
    Each rollout's gradient within ``rel`` of its size, or of its own round-off.

    ``G_ulp`` is the reference at ``K (1 + 2^-52)``: how much the reference itself moves
    for a one-ulp change of the gains. Where a saturated loop is ill-conditioned that is far
    above ``rel`` (neither gradient means anything there, and central differences do not
    settle), and the kernel may differ by a few times as much.
    """
    B = G.shape[0]
    err = np.max(np.abs(G - G_ref).reshape(B, -1), axis=1)
    size = np.max(np.abs(G_ref).reshape(B, -1), axis=1)
    noise = np.max(np.abs(G_ulp - G_ref).reshape(B, -1), axis=1)
    assert np.all(err <= rel * size + ulps * noise), (err, size, noise)


@pytest.mark.parametrize("features", FEATURE_CASES, ids=lambda f: f"{f.kind}{list(f.observed)}")
@pytest.mark.parametrize("saturation", ["clip", "scale"])
@pytest.mark.parametrize("perturbed", [False, True], ids=["nominal", "perturbed"])
def test_kernel_equals_the_numpy_reference(features, saturation, perturbed):
    """
    Same J and gradient to round-off, for every map, both saturations, and a perturbed plant.

    Gains up to 1 (mostly unsaturated) and up to 20 (mostly saturated), 8 of each; the
    circle's own feed-forward (``arc`` for the error maps) is on.
    """
    problem = problem_for(features, saturation)
    plant = perturbed_plant(problem, 16) if perturbed else None
    K = np.concatenate([gains(problem, 8, 1.0), gains(problem, 8, 20.0, seed=1)])
    J, G = value_and_grad(problem, K, plant=plant)
    J_ref, G_ref = numpy_value_and_grad(problem, K, plant=plant)
    _, G_ulp = numpy_value_and_grad(problem, K * (1.0 + 2.0 ** -52), plant=plant)
    assert_close(J[:, None], J_ref[:, None], 1e-13)
    assert_gradient_close(G, G_ref, G_ulp)
    assert np.all(np.isfinite(J)) and np.all(np.isfinite(G))


def test_one_compiled_signature_for_every_kind_of_call():
    """Read-only inputs (broadcast views, a read-only K) do not make numba compile again."""
    problem = problem_for(Features("pose"))
    K = gains(problem, 3, 1.0)
    frozen = K.copy()
    frozen.flags.writeable = False
    plant = perturbed_plant(problem, 3)
    calls = [(K[0], None), (K, None), (frozen, None), (K, plant),
             (K, Plant(q0=np.broadcast_to(problem.q0, (3, 3)))),
             (K, Plant(measurement_noise=np.broadcast_to(plant.measurement_noise[0],
                                                         (3, problem.n_steps, 3))))]
    for gain, p in calls:
        value_and_grad(problem, gain, plant=p)
    assert len(kernel._value_and_grad.signatures) == 1


@pytest.mark.parametrize("mode", ["none", "arc"])
def test_kernel_applies_the_feedforward(mode):
    problem = problem_for(Features("pose_affine"), feedforward=mode)
    K = gains(problem, 4, 2.0)
    J, G = value_and_grad(problem, K)
    J_ref, G_ref = numpy_value_and_grad(problem, K)
    _, G_ulp = numpy_value_and_grad(problem, K * (1.0 + 2.0 ** -52))
    assert_close(J[:, None], J_ref[:, None], 1e-13)
    assert_gradient_close(G, G_ref, G_ulp)


def test_kernel_on_the_paper_scenario_is_the_reference_to_round_off():
    problem = Problem.from_scenario(load_scenario(PAPER))
    K = np.array([[-4.9757, 5.0329, -4.1441], [-4.4723, 4.4451, -3.2941]])
    J, G = value_and_grad(problem, K)
    J_ref, G_ref = numpy_value_and_grad(problem, K)
    assert J[0] == pytest.approx(J_ref[0], rel=1e-13)
    np.testing.assert_allclose(G, G_ref, rtol=1e-10, atol=1e-12 * np.max(np.abs(G_ref)))


def test_kernel_member_results_do_not_depend_on_the_batch():
    problem = problem_for(Features("tracking_error_kanayama"), "scale")
    plant = perturbed_plant(problem, 6)
    K = gains(problem, 6, 3.0)
    J, G = value_and_grad(problem, K, plant=plant)
    for b in (0, 5):
        one = Plant(q0=plant.q0[b:b + 1], wheel_to_twist=plant.wheel_to_twist[b:b + 1],
                    measurement_noise=plant.measurement_noise[b:b + 1])
        Jb, Gb = value_and_grad(problem, K[b], plant=one)
        np.testing.assert_array_equal(Jb[0], J[b])
        np.testing.assert_array_equal(Gb[0], G[b])


def test_kernel_rejects_a_plant_of_another_batch():
    problem = problem_for(Features("pose"))
    plant = perturbed_plant(problem, 3)
    with pytest.raises(ValueError, match="plant has 3 rollouts, the batch 2"):
        value_and_grad(problem, gains(problem, 2, 1.0), plant=plant)


def test_kernel_rejects_a_gain_of_the_wrong_shape():
    problem = problem_for(Features("tracking_error_kanayama"))
    with pytest.raises(ValueError, match=r"gain must have shape \(2, 6\)"):
        value_and_grad(problem, np.zeros((2, 3)))


def test_a_diverging_rollout_gives_a_non_finite_cost_not_an_exception():
    """Huge gains can overflow; the optimiser then sees inf or nan (optim.NonFiniteError)."""
    problem = problem_for(Features("pose"), h=0.4)
    problem = dataclasses.replace(problem, q0=np.array([1e300, -1e300, 1e300]))
    J, G = value_and_grad(problem, np.full((2, 3), 1e10))
    J_ref, _ = numpy_value_and_grad(problem, np.full((2, 3), 1e10))
    assert not np.isfinite(J[0]) and not np.isfinite(J_ref[0])
