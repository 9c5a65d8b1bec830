"""
Robustness on robots the synthesis never saw: the default K against the nominal K.

On the suite's line, circle, figure-eight and sinusoid, each from its offset start, at
h = 0.4 s (the paper's) and h = 0.064 s (the e-puck2 driver's), these controllers are
judged side by side on the same held-out robots:

- ``default K``: ``u = sat(u_ff + K phi)`` on Kanayama's error features
  (``tracking_error_kanayama``, arc feed-forward), K synthesised as a scenario without
  ``synthesis.ensemble`` is: over :func:`ensemble.default_ensemble` (every plant effect at
  once, CVaR at alpha = 0.1) with the stability margin of 0.98;
- ``default K, compensated``: the same with ``latency_compensation = h / 2``;
- ``nominal K``: the same law, synthesised on the nominal robot (``ensemble: none``), the
  nominal-only optimum the price of robustness is measured against;
- ``Kanayama tuned``: Kanayama's law with gains tuned on the nominal J;
- ``LTV default`` and ``LTV tuned``: WPILib's ``LTVUnicycleController``,
  ``[v, omega] = [v_r, omega_r] + K_LQR(v_r) e`` with ``K_LQR`` from the DARE of the
  discretised unicycle error model at each reference speed (:mod:`ddmr_lti_controller.ltv`,
  a gain table every 0.01 m/s interpolated linearly), with WPILib's default weights
  (0.0625 m, 0.125 m, 2 rad; 1 m/s, 2 rad/s) and with weights tuned on the same nominal J,
  both saturated as the case (``clip``: each wheel at its limit);
- ``LTV default, scale``: the same with both wheels scaled by one factor when one is past
  its limit, as WPILib's ``DifferentialDriveWheelSpeeds.desaturate`` does.

Each class has :data:`HELD_OUT` robots drawn from seed :data:`HELD_OUT_SEED` (the
default ensemble trains on seed 0): mismatch + noise (wheel radii x[0.95, 1.05], wheel
base x[0.9, 1.1], odometry noise 1 cm / 1 deg), lag (T_m in [0.05, 0.15] s), slip
([0, 0.15] per step and wheel), quantisation (1000 counts per revolution), latency
([0, h]) and all together. A robot diverges when it ends more than 0.5 m off or its J is
not finite. The spectral radius is that of the nominal loop linearised along the
reference (:mod:`ddmr_lti_controller.stability`).

Writes bench/results/robust.json and robust.md. ``python -m bench.bench_robust
[--periods 0.4 0.064] [--cases line circle ...]``: a run of some cases replaces those in
robust.json and keeps the others (``--fresh``: none kept); ``--only "LTV tuned" ...`` reruns
just those rows.
"""
import argparse
import dataclasses
import json
import math
import os
import time

from bench import _common  # noqa: F401  (environment first)
import numpy as np

from ddmr_lti_controller import kanayama as kan
from ddmr_lti_controller import ltv
from ddmr_lti_controller import stability
from ddmr_lti_controller.ensemble import (EnsembleSpec, default_effects, default_ensemble,
                                          distribution, draw_members, evaluate_members)
from ddmr_lti_controller.features import Features
from ddmr_lti_controller.rollout import Problem, metrics
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.starts import principled_starts
from ddmr_lti_controller.synthesis import synthesize

CASES = {  # name: (suite scenario, its offset start)
    "line": ("suite/line.yaml", [-1.5, 0.0, 0.0]),
    "circle": ("suite/circle.yaml", [-0.5, -0.5, 0.0]),
    "figure_eight": ("suite/figure_eight.yaml", [-0.5, 0.0, 0.7853981633974483]),
    "sinusoid": ("suite/sinusoid.yaml", [-1.5, 0.0, 0.8977460693783675]),
}
PERIODS = (0.4, 0.064)
HELD_OUT, HELD_OUT_SEED = 500, 1
CLASSES = {
    "mismatch + noise": dict(wheel_radius_scale=(0.95, 1.05), wheel_base_scale=(0.9, 1.1),
                             odometry_noise=(0.01, float(np.radians(1.0)))),
    "lag": dict(motor_time_constant=(0.05, 0.15)),
    "slip": dict(wheel_slip=(0.0, 0.15)),
    "quantisation": dict(encoder_resolution=(1000, 1000)),
    "latency": "latency",  # [0, h]: per period
    "all together": "all",
}
CONTROLLERS = ("default K", "default K, compensated", "nominal K", "Kanayama tuned",
               "LTV default", "LTV default, scale", "LTV tuned")
