"""
Robustness: one K synthesised over an ensemble of imperfect robots, against the nominal K.

On the paper's line, the circle and the figure-eight (each from its offset start, at the
scenario's h = 0.4 s), four controllers are judged on the same 500 held-out members:

- ``nominal K``: ``u = sat(u_ff + K phi)`` on Kanayama's error features
  (``tracking_error_kanayama``, arc feed-forward), synthesised on the nominal robot;
- ``ensemble K (mean)``: the same law and features, K synthesised over an ensemble of
  :data:`TRAIN_MEMBERS` members with the objective ``mean`` (the nominal robot is member 0);
- ``ensemble K``: the same ensemble with the objective ``cvar`` at ``alpha = 0.1`` (the
  mean of the worst 10 %), the recipe the goals below are set for: on the circle the mean
  objective leaves rare held-out members far above the rest (see docs/synthesis.md);
- ``Kanayama tuned``: Kanayama's nonlinear law with gains tuned on the nominal J;
- ``Kanayama textbook``: the same law with the textbook gains.

A member has per-wheel radius scales in [0.95, 1.05], a wheel-base scale in [0.9, 1.1]
and odometry noise of 1 cm / 1 deg per step (:mod:`ddmr_lti_controller.ensemble`). The
held-out members come from another stream of the seed than the training members. A
member *diverges* when its final position error exceeds 0.5 m. The spectral radius is
the largest one of the nominal loop linearised along the reference
(:func:`lower_bound.largest_linearised_spectral_radius`).

Goals for the ensemble K: mean J <= 1.2 x its own nominal J, worst <= 1.5 x, no
divergence, spectral radius < 1. Writes bench/results/robust.json, robust.md and
robust.png (J distributions).
"""
import os
import time
from dataclasses import replace

from bench import _common  # noqa: F401  (environment first)
import numpy as np

from ddmr_lti_controller import kanayama as kan
from ddmr_lti_controller.ensemble import distribution, draw_members, evaluate_members
from ddmr_lti_controller.features import Features
from ddmr_lti_controller.lower_bound import largest_linearised_spectral_radius
from ddmr_lti_controller.rollout import Problem, metrics
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.scenario_file import parse_ensemble
from ddmr_lti_controller.starts import principled_starts
from ddmr_lti_controller.synthesis import synthesize

CASES = {  # name: (scenario file, initial pose or None for the file's)
    "line": ("epuck_line.yaml", None),
    "circle": ("suite/circle.yaml", [-0.5, -0.5, 0.0]),
    "figure_eight": ("suite/figure_eight.yaml", [-0.5, 0.0, 0.7853981633974483]),
}
PERTURBATION = {"wheel_radius_scale": [0.95, 1.05], "wheel_base_scale": [0.9, 1.1],
                "odometry_noise": [0.01, float(np.radians(1.0))]}
TRAIN_MEMBERS, HELD_OUT, SEED = 64, 500, 7
#: (row, objective, alpha) of the ensemble syntheses
ENSEMBLES = (("ensemble K (mean)", "mean", 1.0), ("ensemble K", "cvar", 0.1))
CONTROLLERS = ("nominal K", "ensemble K (mean)", "ensemble K", "Kanayama tuned",
               "Kanayama textbook")
GOALS = {"mean_over_nominal": 1.2, "worst_over_nominal": 1.5}


def scenario_of(case):
    path, pose = CASES[case]
    sc = load_scenario(os.path.join(_common.SCENARIOS, path))
    changes = {"features": Features("tracking_error_kanayama"),
               "synthesis": {"initial_gain": None}}
    if pose is not None:
        changes["initial_pose"] = np.array(pose, float)
    return sc.with_changes(**changes)


def run_case(case):
    sc = scenario_of(case)
    spec = parse_ensemble(dict(PERTURBATION, members=TRAIN_MEMBERS, seed=SEED,
                               held_out=HELD_OUT))
    pb = Problem.from_scenario(sc)
    textbook = kan.textbook_gains_of(pb, standstill=True)
    tuned = kan.tune_kanayama(pb, textbook=textbook).gains
    starts = principled_starts(sc, textbook=textbook, tuned=tuned)
    t0 = time.perf_counter()
    nominal = synthesize(sc, starts=starts)
    t_nominal = time.perf_counter() - t0
    synthesised = [("nominal K", nominal.K, t_nominal)]
    training = {}
    for name, objective, alpha in ENSEMBLES:
        t0 = time.perf_counter()
        robust = synthesize(sc.with_changes(synthesis={"ensemble": replace(
            spec, objective=objective, alpha=alpha)}), starts=starts)
        synthesised.append((name, robust.K, time.perf_counter() - t0))
        training[name] = robust.ensemble
    held = draw_members(spec, pb, HELD_OUT, stream=1)
    rows = {}
    for name, K, wall in synthesised:
        ev = evaluate_members(pb, K, held)
        rows[name] = dict(distribution(ev["J"], ev["final_position_error"]),
                          nominal_J=metrics(pb, K)["J"],
                          spectral_radius=largest_linearised_spectral_radius(pb, K),
                          synthesis_s=wall, K=np.asarray(K).tolist(), J_members=ev["J"].tolist())
    pk = kan.kanayama_problem(pb)  # Kanayama's law: its features, the twist feed-forward
    for name, gains in (("Kanayama tuned", tuned), ("Kanayama textbook", textbook)):
        K = kan.kanayama_gain_matrix(gains, pb.robot)
        ev = evaluate_members(pk, K, held)
        rows[name] = dict(distribution(ev["J"], ev["final_position_error"]),
                          nominal_J=metrics(pk, K)["J"],
                          spectral_radius=largest_linearised_spectral_radius(pk, K),
                          gains=np.asarray(gains).tolist(), J_members=ev["J"].tolist())
    for r in rows.values():
        r["mean_over_nominal"] = r["mean_J"] / r["nominal_J"]
        r["worst_over_nominal"] = r["worst_J"] / r["nominal_J"]
    for name, _, _ in ENSEMBLES:
        rows[name]["nominal_cost_of_robustness"] = (rows[name]["nominal_J"]
                                                    / rows["nominal K"]["nominal_J"])
        rows[name]["training"] = training[name]
    return {"scenario": CASES[case][0], "initial_pose": list(map(float, sc.initial_pose)),
            "N": sc.n_steps, "control_period": sc.control_period, "controllers": rows}


