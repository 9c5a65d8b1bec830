"""
Offline synthesis of the constant gain K (the paper's Sec. III), three ways.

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
    The exact gradient of the discrete J by the adjoint of :mod:`kernel`, a
    projected L-BFGS over the same box run for all starts at once (every
    function evaluation is one batched rollout of all active starts); optionally
    (``polish=True``) a final polish of the best start by SciPy's L-BFGS-B.
    With ``synthesis.ensemble`` it minimises the mean, CVaR or max of J over an
    ensemble of perturbed robots instead (:mod:`ensemble`), every start on every
    member in one batched rollout; the result is still one K, judged on held-out
    members.

Every method reports the same discrete J of :func:`rollout.cost`, so their
results compare on one scale.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np
from scipy.optimize import minimize

from . import stability
from .kernel import value_and_grad
from .ensemble import EnsembleObjective, held_out_report, member_problems, member_trajectories
from .gains import Gains, write_gains
from .optim import NonFiniteError, batched_projected_lbfgs
from .paper_method import PAPER_GD_STEP, default_step, paper_gradient_descent  # noqa: F401
from .rollout import Problem, metrics, simulate
from .starts import principled_starts
from .synthesis_result import SynthesisError, SynthesisResult  # noqa: F401

DEFAULT_ITERATIONS = {"lbfgs": 300, "paper_gd": 5000, "paper_vectorized": 5000}
#: Pruning of the multi-start L-BFGS (:func:`optim.batched_projected_lbfgs`): a start still
#: above PRUNE_RATIO times the best after PRUNE_AFTER iterations stops. Pruning earlier
#: (10 iterations, 2x) saved 25 % of the paper scenario's time but lost the best basin on
#: 6 of 50 random scenarios (bench/bench_global.py); a good basin often starts high.
PRUNE_AFTER, PRUNE_RATIO = 60, 5.0
#: Starts that reach another start's point (relative distance below this, no better
#: there) stop: several starts of one basin need only one to finish.
MERGE_TOL = 1e-3
#: Rollouts per batched evaluation of the default multi-start search: the starts of
#: :func:`default_starts`. J is not convex in K, and on 50 random scenarios
#: (bench/bench_global.py) the best K found against a stored 512-start search was within
#: 1 % on 68 % of them with 16 starts, 80 % with 64, 88 % with 256, 94 % with 512 and
#: 96 % with 1024 (worst 1.20, 1.20, 1.18, 1.03, 1.03 times the best); the compiled
#: evaluation (:mod:`kernel`) makes 1024 starts cost a few seconds.
START_BUDGET = 1024
#: Fewest starts of the default search, however large the ensemble.
MIN_STARTS = 16
#: What a multi-start search's message says when no start moved from K0 (its report:
#: ``no_start_improved``).
NO_START_IMPROVED = ("; WARNING: no start improved on K0 (zero gradient everywhere tried: does "
                     "the law give u = 0 along the whole run?)")


def default_starts(members: int = 1) -> int:
    """
    Return the default number of ``lbfgs`` starts: ``max(MIN_STARTS, START_BUDGET // members)``.

    Each start of an ensemble synthesis costs one rollout per member, so the default
    keeps about :data:`START_BUDGET` rollouts per evaluation: 1024 starts on the nominal
    robot, 32 over 32 members, 16 over 64 or more.
    """
    return max(MIN_STARTS, START_BUDGET // max(1, int(members)))


# --------------------------------------------------------------------------- batched L-BFGS

def start_matrix(K0, n_starts: int, seed: int, init_scale: float, extra_starts=(),
                 spread: float = 0.3) -> np.ndarray:
    """
    Return the starting gains of :func:`lbfgs_synthesis`, one row (row-major K) per start.

    Row 0 is ``K0``; then every gain of ``extra_starts``; the remaining rows (up to
    ``n_starts`` in all) alternate, when there are extra starts, between one of them times
    independent log-normal factors ``exp(N(0, spread^2))`` per entry, and uniform random
    gains in ``[-s, s]`` (seeded). Without extra starts, ``s = init_scale`` (the
    paper-setting start set: ``K0`` and uniform random gains); with them, the random
    rows spread over scales, ``s = init_scale 10^U(-1, 1)``: on the error maps good gains
    are tens to hundreds, on the pose maps a few units (``bench/bench_global.py``).
    """
    n = int(np.size(K0))
    rng = np.random.default_rng(seed)
    X0 = rng.uniform(-init_scale, init_scale, size=(max(n_starts, 1 + len(extra_starts)), n))
    X0[0] = np.ravel(K0)
    extras = [np.ravel(K) for K in extra_starts]
    for i, K in enumerate(extras, start=1):
        X0[i] = K
    scales = rng.uniform(-1.0, 1.0, size=X0.shape[0])  # drawn for every row: reproducible
    for i in range(1 + len(extras), X0.shape[0]):
        if extras and (i - len(extras)) % 2:
            base = extras[(i // 2) % len(extras)]
            X0[i] = base * np.exp(rng.normal(0.0, spread, size=n))
        elif extras:
            X0[i] *= 10.0 ** scales[i]
    return X0


def lbfgs_synthesis(problem: Problem, K0, n_starts: int = 16, seed: int = 0,
                    gain_bound: float = 50.0, max_iterations: int = 300,
                    tolerance: float | None = None, init_scale: float = 2.0,
                    polish: bool = False, progress=None, extra_starts=(),
                    objective=None, recorded=None, prune_after: int = PRUNE_AFTER,
                    prune_ratio: float = PRUNE_RATIO,
                    merge_tol: float = MERGE_TOL) -> SynthesisResult:
    """
    Multi-start L-BFGS on the exact adjoint gradient (method ``lbfgs``).

    The starts are those of :func:`start_matrix` (``K0``, ``extra_starts``, perturbations
    of these, uniform random gains), clipped into the box; all share one batched rollout
    per evaluation. With ``polish=True`` the best start is then polished by SciPy's
    L-BFGS-B in the same box. ``objective`` (``K (B, 2, m) -> (f (B,), df/dK)``) replaces
    the nominal J, e.g. :class:`ensemble.EnsembleObjective`; ``recorded`` (same signature,
    default ``objective``) is what the starts' initial J are recorded in (the objective
    without a penalty). ``prune_after`` and
    ``prune_ratio`` are those of :func:`optim.batched_projected_lbfgs`.
    """
    t0 = time.perf_counter()
    shape = np.shape(K0)
    n = int(np.prod(shape))
    X0 = np.clip(start_matrix(K0, n_starts, seed, init_scale, extra_starts), -gain_bound,
                 gain_bound)
    n_starts = X0.shape[0]
    gtol = 1e-5 if tolerance is None else tolerance

    evaluate = objective or (lambda K: value_and_grad(problem, K))

    def fun(X):
        J, G = evaluate(X.reshape((-1,) + shape))
        return J, G.reshape(X.shape[0], n)

    record = recorded or evaluate
    J0, _ = record(X0[:1 + len(extra_starts)].reshape((-1,) + shape))  # for the record
    try:
        opt = batched_projected_lbfgs(fun, X0, gain_bound, max_iterations=max_iterations,
                                      gtol=gtol, progress=progress, prune_after=prune_after,
                                      prune_ratio=prune_ratio, merge_tol=merge_tol)
    except NonFiniteError as exc:
        raise SynthesisError(str(exc)) from None
    f, converged, history = opt.f, opt.converged, opt.history
    n_eval = opt.evaluations + len(J0)
    best = opt.best
    K, J = opt.x[best], float(f[best])
    message = f"best of {n_starts} starts: start {best}"
    if polish:
        evals = [0]

        def single(v):
            evals[0] += 1
            Jv, Gv = fun(v[None])
            return float(Jv[0]), Gv[0]

        res = minimize(single, K, jac=True, method="L-BFGS-B",
                       bounds=[(-gain_bound, gain_bound)] * n,
                       options={"maxiter": max_iterations, "ftol": 1e-15, "gtol": gtol})
        n_eval += evals[0]
        if np.isfinite(res.fun) and res.fun <= J:
            K, J = res.x, float(res.fun)
            converged[best] = converged[best] or bool(res.success)
            message += f"; L-BFGS-B polish: {res.message}"
        history.append(J)
    if not np.isfinite(J):
        raise SynthesisError("lbfgs: non-finite cost")
    J_initial = float(J0[0])
    if objective is None:
        # J of the returned K and of K0 as rollout.metrics computes them (NumPy), which the
        # gains file, the controller and the DDS loop reproduce; the compiled evaluation
        # the search ran on agrees with them to round-off
        pair = np.stack([np.reshape(K, shape), np.reshape(X0[0], shape)])
        J, J_initial = (float(v) for v in simulate(problem, pair).J)
    stuck = bool(J >= J_initial and np.array_equal(np.ravel(K), X0[0]))
    if stuck:
        # a stationary point that is no solution: e.g. every observed feature is zero at the
        # start pose, so u = K phi = 0 for every K and the robot never moves
        message += NO_START_IMPROVED
    return SynthesisResult(K=np.asarray(K).reshape(shape), J=J, initial_J=J_initial,
                           method="lbfgs", iterations=opt.iterations, rollouts=n_eval,
                           wall_s=time.perf_counter() - t0,
                           converged=bool(converged[best]), cost_history=history, message=message,
                           start_costs=[float(v) for v in f],
                           start_gains=[np.reshape(x, shape) for x in opt.x],
                           start_initial_costs=[float(v) for v in J0],
                           report={"no_start_improved": stuck})


# --------------------------------------------------------------------------- entry point

def _kanayama_comparison(scenario, problem: Problem, starts) -> float | None:
    """
    Return the J of tuned Kanayama's own law, for ``tracking_error_kanayama`` (or None).

    Under the ``twist`` or the ``arc`` feed-forward (the same wheel speeds: the row's twist
    is the arc's) the tuned start *is* Kanayama's law, so J is at most its J and nothing is
    computed. Without feed-forward that start is a different law; then Kanayama's own J
    (the same K under ``twist``) is computed, and the caller reports a J above it as a
    warning.
    """
    tuned = dict(starts).get("kanayama_tuned")
    if scenario.features.kind != "tracking_error_kanayama" or tuned is None:
        return None
    if scenario.feedforward_mode in ("twist", "arc"):
        return None
    twist = dataclasses.replace(problem, feedforward="twist")  # u_ff follows (Problem)
    return float(metrics(twist, tuned)["J"])


def start_box(scenario, starts) -> tuple[float, list]:
    """
    Return the box ``|K_ij| <= bound`` of ``lbfgs`` and the labels of the starts it clips.

    The default box must hold the Kanayama starts (a tuned Kanayama law at a short period
    can exceed it), since their J bounds the result: it is raised to twice their largest
    entry. An explicit ``synthesis.gain_bound`` is kept and clips them; the other starts
    are clipped into the box in any case.
    """
    bound = scenario.gain_bound
    largest = max((float(np.max(np.abs(K))) for label, K in starts
                   if label.startswith("kanayama")), default=0.0)
    if scenario.synthesis.gain_bound is None and largest > bound:
        bound = 2.0 * largest
    return bound, [label for label, K in starts if np.max(np.abs(K)) > bound]


#: Ends of the screening search judged on all members (one batched evaluation), and how
#: many of the best on all members, among them and the recorded starts, run there.
SCREEN_CANDIDATES, SCREEN_FINALISTS = 10, 3


def distinct_ends(result: SynthesisResult, count: int, tol: float = MERGE_TOL) -> list:
    """
    Return the ``count`` best distinct finite ends of a multi-start ``result``, best first.

    An end within ``tol`` (relative, as the search's merging) of a better one is the same
    end and is left out.
    """
    return _distinct([np.asarray(K) for K in result.start_gains], result.start_costs, count,
                     tol)


def _distinct(gains: list, costs, count: int, tol: float = MERGE_TOL) -> list:
    """Return the ``gains`` of the ``count`` lowest finite ``costs`` that differ (as above)."""
    picked = []
    for i in np.argsort(np.asarray(costs, float)):
        K = gains[i]
        if not np.isfinite(costs[i]) or not np.all(np.isfinite(K)):
            continue
        if all(np.linalg.norm(K - gains[p]) > tol * max(np.linalg.norm(gains[p]), 1.0)
               for p in picked):
            picked.append(int(i))
        if len(picked) == count:
            break
    return [gains[i] for i in picked]


def screened_search(problem: Problem, K0, ensemble, screen, n_starts: int, seed: int,
                    gain_bound: float, max_iterations: int, tolerance, init_scale: float,
                    progress=None, extra_starts=()) -> SynthesisResult:
    r"""
    Multi-start search over an ensemble, screened on a few of its members.

    Stage 1 runs all ``n_starts`` starts (:func:`lbfgs_synthesis`) on the objective of the
    screening members ``screen`` (:meth:`ensemble.EnsembleObjective.screen`: the nominal
    robot and one member per trajectory among them), at a fraction of the cost of all M;
    the J of ``K0`` and of every ``extra_starts`` on all M is recorded on the way. Its
    :data:`SCREEN_CANDIDATES` best distinct ends are judged on the whole ensemble
    objective ``ensemble`` (the cost J of eq. 12, risk-weighted over the M members) in one
    batched call: an end good on the few can be poor on all M. Stage 2 runs the
    :data:`SCREEN_FINALISTS` best distinct of those ends and of the recorded starts on
    all M and keeps the best: J is never above the best recorded start's J on all M.
    (Pruning the finalists after 10 iterations at 1.01 times the best cut this stage's
    time by 70 % on epuck_circle.yaml but lost up to 3.7 % of J on bench_robust's cases.)

    The result is as :func:`lbfgs_synthesis`'s, on all M (``J``, ``initial_J``,
    ``start_initial_costs``, ``cost_history`` from ``initial_J`` on), except that
    ``start_costs`` and ``start_gains`` are stage 1's ends and their cost on the screening
    members, and ``rollouts`` counts gain evaluations of both stages (a stage-1 evaluation
    runs ``screen.members.count`` rollouts, a stage-2 one M).
    """
    first = lbfgs_synthesis(problem, K0, n_starts=n_starts, seed=seed, gain_bound=gain_bound,
                            max_iterations=max_iterations, tolerance=tolerance,
                            init_scale=init_scale, progress=progress,
                            extra_starts=extra_starts, objective=screen, recorded=ensemble)
    shape = np.shape(K0)
    ends = distinct_ends(first, SCREEN_CANDIDATES)
    J_ends = (ensemble(np.stack(ends))[0] if ends else np.empty(0))
    starts = [np.clip(np.reshape(np.asarray(K, float), shape), -gain_bound, gain_bound)
              for K in [K0, *extra_starts]]
    pool = ends + starts
    finalists = _distinct(pool, np.concatenate([J_ends, first.start_initial_costs]),
                          SCREEN_FINALISTS)
    if not finalists:
        raise SynthesisError("lbfgs: no end of the screening search and no start is finite "
                             "on all members")
    final = lbfgs_synthesis(problem, finalists[0], n_starts=len(finalists), seed=seed,
                            gain_bound=gain_bound, max_iterations=max_iterations,
                            tolerance=tolerance, progress=progress,
                            extra_starts=finalists[1:], objective=ensemble)
    start0 = np.ravel(starts[0])
    stuck = bool(final.J >= first.initial_J and np.array_equal(np.ravel(final.K), start0))
    from_ends = sum(any(F is E for E in ends) for F in finalists)
    message = (f"screened on {screen.members.count} of {ensemble.members.count} members: "
               f"{first.message}; on all {ensemble.members.count}, its {len(ends)} best ends "
               f"J {np.min(J_ends) if ends else np.inf:.6g} to "
               f"{np.max(J_ends) if ends else np.inf:.6g}, the starts' best "
               f"{np.nanmin(first.start_initial_costs):.6g}; the {len(finalists)} best of them "
               f"({from_ends} ends): {final.message.replace(NO_START_IMPROVED, '')}")
    if stuck:
        message += NO_START_IMPROVED
    return SynthesisResult(K=final.K, J=final.J, initial_J=first.initial_J, method="lbfgs",
                           iterations=first.iterations + final.iterations,
                           rollouts=first.rollouts + len(ends) + final.rollouts,
                           wall_s=first.wall_s + final.wall_s, converged=final.converged,
                           cost_history=[first.initial_J] + list(final.cost_history),
                           message=message, start_costs=first.start_costs,
                           start_initial_costs=first.start_initial_costs,
                           start_gains=first.start_gains,
                           report={"no_start_improved": stuck})


def multistart_search(problem: Problem, K0, objective, n_starts: int, seed: int,
                      gain_bound: float, max_iterations: int, tolerance, init_scale: float,
                      rho_max=None, progress=None, extra_starts=()) -> SynthesisResult:
    """
    Run the ``lbfgs`` search of :func:`synthesize` over any objective.

    ``objective``: None (the nominal J), an :class:`ensemble.EnsembleObjective` or any
    callable with its ``screen()`` and ``members``; screened (:func:`screened_search`)
    when ``objective.screen()`` gives members, else every start on the whole objective
    (:func:`lbfgs_synthesis`); then the stability margin ``rho_max`` kept
    (:func:`_keep_margin`; None: no margin).
    """
    screen = None if objective is None else objective.screen()
    if screen is not None:
        result = screened_search(problem, K0, objective, screen, n_starts, seed, gain_bound,
                                 max_iterations, tolerance, init_scale, progress, extra_starts)
    else:
        result = lbfgs_synthesis(problem, K0, n_starts=n_starts, seed=seed,
                                 gain_bound=gain_bound, max_iterations=max_iterations,
                                 tolerance=tolerance, init_scale=init_scale,
                                 progress=progress, extra_starts=extra_starts,
                                 objective=objective)
    return _keep_margin(problem, result, objective, rho_max, gain_bound, max_iterations,
                        tolerance, progress)


#: Starts of the second search that keeps the stability margin (:func:`_keep_margin`).
MARGIN_STARTS = 16


def _keep_margin(problem: Problem, result, ensemble, rho_max, gain_bound, max_it, tolerance,
                 progress):
    """
    Keep the spectral radius of the nominal loop at or below ``rho_max`` (a continuation).

    The search runs first without the margin; only when its K is above ``rho_max`` is it
    searched again from there (and :data:`MARGIN_STARTS` log-normal perturbations of it)
    with :class:`stability.MarginPenalty` added: a penalty from the start would face the
    principled starts far outside the margin with a term that dwarfs J. J is then the
    objective without the penalty; the first result stays when no K inside was found.
    """
    if rho_max is None or not stability.applies_to(problem):
        return result
    if stability.largest_spectral_radius(problem, result.K) <= rho_max:
        return result
    plain = ensemble or (lambda K: value_and_grad(problem, K))
    margin = stability.MarginPenalty(problem, plain, rho_max)
    kept = lbfgs_synthesis(problem, result.K, n_starts=MARGIN_STARTS, seed=1,
                           gain_bound=gain_bound, max_iterations=max_it, tolerance=tolerance,
                           progress=progress, extra_starts=[result.K], objective=margin,
                           recorded=plain)
    if stability.largest_spectral_radius(problem, kept.K) > rho_max:
        result.message += "; the search that keeps the stability margin found no K inside it"
        return result
    J = float(plain(np.asarray(kept.K)[None])[0][0]) if ensemble is not None else \
        float(simulate(problem, kept.K).J[0])
    before = stability.largest_spectral_radius(problem, result.K)
    result.message += (f"; spectral radius {before:.4g} > {rho_max}: searched again with the "
                       f"margin (J {result.J:.6g} -> {J:.6g})")
    result.K, result.J = np.asarray(kept.K), J
    result.rollouts += kept.rollouts
    result.wall_s += kept.wall_s
    result.iterations += kept.iterations
    return result


def margin_report(problem: Problem, K, bound: float | None) -> dict:
    """
    Return the stability margin of ``K`` as a report.

    ``spectral_radius``, ``spectral_radius_max`` and ``spectral_radius_exceeded``
    (:mod:`stability`; the radius is None on a map without a reference).
    """
    if not stability.applies_to(problem):
        return {"spectral_radius": None, "spectral_radius_max": bound,
                "spectral_radius_exceeded": False}
    rho = stability.largest_spectral_radius(problem, K)
    return {"spectral_radius": rho, "spectral_radius_max": bound,
            "spectral_radius_exceeded": bool(bound is not None and rho > bound)}


def synthesize(scenario, method: str | None = None, *, progress=None, starts=None,
               n_starts: int | None = None, seed: int | None = None,
               max_iterations: int | None = None, step: float | None = None
               ) -> SynthesisResult:
    """
    Run the synthesis configured in ``scenario``; the keywords take precedence over it.

    Parameters
    ----------
    scenario : Scenario
        What to synthesise for (:func:`scenario.load_scenario`).
    method : str, optional
        ``lbfgs``, ``paper_gd`` or ``paper_vectorized`` (default: the scenario's).
    progress : callable, optional
        Called with a line of text per iteration.
    starts : list of (label, K), optional
        Replaces the principled starts of :func:`starts.principled_starts` for ``lbfgs``
        (a caller that knows them already).
    n_starts, seed, max_iterations, step
        Override ``synthesis.n_starts``, ``seed``, ``max_iterations``, ``step``.

    Returns
    -------
    SynthesisResult
        K, J and the run's record; ``result.problem`` is the compiled Problem it was
        computed on, ``result.report`` what ``result.message`` says, as data.

    """
    cfg = scenario.synthesis
    method = method or cfg.method
    problem = Problem.from_scenario(scenario)
    K0 = scenario.initial_gain()
    max_it = max_iterations or cfg.max_iterations or DEFAULT_ITERATIONS[method]
    spec = scenario.ensemble_for(method)
    if method != "lbfgs" and spec is not None:
        raise SynthesisError(f"synthesis.ensemble needs method lbfgs, not {method}")
    report: dict = {"initial_J_of_starts": {}, "gain_bound": scenario.gain_bound,
                    "gain_bound_raised": False, "clipped_starts": [], "kanayama_twist_J": None,
                    "above_kanayama": False, "no_start_improved": False}
    if method == "lbfgs":
        problems = None if spec is None else member_problems(scenario, problem)
        ensemble = (None if spec is None
                    else EnsembleObjective(problem, spec, problems=problems))
        extra = principled_starts(scenario, problem=problem) if starts is None else list(starts)
        bound, clipped = start_box(scenario, extra)
        if n_starts is None:
            n_starts = cfg.n_starts
        if n_starts is None:  # the default search
            n_starts = default_starts(1 if ensemble is None else ensemble.members.count)
        result = multistart_search(problem, K0, ensemble, n_starts,
                                   cfg.seed if seed is None else seed, bound, max_it,
                                   cfg.tolerance, cfg.init_scale, scenario.margin_for(method),
                                   progress, [K for _, K in extra])
        labels = ["initial_gain"] + [label for label, _ in extra]
        result.start_labels = labels
        report.update(result.report, gain_bound=bound,
                      gain_bound_raised=bound != scenario.gain_bound,
                      clipped_starts=list(clipped),
                      initial_J_of_starts=dict(zip(labels, result.start_initial_costs)))
        if extra:
            result.message += "; principled starts: " + ", ".join(
                f"{label} J = {J:.6g}" for label, J in zip(labels, result.start_initial_costs))
            if report["gain_bound_raised"]:
                result.message += f"; gain_bound raised to {bound:.6g} to hold the starts"
            if clipped:
                result.message += (f"; starts clipped to synthesis.gain_bound = {bound:.6g}: "
                                   + ", ".join(clipped))
            J_kan = (None if ensemble is not None
                     else _kanayama_comparison(scenario, problem, extra))
            if J_kan is not None:  # (the ensemble's J is another quantity)
                report.update(kanayama_twist_J=J_kan, above_kanayama=bool(result.J > J_kan))
                result.message += f"; tuned Kanayama's law (twist feed-forward) J = {J_kan:.6g}"
                if result.J > J_kan:
                    result.message += (f"; WARNING: J is above it by {result.J / J_kan - 1:.2%} "
                                       "(with feedforward twist or arc the synthesis cannot end "
                                       "above it)")
        if ensemble is not None:
            held_problems, names = problems, None
            if spec.held_out_trajectories > 0:  # trajectories the synthesis never saw
                drawn = member_trajectories(scenario, held_out=True)
                names = [name for name, _ in drawn]
                held_problems = member_problems(scenario, problem, trajectories=drawn)
            result.ensemble = {"objective": spec.objective, "alpha": spec.alpha,
                               "members": ensemble.members.count, "seed": spec.seed,
                               "trajectories": len(problems),
                               "objective_value": result.J,
                               "held_out": held_out_report(problem, result.K, spec,
                                                           held_problems, names)}
            result.message += (f"; ensemble of {ensemble.members.count} members, "
                               f"{spec.objective} J = {result.J:.6g}")
    elif method in ("paper_gd", "paper_vectorized"):
        step = step or cfg.step or default_step(method, problem.robot)
        result = paper_gradient_descent(problem, K0, step=step,
                                        tolerance=cfg.tolerance or 0.0, max_iterations=max_it,
                                        gain_bound=scenario.gain_bound,
                                        vectorized=method == "paper_vectorized",
                                        R=cfg.R, progress=progress)
    else:
        raise ValueError(f"unknown synthesis method {method!r}")
    if not np.all(np.isfinite(result.K)) or not np.isfinite(result.J):
        raise SynthesisError(f"{method}: non-finite result")
    report.update(margin_report(problem, result.K, scenario.margin_for(method)))
    if report["spectral_radius"] is not None:
        result.message += f"; spectral radius {report['spectral_radius']:.4g}"
        if report["spectral_radius_exceeded"]:
            result.message += (f"; WARNING: above spectral_radius_max = "
                               f"{scenario.margin_for(method)} (the margin could not be "
                               "kept: errors along the reference decay slower than asked, or "
                               "grow)")
    result.report, result.problem = report, problem
    return result


def run_synthesis(scenario, gains_path: str | None = None, method: str | None = None,
                  n_starts: int | None = None, progress=None, command: str | None = None):
    """
    Synthesize K for a loaded scenario and optionally write the gains file.

    What ``ddmr-synthesize`` and the ``gain_synthesis`` service both do. The gains
    file applies to whichever controller is given it (key ``/**``); its header says what
    K gives, and ``command`` (the line that made it, when given) how to make it again.

    Returns
    -------
    summary : dict
        The JSON object that ``ddmr-synthesize --json`` prints.
    result : SynthesisResult
    problem : Problem

    Raises
    ------
    SynthesisError
        When the synthesis fails; then no file is touched.

    """
    result = synthesize(scenario, method=method, progress=progress, n_starts=n_starts)
    problem = result.problem
    summary = result.summary(problem)
    if not all(np.isfinite([summary["J"], summary["E"]])):
        raise SynthesisError("synthesis produced a gain whose cost is not finite")
    if gains_path:
        header = (f"ddmr_lti_controller gains: method {result.method}, nominal J = "
                  f"{summary['J']:.6g}, E = {summary['E']:.6g} m s\nscenario: "
                  f"{scenario.source or '-'}")
        if command:
            header += f"\nmade by: {command}"
        if result.ensemble is not None:
            ens, held = result.ensemble, result.ensemble["held_out"]
            header += (f"\nensemble: {ens['objective']} J = {ens['objective_value']:.6g} over "
                       f"{ens['members']} members; held-out {held['members']}: mean "
                       f"{held['mean_J']:.6g}, p95 {held['p95_J']:.6g}, worst "
                       f"{held['worst_J']:.6g}, {held['divergences']} diverged")
            for name in held.get("held_out_trajectories", ()):
                header += f"\nheld-out trajectory {name}"
        else:
            header += "\nnominal synthesis (synthesis.ensemble: none): no held-out robots"
        if summary.get("spectral_radius") is not None:
            header += (f"\nspectral radius of the nominal loop along the reference: "
                       f"{summary['spectral_radius']:.4g}"
                       + (f"; WARNING: above spectral_radius_max = "
                          f"{summary['spectral_radius_max']}"
                          if summary.get("spectral_radius_exceeded") else ""))
        write_gains(gains_path, Gains.for_scenario(scenario, result.K), header=header)
        summary["gains_file"] = gains_path
    return summary, result, problem
