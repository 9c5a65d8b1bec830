"""
Cost against the number of steps N: synthesis and J* on the paper's line with a finer period.

The paper's Sec. IV line (60 s) with control_period 0.4, 0.04 and 0.004 s, i.e.
N = 150, 1,500 and 15,000 steps:

- ``lbfgs`` synthesis with a fixed small number of starts (same seed, same iteration cap
  for every N): wall time, rollouts (one per gain per batched evaluation, each with its
  adjoint pass), wall per rollout and its growth ratio between consecutive N (the
  rollout and the adjoint are one Python loop over k each, so ~10x per 10x N is expected,
  less at small N where per-call overhead counts);
- the cost of one batched evaluation (J and dJ/dK of all starts, median of a few calls):
  the same growth without the optimiser's bookkeeping;
- J* (:func:`lower_bound.optimal_lower_bound`) coarse-to-fine: N = 150 from the synthesised
  K's inputs, each finer N from the optimum of the coarser one held over 10 periods, with
  an iteration cap; whether it converged is recorded.

- the cost of one evaluation, the compiled kernel against the vectorised NumPy oracle
  of the test suite (``test/numpy_oracle.py``), alternating in one fresh process per case
  (``_eval_probe.py``, with the repository's ``test/`` on its ``PYTHONPATH``), for
  B = 1 ... 1024 gains at N = 150 and for N = 150 ... 15,000 at B = 4, with the
  differences of J and of the gradient (round-off) and the kernel's first call (its load
  from the cache, or its compilation).

Writes bench/results/scale.json.
"""
import json
import os
import statistics
import subprocess
import sys
import time

from bench import _common  # noqa: F401  (environment first)
import numpy as np

from ddmr_lti_controller import lower_bound as lb
from ddmr_lti_controller.kernel import value_and_grad
from ddmr_lti_controller.rollout import Problem, metrics
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.synthesis import synthesize

PERIODS = (0.4, 0.04, 0.004)
N_STARTS, SEED = 4, 0
SYNTH_MAX_ITERATIONS = 100          # same cap for every N
JSTAR_MAX_ITERATIONS = {150: 5000, 1500: 1500, 15000: 400}   # L-BFGS-B cap per N (coarse-to-fine)
#: (scenario, features, control period [s], batch, repeats) of the layout comparison
LAYOUT_CASES = [("epuck_line.yaml", "pose", 0.4, b, 15) for b in (1, 4, 16, 64, 256, 1024)] + [
    ("epuck_line.yaml", "pose", 0.04, 4, 5), ("epuck_line.yaml", "pose", 0.004, 4, 3),
    ("suite/circle.yaml", "tracking_error_kanayama", 0.4, 256, 15)]
LAYOUT_GOAL_S = 0.010  # one evaluation of 256 gains at N = 150


