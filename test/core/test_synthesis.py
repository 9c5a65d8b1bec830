"""Synthesis methods: optimiser on known problems, the paper's methods, the paper scenario."""
import inspect

import numpy as np
import pytest

from ddmr_lti_controller.features import Features
from ddmr_lti_controller.optim import batched_projected_lbfgs
from ddmr_lti_controller.rollout import Problem, metrics
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.synthesis import (START_BUDGET, default_starts,
                                           paper_gradient_descent, synthesize)
from ddmr_lti_controller.trajectory import Point
from helpers import PAPER

CONFIG = PAPER
#: J of the default lbfgs synthesis on the paper scenario (``make demo`` prints it)
PAPER_J = 51.2328501327


def test_point_stabilisation_at_the_start_gives_zero_cost():
    sc = load_scenario(CONFIG)
    sc = sc.with_changes(trajectory=Point((-1.5, 0.0, 0.0)), features=Features("pose_affine"),
                         synthesis={"n_starts": 4})
    res = synthesize(sc)
    pb = res.problem
    assert res.J < 1e-8  # K = 0 is optimal and J(0) = 0
    assert metrics(pb, res.K)["final_position_error"] < 1e-5


@pytest.fixture(scope="module")
def paper_lbfgs():
    sc = load_scenario(CONFIG)
    return synthesize(sc)


def test_lbfgs_on_the_paper_scenario(paper_lbfgs):
    res, pb = paper_lbfgs, paper_lbfgs.problem
    assert res.method == "lbfgs" and res.converged
    assert res.J == pytest.approx(PAPER_J, abs=5e-8)  # what make demo prints
    assert np.all(np.abs(res.K) <= load_scenario(CONFIG).gain_bound)
    m = metrics(pb, res.K)
    assert m["J"] == res.J  # the reported J is the contract's J of the returned K
    assert m["max_wheel_speed"] <= 7.0
    assert len(res.start_costs) == default_starts() == 1024  # the default search
    assert res.J <= min(res.start_costs) + 1e-12


def test_default_starts_keep_the_rollouts_per_evaluation():
    assert default_starts() == START_BUDGET == 1024
    assert default_starts(32) == 32 and default_starts(64) == 16 and default_starts(500) == 16
    assert load_scenario(CONFIG).synthesis.n_starts is None  # unset: the default search


def test_multistart_is_no_worse_than_single_start(paper_lbfgs):
    """
    The default search contains the single start's K0, so it is no worse than that start.

    To the optimiser's stopping tolerance: each start stops once an iteration lowers its
    J by less than ``ftol`` (relative), and a start that meets another's point hands its
    descent over to it, so K0's own descent may end on its twin's last step instead.
    """
    res_many = paper_lbfgs
    res1 = synthesize(load_scenario(CONFIG), n_starts=1)
    ftol = inspect.signature(batched_projected_lbfgs).parameters["ftol"].default
    assert res_many.J <= res1.J * (1.0 + ftol)


def test_a_seeded_search_is_reproducible():
    first, again = (synthesize(load_scenario(CONFIG), n_starts=16) for _ in range(2))
    np.testing.assert_array_equal(again.K, first.K)
    assert again.J == first.J and again.start_costs == first.start_costs


def test_paper_gd_descends_and_stops_at_delta():
    sc = load_scenario(CONFIG)
    pb = Problem.from_scenario(sc)
    K0 = sc.initial_gain()
    res = paper_gradient_descent(pb, K0, step=2e-8, tolerance=0.0, max_iterations=300,
                                 gain_bound=50.0)
    assert res.iterations == 300 and not res.converged
    # 300 fixed steps of 2e-8: J 5845 -> 1574 (after a first step up to 9879)
    assert res.cost_history[-1] < 0.3 * res.cost_history[0]
    assert res.J == pytest.approx(metrics(pb, res.K)["J"])
    delta = 2000.0
    res2 = paper_gradient_descent(pb, K0, step=2e-8, tolerance=delta, max_iterations=300,
                                  gain_bound=50.0)
    # Step 5 stops at the first J <= delta
    assert res2.converged and res2.J <= delta < res2.cost_history[-2]


def test_paper_vectorized_R_term_shrinks_gains():
    # the default eps (2e-8 times 2/r); from 3e-8 up the fixed steps are chaotic and where
    # they end depends on last-bit rounding
    sc = load_scenario(CONFIG).with_changes(synthesis={"max_iterations": 200})
    free = synthesize(sc, method="paper_vectorized")
    penalised = synthesize(sc.with_changes(synthesis={"R": 50.0}), method="paper_vectorized")
    assert free.J < free.initial_J
    assert np.linalg.norm(penalised.K) < np.linalg.norm(free.K)


def test_degenerate_partial_observation_is_reported():
    """
    Observing only x and y from the origin gives u = K phi = 0 for every K.

    The robot never moves, every gradient is zero, and the result must say so.
    """
    sc = load_scenario(CONFIG).with_changes(initial_pose=np.zeros(3),
                                            features=Features("pose", ("x", "y")),
                                            synthesis={"n_starts": 2})
    res = synthesize(sc)
    assert res.J == res.initial_J
    assert res.report["no_start_improved"] and "WARNING: no start improved" in res.message


def test_an_unknown_keyword_is_a_type_error():
    with pytest.raises(TypeError, match="n_start"):
        synthesize(load_scenario(CONFIG), n_start=4)
