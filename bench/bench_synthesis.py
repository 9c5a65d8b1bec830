"""
Synthesis speed: the paper's Sec. IV scenario, the default synthesis, one core against two.

Prints, from one run:
- wall time of ``lbfgs`` with 16 starts (median of 5 runs), and its rollouts;
- rollouts that ``paper_gd`` needs to reach its best J within its iteration budget, and
  rollouts that single-start ``lbfgs`` from the same K0 needs to reach that same J: the ratio;
- the default synthesis of ``epuck_circle.yaml`` (the default ensemble and margin) from a
  fresh process, the kernel already compiled: the synthesis's and the process's wall time,
  median of 5, against the same with every start on all 24 members (no screening);
- one batched evaluation (J and dJ/dK) of 1024 rollouts over the default ensemble with
  numba's 1 thread against 2 (the closed loop runs its rollouts in ``numba.prange``).
"""
import json
import os
import statistics
import subprocess
import sys
import time

from bench import _common  # noqa: F401  (environment first)
import numba
import numpy as np

from ddmr_lti_controller import kernel
from ddmr_lti_controller.ensemble import default_ensemble, draw_members
from ddmr_lti_controller.kanayama import kanayama_gain_matrix, kanayama_problem, textbook_gains_of
from ddmr_lti_controller.rollout import Problem
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.synthesis import lbfgs_synthesis, paper_gradient_descent, default_step


def first_reach(history, target):
    """Index of the first entry <= target in a list of (rollouts, J) pairs, or None."""
    for rollouts, J in history:
        if J <= target:
            return rollouts
    return None


#: The default synthesis, timed inside a fresh interpreter.
_DEFAULT_RUN = """
import dataclasses, json, sys, time
t0 = time.perf_counter()
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.synthesis import synthesize
sc = load_scenario(sys.argv[1])
if sys.argv[2] == "unscreened":  # the default ensemble, every start on all its members
    sc = sc.with_changes(synthesis={"ensemble": dataclasses.replace(sc.ensemble_for(),
                                                                    screen_members=0)})
t1 = time.perf_counter()
res = synthesize(sc)
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "synthesis_s": t2 - t1, "J": res.J,
                  "rollouts": res.rollouts, "spectral_radius": res.report["spectral_radius"],
                  "held_out": res.ensemble["held_out"]}))
"""


def default_synthesis(runs: int = 5, unscreened_runs: int = 3) -> dict:
    """
    Time the default synthesis of epuck_circle.yaml in fresh processes (median of runs).

    In the same run, alternating, the same synthesis with every start on all 24 members
    (``screen_members: 0``): the ratio is what screening the starts on 3 members saves.
    """
    path = os.path.join(_common.SCENARIOS, "epuck_circle.yaml")
    subprocess.run([sys.executable, "-c", _DEFAULT_RUN, path, "default"], check=True,
                   capture_output=True)  # compiles the kernel into its cache, once
    records = {"default": [], "unscreened": []}
    walls = {"default": [], "unscreened": []}
    for i in range(runs):
        for kind in ("default", "unscreened") if i < unscreened_runs else ("default",):
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, "-c", _DEFAULT_RUN, path, kind], check=True,
                                  capture_output=True, text=True)
            walls[kind].append(time.perf_counter() - t0)
            records[kind].append(json.loads(proc.stdout.strip().splitlines()[-1]))
    syn = {k: [r["synthesis_s"] for r in v] for k, v in records.items()}
    d, u = records["default"][-1], records["unscreened"][-1]
    return {"scenario": "config/scenarios/epuck_circle.yaml", "runs": runs,
            "synthesis_s_median": statistics.median(syn["default"]),
            "synthesis_s_all": syn["default"],
            "process_s_median": statistics.median(walls["default"]),
            "process_s_all": walls["default"],
            "J": d["J"], "rollouts": d["rollouts"], "spectral_radius": d["spectral_radius"],
            "held_out": d["held_out"], "goal_s": 3.0,
            "unscreened": {"runs": unscreened_runs,
                           "synthesis_s_median": statistics.median(syn["unscreened"]),
                           "synthesis_s_all": syn["unscreened"], "J": u["J"],
                           "rollouts": u["rollouts"], "spectral_radius": u["spectral_radius"],
                           "held_out": u["held_out"]},
            "unscreened_over_default_s": (statistics.median(syn["unscreened"])
                                          / statistics.median(syn["default"]))}


def threads(batch: int = 1024, repeats: int = 5) -> dict:
    """One batched J and dJ/dK over the default ensemble: 1 thread against 2, in one run."""
    sc = load_scenario(f"{_common.SCENARIOS}/epuck_circle.yaml")
    pb = kanayama_problem(Problem.from_scenario(sc))
    K = kanayama_gain_matrix(textbook_gains_of(pb), pb.robot)
    plant = draw_members(default_ensemble(sc.control_period), pb, batch).plant()
    KK = K[None] * np.random.default_rng(0).uniform(0.8, 1.2, (batch,) + K.shape)
    kernel.value_and_grad(pb, KK, plant)  # compiled
    out = {"batch": batch, "cores": os.cpu_count()}
    reference = None
    for n in (1, 2):
        numba.set_num_threads(n)
        walls = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            J, G = kernel.value_and_grad(pb, KK, plant)
            walls.append(time.perf_counter() - t0)
        reference = (J, G) if reference is None else reference
        out[f"{n}_thread_s"] = statistics.median(walls)
        out[f"{n}_thread_same_numbers"] = bool(np.array_equal(J, reference[0])
                                               and np.array_equal(G, reference[1]))
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    out["speed_up"] = out["1_thread_s"] / out["2_thread_s"]
    return out


