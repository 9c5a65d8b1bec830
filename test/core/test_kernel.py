"""
The compiled kernel: against the NumPy oracle map by map, finite differences, its cache key.

* every feature map of ``features.MAPS``, both saturations, the nominal and a perturbed
  plant: the kernel's J and dJ/dK are the oracle's (``test/numpy_oracle.py``, a second
  derivation) to 1e-13 relative, on gains near a stabilising one (where the loop damps
  round-off instead of amplifying it);
* a new map is one registry entry and one scalar function: one defined here runs in the
  controller core, the kernel and the (extended) oracle, which agree;
* dJ/dK of the kernel against central differences of its own J;
* :data:`kernel.MODEL_VERSION` is the hash of the model's source and part of the key of
  every compiled loop: a changed model is compiled again, never loaded from the cache.
"""
import dataclasses
import hashlib
import inspect
import math
import re

import numba
import numpy as np
import pytest
from numba.extending import register_jitable

import numpy_oracle
from ddmr_lti_controller import features, kernel
from ddmr_lti_controller import step_model as sm
from ddmr_lti_controller.controller import ControllerCore
from ddmr_lti_controller.features import MAPS, FeatureMap, Features
from ddmr_lti_controller.kanayama import (kanayama_gain_matrix, linearised_kanayama_matrix,
                                          textbook_gains_of)
from ddmr_lti_controller.ltv import ltv_gain_matrix
from ddmr_lti_controller.model import SATURATION_MODES, mismatched_wheel_to_twist
from ddmr_lti_controller.odometry import planar_odometry
from ddmr_lti_controller.reference import ScenarioReference
from ddmr_lti_controller.rollout import Plant, Problem, closed_loop_step, cost, simulate
from ddmr_lti_controller.scenario import load_scenario
from helpers import PAPER, SUITE

#: The kernel against the oracle: relative to the size of J, and of each rollout's dJ/dK.
REL = 1e-13
K_PAPER = np.array([[-4.9757, 5.0329, -4.1441], [-4.4723, 4.4451, -3.2941]])
CIRCLE = f"{SUITE}/circle.yaml"
OFF_THE_CIRCLE = (-0.45, -0.5, 0.2)  # [m, m, rad]: a transient that saturates the wheels


def _pose_gain(problem):
    return K_PAPER[:, problem.features.observed_index]


def _affine_gain(problem):
    return np.hstack([_pose_gain(problem), [[0.3], [-0.2]]])


def _error_gain(problem):
    v_r = float(np.mean(problem.reference_rows[:, 3]))
    return linearised_kanayama_matrix(textbook_gains_of(problem), v_r, problem.robot)


def _kanayama_gain(problem):
    return kanayama_gain_matrix(textbook_gains_of(problem), problem.robot)


def _ltv_gain(problem):
    return ltv_gain_matrix(problem.h, problem.robot)


#: For every built-in map: scenario, initial pose (None: the file's) and a stabilising
#: gain of it (the paper's optimum K for the pose maps, Kanayama's textbook law for the
#: tracking-error maps, WPILib's LTV law for the scheduled one), around which the
#: comparisons run.
CASE_OF = {"pose": (PAPER, None, _pose_gain), "pose_affine": (PAPER, None, _affine_gain),
           "tracking_error": (CIRCLE, OFF_THE_CIRCLE, _error_gain),
           "tracking_error_kanayama": (CIRCLE, OFF_THE_CIRCLE, _kanayama_gain),
           "tracking_error_scheduled": (CIRCLE, OFF_THE_CIRCLE, _ltv_gain)}
#: Every map, and one with partial observation (the index of the observed components).
FEATURE_CASES = [Features(kind) for kind in MAPS] + [Features("pose_affine", ("x", "theta"))]


def case(feats, saturation="clip", feedforward=None):
    """Return the problem of a map's case and its stabilising gain K0 (2, m)."""
    path, pose, gain = CASE_OF[feats.kind]
    changes = {"features": feats, "saturation": saturation, "synthesis": {"initial_gain": None}}
    if pose is not None:
        changes["initial_pose"] = pose
    if feedforward is not None:
        changes["feedforward"] = feedforward
    problem = Problem.from_scenario(load_scenario(path).with_changes(**changes))
    return problem, gain(problem)


