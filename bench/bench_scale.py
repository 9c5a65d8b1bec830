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

Writes bench/results/scale.json.
"""
import statistics
import time

import _common  # noqa: F401  (environment first)
import numpy as np

from ddmr_lti_controller import lower_bound as lb
from ddmr_lti_controller.adjoint import value_and_grad
from ddmr_lti_controller.rollout import Problem, metrics
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.synthesis import synthesize

PERIODS = (0.4, 0.04, 0.004)
N_STARTS, SEED = 4, 0
SYNTH_MAX_ITERATIONS = 100          # same cap for every N
JSTAR_MAX_ITERATIONS = {150: 5000, 1500: 1500, 15000: 400}   # L-BFGS-B cap per N (coarse-to-fine)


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
        res, pb = synthesize(sc, method="lbfgs", n_starts=N_STARTS, seed=SEED,
                             max_iterations=SYNTH_MAX_ITERATIONS)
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
    out = {"machine": _common.machine(), "scenario": "config/scenarios/epuck_line.yaml (60 s)",
           "rows": rows}
    print("wrote", _common.write_json("scale.json", out))
    return out


if __name__ == "__main__":
    main()
