"""Offline synthesis of the constant gain K (the paper's Sec. III), three ways.

``paper_gd``
    Sec. III-B/C literally: Steps 1-4 give J and ``M^T`` of (18) by the
    continuous costate (16) (:mod:`costate`); Step 6 updates
    ``K <- K - epsilon M^T`` with a fixed step; Step 5 stops when ``J <= delta``.
    K is kept in the box ``|K_ij| <= gain_bound`` (the closed bounded convex
    set of Sec. III-B) by projection.
``paper_vectorized``
    Sec. III-A: ``kbar = vec(K)`` is the open-loop input of (9) with the cost
    (10), whose running term adds ``kbar^T R kbar``; gradient descent on
    ``dH/dkbar = r/2 (q^T kron G)^T psi + 2 R kbar`` integrated over [0, t_f].
    (The identity ``G K q = (q^T kron G) vec(K)`` holds for vec stacking
    *columns*; the paper says rows. Both give the same gradient entries.)
``lbfgs`` (default)
    The exact gradient of the discrete J by the adjoint of :mod:`adjoint`, a
    projected L-BFGS over the same box run for all starts at once (every
    function evaluation is one batched rollout of all active starts); optionally
    (``polish=True``) a final polish of the best start by SciPy's L-BFGS-B.

Every method reports the same discrete J of :func:`rollout.cost`, so their
results compare on one scale.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from .adjoint import value_and_grad
from .costate import costate_gradient
from .rollout import Problem, metrics

DEFAULT_ITERATIONS = {"lbfgs": 300, "paper_gd": 5000, "paper_vectorized": 5000}
# epsilon of (18). The paper gives none. On the Sec. IV scenario from K0 = 1e-6 the
# fixed-step iteration is erratic: 2e-8 and 5e-8 descend steadily, 7e-8 and 1.5e-7
# jump to a plateau near J = 1e4 and stay there (README, "Reproducing Sec. IV").
# 5e-8 is the default. paper_vectorized's gradient carries the r/2 of (9) that M^T
# of (18) omits, so its default is the same step times 2/r.
PAPER_GD_STEP = 5e-8


def default_step(method: str, robot) -> float:
    """Default ``epsilon`` of the paper methods (see :data:`PAPER_GD_STEP`)."""
    return PAPER_GD_STEP if method == "paper_gd" else PAPER_GD_STEP * 2.0 / robot.wheel_radius


class SynthesisError(RuntimeError):
    """The synthesis failed (non-finite cost or gradient, diverging iterates)."""


@dataclass
class SynthesisResult:
    """Outcome of a synthesis run.

    ``cost_history`` holds the best J after each iteration (index 0: the
    starting gain); ``rollouts`` counts closed-loop simulations (one per gain
    per cost evaluation, each with its gradient pass).
    """

    K: np.ndarray
    J: float
    initial_J: float
    method: str
    iterations: int
    rollouts: int
    wall_s: float
    converged: bool
    cost_history: list = field(default_factory=list)
    message: str = ""
    start_costs: list = field(default_factory=list)

    def summary(self, problem: Problem) -> dict:
        """The JSON summary printed by ``ddmr-synthesize --json``."""
        m = metrics(problem, self.K)
        return {"J": m["J"], "initial_J": self.initial_J, "E": m["E"],
                "final_position_error": m["final_position_error"],
                "max_wheel_speed": m["max_wheel_speed"], "K": self.K.tolist(),
                "features": problem.features.kind, "observed": list(problem.features.observed),
                "saturation": problem.saturation, "method": self.method,
                "iterations": self.iterations, "rollouts": self.rollouts, "wall_s": self.wall_s,
                "converged": self.converged, "message": self.message,
                "cost_history": [float(c) for c in self.cost_history]}


def _check_finite(J, grad, what):
    if not (np.all(np.isfinite(J)) and np.all(np.isfinite(grad))):
        raise SynthesisError(f"{what}: non-finite cost or gradient (the iteration diverged)")


# --------------------------------------------------------------------------- paper methods

def paper_gradient_descent(problem: Problem, K0, step: float, tolerance: float, max_iterations: int,
                           gain_bound: float, vectorized: bool = False, R: float = 0.0,
                           progress=None) -> SynthesisResult:
    """Steps 0-6 of Sec. III-C (``vectorized=False``) or Sec. III-A (``vectorized=True``).

    Parameters
    ----------
    K0 : ndarray (2, m)
        Starting gain (the paper: ``1e-6`` in every entry).
    step : float
        ``epsilon`` of (18).
    tolerance : float
        ``delta`` of Step 5: stop as soon as ``J(K_i) <= delta``.
    R : float
        ``paper_vectorized`` only: weight of ``kbar^T R kbar`` in (10).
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