def near(K0, B, spread=0.05, seed=1):
    """B gains within ``spread`` (relative, entry by entry) of K0."""
    rng = np.random.default_rng(seed)
    return K0[None] * (1.0 + spread * rng.uniform(-1.0, 1.0, (B,) + K0.shape))


def perturbed_plant(problem, B, seed=3):
    """Per-rollout initial poses, wheel radii and base, and odometry noise."""
    rng = np.random.default_rng(seed)
    q0 = problem.q0 + rng.normal(0.0, [0.015, 0.015, 0.06], (B, 3))
    T = mismatched_wheel_to_twist(problem.robot, rng.uniform(0.95, 1.05, (B, 2)),
                                  rng.uniform(0.9, 1.1, B))
    noise = rng.normal(0.0, [0.003, 0.003, np.radians(0.3)], (B, problem.n_steps, 3))
    return Plant(q0=q0, wheel_to_twist=T, measurement_noise=noise)


def relative(a, b):
    """Largest ``max|a - b| / max|b|`` over the rollouts (first axis) of a batch."""
    B = np.shape(b)[0]
    a, b = np.reshape(a, (B, -1)), np.reshape(b, (B, -1))
    return float(np.max(np.max(np.abs(a - b), axis=1) / np.max(np.abs(b), axis=1)))


def saturated_steps(problem, K, plant=None):
    """Count the steps (of all rollouts) in which a wheel speed is saturated."""
    raw = numpy_oracle.simulate(problem, K, plant)[2]
    return int(np.sum(np.any(np.abs(raw) > problem.robot.max_wheel_speed, axis=-1)))


# ----------------------------------------------------------------- the kernel and the oracle

def test_every_feature_map_has_a_case_here():
    assert set(CASE_OF) == set(MAPS)


