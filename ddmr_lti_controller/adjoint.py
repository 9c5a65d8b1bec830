r"""
Exact gradient of the discrete cost J by a discrete adjoint (backward) pass.

For the closed loop of :mod:`rollout`,
``q_{k+1} = F(q_k, s_k)``, ``s_k = sat(z_k)``, ``z_k = K phi(q_k)``, and
``J = sum_k L_k(q_k)`` with ``L_k = w_k 1/2 e_k^T Q e_k (+ 1/2 e_N^T P e_N at k = N)``,
the adjoint (the discrete costate, counterpart of the paper's (16)) is

.. math::

    \lambda_N = (w_N Q + P) e_N, \qquad
    g_k = S_k^T B_k^T \lambda_{k+1}, \\
    \lambda_k = w_k Q e_k + A_k^T \lambda_{k+1} + D_k^T K^T g_k,

with ``A_k = dF/dq``, ``B_k = dF/du``, ``S_k = dsat/dz`` and ``D_k = dphi/dq``
at step k. Then

.. math::  \frac{\partial J}{\partial K} = \sum_{k=0}^{N-1} g_k \, \phi(q_k)^T,

the exact discrete counterpart of ``M^T`` in the paper's (18)
(``M = int q (G^T psi)^T dt``). The gradient is exact for the sampled-data model
(to round-off) wherever the saturation and the heading wrap are differentiable,
which a finite-difference test checks. One backward pass costs about one
forward pass, whatever the number of gain entries.
"""
from __future__ import annotations

import numpy as np

from .rollout import (Plant, Problem, as_batch, cost, simulate, small_matmul, sum_over_steps,
                      tracking_error)


def backward_pass(problem: Problem, jac: dict, e: np.ndarray, K: np.ndarray | None) -> np.ndarray:
    """
    Run the adjoint recursion; return ``g`` (B, N, 2), ``dJ/dz_k`` for each step.

    ``jac`` is :func:`rollout.step_jacobians` (``a``, ``C``) plus ``dphi`` (B, N, m, 3),
    ``dz/dq`` of the law. The closed-loop part ``E_k = C_k K D_k`` (``D_k = dphi``) is
    formed for all k at once, component-major (each entry a contiguous (N, B) block), so
    the sequential part is only
    ``lambda_k = w_k Q e_k + A_k^T lambda_{k+1} + E_k^T lambda_{k+1}``, a few elementwise
    operations on (B,) arrays per step. ``K`` is None for an open-loop input sequence
    (then ``E_k = 0``). Time and memory grow linearly in N and in B.
    """
    B, N1, _ = e.shape
    N = N1 - 1
    Q, P, w = problem.Q, problem.P, problem.weights
    a, C = jac["a"], jac["C"]  # (2, N, B), (3, 2, N, B)
    c = np.moveaxis((w[:, None] * Q[None, :]) * e, (0, 2), (2, 1))  # (N+1, 3, B): dL_k/dq_k
    E = None
    if K is not None:
        E = np.ascontiguousarray(np.moveaxis(small_matmul(C, _gain_times_dphi(K, jac["dphi"])),
                                             2, 0))  # (N, 3, 3, B): E[k, i, j]
    lam = np.empty((N1, 3, B))
    lam[N] = c[N] + P[:, None] * e[:, N].T
    for k in range(N - 1, -1, -1):
        nxt = lam[k + 1]
        out = lam[k]
        np.add(c[k], nxt, out=out)
        out[2] += a[0, k] * nxt[0] + a[1, k] * nxt[1]
        if E is not None:
            out += (E[k] * nxt[:, None, :]).sum(axis=0)
    g = small_matmul(np.swapaxes(C, 0, 1), np.moveaxis(lam[1:], 1, 0)[:, None])  # (2, 1, N, B)
    return np.moveaxis(g[:, 0], (0, 2), (2, 0))  # (B, N, 2)


def _gain_times_dphi(K, dphi) -> np.ndarray:
    """
    ``F_k = K D_k`` component-major, (2, 3, N, B); (2, 3, 1, B) when D is constant.

    Summed over the features in a fixed order (no einsum), so that a rollout's gradient
    does not depend on the batch it is computed in.
    """
    dphi = np.asarray(dphi)
    Kt = np.moveaxis(K, 0, -1)  # (2, m, B)
    if dphi.ndim == 4 and dphi.strides[0] == 0 and dphi.strides[1] == 0:
        D = dphi[0, 0][:, :, None, None]  # the pose maps: D_k = C, (m, 3, 1, 1)
    else:
        D = np.moveaxis(dphi, (0, 1), (3, 2))  # (m, 3, N, B)
    F = Kt[:, 0, None, None, :] * D[0][None]
    for m in range(1, Kt.shape[1]):
        F = F + Kt[:, m, None, None, :] * D[m][None]
    return F


def value_and_grad(problem: Problem, K, plant: Plant | None = None):
    """
    Cost J and its exact gradient with respect to K, for a batch of gains.

    Parameters
    ----------
    problem : Problem
        The compiled scenario (:meth:`rollout.Problem.from_scenario`).
    K : array_like (2, m) or (B, 2, m)
        The gain, or a batch of B gains.
    plant : rollout.Plant, optional
        Per-rollout initial poses, robots and odometry noise (an ensemble's members).
        A fixed noise realisation keeps the loop a smooth map of K, so the gradient is
        still exact for it.

    Returns
    -------
    J : ndarray (B,)
    dJ_dK : ndarray (B, 2, m)

    """
    K = as_batch(K, problem.features)
    ro = simulate(problem, K, with_jacobians=True, plant=plant)
    e = tracking_error(problem, ro.states)
    J = cost(problem, ro.states, e)
    g = backward_pass(problem, ro.jac, e, K)
    grad = sum_over_steps(g[:, :, :, None] * ro.jac["phi"][:, :, None, :])  # (B, 2, m)
    return J, grad
