r"""
The stability margin of a gain: the nominal loop linearised along the reference.

A noise-free J cannot see a reference along which small errors grow; the spectral radius
of the sampled loop linearised there can. At step k the loop runs from the reference pose
``q^d_k`` with the command it gives at zero error, ``u^0_k = sat(u_ff,k)``, and with
``latency_compensation = tau_c`` the previous one ``u^0_{k-1}`` in force. To first order
the errors ``dq_k`` (and, with ``tau_c > 0``, the previous command ``du_{k-1}``) evolve by

.. math::

    \begin{bmatrix} dq_{k+1} \\ du_k \end{bmatrix} = M_k
    \begin{bmatrix} dq_k \\ du_{k-1} \end{bmatrix}, \qquad
    M_k = \begin{bmatrix} A_k & 0 \\ 0 & 0 \end{bmatrix}
    + \begin{bmatrix} B_k S_k \\ S_k \end{bmatrix} K D_k \,[P_q \;\; P_u],

``A_k = dF/dq`` and ``B_k = dF/du`` of the exact arc (with the nominal ``T``), ``S_k``
the saturation's Jacobian at ``u_ff,k``, ``D_k = dphi/dq`` at the pose the law sees and
``[P_q, P_u]`` the prediction's Jacobians (:func:`step_model.predict_pose`; ``I`` and
nothing without compensation). The pose rows are taken in the reference's frame
(``R_{k+1} M_k R_k^T``, the eigenvalues of :func:`lower_bound.linearised_spectral_radius`),
so on a line or a circle the matrix is the same at every step. ``rho_k = max |eig(M_k)|``
above 1 means errors grow by that factor per period.

``M_k`` is affine in K, so the derivative of a simple eigenvalue ``lambda = w^H M v``
(``w^H v = 1``) is exact: ``d lambda / dK = (w^H L_k)^T (R_k v)^T`` with
``L_k = [B_k S_k; S_k]`` and ``R_k = D_k [P_q, P_u]``, and
``d rho / dK = Re(conj(lambda) / |lambda| d lambda / dK)``. :class:`MarginPenalty` adds
``w sum_k max(0, rho_k - rho_t)^2`` with this gradient to the synthesis objective.

With ``tau_c > 0`` on a curved reference the law's features at the predicted pose are
not exactly zero, so ``M_k`` is the loop's Jacobian only approximately (relative 2e-3 on
the figure-eight at ``tau_c = h``, 3e-4 in the radius), within the penalty's margin.

The linearisation point does not depend on K, so this is the maps that use a reference:
at the reference pose their features vanish (exactly without compensation, where it is
:func:`lower_bound.linearised_spectral_radius` to its finite differences). The paper's
maps on the absolute pose have no such point; for them no margin is computed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import step_model as sm
from .constants import SPECTRAL_RADIUS_MAX

__all__ = ["SPECTRAL_RADIUS_MAX", "Linearisation", "MarginPenalty", "applies_to", "frame",
           "largest_spectral_radius", "linearise", "loop_matrices", "spectral_radii",
           "spectral_radii_and_grad"]
#: The penalty aims this far below the bound, so that its optimum lands inside it.
PENALTY_TARGET_MARGIN = 0.005
#: Weight ``w`` of the squared excess in units of J: 1e4 left the line at h = 0.064 s at
#: 0.998 (the penalty 3 against J = 46); 1e6 keeps it at 0.975 (bench/bench_robust.py).
PENALTY_WEIGHT = 1.0e6
#: Reference steps the margin is sampled at (evenly spread, at most this many).
MARGIN_SAMPLES = 24
#: Sampled steps whose parts agree to this share of their largest entry are one step.
DISTINCT = 1e-9


@dataclass(frozen=True)
class Linearisation:
    """
    The K-independent parts of ``M_k = A5_k + L_k K R_k`` at the sampled steps.

    Attributes
    ----------
    steps : ndarray (S,) of int
    A5 : ndarray (S, n, n)
        ``blockdiag(A_k, 0)`` in the reference's frame (n = 3, or 5 with compensation).
    L : ndarray (S, n, 2)
        ``[B_k S_k; S_k]`` in the reference's frame.
    R : ndarray (S, m, n)
        ``D_k [P_q, P_u]``.

    """

    steps: np.ndarray
    A5: np.ndarray
    L: np.ndarray
    R: np.ndarray


def applies_to(problem) -> bool:
    """Tell whether the margin is defined for the problem's features (a reference map)."""
    return bool(problem.features.uses_reference)


