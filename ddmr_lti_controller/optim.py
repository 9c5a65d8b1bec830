"""
Batched box-constrained L-BFGS: many independent starts, one batched function per step.

The optimiser behind ``synthesis.method: lbfgs`` (gains K) and the Kanayama tuning
(:mod:`ddmr_lti_controller.kanayama`). It is plain numpy: every call of the objective
evaluates the current trial point of all active starts at once (one batched closed-loop
rollout), and each start then accepts or backtracks on its own. SciPy's L-BFGS-B cannot
share one batched evaluation between starts, which is why this exists.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


class NonFiniteError(RuntimeError):
    """The objective or its gradient is not finite where the optimiser needs it."""


@dataclass
class LbfgsResult:
    """
    Outcome of :func:`batched_projected_lbfgs` for B starts.

    Attributes
    ----------
    x : ndarray (B, n)
        Final point of each start.
    f : ndarray (B,)
        Objective at ``x``.
    iterations : int
        Accepted iterations of the start that ran longest.
    evaluations : int
        Points evaluated (the sum of the batch sizes of all calls).
    converged : ndarray (B,) of bool
        Stationary point or no further decrease (not: capped or pruned).
    history : list of float
        Best ``f`` over all starts after each batched call (index 0: the starts).

    """

    x: np.ndarray
    f: np.ndarray
    iterations: int
    evaluations: int
    converged: np.ndarray
    history: list

    @property
    def best(self) -> int:
        """Index of the start with the lowest objective."""
        return int(np.argmin(self.f))


def check_finite(f, g, what):
    """Raise :class:`NonFiniteError` naming ``what`` unless ``f`` and ``g`` are finite."""
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(g))):
        raise NonFiniteError(f"{what}: non-finite cost or gradient (the iteration diverged)")


def _two_loop(S, Y, rho, g, free):
    """
    L-BFGS two-loop recursion, batched: ``-H g`` on the free variables.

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


def _merged(x, f, idx, tol: float, into=None) -> np.ndarray:
    """
    Return the starts of ``idx`` that sit on another start's point, no better there.

    Start i is merged into start j (i stops) when ``max|x_i - x_j| <= tol (1 + max|x_j|)``
    and ``f_i >= f_j``: both are in the same basin at the same point, and only one needs
    to finish. ``into`` (indices) are the starts j may be (None: every start); the L-BFGS
    passes the running ones, since a start that stopped on the small-decrease test may
    have stopped short of where i is heading.

    The candidate pairs come from k-d trees in the max-norm (:class:`scipy.spatial.cKDTree`),
    one query per octave of the tolerances, and each pair is then checked with its own, so
    the cost grows with the pairs that are close, not with ``len(idx) * B`` (at a thousand
    starts of 12 entries the array of that product was 100 MB an iteration).
    """
    if idx.size == 0 or tol <= 0.0:
        return idx[:0]
    scale = tol * (1.0 + np.max(np.abs(x), axis=1))  # (B,): the tolerance of each j
    # candidates: the (i in idx, j) pairs within 2^e of each other for the j whose
    # tolerance is in (2^(e-1), 2^e] (inflated by a relative 1e-9 so that a pair exactly on
    # it is one whatever the tree's rounding), then the exact test. The pairs among stopped
    # starts, which cluster, are never formed, and one start far out (a large tolerance)
    # does not make every pair a candidate.
    into = np.arange(x.shape[0]) if into is None else np.asarray(into, dtype=int)
    if into.size == 0:
        return idx[:0]
    octave = np.ceil(np.log2(scale[into])).astype(int)
    active = cKDTree(x[idx])
    i, j = [], []
    for e in np.unique(octave):
        js = into[octave == e]
        pairs = active.sparse_distance_matrix(cKDTree(x[js]), 2.0 ** e * (1.0 + 1e-9),
                                              p=np.inf, output_type="ndarray")
        i.append(idx[pairs["i"]])
        j.append(js[pairs["j"]])
    i, j = np.concatenate(i), np.concatenate(j)
    keep = i != j
    i, j = i[keep], j[keep]
    if i.size == 0:
        return idx[:0]
    close = np.max(np.abs(x[i] - x[j]), axis=1) <= scale[j]
    no_better = (f[i] > f[j]) | ((f[i] == f[j]) & (i > j))
    return np.intersect1d(idx, i[close & no_better])


def batched_projected_lbfgs(fun, x0, bound: float, max_iterations: int = 300, memory: int = 10,
                            gtol: float = 1e-5, ftol: float = 1e-9, prune_after: int = 10,
                            prune_ratio: float = 2.0, progress=None, merge_tol: float = 0.0):
    """
    Minimise B independent box-constrained problems with one batched function.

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
        Starting points, one row per start (clipped into the box).
    bound : float
        Half-width of the box ``|x| <= bound``.
    max_iterations : int
        Accepted iterations per start at most.
    memory : int
        L-BFGS memory (pairs kept per start).
    gtol : float
        Projected-gradient tolerance, relative to ``1 + |f|``.
    ftol : float
        Relative decrease tolerance of an accepted step.
    prune_after : int
        Iterations after which a start may be pruned.
    prune_ratio : float
        A start is pruned when its cost is above this times the best start's.
    merge_tol : float
        A start that reaches another one's point (within ``merge_tol`` relative, and no
        better there) stops; 0 (default) never merges.
    progress : callable or None
        ``progress(iteration, best_f, evaluations)`` after each batched call.

    Returns
    -------
    LbfgsResult

    """
    x = np.clip(np.array(x0, dtype=float), -bound, bound)
    B, n = x.shape
    f, g = fun(x)
    n_eval = B
    check_finite(f, g, "L-BFGS start")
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
        with np.errstate(over="ignore", invalid="ignore"):  # a non-finite d is caught below
            d = _two_loop(S[idx], Y[idx], rho[idx], gi, free)
        bad = ~(np.einsum("bn,bn->b", d, gi) < 0)
        if np.any(bad):  # not a descent direction: forget the memory, steepest descent
            rho[idx[bad]] = 0.0
            d[bad] = -gi[bad] * free[bad]
        first = rho[idx, -1] == 0
        step0 = np.where(first,
                         np.minimum(1.0, 1.0 / np.maximum(np.max(np.abs(d), axis=1), 1e-300)),
                         1.0)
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
            # no decrease along a descent direction: numerically stationary
            converged[failed] = True
            stopped[failed] = True
        # --- accepted trials: store the pair, move, test convergence, new direction
        accd = act[ok]
        if accd.size:
            s_new, y_new = xt[ok] - x[accd], gt[ok] - g[accd]
            sy = np.einsum("bn,bn->b", s_new, y_new)
            with np.errstate(over="ignore"):  # a diverging start's huge y: inf, not good
                good = sy > (1e-12 * np.linalg.norm(s_new, axis=1)
                             * np.linalg.norm(y_new, axis=1) + 1e-300)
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
            stopped[_merged(x, f, accd[~stopped[accd]], merge_tol,
                            np.flatnonzero(~stopped))] = True
            cont = accd[~stopped[accd]]
            if cont.size:
                D[cont], alpha[cont] = new_directions(cont)
        history.append(float(np.min(f)))
        if progress is not None:
            progress(int(iters.max()), history[-1], n_eval)
    return LbfgsResult(x=x, f=f, iterations=int(iters.max()), evaluations=n_eval,
                       converged=converged, history=history)
