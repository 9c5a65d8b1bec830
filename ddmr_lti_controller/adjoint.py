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

from .rollout import (Plant, Problem, as_batch, block_steps, cost, jacobian_block, simulate,
                      small_matmul, sum_of_outer_products, tracking_error)


def backward_pass(problem: Problem, jac, e: np.ndarray, K: np.ndarray | None) -> np.ndarray:
    """
    Run the adjoint recursion; return ``g`` (B, N, 2), ``dJ/dz_k`` for each step.

    ``jac`` is a :class:`rollout.StepJacobians` or the dict of :func:`rollout.step_jacobians`
    (``a``, ``C``, and ``dphi`` (B, N, m, 3), ``dz/dq`` of the law). It is read a block
    of :func:`rollout.block_steps` steps at a time, last block first
    (:func:`rollout.jacobian_block`). For each block the transition of the costate,
    ``M_k = A_k + C_k K D_k`` (``D_k = dphi``), is formed for all its steps at once,
    component-major, so the sequential part is only

    ``lambda_k = w_k Q e_k + M_k^T lambda_{k+1}``,

    six elementwise operations on (3, B) arrays per step. ``K`` is None for an
    open-loop input sequence (then ``M_k = A_k``). Time grows linearly in N and in B;
    the memory of the Jacobians is that of one block.
    """
    B, N1, _ = e.shape
    N = N1 - 1
    Q, P, w = problem.Q, problem.P, problem.weights
    c = np.moveaxis((w[:, None] * Q[None, :]) * e, (0, 2), (2, 1))  # (N+1, 3, B): dL_k/dq_k
    lam = np.empty((N1, 3, B))
    lam[N] = c[N] + P[:, None] * e[:, N].T
    g = np.empty((2, N, B))
    tmp = np.empty((3, B))
    steps = block_steps(B)
    for stop in range(N, 0, -steps):
        start = max(0, stop - steps)
        block = jacobian_block(jac, start, stop)
        C = block["C"]  # (3, 2, n, B)
        M = _costate_transition(block["a"], C, K, block.get("dphi"))  # (n, 3, 3, B)
        for k in range(stop - 1, start - 1, -1):
            Mk, nxt, out = M[k - start], lam[k + 1], lam[k]
            np.multiply(Mk[0], nxt[0], out=out)  # out[j] = sum_i M_k[i, j] lambda_{k+1}[i]
            np.multiply(Mk[1], nxt[1], out=tmp)
            out += tmp
            np.multiply(Mk[2], nxt[2], out=tmp)
            out += tmp
            out += c[k]
        after = lam[start + 1:stop + 1]  # lambda_{k+1}, (n, 3, B)
        for j in range(2):  # g_k = C_k^T lambda_{k+1}
            gj = np.multiply(C[0, j], after[:, 0], out=g[j, start:stop])
            gj += C[1, j] * after[:, 1]
            gj += C[2, j] * after[:, 2]
    return np.moveaxis(g, (0, 2), (2, 0))  # (B, N, 2)


def _costate_transition(a, C, K, dphi) -> np.ndarray:
    """
    ``M_k = A_k + C_k K D_k`` for the steps of a block, laid out (n, 3, 3, B).

    ``a`` (2, n, B) holds the two non-identity entries of ``A_k`` (:func:`rollout.step_jacobians`),
    ``C`` (3, 2, n, B); ``K`` None leaves ``M_k = A_k``.
    """
    n, B = C.shape[2], C.shape[3]
    if K is None:
        M = np.zeros((3, 3, n, B))
    else:
        M = small_matmul(C, _gain_times_dphi(K, dphi))  # (3, 3, n, B)
    for i in range(3):
        M[i, i] += 1.0
    M[0, 2] += a[0]
    M[1, 2] += a[1]
    return np.ascontiguousarray(np.moveaxis(M, 2, 0))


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
    Cost J and its exact gradient with respect to K, for a batch of gains (compiled).

    What the synthesis and the ensemble call: :func:`kernel.value_and_grad`, the
    compiled form of :func:`numpy_value_and_grad`, with the same arguments and results
    and the same numbers to round-off.
    """
    from . import kernel  # noqa: PLC0415 - numba is imported only where it is used

    return kernel.value_and_grad(problem, K, plant)


def numpy_value_and_grad(problem: Problem, K, plant: Plant | None = None):
    """
    Cost J and its exact gradient with respect to K, for a batch of gains (NumPy).

    The vectorised reference of :func:`value_and_grad`: one rollout loop over k for all
    gains (:func:`rollout.simulate`), then :func:`backward_pass`.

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
    grad = sum_of_outer_products(g, ro.jac.phi)  # (B, 2, m)
    return J, grad