#: The rows that need no synthesis.
PEERS = ("Kanayama tuned", "LTV default", "LTV default, scale", "LTV tuned")
#: The peers the default K must beat in every class: no divergence and a lower mean J.
PEER = ("LTV default", "LTV default, scale")
GOALS = {"mean_over_nominal": 1.2, "worst_over_nominal": 1.5, "price": 1.10}


def classes_record():
    """Return :data:`CLASSES` as robust.json records them (ranges as lists)."""
    return {k: (v if isinstance(v, str) else {a: list(b) if isinstance(b, tuple) else b
                                              for a, b in v.items()})
            for k, v in CLASSES.items()}


def whole_periods(duration, h):
    """Return ``duration`` rounded up to a whole number of periods ``h``."""
    return math.ceil(round(duration / h, 9)) * h


def scenario_of(case, h, ensemble, compensation=0.0):
    """Return the case at period ``h``: Kanayama error features, arc feed-forward, offset."""
    path, pose = CASES[case]
    sc = load_scenario(os.path.join(_common.SCENARIOS, path))
    spec = default_ensemble(h) if ensemble else None
    return sc.with_changes(
        features=Features("tracking_error_kanayama"), feedforward="arc", control_period=h,
        duration=whole_periods(sc.duration, h), initial_pose=np.array(pose, float),
        latency_compensation=compensation,
        synthesis={"initial_gain": None, "ensemble": spec,
                   "spectral_radius_max": stability.SPECTRAL_RADIUS_MAX if ensemble else None})


def class_spec(name, h):
    """Return the spec of the held-out robots of one class at period ``h``."""
    effects = CLASSES[name]
    if effects == "latency":
        effects = {"actuation_latency": (0.0, h)}
    elif effects == "all":
        effects = default_effects(h)
    return EnsembleSpec(members=1, seed=HELD_OUT_SEED, include_nominal=False, **effects)


def judge(pb, K, held):
    """Return the distribution of J over the held-out robots of each class, the nominal J."""
    nominal = metrics(pb, K)["J"]
    out = {"nominal_J": nominal, "classes": {}}
    for name, members in held.items():
        ev = evaluate_members(pb, K, members)
        d = distribution(ev["J"], ev["final_position_error"])
        d["mean_over_nominal"] = d["mean_J"] / nominal
        d["worst_over_nominal"] = d["worst_J"] / nominal
        out["classes"][name] = d
    return out


