r"""
WPILib's LTV unicycle law as one constant gain of the scheduled features, and its tuning.

The peer the default K is measured against (``bench/bench_robust.py``): the law most users
pick, WPILib's ``LTVUnicycleController``. Like Kanayama's (:mod:`.kanayama`) it is not a
second controller: it is the LTI law ``sat(u_ff + K phi)`` with the features
``tracking_error_scheduled`` (:func:`step_model.scheduled_features`) and the ``twist``
feed-forward ``T^{-1} [v_r, omega_r]`` (:func:`ltv_problem`), so it runs on the one model
and is scored by the same J.

The law
    With the pose error in the robot's frame ``e = [e_x, e_y, e_theta]``
    (:func:`step_model.tracking_error_features`, WPILib's ``poseRef.relativeTo(pose)``)
    and the reference twist ``[v_r, omega_r]``,

    .. math::

        [v, \omega] = [v_r, \omega_r] + K_{LQR}(v_r)\, e,

    mapped to wheels and saturated as every law here. ``K_LQR(v)`` is the discrete LQR
    gain of the unicycle's error model linearised about a straight run at speed ``v``,

    .. math::

        \dot e = A(v) e + B \delta u, \quad
        A(v) = \begin{bmatrix} 0 & 0 & 0 \\ 0 & 0 & v \\ 0 & 0 & 0 \end{bmatrix}, \quad
        B = \begin{bmatrix} 1 & 0 \\ 0 & 0 \\ 0 & 1 \end{bmatrix},

    held over the period ``h``: ``A_d = e^{A h} = I + A h`` and
    ``B_d = (I h + A h^2 / 2) B`` (exact, ``A^2 = 0``), with Bryson's weights
    ``Q = diag(1 / q_i^2)``, ``R = diag(1 / r_i^2)``:
    ``K = (B_d^T S B_d + R)^{-1} B_d^T S A_d``, ``S`` the DARE's solution
    (:func:`lqr_gain`). Below ``|v| = 1e-4`` m/s, where the DARE is ill-conditioned,
    ``v = 1e-4`` (as WPILib does). WPILib's defaults are ``q = (0.0625 m, 0.125 m, 2 rad)``,
    ``r = (1 m/s, 2 rad/s)`` (:data:`DEFAULT_Q`, :data:`DEFAULT_R`).
As one constant gain
    ``K_LQR`` at the schedule's nodes ``v_j`` (-0.16 to 0.16 m/s every 0.01 m/s), in wheel
    units ``T^{-1} K_LQR(v_j)``, are the blocks of the K (2 x 99) of
    ``tracking_error_scheduled`` (:func:`ltv_gain_matrix`): between the nodes the gain is
    interpolated linearly, as WPILib's gain table (``InterpolatingMatrixTreeMap`` at 0.01
    m/s) does; newer WPILib solves the DARE at ``v_r`` itself. On the e-puck's speeds
    (0.02 to 0.15 m/s) the table is within 4.2e-3 of the exact gain at h = 0.4 s and 1.4e-3
    at h = 0.064 s (entries up to 15.5), :func:`interpolation_error`.
Tuning
    :func:`tune_ltv` tunes ``(q, r)`` on the nominal J of a problem: a batched screen of
    weights within two decades of WPILib's, then Nelder-Mead on their logarithms from the
    best (``r_v`` stays fixed, since scaling Q and R together leaves K unchanged).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize

from . import model
from .features import Features, schedule_speeds
from . import step_model as sm
from .rollout import Problem, metrics, simulate

#: WPILib's default weights: largest wanted errors ``(x [m], y [m], theta [rad])`` and
#: efforts ``(v [m/s], omega [rad/s])``.
DEFAULT_Q = (0.0625, 0.125, 2.0)
DEFAULT_R = (1.0, 2.0)
#: Below this speed [m/s] the DARE is solved at this speed (WPILib's guard).
MIN_SPEED = 1e-4
#: The features in which the LTV law is one constant K.
LTV_FEATURES = Features("tracking_error_scheduled")


def discretised_error_model(v: float, h: float):
    """Return ``(A_d, B_d)`` of the error model at speed ``v`` [m/s] held over ``h`` [s]."""
    v = v if abs(v) >= MIN_SPEED else MIN_SPEED
    A_d = np.eye(3)
    A_d[1, 2] = v * h
    B_d = np.array([[h, 0.0], [0.0, 0.5 * v * h * h], [0.0, h]])
    return A_d, B_d


def lqr_gain(v: float, h: float, q=DEFAULT_Q, r=DEFAULT_R) -> np.ndarray:
    """
    Return ``K_LQR(v)`` (2x3) in twist units: ``[dv, domega] = K e`` (module docstring).

    Parameters
    ----------
    v : float
        Reference speed [m/s].
    h : float
        Control period [s].
    q, r : array_like (3,), (2,)
        Bryson's largest errors ``[m, m, rad]`` and efforts ``[m/s, rad/s]``.

    """
    q, r = np.asarray(q, float), np.asarray(r, float)
    if q.shape != (3,) or r.shape != (2,) or not (np.all(q > 0) and np.all(r > 0)):
        raise ValueError(f"q (3 positive) and r (2 positive) expected, got {q}, {r}")
    A_d, B_d = discretised_error_model(float(v), float(h))
    Q, R = np.diag(1.0 / q ** 2), np.diag(1.0 / r ** 2)
    S = scipy.linalg.solve_discrete_are(A_d, B_d, Q, R)
    return np.linalg.solve(B_d.T @ S @ B_d + R, B_d.T @ S @ A_d)


def ltv_gain_matrix(h: float, robot: model.RobotParams, q=DEFAULT_Q, r=DEFAULT_R,
                    nodes=None) -> np.ndarray:
    """
    Return the LTV law as the gain K (2x99) of ``tracking_error_scheduled``.

    Block ``j`` (columns ``3j .. 3j + 2``) is ``T^{-1} K_LQR(v_j)``, the wheel speeds
    [rad/s] of the twist correction at node ``v_j``; with the twist feed-forward the LTI law
    is then the LTV law with its gain interpolated between the nodes. ``nodes`` (indices)
    restricts the DARE to those nodes, the others' blocks are zero: the same law along a
    reference whose speeds weight only these (:func:`active_nodes`).
    """
    Tinv = np.linalg.inv(robot.wheel_to_twist)
    speeds = schedule_speeds()
    K = np.zeros((2, 3 * len(speeds)))
    for j in (range(len(speeds)) if nodes is None else nodes):
        K[:, 3 * j:3 * j + 3] = Tinv @ lqr_gain(speeds[j], h, q, r)
    return K


def active_nodes(problem: Problem) -> list:
    """Return the schedule's nodes that the reference speeds of ``problem`` weight at all."""
    used = set()
    for v in problem.reference_rows[:, 3]:
        j, w = sm.schedule_node(float(v))
        used.update(node for node, weight in ((j, 1.0 - w), (j + 1, w)) if weight > 0.0)
    return sorted(used)