# --------------------------------------------------------------------------- batched L-BFGS

def _two_loop(S, Y, rho, g, free):
    """L-BFGS two-loop recursion, batched: ``-H g`` on the free variables.

    ``S``, ``Y`` (b, m, n) hold the pairs oldest first, ``rho`` (b, m) their
    ``1/s^T y`` (0 for an empty slot); ``free`` (b, n) masks the variables
    that are not held at a bound.
    """
    memory = S.shape[1]
    q = g * free
    alphas = np.zeros(rho.shape)
    for j in range(memory - 1, -1, -1):
        alphas[:, j] = rho[:, j] * np.einsum("bn,bn->b", S[:, j] * free, q)
        q = q - alphas[:, j, None] * Y[:, j] * free
    newest = rho[:, -1] > 0
    yy = np.einsum("bn,bn->b", Y[:, -1] * free, Y[:, -1] * free)
    sy = np.where(newest, 1.0 / np.where(newest, rho[:, -1], 1.0), 0.0)
    gamma = np.where(newest & (yy > 0) & (sy > 0), sy / np.where(yy > 0, yy, 1.0), 1.0)
    q = q * gamma[:, None]
    for j in range(memory):
        beta = rho[:, j] * np.einsum("bn,bn->b", Y[:, j] * free, q)
        q = q + (alphas[:, j] - beta)[:, None] * S[:, j] * free
    return -q * free