def run_case(case, h, only=None, previous=None):
    """
    Judge every controller of :data:`CONTROLLERS` on one case at period ``h``.

    ``only`` (names of :data:`CONTROLLERS`) reruns just those rows and takes the others
    from ``previous`` (the case's rows of an earlier run on the same held-out robots).
    """
    nominal_sc = scenario_of(case, h, ensemble=False)
    pb = Problem.from_scenario(nominal_sc)
    held = {name: draw_members(class_spec(name, h), pb, HELD_OUT, stream=1)
            for name in CLASSES}
    wanted = set(only) if only else set(CONTROLLERS)
    rows = {}
    if only:
        rows = {name: r for name, r in previous["controllers"].items() if name not in wanted}
        missing = [name for name in CONTROLLERS if name not in rows and name not in wanted]
        if missing:
            raise SystemExit(f"--only: {case} h={h} in robust.json has no rows {missing}; "
                             "rerun the case whole")
    syntheses = [(name, sc) for name, sc in (
        ("nominal K", nominal_sc), ("default K", scenario_of(case, h, True)),
        ("default K, compensated", scenario_of(case, h, True, 0.5 * h))) if name in wanted]
    if syntheses or "Kanayama tuned" in wanted:
        textbook = kan.textbook_gains_of(pb, standstill=True)
        tuned = kan.tune_kanayama(pb, textbook=textbook).gains
    if syntheses:
        starts = principled_starts(nominal_sc, textbook=textbook, tuned=tuned)
    for name, sc in syntheses:
        t0 = time.perf_counter()
        res = synthesize(sc, starts=starts)
        wall = time.perf_counter() - t0
        pbc = Problem.from_scenario(sc)
        rows[name] = dict(judge(pbc, res.K, held), synthesis_s=wall,
                          spectral_radius=stability.largest_spectral_radius(pbc, res.K),
                          K=np.asarray(res.K).tolist(), message=res.message)
        print(f"  {case} h={h}: {name} synthesised in {wall:.1f} s", flush=True)
    if "Kanayama tuned" in wanted:
        pk = kan.kanayama_problem(pb)
        K = kan.kanayama_gain_matrix(tuned, pb.robot)
        rows["Kanayama tuned"] = dict(judge(pk, K, held),
                                      spectral_radius=stability.largest_spectral_radius(pk, K),
                                      gains=np.asarray(tuned).tolist())
    pl = ltv.ltv_problem(pb)
    laws = [("LTV default", ltv.DEFAULT_Q, ltv.DEFAULT_R, pl.saturation),
            ("LTV default, scale", ltv.DEFAULT_Q, ltv.DEFAULT_R, "scale")]
    tuning = ltv.tune_ltv(pb) if "LTV tuned" in wanted else None
    if tuning is not None:
        laws.append(("LTV tuned", tuning.q, tuning.r, pl.saturation))
    for name, q, r, saturation in laws:
        if name not in wanted:
            continue
        K = ltv.ltv_gain_matrix(h, pb.robot, q, r)
        ps = dataclasses.replace(pl, saturation=saturation)
        rows[name] = dict(judge(ps, K, held), saturation=saturation,
                          spectral_radius=stability.largest_spectral_radius(ps, K),
                          q=np.asarray(q, float).tolist(), r=np.asarray(r, float).tolist(),
                          table_error=ltv.interpolation_error(h, pb.reference_rows[:-1, 3], q, r))
    if tuning is not None:
        rows["LTV tuned"].update(tuning_s=tuning.seconds, tuning_evaluations=tuning.evaluations)
    for name in ("default K", "default K, compensated"):
        rows[name]["price"] = rows[name]["nominal_J"] / rows["nominal K"]["nominal_J"]
    return {"scenario": CASES[case][0], "initial_pose": CASES[case][1], "control_period": h,
            "N": pb.n_steps, "controllers": rows}


def goals(results):
    out = []
    for key, res in results.items():
        for name in ("default K", "default K, compensated"):
            r = res["controllers"][name]
            for cls, d in r["classes"].items():
                out.append({"case": key, "controller": name, "class": cls,
                            "divergences": d["divergences"],
                            "mean_over_nominal": d["mean_over_nominal"],
                            "worst_over_nominal": d["worst_over_nominal"],
                            "met": bool(d["divergences"] == 0
                                        and d["mean_over_nominal"] <= GOALS["mean_over_nominal"]
                                        and d["worst_over_nominal"]
                                        <= GOALS["worst_over_nominal"])})
            out.append({"case": key, "controller": name, "class": "price",
                        "price": r["price"], "met": bool(r["price"] <= GOALS["price"])})
            for peer_name in PEER:
                peer = res["controllers"].get(peer_name)
                for cls, d in (r["classes"].items() if peer else ()):
                    p = peer["classes"][cls]
                    out.append({"case": key, "controller": name,
                                "class": f"{cls} against {peer_name}",
                                "divergences": d["divergences"],
                                "peer_divergences": p["divergences"],
                                "mean_J": d["mean_J"], "peer_mean_J": p["mean_J"],
                                "met": bool(d["divergences"] == 0
                                            and d["mean_J"] < p["mean_J"])})
    return out