def interpolation_error(h: float, speeds, q=DEFAULT_Q, r=DEFAULT_R) -> float:
    """Return ``max |K_table(v) - K_LQR(v)|`` (twist units) over ``speeds`` [m/s]."""
    table = np.array([lqr_gain(v, h, q, r) for v in schedule_speeds()])
    worst = 0.0
    for v in np.asarray(speeds, float).ravel():
        j, w = sm.schedule_node(float(v))  # the law's own hat functions
        Kt = (1.0 - w) * table[j] + w * table[j + 1]
        worst = max(worst, float(np.max(np.abs(Kt - lqr_gain(v, h, q, r)))))
    return worst


def ltv_problem(problem: Problem) -> Problem:
    """Return the problem of the LTV law: its features with the ``twist`` feed-forward."""
    return dataclasses.replace(problem, features=LTV_FEATURES, feedforward="twist")


@dataclass
class LTVTuning:
    """The tuned weights of the LTV law and how they were found."""

    q: np.ndarray
    r: np.ndarray
    J: float
    J_default: float
    evaluations: int
    seconds: float


def tune_ltv(problem: Problem, candidates: int = 128, refined: int = 3,
             max_evaluations: int = 150, seed: int = 0) -> LTVTuning:
    """
    Tune the LTV law's weights ``(q, r_omega)`` on the nominal J of ``problem``.

    The logarithms ``log q_x, log q_y, log q_theta, log r_omega`` (``r_v`` fixed at 1 m/s:
    K depends on Q and R only through their ratio): WPILib's defaults and ``candidates - 1``
    weights drawn uniformly within two decades of them either way (seeded), judged in one
    batched rollout; then Nelder-Mead from the ``refined`` best, ``max_evaluations`` each.
    Only the nodes the reference's speeds weight are solved (:func:`active_nodes`). A
    weight that makes J non-finite scores ``inf``.

    Returns
    -------
    LTVTuning
        The best weights, their J and the defaults' J.

    """
    pb = ltv_problem(problem)
    h, robot, nodes = pb.h, pb.robot, active_nodes(pb)
    p_default = np.log(np.r_[DEFAULT_Q, DEFAULT_R[1]])

    def weights(p):
        return np.exp(p[:3]), np.array([DEFAULT_R[0], np.exp(p[3])])

    def gain(p):
        """Return the K of the weights ``p``, or None where the DARE has no solution."""
        try:
            return ltv_gain_matrix(h, robot, *weights(p), nodes=nodes)
        except (np.linalg.LinAlgError, ValueError):
            return None

    def J_of(p):
        K = gain(p)
        J = np.inf if K is None else float(metrics(pb, K)["J"])
        return J if np.isfinite(J) else np.inf

    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    P = np.vstack([p_default, p_default + rng.uniform(-1.0, 1.0, (candidates - 1, 4))
                   * np.log(100.0)])
    Ks = [gain(p) for p in P]
    ok = np.array([K is not None for K in Ks])
    J = np.full(len(P), np.inf)
    J[ok] = simulate(pb, np.stack([K for K in Ks if K is not None])).J
    J = np.where(np.isfinite(J), J, np.inf)
    evaluations = len(P)
    best_p, best_J = P[int(np.argmin(J))], float(np.min(J))
    for i in np.argsort(J)[:refined]:
        if not np.isfinite(J[i]):
            continue
        res = scipy.optimize.minimize(J_of, P[i], method="Nelder-Mead",
                                      options={"maxfev": max_evaluations, "xatol": 1e-3,
                                               "fatol": 1e-9 * max(1.0, J[i])})
        evaluations += int(res.nfev)
        if res.fun < best_J:
            best_p, best_J = res.x, float(res.fun)
    q, r = weights(best_p)
    return LTVTuning(q=q, r=r, J=best_J, J_default=float(J[0]), evaluations=evaluations,
                     seconds=time.perf_counter() - t0)