def batched_projected_lbfgs(fun, x0, bound: float, max_iterations: int = 300, memory: int = 10,
                            gtol: float = 1e-5, ftol: float = 1e-9, prune_after: int = 10,
                            prune_ratio: float = 2.0, progress=None):
    """Minimise B independent box-constrained problems with one batched function.

    A projected L-BFGS: the quasi-Newton direction (two-loop recursion, per
    start) is computed on the free variables (those not held at a bound by the
    gradient); the trial point is projected on the box ``|x| <= bound`` and
    accepted by the Armijo rule, else the step shrinks by safeguarded quadratic
    interpolation. The starts run *asynchronously in lockstep*: each call of
    ``fun`` evaluates the current trial point of every active start in one
    batch, and each start then either accepts it (new iteration) or backtracks,
    so no start waits for another's line search.

    A start stops when its projected gradient is below ``gtol (1 + |f|)``, its
    relative decrease falls below ``ftol``, its line search fails, it reaches
    ``max_iterations``, or (pruning) it has run ``prune_after`` iterations and
    its cost is still above ``prune_ratio`` times the best start's cost.

    Parameters
    ----------
    fun : callable
        ``fun(X) -> (f, g)`` with ``X`` (b, n), ``f`` (b,), ``g`` (b, n).
    x0 : ndarray (B, n)

    Returns
    -------
    x, f (B,), iterations (max over starts), n_evaluations (sum of batch sizes),
    converged (B,) bool, history (best f after each batched call)
    """
    x = np.clip(np.array(x0, dtype=float), -bound, bound)
    B, n = x.shape
    f, g = fun(x)
    n_eval = B
    _check_finite(f, g, "L-BFGS start")
    S = np.zeros((B, memory, n))
    Y = np.zeros((B, memory, n))
    rho = np.zeros((B, memory))
    iters = np.zeros(B, int)
    backtracks = np.zeros(B, int)
    converged = np.zeros(B, bool)   # reached a stationary point / no further decrease
    stopped = np.zeros(B, bool)     # not evaluated any more (converged, capped or pruned)
    history = [float(np.min(f))]

    def new_directions(idx):
        """Direction and first trial step for the starts ``idx`` at their accepted point."""
        xi, gi = x[idx], g[idx]
        free = ~(((xi <= -bound) & (gi > 0)) | ((xi >= bound) & (gi < 0)))
        d = _two_loop(S[idx], Y[idx], rho[idx], gi, free)
        bad = ~(np.einsum("bn,bn->b", d, gi) < 0)
        if np.any(bad):  # not a descent direction: forget the memory, steepest descent
            rho[idx[bad]] = 0.0
            d[bad] = -gi[bad] * free[bad]
        first = rho[idx, -1] == 0
        step0 = np.where(first, np.minimum(1.0, 1.0 / np.maximum(np.max(np.abs(d), axis=1), 1e-300)), 1.0)
        return d, step0

    def check_stationary(idx):
        pg = x[idx] - np.clip(x[idx] - g[idx], -bound, bound)
        return np.max(np.abs(pg), axis=1) <= gtol * (1.0 + np.abs(f[idx]))

    converged[:] = check_stationary(np.arange(B))
    stopped[:] = converged
    D = np.zeros((B, n))
    alpha = np.ones(B)
    act = np.flatnonzero(~stopped)
    if act.size:
        D[act], alpha[act] = new_directions(act)
    while True:
        act = np.flatnonzero(~stopped)
        if act.size == 0:
            break
        xt = np.clip(x[act] + alpha[act, None] * D[act], -bound, bound)
        ft, gt = fun(xt)
        n_eval += act.size
        finite = np.isfinite(ft) & np.all(np.isfinite(gt), axis=1)
        slope = np.einsum("bn,bn->b", g[act], xt - x[act])  # < 0: predicted decrease
        ok = finite & (ft <= f[act] + 1e-4 * slope)
        # --- rejected trials: shrink the step (quadratic interpolation, kept in [0.1, 0.5])
        rej = act[~ok]
        if rej.size:
            fr, sr = ft[~ok], slope[~ok]
            curv = np.where(np.isfinite(fr), fr - f[rej] - sr, np.inf)
            ratio = np.where(curv > 0, -sr / (2.0 * np.where(curv > 0, curv, 1.0)), 0.5)
            alpha[rej] *= np.clip(ratio, 0.1, 0.5)
            backtracks[rej] += 1
            failed = rej[backtracks[rej] > 30]
            converged[failed] = True  # no decrease along a descent direction: numerically stationary
            stopped[failed] = True
        # --- accepted trials: store the pair, move, test convergence, new direction
        accd = act[ok]
        if accd.size:
            s_new, y_new = xt[ok] - x[accd], gt[ok] - g[accd]
            sy = np.einsum("bn,bn->b", s_new, y_new)
            good = sy > 1e-12 * np.linalg.norm(s_new, axis=1) * np.linalg.norm(y_new, axis=1) + 1e-300
            gi = accd[good]
            S[gi] = np.roll(S[gi], -1, axis=1)
            Y[gi] = np.roll(Y[gi], -1, axis=1)
            rho[gi] = np.roll(rho[gi], -1, axis=1)
            S[gi, -1], Y[gi, -1], rho[gi, -1] = s_new[good], y_new[good], 1.0 / sy[good]
            tiny = (f[accd] - ft[ok]) <= ftol * np.maximum(1.0, np.abs(f[accd]))
            x[accd], f[accd], g[accd] = xt[ok], ft[ok], gt[ok]
            iters[accd] += 1
            backtracks[accd] = 0
            done = tiny | check_stationary(accd)
            converged[accd[done]] = True
            stopped[accd[done]] = True
            stopped[accd[iters[accd] >= max_iterations]] = True
            best = np.min(f)
            prune = accd[(iters[accd] >= prune_after) & (f[accd] > prune_ratio * best)]
            stopped[prune] = True
            cont = accd[~stopped[accd]]
            if cont.size:
                D[cont], alpha[cont] = new_directions(cont)
        history.append(float(np.min(f)))
        if progress is not None:
            progress(int(iters.max()), history[-1], n_eval)
    return x, f, int(iters.max()), n_eval, converged, history