def main():
    sc = load_scenario(f"{_common.SCENARIOS}/epuck_line.yaml")
    pb = Problem.from_scenario(sc)
    K0 = sc.initial_gain()
    cfg = sc.synthesis

    walls, res16, hist16 = [], None, []
    for _ in range(5):
        hist16 = []
        t0 = time.perf_counter()
        res16 = lbfgs_synthesis(pb, K0, n_starts=16, seed=cfg.seed, gain_bound=sc.gain_bound,
                                max_iterations=300, init_scale=cfg.init_scale,
                                progress=lambda i, J, n: hist16.append((n, J)))
        walls.append(time.perf_counter() - t0)
    wall16 = statistics.median(walls)

    gd_hist = []
    t0 = time.perf_counter()
    gd = paper_gradient_descent(pb, K0, step=default_step("paper_gd", sc.robot), tolerance=0.0,
                                max_iterations=5000, gain_bound=sc.gain_bound,
                                progress=lambda i, J, n: gd_hist.append((n, J)))
    gd_wall = time.perf_counter() - t0
    target = min(J for _, J in gd_hist)
    gd_rollouts = first_reach(gd_hist, target)

    lb_hist = []
    t0 = time.perf_counter()
    single = lbfgs_synthesis(pb, K0, n_starts=1, gain_bound=sc.gain_bound, max_iterations=300,
                             progress=lambda i, J, n: lb_hist.append((n, J)))
    single_wall = time.perf_counter() - t0
    lb_rollouts = first_reach([(1, single.initial_J)] + lb_hist, target)
    lb16_rollouts = first_reach(hist16, target)

    out = {
        "machine": _common.machine(),
        "lbfgs_16_starts": {"wall_s_median_of_5": wall16, "wall_s_all": walls, "J": res16.J,
                            "rollouts": res16.rollouts, "iterations": res16.iterations},
        "paper_gd": {"step": default_step("paper_gd", sc.robot), "iterations": gd.iterations,
                     "best_J": target, "final_J": gd.J, "rollouts_to_best_J": gd_rollouts,
                     "wall_s": gd_wall},
        "lbfgs_1_start": {"J": single.J, "rollouts_to_paper_gd_best_J": lb_rollouts,
                          "rollouts": single.rollouts, "wall_s": single_wall},
        "rollout_ratio": (gd_rollouts / lb_rollouts) if lb_rollouts else None,
        "lbfgs_16_starts_rollouts_to_paper_gd_best_J": lb16_rollouts,
        "rollout_ratio_16_starts": (gd_rollouts / lb16_rollouts) if lb16_rollouts else None,
        "threads": threads(),
        "default_synthesis": default_synthesis(),
    }
    print(f"machine: {out['machine']}")
    print(f"lbfgs, 16 starts, paper scenario: wall {wall16:.3f} s (median of 5: "
          f"{', '.join(f'{w:.3f}' for w in walls)}), J = {res16.J:.6f}, {res16.rollouts} rollouts")
    print(f"paper_gd (step {out['paper_gd']['step']:g}, 5000 iterations, {gd_wall:.1f} s): "
          f"best J = {target:.4f} "
          f"after {gd_rollouts} rollouts")
    print(f"lbfgs, 1 start from the same K0: reaches J <= {target:.4f} "
          f"after {lb_rollouts} rollouts "
          f"(final J = {single.J:.6f} after {single.rollouts} rollouts)")
    if out["rollout_ratio"]:
        print(f"rollout ratio paper_gd / lbfgs (1 start) to the same J: "
              f"{out['rollout_ratio']:.1f}x")
    if out["rollout_ratio_16_starts"]:
        print(f"rollout ratio paper_gd / lbfgs (16 starts, all their rollouts counted) "
              f"to the same J: "
              f"{out['rollout_ratio_16_starts']:.1f}x ({lb16_rollouts} rollouts)")
    t, d = out["threads"], out["default_synthesis"]
    print(f"batched J and dJ/dK, {t['batch']} rollouts over the default ensemble: 1 thread "
          f"{t['1_thread_s']:.3f} s, 2 threads {t['2_thread_s']:.3f} s: x{t['speed_up']:.2f} "
          f"(same numbers: {t['2_thread_same_numbers']})")
    print(f"default synthesis of epuck_circle.yaml from a fresh process: synthesis "
          f"{d['synthesis_s_median']:.1f} s, process {d['process_s_median']:.1f} s (median of "
          f"{d['runs']}; goal {d['goal_s']} s), J {d['J']:.4f}; every start on all members: "
          f"{d['unscreened']['synthesis_s_median']:.1f} s, J {d['unscreened']['J']:.4f} "
          f"(x{d['unscreened_over_default_s']:.1f} the time)")
    print("wrote", _common.write_json("synthesis.json", out))
    return out


if __name__ == "__main__":
    main()
