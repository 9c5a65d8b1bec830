r"""
The paper's continuous-time costate gradient (Sec. III-B, III-C).

This is the gradient the paper's method uses, kept literal so that it can be
reproduced and compared with the exact discrete adjoint of :mod:`kernel`.

Step 1 integrates the feedback model (7); here that is the sampled-data rollout
of :mod:`rollout` on the N subintervals of Step 0 (the paper's simulation holds
the input over its 0.4 s sampling period too). Step 2 integrates the costate
equation (16),

.. math::

    \dot\psi = -\frac{\partial H}{\partial q}
              = -\Big(\frac{\partial f}{\partial q}\Big)^T \psi - Q e, \qquad
    \psi(t_f) = P e(t_f),

backward by the explicit Euler rule on the same grid,
``psi_k = psi_{k+1} + h [ f_q(q_{k+1})^T psi_{k+1} + Q e_{k+1} ]``, where
``f(q) = r/2 G(q) sat(K phi(q))`` is the closed-loop vector field (the
saturation's derivative enters ``f_q``). Step 4 forms the matrix of (18),

.. math::  M = \int_0^{t_f} \phi(q) \odot (S^T G(q)^T \psi)\, dt  \in R^{m \times 2}

(trapezoid rule; ``S = dsat/dz``, the identity when no wheel saturates, which is
the paper's assumption K in the admissible set). In continuous time
``(r/2) M^T = dJ/dK``; on the sampled grid it is only an approximation, which is
why the paper's method and the exact adjoint end at slightly different K.

The same holds beyond the paper's law. With features on the reference and a
feed-forward (:mod:`ddmr_lti_controller.feedforward`) the vector field is
``f(q, t) = r/2 G(q) sat(u_ff(t) + K phi(q, r(t)))``: the costate (16) keeps its form
with ``f_q = r/2 (dG/dtheta u) e_3^T + r/2 G S K dphi/dq``, where ``dphi/dq`` now
depends on ``q`` and ``t``, and (18) becomes ``M = int phi(q, r) (S^T G^T psi)^T dt``:
the paper's ``q`` in M is replaced by the features ``phi(q, r(t))``. ``u_ff`` enters
only through ``S`` and ``u``, not M, since it does not depend on K.
"""
from __future__ import annotations

import numpy as np

from . import step_model as sm
from .rollout import Problem, as_batch, simulate, tracking_error


def saturate_all(z: np.ndarray, umax: float, scale: bool):
    """``sat(z)`` (..., 2) and ``dsat/dz`` (..., 2, 2) of :func:`step_model.saturate`."""
    out = np.array([sm.saturate(float(a), float(b), umax, scale) for a, b in z.reshape(-1, 2)])
    return out[:, :2].reshape(z.shape), out[:, 2:].reshape(z.shape[:-1] + (2, 2))


def paper_G(theta: np.ndarray, wheel_base: float) -> np.ndarray:
    """Return the matrix ``G(q)`` of (1), shape (..., 3, 2), so that ``q_dot = r/2 G u``."""
    c, s = np.cos(theta), np.sin(theta)
    G = np.zeros(np.shape(theta) + (3, 2))
    G[..., 0, 0] = G[..., 0, 1] = c
    G[..., 1, 0] = G[..., 1, 1] = s
    G[..., 2, 0] = 2.0 / wheel_base
    G[..., 2, 1] = -2.0 / wheel_base
    return G


def costate_gradient(problem: Problem, K):
    """
    Cost J and the paper's ``M^T`` of (18) for a batch of gains (Steps 1, 2 and 4).

    Returns
    -------
    J : ndarray (B,)
        The discrete cost of :func:`rollout.cost`.
    MT : ndarray (B, 2, m)
        ``M^T``; the paper's update is ``K <- K - epsilon M^T``.
    psi : ndarray (B, N+1, 3)
        The costate on the grid.

    """
    K = as_batch(K, problem.features)
    robot, h, feats = problem.robot, problem.h, problem.features
    r = robot.wheel_radius
    ro = simulate(problem, K)
    q, J = ro.states, ro.J  # (B, N+1, 3), (B,)
    e = tracking_error(problem, q)
    B, N1, _ = q.shape
    N = N1 - 1
    # closed-loop input and saturation Jacobian at every grid point, including t_N
    rows = problem.reference_rows[None]  # (1, N+1, 5)
    phi, D = feats.value_and_jacobian(q, rows)  # (B, N+1, m), (B, N+1, m, 3)
    u_ff = problem.u_ff
    u_ff = np.vstack([u_ff, u_ff[-1:]]) if u_ff.size else np.zeros((1, 2))  # held at t_N
    z = u_ff[None] + np.einsum("bij,bkj->bki", K, phi)
    u, S = saturate_all(z, robot.max_wheel_speed, problem.saturation == "scale")
    G = paper_G(q[..., 2], robot.wheel_base)  # (B, N+1, 3, 2)
    v = 0.5 * r * (u[..., 0] + u[..., 1])
    # f_q = d/dq [r/2 G(q) u(q)] = (dG/dtheta u) e_3^T r/2 + r/2 G S K D
    fq = 0.5 * r * np.einsum("bkij,bkjl,blm,bkmn->bkin", G, S, K, D)
    fq[..., 0, 2] += -v * np.sin(q[..., 2])
    fq[..., 1, 2] += v * np.cos(q[..., 2])
    psi = np.empty_like(q)
    psi[:, N] = problem.P * e[:, N]
    for k in range(N - 1, -1, -1):
        psi[:, k] = psi[:, k + 1] + h * (np.einsum("bij,bi->bj", fq[:, k + 1], psi[:, k + 1])
                                         + problem.Q * e[:, k + 1])
    GtPsi = np.einsum("bkji,bkj->bki", G, psi)  # G^T psi, (B, N+1, 2)
    StGtPsi = np.einsum("bkij,bki->bkj", S, GtPsi)
    MT = np.einsum("k,bki,bkm->bim", problem.weights, StGtPsi, phi)
    return J, MT, psi