@pytest.mark.parametrize("feats", FEATURE_CASES, ids=lambda f: f"{f.kind}{list(f.observed)}")
@pytest.mark.parametrize("saturation", SATURATION_MODES)
@pytest.mark.parametrize("perturbed", [False, True], ids=["nominal", "perturbed"])
def test_kernel_equals_the_numpy_oracle(feats, saturation, perturbed):
    """
    Same J and dJ/dK to 1e-13 relative, for every map, both saturations, a perturbed plant.

    Eight gains within 5 % of the map's stabilising gain, from an initial pose off the
    reference, so that the wheels saturate in the transient: a loop that damps round-off,
    where two derivations can be held to it.
    """
    problem, K0 = case(feats, saturation)
    B = 8
    K = near(K0, B)
    plant = perturbed_plant(problem, B) if perturbed else None
    J, G = kernel.value_and_grad(problem, K, plant=plant)
    J_ref, G_ref = numpy_oracle.numpy_value_and_grad(problem, K, plant=plant)
    assert relative(J[:, None], J_ref[:, None]) < REL
    assert relative(G, G_ref) < REL
    assert saturated_steps(problem, K, plant) > 0  # the saturation's Jacobian counts
    # the rollout of the same loop: the oracle's states, and the J of the gradient call
    ro = simulate(problem, K, plant=plant)
    states, inputs, raw, _ = numpy_oracle.simulate(problem, K, plant)
    np.testing.assert_allclose(ro.states, states, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ro.inputs, inputs, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ro.raw_inputs, raw, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(ro.J, J)
    assert relative(cost(problem, ro.states)[:, None], J[:, None]) < REL


@pytest.mark.parametrize("mode", ["none", "twist", "arc"])
def test_kernel_applies_the_feedforward(mode):
    problem, K0 = case(Features("tracking_error"), feedforward=mode)
    K = near(K0, 4)
    J, G = kernel.value_and_grad(problem, K)
    J_ref, G_ref = numpy_oracle.numpy_value_and_grad(problem, K)
    assert relative(J[:, None], J_ref[:, None]) < REL
    assert relative(G, G_ref) < REL
    ro = simulate(problem, K)
    np.testing.assert_allclose(ro.raw_inputs[:, 0] - np.einsum(
        "bij,j->bi", K, problem.features.value(problem.q0, problem.reference_rows[0])),
        np.broadcast_to(problem.u_ff[0], (4, 2)), rtol=0, atol=1e-9)


def test_kernel_at_the_papers_optimum_is_the_oracle_to_round_off():
    """
    At the paper's optimum K dJ/dK is almost zero: the sum of terms that cancel.

    Its round-off is then that of the terms, not of the small sum, so the gradient is
    compared entry by entry to 1e-10 and to 1e-12 of its largest entry.
    """
    problem = Problem.from_scenario(load_scenario(PAPER))
    J, G = kernel.value_and_grad(problem, K_PAPER)
    J_ref, G_ref = numpy_oracle.numpy_value_and_grad(problem, K_PAPER)
    assert J[0] == pytest.approx(J_ref[0], rel=REL)
    np.testing.assert_allclose(G, G_ref, rtol=1e-10, atol=1e-12 * np.max(np.abs(G_ref)))


def test_kernel_member_results_do_not_depend_on_the_batch():
    problem, K0 = case(Features("tracking_error_kanayama"), "scale")
    plant = perturbed_plant(problem, 6)
    K = near(K0, 6, spread=0.3)
    J, G = kernel.value_and_grad(problem, K, plant=plant)
    for b in (0, 5):
        one = Plant(q0=plant.q0[b:b + 1], wheel_to_twist=plant.wheel_to_twist[b:b + 1],
                    measurement_noise=plant.measurement_noise[b:b + 1])
        Jb, Gb = kernel.value_and_grad(problem, K[b], plant=one)
        np.testing.assert_array_equal(Jb[0], J[b])
        np.testing.assert_array_equal(Gb[0], G[b])


def test_one_compiled_signature_for_every_kind_of_call():
    """Read-only inputs (broadcast views, a read-only K) do not make numba compile again."""
    problem, K0 = case(Features("pose"))
    K = near(K0, 3)
    frozen = K.copy()
    frozen.flags.writeable = False
    plant = perturbed_plant(problem, 3)
    calls = [(K[0], None), (K, None), (frozen, None), (K, plant),
             (K, Plant(q0=np.broadcast_to(problem.q0, (3, 3)))),
             (K, Plant(measurement_noise=np.broadcast_to(plant.measurement_noise[0],
                                                         (3, problem.n_steps, 3))))]
    for gain, p in calls:
        kernel.value_and_grad(problem, gain, plant=p)
        simulate(problem, gain, plant=p)
    assert len(kernel.closed_loop_kernel("pose").signatures) == 1


def test_open_loop_kernel_is_the_closed_loop_of_a_constant_input():
    """
    ``u = sat(K [q, 1])`` with only the bias column is the open-loop input ``u_k = K_:,3``.

    Unsaturated, the closed loop's ``dJ/dK`` of that column is ``sum_k dJ/du_k`` of the open
    loop (``phi = 1`` and ``K D = 0``): the two loops of the kernel agree.
    """
    problem, _ = case(Features("pose_affine"))
    K = np.zeros((2, 4))
    K[:, 3] = [3.0, 2.5]  # [rad/s], inside the limit: a slow left turn
    J, G = kernel.value_and_grad(problem, K)
    U = np.broadcast_to(K[:, 3], (1, problem.n_steps, 2))
    J_open, G_open, states = kernel.open_loop_value_and_grad(problem, U)
    np.testing.assert_allclose(states, simulate(problem, K).states, rtol=0, atol=1e-13)
    assert J_open[0] == pytest.approx(J[0], rel=REL)
    np.testing.assert_allclose(G[0, :, 3], G_open[0].sum(axis=0), rtol=1e-12)


def test_wrap_array_is_the_oracles_wrap():
    a = np.array([0.0, np.pi, -np.pi, np.nextafter(-np.pi, 0.0), 3 * np.pi, -3 * np.pi, 1e-300,
                  7.5, -7.5, 1e6, -1e6, 2.0 * np.pi, 1e-17 - np.pi]).reshape(13, 1)
    wrapped = kernel.wrap_array(a)
    assert wrapped.shape == a.shape
    np.testing.assert_array_equal(wrapped, numpy_oracle.wrap_angle(a))
    assert np.all((wrapped > -np.pi) & (wrapped <= np.pi))


def test_kernel_rejects_a_plant_of_another_batch():
    problem, K0 = case(Features("pose"))
    plant = perturbed_plant(problem, 3)
    with pytest.raises(ValueError, match="plant has 3 rollouts, the batch 2"):
        kernel.value_and_grad(problem, near(K0, 2), plant=plant)


def test_kernel_rejects_a_gain_of_the_wrong_shape():
    problem, _ = case(Features("tracking_error_kanayama"))
    with pytest.raises(ValueError, match=r"gain must have shape \(2, 6\)"):
        kernel.value_and_grad(problem, np.zeros((2, 3)))


def test_a_diverging_rollout_gives_a_non_finite_cost_not_an_exception():
    """Huge gains can overflow; the optimiser then sees inf or nan (optim.NonFiniteError)."""
    problem, _ = case(Features("pose"))
    problem = dataclasses.replace(problem, q0=np.array([1e300, -1e300, 1e300]))
    J, G = kernel.value_and_grad(problem, np.full((2, 3), 1e10))
    with np.errstate(over="ignore", invalid="ignore"):
        J_ref, _ = numpy_oracle.numpy_value_and_grad(problem, np.full((2, 3), 1e10))
    assert not np.isfinite(J[0]) and not np.isfinite(J_ref[0])


# ----------------------------------------------------------------- finite differences

def central_differences(problem, K, plant=None, rel_step=1e-6):
    """dJ/dK (2, m) by central differences of the kernel's J, one batched call."""
    n = K.size
    steps = rel_step * np.maximum(np.abs(K), 1.0)
    E = (np.eye(n) * steps.ravel()).reshape(n, *K.shape)
    batch = np.concatenate([K[None] + E, K[None] - E])
    if plant is not None:
        plant = Plant(*(None if a is None else np.repeat(a, 2 * n, axis=0)
                        for a in (plant.q0, plant.wheel_to_twist, plant.measurement_noise)))
    J, _ = kernel.value_and_grad(problem, batch, plant=plant)
    return ((J[:n] - J[n:]) / (2.0 * steps.ravel())).reshape(K.shape)


def one_member(plant, b=0):
    return Plant(plant.q0[b:b + 1], plant.wheel_to_twist[b:b + 1],
                 plant.measurement_noise[b:b + 1])


@pytest.mark.parametrize("feats", [Features(kind) for kind in MAPS], ids=lambda f: f.kind)
@pytest.mark.parametrize("saturation", SATURATION_MODES)
def test_kernel_gradient_matches_finite_differences(feats, saturation):
    """dJ/dK of the kernel is the derivative of its own J, on a perturbed plant too."""
    problem, K0 = case(feats, saturation)
    plant = one_member(perturbed_plant(problem, 2), 1)
    for K, p in ((near(K0, 1, seed=4)[0], None), (near(K0, 1, seed=5)[0], plant)):
        _, G = kernel.value_and_grad(problem, K, plant=p)
        fd = central_differences(problem, K, p)
        assert relative(G, fd[None]) < 1e-6
        assert saturated_steps(problem, K, p) > 0


# ----------------------------------------------------------------- a new feature map

NEW_MAP = "test_sine_heading"


def sine_heading_features(s0, s1, s2, row, index, phi, D):
    """``phi = [e_x, e_y, sin(theta_d - theta)]`` and ``D = dphi/dq``: a map of this test only."""
    dx = row[0] - s0
    dy = row[1] - s1
    c = math.cos(s2)
    sn = math.sin(s2)
    d_theta = row[2] - s2
    phi[0] = c * dx + sn * dy
    phi[1] = -sn * dx + c * dy
    phi[2] = math.sin(d_theta)
    D[0, 0], D[0, 1], D[0, 2] = -c, -sn, phi[1]
    D[1, 0], D[1, 1], D[1, 2] = sn, -c, -phi[0]
    D[2, 0], D[2, 1], D[2, 2] = 0.0, 0.0, -math.cos(d_theta)


def sine_heading_numpy(q, reference):
    """Return the same map vectorised (the oracle's): ``phi`` (..., 3), ``dphi/dq`` (..., 3, 3)."""
    q, reference = np.broadcast_arrays(np.asarray(q, float)[..., :3],
                                       np.asarray(reference, float)[..., :3])
    dx, dy = reference[..., 0] - q[..., 0], reference[..., 1] - q[..., 1]
    c, s = np.cos(q[..., 2]), np.sin(q[..., 2])
    d_theta = reference[..., 2] - q[..., 2]
    e_x, e_y = c * dx + s * dy, -s * dx + c * dy
    phi = np.stack([e_x, e_y, np.sin(d_theta)], axis=-1)
    zero = np.zeros_like(c)
    D = np.stack([np.stack([-c, -s, e_y], axis=-1), np.stack([s, -c, -e_x], axis=-1),
                  np.stack([zero, zero, -np.cos(d_theta)], axis=-1)], axis=-2)
    return phi, D


@pytest.fixture
def new_map(monkeypatch, tmp_path):
    """
    Register :func:`sine_heading_features` as one more map, for one test.

    One registry entry in ``features.MAPS`` (removed after the test) and the function
    registered with numba; its compiled loop goes to a scratch cache. The oracle learns
    the map's vectorised formula.
    """
    register_jitable(sine_heading_features)
    entry = FeatureMap(NEW_MAP, sine_heading_features,
                       lambda observed: ["e_x", "e_y", "sin e_theta"], uses_reference=True,
                       feedforward="arc")
    monkeypatch.setitem(features.MAPS, NEW_MAP, entry)
    monkeypatch.setattr(kernel, "_CLOSED_LOOPS", dict(kernel._CLOSED_LOOPS))
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path))
    builtin = numpy_oracle.feature_value_and_jacobian

    def oracle_maps(feats, q, reference):
        if feats.kind == NEW_MAP:
            return sine_heading_numpy(q, reference)
        return builtin(feats, q, reference)

    monkeypatch.setattr(numpy_oracle, "feature_value_and_jacobian", oracle_maps)
    return Features(NEW_MAP)


