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

from .rollout import Problem, as_batch, cost, simulate, tracking_error


def backward_pass(problem: Problem, jac: dict, e: np.ndarray, K: np.ndarray | None) -> np.ndarray:
    """
    Run the adjoint recursion; return ``g`` (B, N, 2), ``dJ/dz_k`` for each step.

    The step matrices are formed for all k at once, ``C_k = B_k S_k`` and the
    closed-loop ``M_k = A_k + C_k K D_k``, so the sequential part is only
    ``lambda_k = w_k Q e_k + M_k^T lambda_{k+1}``. ``K`` is None for an
    open-loop input sequence (then ``M_k = A_k``).
    """
    B, N1, _ = e.shape
    N = N1 - 1
    Q, P, w = problem.Q, problem.P, problem.weights
    C = jac["Bu"] @ jac["S"]  # (B, N, 3, 2)
    M = jac["A"]
    if K is not None:
        M = M + C @ (K[:, None] @ jac["dphi"])
    MT = np.swapaxes(M, -1, -2)
    c = (w[:, None] * Q[None, :]) * e  # (B, N+1, 3): dL_k/dq_k
    lam = np.empty((B, N1, 3, 1))
    lam[:, N, :, 0] = c[:, N] + P * e[:, N]
    for k in range(N - 1, -1, -1):
        lam[:, k] = c[:, k, :, None] + MT[:, k] @ lam[:, k + 1]
    return (np.swapaxes(C, -1, -2) @ lam[:, 1:])[..., 0]


def value_and_grad(problem: Problem, K):
    """
    Cost J and its exact gradient with respect to K, for a batch of gains.

    Parameters
    ----------
    problem : Problem
        The compiled scenario (:meth:`rollout.Problem.from_scenario`).
    K : array_like (2, m) or (B, 2, m)
        The gain, or a batch of B gains.

    Returns
    -------
    J : ndarray (B,)
    dJ_dK : ndarray (B, 2, m)

    """
    K = as_batch(K, problem.features)
    ro = simulate(problem, K, with_jacobians=True)
    e = tracking_error(problem, ro.states)
    J = cost(problem, ro.states)
    g = backward_pass(problem, ro.jac, e, K)
    grad = np.einsum("bki,bkm->bim", g, ro.jac["phi"])
    return J, grad
