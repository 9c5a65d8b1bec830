"""
The stability margin: the nominal loop linearised along the reference (:mod:`stability`).

Its spectral radius against the finite differences of one period of the model
(:func:`lower_bound.linearised_spectral_radius`), its gradient against central
differences (with and without latency compensation), the penalty's gradient, and the
synthesis keeping the margin and reporting it.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ddmr_lti_controller import stability
from ddmr_lti_controller.kanayama import kanayama_gain_matrix, kanayama_problem, textbook_gains_of
from ddmr_lti_controller.lower_bound import linearised_spectral_radius
from ddmr_lti_controller.rollout import Problem, simulate
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.synthesis import margin_report, synthesize
from helpers import SUITE


def kanayama_case(name):
    sc = load_scenario(f"{SUITE}/{name}.yaml")
    pb = kanayama_problem(Problem.from_scenario(sc))
    return pb, kanayama_gain_matrix(textbook_gains_of(pb), pb.robot)


@pytest.mark.parametrize("name", ["circle", "figure_eight", "line"])
def test_the_radius_is_that_of_the_model_s_finite_differences(name):
    pb, K = kanayama_case(name)
    lin = stability.linearise(pb)
    rho = stability.spectral_radii(lin, K)[0]
    fd = np.array([linearised_spectral_radius(pb, K, k=int(k)) for k in lin.steps])
    np.testing.assert_allclose(rho, fd, rtol=0, atol=1e-7)


def test_a_line_or_a_circle_is_one_linear_loop_and_the_figure_eight_many():
    assert stability.linearise(kanayama_case("circle")[0]).steps.size == 1
    assert stability.linearise(kanayama_case("line")[0]).steps.size == 1
    assert stability.linearise(kanayama_case("figure_eight")[0]).steps.size > 10


@pytest.mark.parametrize("name,tau_c", [("circle", 0.0), ("figure_eight", 0.0),
                                        ("circle", 0.2), ("figure_eight", 0.4)])
def test_the_radius_gradient_is_the_central_differences(name, tau_c):
    pb, K = kanayama_case(name)
    lin = stability.linearise(dataclasses.replace(pb, latency_compensation=tau_c))
    KK = K[None] * np.random.default_rng(0).uniform(0.5, 2.0, (3,) + K.shape)
    _, grad = stability.spectral_radii_and_grad(lin, KK)
    for i in range(2):
        for j in range(K.shape[1]):
            d = np.zeros_like(KK)
            d[:, i, j] = 1e-6 * np.maximum(1.0, np.abs(KK[:, i, j]))
            fd = ((stability.spectral_radii(lin, KK + d) - stability.spectral_radii(lin, KK - d))
                  / (2.0 * d[:, i, j][:, None]))
            np.testing.assert_allclose(grad[:, :, i, j], fd, rtol=0,
                                       atol=1e-6 * max(1.0, np.max(np.abs(grad))))


def test_the_penalty_is_zero_inside_the_margin_and_its_gradient_exact_outside():
    pb, K = kanayama_case("figure_eight")
    zero = (lambda K: (np.zeros(K.shape[0]), np.zeros_like(K)))
    penalty = stability.MarginPenalty(pb, zero, rho_max=0.5)  # textbook K is beyond 0.5
    value, grad = penalty(K[None])
    assert value[0] > 0.0
    fd = np.zeros_like(K)
    for i in range(2):
        for j in range(K.shape[1]):
            d = np.zeros_like(K)
            d[i, j] = 1e-6 * max(1.0, abs(K[i, j]))
            fd[i, j] = ((penalty((K + d)[None])[0][0] - penalty((K - d)[None])[0][0])
                        / (2 * d[i, j]))
    np.testing.assert_allclose(grad[0], fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(fd)))
    inside = stability.MarginPenalty(pb, zero, rho_max=0.99)(K[None])
    assert inside[0][0] == 0.0 and np.all(inside[1] == 0.0)


def test_no_margin_is_defined_for_the_paper_s_maps_on_the_absolute_pose():
    sc = load_scenario(f"{SUITE}/circle.yaml")  # features pose
    pb = Problem.from_scenario(sc)
    assert not stability.applies_to(pb)
    with pytest.raises(ValueError, match="uses a reference"):
        stability.linearise(pb)
    assert margin_report(pb, np.zeros((2, 3)), 0.98)["spectral_radius"] is None


def test_the_synthesis_keeps_a_tight_margin_it_is_given_and_reports_it():
    sc = load_scenario(f"{SUITE}/circle.yaml").with_changes(
        features=kanayama_case("circle")[0].features, feedforward="arc", duration=20.0,
        initial_pose=(-0.45, -0.5, 0.2))
    free = synthesize(sc.with_changes(synthesis={"n_starts": 8, "spectral_radius_max": None}))
    tight = 0.9 * free.report["spectral_radius"]
    kept = synthesize(sc.with_changes(synthesis={"n_starts": 8, "spectral_radius_max": tight}))
    assert kept.report["spectral_radius"] <= tight < free.report["spectral_radius"]
    assert not kept.report["spectral_radius_exceeded"]
    assert kept.J == simulate(kept.problem, kept.K).J[0]  # J, without the penalty
    assert f"spectral radius {kept.report['spectral_radius']:.4g}" in kept.message
    # gains within |K_ij| <= 1 cannot make the loop decay by half per period
    impossible = synthesize(sc.with_changes(synthesis={"n_starts": 4, "gain_bound": 1.0,
                                                       "spectral_radius_max": 0.5}))
    assert impossible.report["spectral_radius_exceeded"]
    assert "WARNING: above spectral_radius_max = 0.5" in impossible.message
    assert "found no K inside it" in impossible.message