def test_a_new_map_is_one_registry_entry_and_one_scalar_function(new_map):
    """The controller core, the kernel and the oracle all run a map defined in this test."""
    assert new_map.dim == 3 and new_map.uses_reference and new_map.default_feedforward == "arc"
    sc = load_scenario(CIRCLE).with_changes(initial_pose=OFF_THE_CIRCLE,
                                            synthesis={"initial_gain": None})
    problem = dataclasses.replace(Problem.from_scenario(sc), features=new_map,
                                  feedforward="arc")
    # the map itself: the scalar function (Features' loop) is the vectorised formula and
    # its D the derivative of its phi
    rng = np.random.default_rng(8)
    q = problem.reference[:40] + rng.normal(0.0, [0.1, 0.1, 1.0], (40, 3))
    rows = problem.reference_rows[:40]
    phi, D = new_map.value_and_jacobian(q, rows)
    phi_np, D_np = sine_heading_numpy(q, rows)
    np.testing.assert_allclose(phi, phi_np, rtol=0, atol=1e-15)
    np.testing.assert_allclose(D, D_np, rtol=0, atol=1e-15)
    eps = 1e-6
    fd = np.stack([(new_map.value(q + eps * e, rows) - new_map.value(q - eps * e, rows))
                   / (2 * eps) for e in np.eye(3)], axis=-1)
    np.testing.assert_allclose(D, fd, rtol=0, atol=1e-8)
    # the kernel compiles it, and agrees with the oracle and with its finite differences
    K0 = _error_gain(problem)
    B = 8
    K = near(K0, B)
    plant = perturbed_plant(problem, B)
    J, G = kernel.value_and_grad(problem, K, plant=plant)
    J_ref, G_ref = numpy_oracle.numpy_value_and_grad(problem, K, plant=plant)
    assert relative(J[:, None], J_ref[:, None]) < REL
    assert relative(G, G_ref) < REL
    assert saturated_steps(problem, K, plant) > 0
    fd = central_differences(problem, K[0], one_member(plant, 0))
    assert relative(G[:1], fd[None]) < 1e-6
    # sin(e_theta) is not e_theta: a law on this map is not one on tracking_error
    other = dataclasses.replace(problem, features=Features("tracking_error"))
    assert abs(kernel.value_and_grad(other, K0)[0][0] - kernel.value_and_grad(problem, K0)[0][0]
               ) > 1e-3
    # one period uncompiled (the simulator's and the controller's functions) is the kernel's
    ro = simulate(problem, K0)
    for k in range(problem.n_steps):
        q_next, u = closed_loop_step(problem, K0, k, ro.states[0, k])
        np.testing.assert_allclose(q_next, ro.states[0, k + 1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(u, ro.inputs[0, k], rtol=0, atol=1e-9)
    # the controller core on those features: at each pose of the rollout, the rollout's input
    core = ControllerCore(K0, new_map, problem.robot, "clip",
                          reference=ScenarioReference.from_scenario(sc), feedforward="arc",
                          control_period=problem.h)
    for k in range(problem.n_steps):
        cmd = core.command(planar_odometry(ro.states[0, k]), stamp_ns=round(k * problem.h * 1e9))
        assert cmd.valid, cmd.reason
        np.testing.assert_allclose(cmd.u, ro.inputs[0, k], rtol=0, atol=1e-9)
    assert np.max(np.abs(ro.inputs)) == problem.robot.max_wheel_speed  # it saturated


# ----------------------------------------------------------------- the model's version

def edit_threshold(source):
    """Return the model's source with another series threshold of the arc's derivative."""
    edited, count = re.subn(r"^SERIES_THRESHOLD = .*$", "SERIES_THRESHOLD = 1.5e-2", source,
                            flags=re.M)
    assert count == 1
    return edited


def model_hash(step_model_source, maps):
    """Hash the model's source with an edited step_model part, as the kernel keys its loops."""
    text = kernel.model_source(maps).replace(inspect.getsource(sm), step_model_source, 1)
    return hashlib.sha256(text.encode()).hexdigest()


def test_model_version_is_the_hash_of_the_model_source():
    source = inspect.getsource(sm)
    assert kernel.MODEL_VERSION == model_hash(source, MAPS)
    # what is hashed: the whole per-step model, the cost and every registered map's function
    text = kernel.model_source()
    assert source in text and inspect.getsource(kernel.trajectory_cost) in text
    assert all(inspect.getsource(m.function) in text for m in MAPS.values())
    # any change of the model's source is a new version: a constant, or one sign
    for edited in (edit_threshold(source), source.replace(" + ", " - ", 1)):
        assert edited != source
        assert model_hash(edited, MAPS) != kernel.MODEL_VERSION
    # and so is a map added to the registry (its function is part of the hash)
    more = dict(MAPS, extra=FeatureMap("extra", sine_heading_features, list))
    assert model_hash(source, more) != kernel.MODEL_VERSION


def test_every_compiled_loop_holds_the_model_version_in_its_cache_key():
    """Each loop closes over MODEL_VERSION, and numba's cache key hashes a loop's closure."""
    loops = [(kernel.closed_loop_kernel(kind), kernel.loop_version(MAPS[kind].function))
             for kind in MAPS]
    loops += [(kernel._wrap_kernel(), kernel.MODEL_VERSION),
              (kernel._open_loop_kernel(), kernel.MODEL_VERSION)]
    for loop, version in loops:
        cells = [c.cell_contents for c in loop.py_func.__closure__]
        assert version in cells, loop.py_func.__qualname__
    # a map's loop key follows both the model and the map's own function
    assert len({v for _, v in loops[:len(MAPS)]}) == len(MAPS)
    assert kernel.loop_version(sine_heading_features) not in {v for _, v in loops}


def test_a_changed_model_is_compiled_again_never_loaded_from_the_cache(monkeypatch, tmp_path):
    """
    The same loop and model version load from numba's cache; a new version does not.

    The wrap loop, compiled into a scratch cache: once, again with the same version (a hit)
    and with the version of an edited model source (a miss, so compiled anew).
    """
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path))
    source = inspect.getsource(sm)
    edited = model_hash(edit_threshold(source), MAPS)
    angles = np.array([4.0, -4.0, 0.5])

    def compiled_with(version):
        monkeypatch.setattr(kernel, "MODEL_VERSION", version)
        loop = kernel._wrap_kernel()
        out = np.empty(3)
        loop(angles, out)
        np.testing.assert_array_equal(out, numpy_oracle.wrap_angle(angles))
        return sum(loop.stats.cache_hits.values()), sum(loop.stats.cache_misses.values())

    original = model_hash(source, MAPS)
    assert compiled_with(original) == (0, 1)  # an empty cache: compiled and stored
    assert compiled_with(original) == (1, 0)  # the same model: loaded
    assert compiled_with(edited) == (0, 1)    # another model: compiled again
    assert compiled_with(edited) == (1, 0)