def goals(results):
    out = []
    for case, res in results.items():
        r = res["controllers"]["ensemble K"]
        out += [
            {"case": case, "goal": "mean J <= 1.2 x nominal J", "value": r["mean_over_nominal"],
             "met": r["mean_over_nominal"] <= GOALS["mean_over_nominal"]},
            {"case": case, "goal": "worst J <= 1.5 x nominal J", "value": r["worst_over_nominal"],
             "met": r["worst_over_nominal"] <= GOALS["worst_over_nominal"]},
            {"case": case, "goal": "no divergence", "value": r["divergences"],
             "met": r["divergences"] == 0},
            {"case": case, "goal": "spectral radius < 1", "value": r["spectral_radius"],
             "met": r["spectral_radius"] < 1.0},
        ]
    return out


def markdown(results, checks):
    L = ["| case | controller | nominal J | mean J | p95 J | worst J | mean / nominal | "
         "worst / nominal | diverged | spectral radius |", "|---" * 10 + "|"]
    for case, res in results.items():
        for name in CONTROLLERS:
            r = res["controllers"][name]
            L.append(f"| {case} | {name} | {r['nominal_J']:.4g} | {r['mean_J']:.4g} | "
                     f"{r['p95_J']:.4g} | {r['worst_J']:.4g} | {r['mean_over_nominal']:.2f} | "
                     f"{r['worst_over_nominal']:.2f} | {r['divergences']} / {r['members']} | "
                     f"{r['spectral_radius']:.3f} |")
    price = "; ".join(
        f"{case} " + ", ".join(
            f"{res['controllers'][n]['nominal_cost_of_robustness']:.3f} ({n})"
            for n, _, _ in ENSEMBLES) for case, res in results.items())
    L += ["", f"Nominal J of an ensemble K over that of the nominal K (the price of robustness): "
          f"{price}.", "", "| case | goal (ensemble K) | value | met |", "|---|---|---|---|"]
    for g in checks:
        v = g["value"]
        L.append(f"| {g['case']} | {g['goal']} | {v:.3f} | {'yes' if g['met'] else 'no'} |"
                 if isinstance(v, float) else
                 f"| {g['case']} | {g['goal']} | {v} | {'yes' if g['met'] else 'no'} |")
    return "\n".join(L) + "\n"


def plot(results, filename):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(results), figsize=(5.0 * len(results), 4.2))
    for ax, (case, res) in zip(np.atleast_1d(axes), results.items()):
        data = [np.asarray(res["controllers"][c]["J_members"]) for c in CONTROLLERS]
        ax.boxplot(data, whis=(0, 100))
        ax.set_xticks(range(1, len(CONTROLLERS) + 1))
        ax.set_xticklabels([c.replace(" ", "\n", 1) for c in CONTROLLERS], fontsize=8)
        for i, c in enumerate(CONTROLLERS, start=1):
            ax.plot(i, res["controllers"][c]["nominal_J"], "r_", ms=18, mew=2)
        ax.set_yscale("log")
        ax.set_title(f"{case}: J on {HELD_OUT} held-out robots (red: nominal robot)", fontsize=9)
        ax.set_ylabel("J")
    fig.tight_layout()
    fig.savefig(filename, dpi=100)
    plt.close(fig)


def main():
    results = {}
    for case in CASES:
        t0 = time.perf_counter()
        results[case] = run_case(case)
        rows = results[case]["controllers"]
        for name in CONTROLLERS:
            r = rows[name]
            print(f"{case:>12} {name:>17}: nominal J {r['nominal_J']:9.4g}, "
                  f"mean {r['mean_J']:9.4g}, p95 {r['p95_J']:9.4g}, worst {r['worst_J']:9.4g} "
                  f"(x{r['mean_over_nominal']:.2f} / x{r['worst_over_nominal']:.2f}), diverged "
                  f"{r['divergences']}, rho {r['spectral_radius']:.3f}", flush=True)
        print(f"{case}: {time.perf_counter() - t0:.1f} s", flush=True)
    checks = goals(results)
    for g in checks:
        verdict = "met" if g["met"] else "NOT met"
        print(f"goal {g['case']}: {g['goal']}: {g['value']:.4g} -> {verdict}")
    _common.write_text("robust.md", markdown(results, checks))
    plot(results, os.path.join(_common.RESULTS, "robust.png"))
    out = {"machine": _common.machine(), "perturbation": PERTURBATION,
           "train_members": TRAIN_MEMBERS, "held_out": HELD_OUT, "seed": SEED,
           "results": results, "goals": checks}
    print("wrote", _common.write_json("robust.json", out))
    return out


if __name__ == "__main__":
    main()
