r"""
The open-loop optimum J*, the lowest J any input sequence reaches, and loop analysis.

Open-loop optimum J*
    The cost minimised over *every* piecewise-constant wheel-speed sequence
    ``U = (u_0 .. u_{N-1})`` with ``|u_k,i| <= u_max``,

    .. math::  J^* = \min_{U \in [-u_{max}, u_{max}]^{2N}} J(U),

    with the exact gradient of the discrete adjoint
    (:func:`kernel.open_loop_value_and_grad`: ``K = 0``, ``S = I``). The inputs of
    any feedback law (saturated) are feasible for this problem, so the *global* J* is
    below the J of every controller on the same scenario. The problem is not convex; the optimiser
    is a local one, so the J* returned is guaranteed below the J of each warm
    start given (L-BFGS-B only accepts decreasing steps) and below any other
    controller only as far as the local optimum found is the global one.

Beside J*, the analysis the tracking benchmark reports: J* restarted in chunks
(:func:`chunked_lower_bound`), how well a constant K can reproduce the reference's own
wheel speeds (:func:`feedforward_residual`), and the spectral radius of a sampled loop
linearised along the reference (:func:`linearised_spectral_radius`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from .feedforward import twists_to_wheels
from .kanayama import kanayama_gain_matrix, kanayama_problem, textbook_gains_of
from .rollout import Problem, Rollout, closed_loop_step, simulate


# --------------------------------------------------------------------------- open-loop optimum

def simulate_open_loop(problem: Problem, U) -> Rollout:
    """
    Rollout of open-loop wheel-speed sequences, ``q_{k+1} = F(q_k, T u_k)``.

    The same plant as :func:`rollout.simulate` (the exact arc of
    :func:`step_model.arc_step`, in the compiled kernel), with no feedback and no
    saturation: ``U`` (N, 2) or (B, N, 2) [rad/s] must already satisfy ``|u| <= u_max``.
    """
    J, _, states = open_loop_value_and_grad(problem, U)
    U = np.asarray(U, dtype=float).reshape(states.shape[0], -1, 2)
    return Rollout(states, U, U, J)


def open_loop_value_and_grad(problem: Problem, U):
    """
    J(U) (B,), its exact gradient ``dJ/du_k`` (B, N, 2) and the states (B, N+1, 3).

    ``lambda_N = (w_N Q + P) e_N``, ``lambda_k = w_k Q e_k + A_k^T lambda_{k+1}``,
    ``dJ/du_k = B_k^T lambda_{k+1}`` (:func:`kernel.open_loop_value_and_grad`).
    """
    from .kernel import open_loop_value_and_grad as compiled  # noqa: PLC0415

    U = np.asarray(U, dtype=float)
    if U.ndim == 2:
        U = U[None]
    N = problem.n_steps
    if U.ndim != 3 or U.shape[1:] != (N, 2):
        raise ValueError(f"U must have shape (N, 2) or (B, N, 2) with N = {N}, got {U.shape}")
    return compiled(problem, U)


@dataclass
class OpenLoopOptimum:
    """
    Result of :func:`optimal_lower_bound`.

    Attributes
    ----------
    J_star : float
        Best J found over the input sequences (the lower bound).
    inputs : ndarray (N, 2)
        Optimal wheel speeds [rad/s].
    states : ndarray (N+1, 3)
    iterations : int
        L-BFGS-B iterations (summed over warm starts).
    wall_s : float
    evaluations : int
        Function/gradient evaluations.
    initial_J : list
        J of each warm start.
    converged : bool
    message : str

    """

    J_star: float
    inputs: np.ndarray
    states: np.ndarray
    iterations: int
    wall_s: float
    evaluations: int = 0
    initial_J: list = field(default_factory=list)
    converged: bool = False
    message: str = ""


def optimal_lower_bound(scenario, U0=None, max_iterations: int = 20000, ftol: float = 1e-13,
                        gtol: float | None = None, memory: int = 20, problem: Problem | None = None
                        ) -> OpenLoopOptimum:
    """
    J*: minimise J over all piecewise-constant wheel speeds in ``[-u_max, u_max]^{2N}``.

    SciPy's L-BFGS-B with the box as bounds and the exact adjoint gradient of
    :func:`open_loop_value_and_grad`.

    Parameters
    ----------
    scenario : Scenario
        The scenario whose J is minimised.
    U0 : array_like (n, 2) or (M, n, 2) or None
        Warm start(s), e.g. the inputs of the best feedback laws (clipped into the
        box). Each is optimised and the best result is kept, so ``J* <= J(U0_i)``
        for every i. ``n`` may be a divisor of N: a coarser sequence (e.g. the
        optimum for a 10x longer period) is held over ``N / n`` periods, which is
        feasible and much better than a feedback law as a start for large N.
        None: the inputs of the textbook Kanayama law.
    max_iterations : int
        L-BFGS-B iteration cap per warm start.
    ftol : float
        L-BFGS-B relative decrease tolerance.
    gtol : float or None
        Projected-gradient tolerance; None: ``1e-9 * h`` (``dJ/du_k`` scales with h).
    memory : int
        L-BFGS memory.
    problem : Problem or None
        The compiled scenario (built if None).

    """
    t0 = time.perf_counter()
    problem = Problem.from_scenario(scenario) if problem is None else problem
    N, umax = problem.n_steps, problem.robot.max_wheel_speed
    if U0 is None:
        U0 = simulate(kanayama_problem(problem),
                      kanayama_gain_matrix(textbook_gains_of(problem), problem.robot)).inputs
    starts = np.asarray(U0, dtype=float)
    if starts.ndim == 2:
        starts = starts[None]
    if starts.ndim != 3 or starts.shape[2] != 2 or starts.shape[1] < 1 or N % starts.shape[1]:
        raise ValueError(f"U0 must have shape (n, 2) or (M, n, 2) with n dividing N = {N}, "
                         f"got {starts.shape}")
    starts = np.repeat(starts, N // starts.shape[1], axis=1)  # coarse-to-fine: hold each input
    starts = np.clip(starts, -umax, umax)
    gtol = 1e-9 * problem.h if gtol is None else gtol
    evals = [0]

    def fun(x):
        evals[0] += 1
        J, g, _ = open_loop_value_and_grad(problem, x.reshape(1, N, 2))
        return float(J[0]), g.ravel()

    best, iterations, initial, messages, converged = None, 0, [], [], False
    for U in starts:
        J_init = fun(U.ravel())[0]
        initial.append(J_init)
        res = minimize(fun, U.ravel(), jac=True, method="L-BFGS-B",
                       bounds=[(-umax, umax)] * (2 * N),
                       options={"maxiter": max_iterations, "maxfun": 2 * max_iterations,
                                "ftol": ftol, "gtol": gtol, "maxcor": memory})
        iterations += int(res.nit)
        x, J = (res.x, float(res.fun)) if res.fun <= J_init else (U.ravel(), J_init)
        messages.append(str(res.message))
        if best is None or J < best[1]:
            best, converged = (x, J), bool(res.success)
    U_star = np.clip(best[0].reshape(N, 2), -umax, umax)
    ro = simulate_open_loop(problem, U_star)
    J_star = float(ro.J[0])
    return OpenLoopOptimum(J_star=J_star, inputs=U_star, states=ro.states[0],
                           iterations=iterations, wall_s=time.perf_counter() - t0,
                           evaluations=evals[0], initial_J=initial,
                           converged=converged, message="; ".join(messages))


# --------------------------------------------------------------------------- analysis

@dataclass
class ChunkedLowerBound:
    """
    J* of :func:`chunked_lower_bound`: the final optimum and how it was reached.

    Attributes
    ----------
    J_star : float
    inputs : ndarray (N, 2)
    states : ndarray (N+1, 3)
    iterations, evaluations : int
        Summed over the chunks.
    wall_s : float
    converged : bool
        L-BFGS-B's verdict on the last chunk.
    chunks : list of float
        J* after each chunk.
    last_rel_decrease : float
        Relative decrease of the last chunk: how far from converged J* may still be.

    """

    J_star: float
    inputs: np.ndarray
    states: np.ndarray
    iterations: int = 0
    evaluations: int = 0
    wall_s: float = 0.0
    converged: bool = False
    chunks: list = field(default_factory=list)
    last_rel_decrease: float = 0.0


def chunked_lower_bound(scenario, U0, J0: float, chunk_iterations: int = 2500, max_chunks: int = 6,
                        rel_stop: float = 1e-3, zero: float = 1e-6) -> ChunkedLowerBound:
    """
    J* by :func:`optimal_lower_bound` restarted in chunks from its own optimum.

    One long L-BFGS-B run stalls early (line/offset: 38.3 after 237 iterations, 31.2
    after restarts); each chunk restarts with a fresh memory from the previous optimum.
    At least 2 and at most ``max_chunks`` chunks of ``chunk_iterations``; stop when a
    chunk lowers J* by less than ``rel_stop`` (relative) or J* falls below ``zero``.

    Parameters
    ----------
    scenario : Scenario
        The scenario whose J is minimised.
    U0 : ndarray (N, 2)
        Warm start (e.g. the inputs of the best controller), of cost ``J0``.
    J0 : float
        Cost of ``U0``, the reference for the first chunk's relative decrease.
    chunk_iterations, max_chunks : int
        L-BFGS-B iteration cap per chunk, and the most chunks run.
    rel_stop, zero : float
        Stop when a chunk lowers J* by less than ``rel_stop`` (relative), or when
        J* falls below ``zero``.

    """
    U, prev, out = U0, J0, None
    for i in range(max_chunks):
        opt = optimal_lower_bound(scenario, U0=U, max_iterations=chunk_iterations)
        dec = max(prev - opt.J_star, 0.0) / prev if prev > 0 else 0.0
        if out is None:
            out = ChunkedLowerBound(opt.J_star, opt.inputs, opt.states)
        out.J_star, out.inputs, out.states = opt.J_star, opt.inputs, opt.states
        out.iterations += opt.iterations
        out.evaluations += opt.evaluations
        out.wall_s += opt.wall_s
        out.converged = opt.converged
        out.chunks.append(opt.J_star)
        out.last_rel_decrease = dec
        U, prev = opt.inputs, opt.J_star
        if opt.J_star < zero or (i >= 1 and dec < rel_stop):
            break
    return out


def feedforward_residual(scenario, features, feedforward: str | None = None) -> float:
    """
    Return how well ``u_ff + K phi`` can reproduce the reference's own wheel speeds.

    ``min_K sum_k |u_ref,k - u_ff,k - K phi(q_ref,k, r_k)|^2 / sum_k |u_ref,k|^2`` (least
    squares, unsaturated), ``u_ref = T^-1 [v_r, omega_r]``: 0 means some constant K drives
    the reference exactly when started on it; 1 means no K does better than u = 0. The
    point (u_ref = 0) gives 0. On the tracking-error maps ``phi = 0`` on the reference, so
    this measures the feed-forward alone (``feedforward`` None: the features' default).
    """
    sc = scenario.with_changes(features=features, feedforward=feedforward)
    pb = Problem.from_scenario(sc)
    rows = pb.reference_rows[:-1]
    u_ref = twists_to_wheels(rows[:, 3], rows[:, 4], sc.robot)  # (N, 2) [rad/s]
    U = u_ref - pb.u_ff
    den = float(np.sum(u_ref ** 2))
    if den == 0.0:
        return 0.0
    Phi = features.value(rows[:, :3], rows)  # (N, m)
    X, *_ = np.linalg.lstsq(Phi, U, rcond=None)
    return float(np.sum((U - Phi @ X) ** 2) / den)


def linearised_spectral_radius(problem: Problem, K, k: int = 10, eps: float = 1e-7) -> float:
    r"""
    Spectral radius of a sampled closed loop linearised on the reference at step k.

    ``M = d/dq F(q, sat(u_ff,k + K phi(q, r_k)))`` by central differences of one period of
    the model (:func:`rollout.closed_loop_step`) at ``q = q^d(t_k)``, taken in the
    reference's frame: with ``R_k = diag(Rot(-theta^d_k), 1)`` the error
    ``e_k = R_k (q_k - q^d_k)`` evolves by ``R_{k+1} M R_k^T`` to first order, whose
    eigenvalues are those of ``R_k^T R_{k+1} M``. On a line the two frames agree; on a
    circle this matrix is the same at every k (the error dynamics are time-invariant
    there), while ``M`` alone is not. A value above 1 means that the reference is
    locally unstable for the sampled loop (errors grow by that factor per period),
    whatever the noise-free J says.

    Parameters
    ----------
    problem : Problem
        The compiled scenario with the law's features and feed-forward (for Kanayama's
        law: :func:`kanayama.kanayama_problem`).
    K : array_like (2, m)
        The gain.
    k : int
        Step whose reference pose ``q^d(t_k)`` is linearised on (``0 <= k < N``).
    eps : float
        Central-difference step of the pose.

    """
    ref = problem.reference[k]

    def step(q):
        return closed_loop_step(problem, K, k, q)[0]

    M = np.column_stack([(step(ref + eps * e) - step(ref - eps * e)) / (2 * eps)
                         for e in np.eye(3)])
    turn = float(problem.reference[k + 1, 2] - ref[2])  # reference heading change [rad]
    c, s = np.cos(turn), np.sin(turn)
    frame = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # R_{k+1} R_k^T
    return float(np.max(np.abs(np.linalg.eigvals(frame @ M))))


def largest_linearised_spectral_radius(problem: Problem, K, samples: int = 100) -> float:
    """
    Largest :func:`linearised_spectral_radius` over about ``samples`` steps of the run.

    On a line or a circle the loop linearised on the reference is the same at every
    step (in the tracking-error coordinates); on a curve whose curvature changes, such
    as the figure-eight, it is not, and the worst step is reported. A frozen-time value
    below 1 at every step does not prove stability of the time-varying loop, but one
    above 1 shows a reference along which errors grow.
    """
    N = problem.n_steps
    steps = np.unique(np.linspace(0, N - 1, min(samples, N)).round().astype(int))
    return max(linearised_spectral_radius(problem, K, k=int(k)) for k in steps)
