"""
Synthesis speed on the paper's Sec. IV scenario (issue: lbfgs vs the paper's method).

Prints, from one run:
- wall time of ``lbfgs`` with 16 starts (median of 5 runs), and its rollouts;
- rollouts that ``paper_gd`` needs to reach its best J within its iteration budget, and
  rollouts that single-start ``lbfgs`` from the same K0 needs to reach that same J: the ratio.
"""
import statistics
import time

from bench import _common  # noqa: F401  (environment first)

from ddmr_lti_controller.rollout import Problem
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.synthesis import lbfgs_synthesis, paper_gradient_descent, default_step


def first_reach(history, target):
    """Index of the first entry <= target in a list of (rollouts, J) pairs, or None."""
    for rollouts, J in history:
        if J <= target:
            return rollouts
    return None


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
    print("wrote", _common.write_json("synthesis.json", out))
    return out


if __name__ == "__main__":
    main()
