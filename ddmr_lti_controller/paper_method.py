"""
The paper's own methods, ``paper_gd`` (Sec. III-B/C) and ``paper_vectorized`` (Sec. III-A).

Fixed-step gradient descent on the continuous costate gradient (:mod:`.costate`),
projected on the box ``|K_ij| <= gain_bound``; :func:`paper_gradient_descent` runs
either, :mod:`.synthesis` chooses.
"""
from __future__ import annotations

import time

import numpy as np

from .costate import costate_gradient
from .rollout import Problem
from .synthesis_result import SynthesisResult, _check_finite

# epsilon of (18). The paper gives none. On the Sec. IV scenario from K0 = 1e-6 the
# fixed-step iteration is chaotic from 3e-8 up: J jumps to ~1e4 within a few steps, and
# whether it comes back down depends on last-bit rounding (at 5e-8 after 5000 steps:
# J = 67.6 by paper_gd, 10533 by paper_vectorized, whose update is the same up to
# rounding). 2e-8 descends steadily and gives the same J to 1e-14 under either memory
# layout of the rollout, so it is the default (docs/paper.md).
# paper_vectorized's gradient carries the r/2 of (9) that M^T of (18) omits, so its
# default is the same step times 2/r.
PAPER_GD_STEP = 2e-8


def default_step(method: str, robot) -> float:
    """Return the default ``epsilon`` of the paper methods (see :data:`PAPER_GD_STEP`)."""
    return PAPER_GD_STEP if method == "paper_gd" else PAPER_GD_STEP * 2.0 / robot.wheel_radius


def paper_gradient_descent(problem: Problem, K0, step: float, tolerance: float,
                           max_iterations: int, gain_bound: float, vectorized: bool = False,
                           R: float = 0.0, progress=None) -> SynthesisResult:
    """
    Run Steps 0-6 of Sec. III-C (``vectorized=False``) or Sec. III-A (``vectorized=True``).

    Parameters
    ----------
    problem : Problem
        The compiled scenario (:meth:`rollout.Problem.from_scenario`).
    K0 : ndarray (2, m)
        Starting gain (the paper: ``1e-6`` in every entry).
    step : float
        ``epsilon`` of (18).
    tolerance : float
        ``delta`` of Step 5: stop as soon as ``J(K_i) <= delta``.
    max_iterations : int
        Iteration cap (the last iterate is reported when it is reached).
    gain_bound : float
        ``K0`` and every step are projected on the box ``|K_ij| <= gain_bound``.
    vectorized : bool
        Sec. III-A (objective ``J + R t_f |K|^2``) instead of Sec. III-C.
    R : float
        ``paper_vectorized`` only: weight of ``kbar^T R kbar`` in (10).
    progress : callable or None
        ``progress(iteration, objective, rollouts)`` after each iteration.

    """
    t0 = time.perf_counter()
    K = np.clip(np.array(K0, dtype=float), -gain_bound, gain_bound)
    t_f = problem.n_steps * problem.h
    r = problem.robot.wheel_radius
    history, converged, rollouts = [], False, 0
    for i in range(max_iterations + 1):
        J, MT, _ = costate_gradient(problem, K)
        rollouts += 1
        J = float(J[0])
        if vectorized:
            grad = 0.5 * r * MT[0] + 2.0 * R * t_f * K
            objective = J + R * t_f * float(np.sum(K * K))
        else:
            grad = MT[0]
            objective = J
        _check_finite(J, grad, "paper method")
        history.append(objective)
        if progress is not None:
            progress(i, objective, rollouts)
        if J <= tolerance:  # Step 5
            converged = True
            break
        if i == max_iterations:
            break
        K = np.clip(K - step * grad, -gain_bound, gain_bound)  # Step 6, projected on the box
    method = "paper_vectorized" if vectorized else "paper_gd"
    msg = (f"J <= delta = {tolerance} after {i} iterations" if converged
           else f"stopped at max_iterations = {max_iterations} (J > delta = {tolerance})")
    # report the last iterate, as the paper's iteration does (Step 5/6 returns K_i)
    return SynthesisResult(K=K, J=history[-1] if not vectorized else J, initial_J=history[0],
                           method=method, iterations=i, rollouts=rollouts,
                           wall_s=time.perf_counter() - t0, converged=converged,
                           cost_history=history, message=msg)