def frame(theta: float, n: int) -> np.ndarray:
    """``R = blockdiag(Rot(-theta), 1, ...)`` (n, n): world errors into the reference's frame."""
    c, s = np.cos(theta), np.sin(theta)
    R = np.eye(n)
    R[:2, :2] = [[c, s], [-s, c]]
    return R


def linearise(problem, samples: int = MARGIN_SAMPLES) -> Linearisation:
    """Linearise the nominal loop of ``problem`` at about ``samples`` reference steps."""
    if not applies_to(problem):
        raise ValueError(f"the stability margin needs a map that uses a reference, not "
                         f"{problem.features.kind}")
    N, h, tau = problem.n_steps, float(problem.h), float(problem.latency_compensation)
    robot = problem.robot
    r, base, umax = robot.wheel_radius, robot.wheel_base, robot.max_wheel_speed
    scale = problem.saturation == "scale"
    T = np.asarray(robot.wheel_to_twist, float)
    first = 1 if N > 1 else 0  # a previous command exists from step 1 on
    steps = np.unique(np.linspace(first, N - 1, min(samples, N - first)).round().astype(int))
    n = 5 if tau > 0.0 else 3
    feats = problem.features
    m = feats.dim
    A5, L, R = (np.zeros((steps.size, n, n)), np.zeros((steps.size, n, 2)),
                np.zeros((steps.size, m, n)))
    phi, D = np.empty(m), np.empty((m, 3))
    for i, k in enumerate(steps):
        q = [float(v) for v in problem.reference_rows[k, :3]]
        u0, u1, s00, s01, s10, s11 = sm.saturate(float(problem.u_ff[k, 0]),
                                                 float(problem.u_ff[k, 1]), umax, scale)
        S = np.array([[s00, s01], [s10, s11]])
        v, omega = sm.wheels_to_twist(u0, u1, r, base)
        _, _, _, sigma, cm, smn = sm.arc_step(q[0], q[1], q[2], v, omega, h)
        a02, a12, bv0, bv1, bw0, bw1 = sm.arc_jacobian(v, omega, h, sigma, cm, smn)
        A = np.eye(3)
        A[0, 2], A[1, 2] = a02, a12
        B = np.array([[bv0, bw0], [bv1, bw1], [0.0, h]]) @ T
        P = np.zeros((3, n))
        P[:, :3] = np.eye(3)
        seen = q
        if tau > 0.0:  # the law sees the pose predicted by the previous command
            p0, p1 = (sm.saturate(float(problem.u_ff[k - 1, 0]), float(problem.u_ff[k - 1, 1]),
                                  umax, scale)[:2] if k > 0 else (0.0, 0.0))
            x, y, th, ps, pc, pn = sm.predict_pose(q[0], q[1], q[2], p0, p1, r, base, tau)
            pv, pw = sm.wheels_to_twist(p0, p1, r, base)
            c02, c12, cv0, cv1, cw0, cw1 = sm.arc_jacobian(pv, pw, tau, ps, pc, pn)
            P[0, 2], P[1, 2] = c02, c12
            P[:, 3:] = np.array([[cv0, cw0], [cv1, cw1], [0.0, tau]]) @ T
            seen = [x, y, th]
        feats.map.function(seen[0], seen[1], seen[2], problem.law_rows[k],
                           feats.observed_index, phi, D)
        now = frame(problem.reference_rows[k, 2], n)
        after = frame(problem.reference_rows[k + 1, 2], n)
        A5[i, :3, :3] = A
        L[i, :3] = B @ S
        if n == 5:
            L[i, 3:] = S
        # R_{k+1} M R_k^T: the same matrix at every step of a line or a circle
        A5[i], L[i], R[i] = after @ A5[i] @ now.T, after @ L[i], D @ P @ now.T
    # steps whose linear loop is the same (a line, a circle) count once
    flat = np.concatenate([A5.reshape(steps.size, -1), L.reshape(steps.size, -1),
                           R.reshape(steps.size, -1)], axis=1)
    scale = max(float(np.max(np.abs(flat))), 1.0)
    _, keep = np.unique(np.round(flat / (scale * DISTINCT), 0), axis=0, return_index=True)
    keep = np.sort(keep)
    return Linearisation(steps[keep], A5[keep], L[keep], R[keep])