def lbfgs_synthesis(problem: Problem, K0, n_starts: int = 16, seed: int = 0, gain_bound: float = 50.0,
                    max_iterations: int = 300, tolerance: float | None = None, init_scale: float = 2.0,
                    polish: bool = False, progress=None) -> SynthesisResult:
    """Multi-start L-BFGS on the exact adjoint gradient (method ``lbfgs``).

    Start 0 is ``K0``; starts 1.. are uniform in ``[-init_scale, init_scale]``
    (seeded). All starts share one batched rollout per evaluation. With
    ``polish=True`` the best start is then polished by SciPy's L-BFGS-B in the same box.
    """
    t0 = time.perf_counter()
    shape = np.shape(K0)
    n = int(np.prod(shape))
    rng = np.random.default_rng(seed)
    X0 = rng.uniform(-init_scale, init_scale, size=(n_starts, n))
    X0[0] = np.ravel(K0)
    X0 = np.clip(X0, -gain_bound, gain_bound)
    gtol = 1e-5 if tolerance is None else tolerance

    def fun(X):
        J, G = value_and_grad(problem, X.reshape((-1,) + shape))
        return J, G.reshape(X.shape[0], n)

    J0, _ = fun(X0[:1])
    x, f, iterations, n_eval, converged, history = batched_projected_lbfgs(
        fun, X0, gain_bound, max_iterations=max_iterations, gtol=gtol, progress=progress)
    n_eval += 1
    best = int(np.argmin(f))
    K, J = x[best], float(f[best])
    message = f"best of {n_starts} starts: start {best}"
    if polish:
        evals = [0]

        def single(v):
            evals[0] += 1
            Jv, Gv = fun(v[None])
            return float(Jv[0]), Gv[0]

        res = minimize(single, K, jac=True, method="L-BFGS-B", bounds=[(-gain_bound, gain_bound)] * n,
                       options={"maxiter": max_iterations, "ftol": 1e-15, "gtol": gtol})
        n_eval += evals[0]
        if np.isfinite(res.fun) and res.fun <= J:
            K, J = res.x, float(res.fun)
            converged[best] = converged[best] or bool(res.success)
            message += f"; L-BFGS-B polish: {res.message}"
        history.append(J)
    if not np.isfinite(J):
        raise SynthesisError("lbfgs: non-finite cost")
    if J >= float(J0[0]) and np.array_equal(np.ravel(K), X0[0]):
        # a stationary point that is no solution: e.g. every observed feature is zero at the
        # start pose, so u = K phi = 0 for every K and the robot never moves
        message += ("; WARNING: no start improved on K0 (zero gradient everywhere tried: does the "
                    "law give u = 0 along the whole run?)")
    return SynthesisResult(K=np.asarray(K).reshape(shape), J=J, initial_J=float(J0[0]), method="lbfgs",
                           iterations=iterations, rollouts=n_eval, wall_s=time.perf_counter() - t0,
                           converged=bool(converged[best]), cost_history=history, message=message,
                           start_costs=[float(v) for v in f])


# --------------------------------------------------------------------------- entry point

def synthesize(scenario, method: str | None = None, progress=None, **overrides) -> tuple[SynthesisResult, Problem]:
    """Run the synthesis configured in ``scenario`` (``method``/``overrides`` take precedence).

    Returns the result and the compiled :class:`Problem` it was computed on.
    """
    cfg = scenario.synthesis
    method = method or cfg.method
    problem = Problem.from_scenario(scenario)
    K0 = scenario.initial_gain()
    max_it = overrides.get("max_iterations") or cfg.max_iterations or DEFAULT_ITERATIONS[method]
    if method == "lbfgs":
        result = lbfgs_synthesis(problem, K0, n_starts=overrides.get("n_starts", cfg.n_starts),
                                 seed=overrides.get("seed", cfg.seed), gain_bound=cfg.gain_bound,
                                 max_iterations=max_it, tolerance=cfg.tolerance,
                                 init_scale=cfg.init_scale, progress=progress)
    elif method in ("paper_gd", "paper_vectorized"):
        step = overrides.get("step") or cfg.step or default_step(method, problem.robot)
        result = paper_gradient_descent(problem, K0, step=step,
                                        tolerance=cfg.tolerance or 0.0, max_iterations=max_it,
                                        gain_bound=cfg.gain_bound, vectorized=method == "paper_vectorized",
                                        R=cfg.R, progress=progress)
    else:
        raise ValueError(f"unknown synthesis method {method!r}")
    if not np.all(np.isfinite(result.K)) or not np.isfinite(result.J):
        raise SynthesisError(f"{method}: non-finite result")
    return result, problem