def markdown(results, checks):
    L = ["| case | h [s] | controller | nominal J | spectral radius | "
         + " | ".join(f"{c}: mean / nominal, worst / nominal, diverged" for c in CLASSES)
         + " |", "|---" * (5 + len(CLASSES)) + "|"]
    for res in results.values():
        for name in CONTROLLERS:
            if name not in res["controllers"]:
                continue
            r = res["controllers"][name]
            cells = [f"{d['mean_over_nominal']:.2f}, {d['worst_over_nominal']:.2f}, "
                     f"{d['divergences']}" for d in r["classes"].values()]
            L.append(f"| {res['case']} | {res['control_period']} | {name} | "
                     f"{r['nominal_J']:.4g} | {r['spectral_radius']:.3f} | "
                     + " | ".join(cells) + " |")
    met = sum(g["met"] for g in checks)
    L += ["", f"Goals of the default K (0 divergences, mean <= {GOALS['mean_over_nominal']} x and "
          f"worst <= {GOALS['worst_over_nominal']} x its own nominal J per class; nominal J <= "
          f"{GOALS['price']} x the nominal K's; no divergence and a lower mean J than "
          f"{' and '.join(PEER)} in every class): {met} of {len(checks)} met.", "",
          "| case | controller | price of robustness (nominal J / nominal K's) |",
          "|---|---|---|"]
    for g in checks:
        if g["class"] == "price":
            L.append(f"| {g['case']} | {g['controller']} | {g['price']:.3f} |")
    for peer in PEER:
        L += ["", f"Against {peer}: mean J of the default K / mean J of {peer}, per class "
              "(below 1: the default K is ahead; missed: a divergence or not ahead).", "",
              "| case | controller | " + " | ".join(CLASSES) + " |",
              "|---" * (2 + len(CLASSES)) + "|"]
        by = {}
        for g in checks:
            if g["class"].endswith(f" against {peer}"):
                by.setdefault((g["case"], g["controller"]), []).append(
                    f"{g['mean_J'] / g['peer_mean_J']:.3f}" + ("" if g["met"] else " (missed)"))
        for (case, name), cells in by.items():
            L.append(f"| {case} | {name} | " + " | ".join(cells) + " |")
    L += ["", "Nominal J of each controller / the nominal K's (the nominal-only optimum):", "",
          "| case | " + " | ".join(CONTROLLERS) + " |", "|---" * (1 + len(CONTROLLERS)) + "|"]
    for key, res in results.items():
        c = res["controllers"]
        L.append(f"| {key} | " + " | ".join(
            f"{c[n]['nominal_J'] / c['nominal K']['nominal_J']:.3f}" if n in c else "-"
            for n in CONTROLLERS) + " |")
    return "\n".join(L) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--periods", type=float, nargs="+", default=list(PERIODS))
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--fresh", action="store_true", help="keep no case of robust.json")
    ap.add_argument("--only", nargs="+", choices=CONTROLLERS,
                    help="rerun only these rows of the cases in robust.json")
    args = ap.parse_args(argv)
    if args.only and args.fresh:
        ap.error("--only reruns rows of robust.json: not with --fresh")
    results = {}
    previous = os.path.join(_common.RESULTS, "robust.json")
    if not args.fresh and os.path.exists(previous):
        with open(previous, encoding="utf-8") as fh:
            kept = json.load(fh)
        same = (kept.get("held_out") == HELD_OUT and kept.get("held_out_seed") == HELD_OUT_SEED
                and kept.get("classes") == classes_record())
        if not same:  # other held-out robots: nothing of it can stand beside this run's
            print("robust.json judged other held-out robots: none of its cases kept")
            if args.only:
                ap.error("--only needs a robust.json of the same held-out robots")
        results = kept["results"] if same else {}
    for h in args.periods:
        for case in args.cases:
            t0 = time.perf_counter()
            key = f"{case} h={h}"
            if args.only and key not in results:
                print(f"{key}: not in robust.json, skipped (--only)", flush=True)
                continue
            results[key] = dict(run_case(case, h, args.only, results.get(key)), case=case)
            for name in CONTROLLERS:
                r = results[key]["controllers"][name]
                worst = max(d["worst_over_nominal"] for d in r["classes"].values())
                div = sum(d["divergences"] for d in r["classes"].values())
                print(f"{key:>22} {name:>24}: nominal J {r['nominal_J']:9.4g}, rho "
                      f"{r['spectral_radius']:.3f}, worst/nominal {worst:9.3g}, diverged {div}",
                      flush=True)
            print(f"{key}: {time.perf_counter() - t0:.1f} s", flush=True)
            checks = goals(results)
            _common.write_text("robust.md", markdown(results, checks))
            _common.write_json("robust.json", {
                "machine": _common.machine(), "held_out": HELD_OUT,
                "held_out_seed": HELD_OUT_SEED, "classes": classes_record(),
                "results": results, "goals": checks})
    for g in goals(results):
        if not g["met"]:
            print("goal NOT met:", g)
    return results


if __name__ == "__main__":
    main()
