r"""
Principled starting gains of the synthesis, for every feature map.

The batched L-BFGS of :mod:`ddmr_lti_controller.synthesis` starts from ``K0`` (the
scenario's ``initial_gain``, the paper's ``1e-6`` by default), from the gains below, from
random perturbations of these, and from uniform random gains, all in one batched rollout.
J is not convex in K, and a random start knows nothing of where the good basins are;
these starts do.

``reference_fit`` (every map)
    The least-squares K of ``u_ref,k - u_ff,k ~ K phi(q^d_k, r_k)`` over the run, where
    ``u_ref`` are the wheel speeds that follow the reference exactly (the ``arc``
    feed-forward). On ``pose_affine`` its bias column carries the reference's own speed;
    on the error maps (``phi = 0`` on the reference) it is zero and is left out.
``lqr_<rho>`` (every map, where the linearisation is stabilisable)
    A discrete LQR on the tracking error linearised along the reference. With the
    reference's mean twist ``(v, omega)``, the error in the reference's frame,
    ``eps = [Rot(-theta^d)(p - p^d), theta - theta^d]``, evolves to first order as
    ``eps_{k+1} = A eps_k + B du_k`` (``du`` the wheel speeds beyond ``u_ref``), the same
    at every k. ``L = dlqr(A, B, h Q, rho I)`` (:func:`scipy.linalg.solve_discrete_are`)
    gives ``du = -L eps``. That law is then *mapped into the feature map*: K is the
    least-squares fit of ``u_ff,k + K phi(q, r_k) ~ u_ref,k - L eps(q)`` on poses ``q``
    around the reference (:func:`imitation_fit`). On ``tracking_error`` the fit is exact
    to first order; on the pose maps it is the constant gain closest to the LQR along
    this reference. A point (no motion) is not stabilisable by a smooth law and gets none.
``kanayama_textbook``, ``kanayama_tuned`` (the error maps)
    Kanayama's law with textbook gains and with gains tuned on the same J
    (:func:`kanayama.tune_kanayama`), as the K of ``tracking_error_kanayama``
    (:func:`kanayama.kanayama_gain_matrix`) or linearised at the reference's mean speed
    for ``tracking_error`` (:func:`kanayama.linearised_kanayama_matrix`), the same at every
    node for ``tracking_error_scheduled``. Since L-BFGS only accepts decreasing steps, the
    synthesised J is never above the J of these gains.
``ltv_default`` (``tracking_error_scheduled``)
    WPILib's LTV unicycle law with its default weights (:func:`ltv.ltv_gain_matrix`).
``warm_start``
    The K of a related scenario's gains file, when ``synthesis.warm_start`` names one.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg

from . import kanayama
from . import step_model as sm
from .feedforward import feedforward

#: Input weights rho of the LQR starts, relative to the largest entry of h Q.
LQR_RHO = (1e-3, 1e-2, 1e-1)
#: Half-widths of the pose perturbations of the imitation fit [m, m, rad].
IMITATION_SPREAD = (0.05, 0.05, 0.2)
#: Reference steps sampled by the imitation fit.
IMITATION_STEPS = 60


def reference_inputs(problem) -> np.ndarray:
    """Wheel speeds ``u_ref,k`` (N, 2) [rad/s] that move the model exactly along the reference."""
    return feedforward("arc", problem.reference_rows, problem.robot)


def reference_fit(problem) -> np.ndarray | None:
    """
    Least-squares K of ``u_ref,k - u_ff,k ~ K phi(q^d_k, r_k)``, or None when phi = 0 there.

    The residual of this fit is :func:`lower_bound.feedforward_residual`.
    """
    rows = problem.reference_rows[:-1]
    Phi = problem.features.value(rows[:, :3], rows)  # (N, m)
    if not np.any(Phi):
        return None
    U = reference_inputs(problem) - problem.u_ff
    X, *_ = np.linalg.lstsq(Phi, U, rcond=None)
    return X.T  # (2, m)


def error_dynamics(problem, eps: float = 1e-6):
    """
    Return ``A`` (3, 3), ``B`` (3, 2) of the tracking error in the reference frame (module doc).

    Linearised by central differences of one exact arc step at the reference's mean twist,
    from the reference pose ``(0, 0, 0)``: the error dynamics of a constant-twist reference
    do not depend on where it is.
    """
    robot, h = problem.robot, problem.h
    twist = problem.reference_rows[:-1, 3:5]
    v, omega = (float(x) for x in np.mean(twist, axis=0))
    u_ref = np.array(sm.twist_to_wheels(v, omega, robot.wheel_radius, robot.wheel_base))
    ref_next = np.array(sm.arc_step(0.0, 0.0, 0.0, v, omega, h)[:3])

    def error_after(e0, du):
        u = u_ref + du  # the reference frame is the world frame at k
        vw = sm.wheels_to_twist(u[0], u[1], robot.wheel_radius, robot.wheel_base)
        d = np.array(sm.arc_step(e0[0], e0[1], e0[2], *vw, h)[:3]) - ref_next
        c, s = np.cos(ref_next[2]), np.sin(ref_next[2])
        return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])

    A = np.column_stack([(error_after(eps * e, np.zeros(2)) - error_after(-eps * e, np.zeros(2)))
                         / (2 * eps) for e in np.eye(3)])
    B = np.column_stack([(error_after(np.zeros(3), eps * e) - error_after(np.zeros(3), -eps * e))
                         / (2 * eps) for e in np.eye(2)])
    return A, B


def lqr_gain(problem, rho: float) -> np.ndarray | None:
    """``L`` (2, 3) of ``dlqr(A, B, h Q, rho max(h Q) I)``; None if the DARE has no solution."""
    A, B = error_dynamics(problem)
    Qd = problem.h * np.diag(problem.Q)
    R = rho * max(float(np.max(np.diag(Qd))), 1e-12) * np.eye(2)
    try:
        with np.errstate(all="ignore"):
            X = scipy.linalg.solve_discrete_are(A, B, Qd, R)
    except (ValueError, np.linalg.LinAlgError):
        return None
    L = np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A)
    if not np.all(np.isfinite(L)) or np.max(np.abs(np.linalg.eigvals(A - B @ L))) >= 1.0:
        return None
    return L


def imitation_fit(problem, L: np.ndarray, seed: int = 0) -> np.ndarray:
    r"""
    Return the K of the problem's feature map closest to the error law ``u_ref - L eps``.

    Least squares of ``u_ff,k + K phi(q, r_k) ~ u_ref,k - L eps_k(q)`` over
    :data:`IMITATION_STEPS` steps of the reference and, at each, the reference pose and
    seeded perturbations of it within :data:`IMITATION_SPREAD`.
    """
    rng = np.random.default_rng(seed)
    rows = problem.reference_rows
    N = problem.n_steps
    steps = np.unique(np.linspace(0, N - 1, min(IMITATION_STEPS, N)).round().astype(int))
    per_step = 8
    k = np.repeat(steps, per_step)
    dq = rng.uniform(-1.0, 1.0, size=(k.size, 3)) * np.asarray(IMITATION_SPREAD)
    dq[::per_step] = 0.0  # the reference pose itself
    ref = rows[k, :3]
    q = ref + dq
    c, s = np.cos(ref[:, 2]), np.sin(ref[:, 2])
    eps = np.column_stack([c * dq[:, 0] + s * dq[:, 1], -s * dq[:, 0] + c * dq[:, 1], dq[:, 2]])
    target = reference_inputs(problem)[k] - eps @ L.T - problem.u_ff[k]
    Phi = problem.features.value(q, rows[k])
    X, *_ = np.linalg.lstsq(Phi, target, rcond=None)
    return X.T


def principled_starts(scenario, textbook=None, tuned=None, problem=None,
                      warm_start=None) -> list:
    """
    Return ``[(label, K), ...]`` for the scenario's feature map (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        The scenario whose synthesis starts from these gains.
    textbook, tuned : array_like (3,), optional
        Kanayama gains ``(k_x, k_y, k_theta)`` already known for this scenario (computed
        when not given: :func:`kanayama.textbook_gains_of`, :func:`kanayama.tune_kanayama`).
    problem : rollout.Problem, optional
        The compiled scenario, when the caller has it.
    warm_start : array_like (2, m), optional
        The K of a related scenario (default: the scenario's ``synthesis.warm_start``).

    """
    from .rollout import Problem  # noqa: PLC0415 - rollout imports nothing from here

    problem = problem or Problem.from_scenario(scenario)
    out = []
    if warm_start is None:
        warm_start = getattr(scenario.synthesis, "warm_start", None)
    if warm_start is not None:
        out.append(("warm_start", np.asarray(warm_start, float)))
    fit = reference_fit(problem)
    if fit is not None:
        out.append(("reference_fit", fit))
    for rho in LQR_RHO:
        L = lqr_gain(problem, rho)
        if L is not None:
            out.append((f"lqr_{rho:g}", imitation_fit(problem, L)))
    kind = scenario.features.kind
    if kind not in ("tracking_error", "tracking_error_kanayama", "tracking_error_scheduled"):
        return out
    if textbook is None:
        textbook = kanayama.textbook_gains_of(problem, standstill=True)
    if tuned is None:
        tuned = kanayama.tune_kanayama(problem, textbook=textbook).gains
    laws = (("kanayama_textbook", textbook), ("kanayama_tuned", tuned))
    if kind == "tracking_error_kanayama":
        return out + [(label, kanayama.kanayama_gain_matrix(g, scenario.robot))
                      for label, g in laws]
    v_bar = float(np.mean(problem.reference_rows[:-1, 3]))  # v_r at t_0 .. t_{N-1}
    nodes = sm.SCHEDULE_NODES if kind == "tracking_error_scheduled" else 1
    out += [(f"{label}_linearised",
             np.tile(kanayama.linearised_kanayama_matrix(g, v_bar, scenario.robot), nodes))
            for label, g in laws]
    if kind == "tracking_error_scheduled":
        from . import ltv  # noqa: PLC0415 - ltv imports rollout, which imports nothing here

        out.append(("ltv_default", ltv.ltv_gain_matrix(problem.h, scenario.robot)))
    return out