def loop_matrices(lin: Linearisation, K) -> np.ndarray:
    """``M_k`` (B, S, n, n) of a batch of gains ``K`` (B, 2, m) (or one, (2, m))."""
    K = np.asarray(K, float).reshape((-1,) + np.shape(K)[-2:])
    return lin.A5[None] + np.einsum("sna,bam,smj->bsnj", lin.L, K, lin.R)


def spectral_radii(lin: Linearisation, K) -> np.ndarray:
    """``rho_k`` (B, S): the largest eigenvalue modulus of each ``M_k``."""
    return np.max(np.abs(np.linalg.eigvals(loop_matrices(lin, K))), axis=-1)


def spectral_radii_and_grad(lin: Linearisation, K) -> tuple[np.ndarray, np.ndarray]:
    """``rho_k`` (B, S) and ``d rho_k / dK`` (B, S, 2, m) (module docstring)."""
    M = loop_matrices(lin, K)
    lam, V = np.linalg.eig(M)
    top = np.argmax(np.abs(lam), axis=-1)  # (B, S)
    lam_top = np.take_along_axis(lam, top[..., None], axis=-1)[..., 0]
    W = np.linalg.inv(V)  # rows: left eigenvectors with w^H v = 1
    v = np.take_along_axis(V, top[..., None, None], axis=-1)[..., 0]  # (B, S, n)
    w = np.take_along_axis(W, top[..., None, None], axis=-2)[..., 0, :]  # (B, S, n)
    left = np.einsum("bsn,sna->bsa", w, lin.L)  # w^H L
    right = np.einsum("smn,bsn->bsm", lin.R, v)  # R v
    dlam = left[..., :, None] * right[..., None, :]  # (B, S, 2, m)
    rho = np.abs(lam_top)
    phase = np.where(rho > 0.0, np.conj(lam_top) / np.where(rho > 0.0, rho, 1.0), 0.0)
    return rho, np.real(phase[..., None, None] * dlam)


def largest_spectral_radius(problem, K, samples: int = MARGIN_SAMPLES) -> float:
    """``max_k rho_k`` of one gain ``K`` (2, m) on ``problem`` (the report's number)."""
    return float(np.max(spectral_radii(linearise(problem, samples), K)))


class MarginPenalty:
    """
    ``objective + w sum_k max(0, rho_k - rho_t)^2`` with its exact gradient.

    Wraps a batched objective ``K (B, 2, m) -> (f (B,), df/dK)`` (the nominal J, or an
    :class:`ensemble.EnsembleObjective`); ``rho_t = rho_max - PENALTY_TARGET_MARGIN``.
    """

    def __init__(self, problem, objective, rho_max: float = SPECTRAL_RADIUS_MAX,
                 weight: float = PENALTY_WEIGHT, samples: int = MARGIN_SAMPLES):
        self.lin = linearise(problem, samples)
        self.objective = objective
        self.rho_max = float(rho_max)
        self.target = self.rho_max - PENALTY_TARGET_MARGIN
        self.weight = float(weight)

    def penalty(self, K) -> tuple[np.ndarray, np.ndarray]:
        """Return the value (B,) of the margin term and its gradient (B, 2, m)."""
        rho, grad = spectral_radii_and_grad(self.lin, K)
        excess = np.maximum(rho - self.target, 0.0)
        value = self.weight * np.sum(excess ** 2, axis=1)
        return value, 2.0 * self.weight * np.einsum("bs,bsij->bij", excess, grad)

    def __call__(self, K) -> tuple[np.ndarray, np.ndarray]:
        J, G = self.objective(K)
        p, dp = self.penalty(K)
        return J + p, G + dp
