"""
Reproduce Sec. IV of the paper with every method; write bench/results/reproduction.md, Fig. 3.

Writes bench/results/reproduction.md, bench/results/reproduction.json and
docs/fig3_<method>.png.
"""
import os

from bench import _common  # noqa: F401
import numpy as np

from ddmr_lti_controller.features import Features
from ddmr_lti_controller.plotting import plot_synthesis
from ddmr_lti_controller.rollout import metrics
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.synthesis import synthesize

RUNS = [  # (label, method, features)
    ("paper_gd", "paper_gd", "pose"),
    ("paper_vectorized", "paper_vectorized", "pose"),
    ("lbfgs", "lbfgs", "pose"),
    ("lbfgs (pose_affine)", "lbfgs", "pose_affine"),
]


def main():
    base = load_scenario(os.path.join(_common.SCENARIOS, "epuck_line.yaml"))
    rows = []
    for label, method, feats in RUNS:
        sc = base.with_changes(features=Features(feats))
        res = synthesize(sc, method=method)
        pb = res.problem
        m = metrics(pb, res.K)
        end = np.linalg.norm(m["states"][-1, :2] - np.array([1.0, 2.0]))
        rows.append({"method": label, "features": feats, "initial_J": res.initial_J, "J": m["J"],
                     "E": m["E"], "distance_to_end_point": float(end),
                     "max_wheel_speed": m["max_wheel_speed"],
                     "iterations": res.iterations, "rollouts": res.rollouts, "wall_s": res.wall_s,
                     "converged": res.converged, "K": np.asarray(res.K).tolist()})
        fname = os.path.join(_common.ROOT, "docs",
                             f"fig3_{label.split()[0]}"
                             f"{'_affine' if feats != 'pose' else ''}.png")
        plot_synthesis(pb, res.K, res.cost_history, fname,
                       title=f"Sec. IV scenario, {label}: J = {m['J']:.2f}",
                       history_label=("batched evaluation (all starts)" if method == "lbfgs"
                                      else "iteration"))
        print(f"{label:22s} J0 = {res.initial_J:9.2f}  J = {m['J']:8.3f}  "
              f"end error = {end * 100:5.2f} cm  "
              f"max|u| = {m['max_wheel_speed']:.3f}  it = {res.iterations}  "
              f"wall = {res.wall_s:.2f} s")
    lines = ["| method | features | initial J | final J | E [m s] | distance to (1, 2) [cm] | "
             "max abs(u) [rad/s] | iterations | rollouts | wall [s] |",
             "|---|---|---|---|---|---|---|---|---|---|",
             "| paper (Sec. IV, Fig. 3) | 2x3 (K0 printed 2x4) | not printed | 4.5 | "
             "not printed | about 10 (experiment) | <= 7 | not printed | not printed | "
             "not printed |"]
    for r in rows:
        lines.append(f"| {r['method']} | {r['features']} | {r['initial_J']:.1f} | "
                     f"{r['J']:.3f} | {r['E']:.3f} | "
                     f"{r['distance_to_end_point'] * 100:.2f} | {r['max_wheel_speed']:.3f} | "
                     f"{r['iterations']} | "
                     f"{r['rollouts']} | {r['wall_s']:.2f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    _common.write_text("reproduction.md", text)
    _common.write_json("reproduction.json", {"machine": _common.machine(), "rows": rows})


if __name__ == "__main__":
    main()