def _probe_environment() -> dict:
    """Return this environment with the repository's ``test/`` (``numpy_oracle``) on PYTHONPATH."""
    env = dict(os.environ)
    paths = [os.path.join(_common.ROOT, "test")] + [
        p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    env["PYTHONPATH"] = os.pathsep.join(paths)
    return env


def _probe(case) -> dict:
    path, features, period, batch, repeats = case
    args = [os.path.join(_common.SCENARIOS, path), features, str(period), str(batch), str(repeats)]
    out = subprocess.run([sys.executable, "-m", "bench._eval_probe", *args], cwd=_common.ROOT,
                         env=_probe_environment(), check=True, capture_output=True,
                         text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def layout_comparison() -> dict:
    """Time the compiled kernel's evaluation against the NumPy oracle's, case by case."""
    rows = []
    for case in LAYOUT_CASES:
        r = _probe(case)
        rows.append({"scenario": case[0], "features": case[1], "N": r["N"], "batch": case[3],
                     "oracle_s": r["oracle_median_s"], "current_s": r["median_s"],
                     "oracle_min_s": r["oracle_min_s"], "current_min_s": r["min_s"],
                     "current_first_call_s": r["first_call_s"],
                     "speedup_over_oracle": r["oracle_median_s"] / r["median_s"],
                     "J_relative_difference": r["J_relative_difference"],
                     "gradient_scaled_difference": r["gradient_scaled_difference"]})
        print(f"{case[1]:>24} N = {r['N']:6d} B = {case[3]:4d}: oracle "
              f"{1e3 * r['oracle_median_s']:8.2f} ms, kernel {1e3 * r['median_s']:8.2f} ms "
              f"(min {1e3 * r['min_s']:.2f}; oracle / kernel = "
              f"{r['oracle_median_s'] / r['median_s']:.1f}), J differs by "
              f"{r['J_relative_difference']:.1e} (relative), gradient by "
              f"{r['gradient_scaled_difference']:.1e}; first call {r['first_call_s']:.2f} s",
              flush=True)
    pose = [r for r in rows if r["features"] == "pose"]
    pose150 = {r["batch"]: r["current_s"] for r in pose if r["N"] == 150}
    b4 = {r["N"]: r["current_s"] for r in pose if r["batch"] == 4}
    summary = {
        "goal_256_gains_N150_s": LAYOUT_GOAL_S,
        "current_256_gains_N150_s": pose150[256],
        "goal_met": pose150[256] <= LAYOUT_GOAL_S,
        "current_growth_B1_to_B256": pose150[256] / pose150[1],
        "current_growth_N150_to_N1500_at_B4": b4[1500] / b4[150],
        "current_growth_N1500_to_N15000_at_B4": b4[15000] / b4[1500],
    }
    print(f"256 gains at N = 150: {1e3 * pose150[256]:.2f} ms (goal <= "
          f"{1e3 * LAYOUT_GOAL_S:.0f} ms: {'met' if summary['goal_met'] else 'NOT met'}); "
          f"x{summary['current_growth_B1_to_B256']:.2f} from 1 to 256 gains; "
          f"x{summary['current_growth_N150_to_N1500_at_B4']:.2f} from N = 150 to 1500 and "
          f"x{summary['current_growth_N1500_to_N15000_at_B4']:.2f} from 1500 to 15000 (B = 4)")
    return {"rows": rows, "summary": summary}


def eval_cost(problem, K, repeats):
    """Median wall time of one batched J + gradient evaluation of the gains K (B, 2, m)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        value_and_grad(problem, K)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main():
    base = load_scenario(f"{_common.SCENARIOS}/epuck_line.yaml")
    rows, U_coarse = [], None
    rng = np.random.default_rng(SEED)
    K_probe = rng.uniform(-2.0, 2.0, size=(N_STARTS, 2, base.features.dim))
    for h in PERIODS:
        sc = base.with_changes(control_period=h)
        N = sc.n_steps
        res = synthesize(sc, method="lbfgs", n_starts=N_STARTS, seed=SEED,
                         max_iterations=SYNTH_MAX_ITERATIONS)
        pb = res.problem
        m = metrics(pb, res.K)
        t_eval = eval_cost(pb, K_probe, repeats=5 if N <= 1500 else 3)
        # J*: coarse-to-fine warm start
        U0 = m["inputs"] if U_coarse is None else U_coarse
        cap = JSTAR_MAX_ITERATIONS.get(N, 500)
        opt = lb.optimal_lower_bound(sc, U0=U0, max_iterations=cap,
                                     problem=Problem.from_scenario(sc))
        U_coarse = opt.inputs
        rows.append({"N": N, "control_period": h,
                     "synthesis": {"wall_s": res.wall_s, "rollouts": res.rollouts,
                                   "iterations": res.iterations,
                                   "wall_per_rollout_s": res.wall_s / res.rollouts, "J": res.J,
                                   "converged": res.converged, "n_starts": N_STARTS, "seed": SEED,
                                   "max_iterations": SYNTH_MAX_ITERATIONS,
                                   "K": np.asarray(res.K).tolist(),
                                   "final_position_error": m["final_position_error"]},
                     "batched_evaluation": {"wall_s": t_eval, "batch": N_STARTS,
                                            "wall_per_rollout_s": t_eval / N_STARTS},
                     "J_star": {"J_star": opt.J_star, "wall_s": opt.wall_s,
                                "iterations": opt.iterations,
                                "evaluations": opt.evaluations, "converged": opt.converged,
                                "max_iterations": cap, "message": opt.message,
                                "warm_start": "synthesised K's inputs" if len(rows) == 0
                                else f"J* optimum at N = {rows[-1]['N']}, "
                                     f"held {N // rows[-1]['N']} periods",
                                "warm_start_J": opt.initial_J[0],
                                "wall_per_evaluation_s": opt.wall_s / max(opt.evaluations, 1)}})
        print(f"N = {N:6d} (h = {h:g} s): synthesis {res.wall_s:8.2f} s, "
              f"{res.rollouts:5d} rollouts, "
              f"{res.iterations:3d} it, J = {res.J:.4f}, "
              f"wall/rollout {1e3 * res.wall_s / res.rollouts:8.3f} ms; "
              f"one batched J+grad of {N_STARTS}: {1e3 * t_eval:8.2f} ms; "
              f"J* = {opt.J_star:.4f} in {opt.wall_s:.2f} s ({opt.iterations} it, cap {cap}, "
              f"converged {opt.converged})", flush=True)
    for prev, cur in zip(rows, rows[1:]):
        g = {"N_ratio": cur["N"] / prev["N"],
             "synthesis_wall_per_rollout_ratio": (cur["synthesis"]["wall_per_rollout_s"]
                                                  / prev["synthesis"]["wall_per_rollout_s"]),
             "batched_evaluation_ratio": (cur["batched_evaluation"]["wall_s"]
                                          / prev["batched_evaluation"]["wall_s"]),
             "synthesis_wall_ratio": cur["synthesis"]["wall_s"] / prev["synthesis"]["wall_s"],
             "J_star_wall_per_evaluation_ratio": (cur["J_star"]["wall_per_evaluation_s"]
                                                  / prev["J_star"]["wall_per_evaluation_s"])}
        cur["growth_from_previous_N"] = g
        print(f"N {prev['N']} -> {cur['N']} (x{g['N_ratio']:.0f}): "
              f"wall/rollout x{g['synthesis_wall_per_rollout_ratio']:.2f}, "
              f"batched evaluation x{g['batched_evaluation_ratio']:.2f}, "
              f"synthesis wall x{g['synthesis_wall_ratio']:.2f}, "
              f"J* wall/evaluation x{g['J_star_wall_per_evaluation_ratio']:.2f}")
    layout = layout_comparison()
    out = {"machine": _common.machine(), "scenario": "config/scenarios/epuck_line.yaml (60 s)",
           "rows": rows, "evaluation_layout": layout}
    print("wrote", _common.write_json("scale.json", out))
    return out


if __name__ == "__main__":
    main()
