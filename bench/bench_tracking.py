"""
Tracking benchmark: every suite trajectory x initial pose x controller, against the optimum J*.

For each case of ``config/scenarios/suite/suite.yaml`` (trajectory x initial pose), at two
control periods (0.4 s, the paper's, and 0.064 s, the e-puck2 ROS 2 driver's; durations
rounded up to whole periods), and each controller

- ``lti_pose``            u = sat(K q), K 2x3, ``lbfgs`` with the scenario's defaults,
- ``lti_affine``          u = sat(K [q, 1]), K 2x4,
- ``lti_partial_xy``      u = sat(K [x, y]), K 2x2 (heading not observed),
- ``lti_error``           u = sat(u_ff + K [e_x, e_y, e_theta]), arc feed-forward,
- ``lti_error_kanayama``  u = sat(u_ff + K phi) on Kanayama's features, arc feed-forward
                          (its starts include the tuned Kanayama law as a K),
- ``kanayama``            Kanayama's law with gains tuned on the same J,
- ``kanayama_textbook``   Kanayama's law with the textbook gains (zeta 0.7, a 1 rad/s),

it reports J, E, the final position error, the peak wheel speed and the synthesis (tuning)
wall time, and the case's J*: the open-loop optimum over all wheel-speed sequences within the
limits (:func:`lower_bound.chunked_lower_bound`), warm-started from the inputs of the case's
best controller, so J* <= every J. Odometry noise (the suite's ``noise`` block: sigma and
seeded realisations) is applied on every trajectory's offset case, at both periods, to every
controller's noise-free gains, and to ``default K``: ``lti_error_kanayama`` synthesised as a
scenario without ``synthesis.ensemble`` is (the default ensemble, CVaR, the margin 0.98), the
K the package hands out by default.

Writes bench/results/tracking.json, tracking.md and tracking_<trajectory>.png (h = 0.4 s).
``python -m bench.bench_tracking [--periods 0.4 0.064] [--default-k-only]``
(``--default-k-only``: the default K's noise rows again, the rest of tracking.json kept).
"""
import argparse
import json
import math
import os
import time

from bench import _common  # noqa: F401  (environment first)
import numpy as np
import yaml

from ddmr_lti_controller import kanayama as kan
from ddmr_lti_controller import lower_bound as lb
from ddmr_lti_controller import stability
from ddmr_lti_controller.ensemble import default_ensemble
from ddmr_lti_controller.features import Features
from ddmr_lti_controller.rollout import (Problem, final_position_error, position_error_integral,
                                         simulate)
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.starts import principled_starts
from ddmr_lti_controller.synthesis import default_starts, synthesize

SUITE = os.path.join(_common.SCENARIOS, "suite", "suite.yaml")
XYZ = ("x", "y", "theta")
#: (name, features, observed): the constant-gain laws, each synthesised by lbfgs on J
LTI = (("lti_pose", "pose", XYZ), ("lti_affine", "pose_affine", XYZ),
       ("lti_partial_xy", "pose", ("x", "y")), ("lti_error", "tracking_error", XYZ),
       ("lti_error_kanayama", "tracking_error_kanayama", XYZ))
CONTROLLERS = [name for name, _, _ in LTI] + ["kanayama", "kanayama_textbook"]
#: The robust default K, in the odometry-noise rows only (the offset cases).
DEFAULT_K = "default K"
PERIODS = (0.4, 0.064)
POSE_ORDER = ("offset", "on_track", "heading_90")
# J*: L-BFGS-B in chunks of `chunk_iterations`, each restarted from the previous optimum (one
# long run stalls early: line/offset 38.3 after 237 iterations, 31.2 after restarts); 2 to
# `max_chunks` chunks, stop when a chunk gains less than `rel_stop` (relative).
JSTAR = {"chunk_iterations": 2500, "max_chunks": 6, "rel_stop": 1e-3}
JSTAR_ZERO = 1e-6  # J* below this is "zero": J/J* is not reported
KANAYAMA_TUNING = {"n_starts": 8, "seed": 0, "max_iterations": 200}
ZETA, A = 0.7, 1.0  # textbook Kanayama gains (point: v_r = 0, only k_x = 2 zeta a acts)
#: Goals of the benchmark (docs/benchmarks.md)
GOAL_RATIO = 1.10      # lti_error_kanayama J / J* on every offset and heading_90 case
GOAL_NOISE_RISE = 0.20  # mean J under odometry noise at most 20 % above the noise-free J


# --------------------------------------------------------------------------- suite

def whole_periods(duration: float, h: float) -> float:
    """Return ``duration`` rounded up to a whole number of periods ``h``."""
    n = math.ceil(round(duration / h, 9))
    return n * h


def load_suite(path=None):
    """Return ``{trajectory: (scenario, {pose_name: pose})}`` and the noise block."""
    path = path or SUITE
    with open(path, encoding="utf-8") as fh:
        doc = yaml.safe_load(fh)
    base = os.path.dirname(path)
    cases = {}
    for name, spec in doc["cases"].items():
        sc = load_scenario(os.path.join(base, spec["scenario"]))
        cases[name] = (sc, {k: np.asarray(v, float) for k, v in spec["initial_poses"].items()})
    return cases, dict(doc["noise"])


def at_period(sc, h: float):
    """Return the scenario at control period ``h`` (duration rounded up to whole periods)."""
    return sc.with_changes(control_period=h, duration=whole_periods(sc.duration, h))


# --------------------------------------------------------------------------- evaluation

def summarise(problem, ro):
    """Return per-rollout J, E, final position error, peak |u| (arrays of shape (B,))."""
    final = final_position_error(problem, ro.states)
    return {"J": ro.J, "E": position_error_integral(problem, ro.states),
            "final_position_error": final,
            "max_wheel_speed": np.max(np.abs(ro.inputs), axis=(1, 2))}


def first(m):
    return {k: float(v[0]) for k, v in m.items()}


def run_controllers(sc):
    """Synthesise / tune every controller on scenario ``sc`` (initial pose included)."""
    out = {}
    pb = Problem.from_scenario(sc)
    pk = kan.kanayama_problem(pb)  # Kanayama's law: its features, the twist feed-forward
    textbook = kan.textbook_gains_of(pb, ZETA, A, standstill=True)
    tune = kan.tune_kanayama(pb, textbook=textbook, **KANAYAMA_TUNING)
    for name, gains, extra in (
            ("kanayama", tune.gains, {"synthesis_s": tune.wall_s, "rollouts": tune.rollouts,
                                      "iterations": tune.iterations}),
            ("kanayama_textbook", textbook, {"synthesis_s": 0.0, "rollouts": 0, "iterations": 0})):
        K = kan.kanayama_gain_matrix(gains, pb.robot)
        ro = simulate(pk, K)
        out[name] = dict(first(summarise(pk, ro)), **extra, gains=np.asarray(gains).tolist(),
                         gain_names=list(kan.GAIN_NAMES), problem=pk, law=K,
                         rollout=lambda noise, R, K=K, p=pk: simulate(
                             p, np.repeat(K[None], R, axis=0), measurement_noise=noise),
                         states=ro.states[0], inputs=ro.inputs[0])
    for name, kind, observed in LTI:
        s = sc.with_changes(features=Features(kind, observed), synthesis={"initial_gain": None})
        t0 = time.perf_counter()
        starts = principled_starts(s, textbook=textbook, tuned=tune.gains)
        res = synthesize(s, starts=starts)
        pb_s = res.problem
        ro = simulate(pb_s, res.K)
        K = np.asarray(res.K)
        out[name] = dict(first(summarise(pb_s, ro)), synthesis_s=time.perf_counter() - t0,
                         rollouts=res.rollouts, iterations=res.iterations,
                         converged=res.converged, gains=K.tolist(), features=kind,
                         observed=list(observed), feedforward=s.feedforward_mode,
                         problem=pb_s, law=K,
                         rollout=lambda noise, R, K=K, p=pb_s: simulate(
                             p, np.repeat(K[None], R, axis=0), measurement_noise=noise),
                         states=ro.states[0], inputs=ro.inputs[0],
                         start_costs=dict(zip(["initial_gain"] + [lbl for lbl, _ in starts],
                                              res.start_initial_costs)))
    # The tuning's J came from a batched rollout (the tuned and the textbook gains); the
    # kernel's rollouts do not depend on the batch, so it is this run's J of the gains
    # alone: recorded both, a check (the table reports the rollout alone).
    out["kanayama"]["J_tuning"] = tune.J
    out["kanayama"]["roundoff_rel"] = abs(out["kanayama"]["J"] - tune.J) / max(1.0, tune.J)
    return out


def default_controller(sc, ctrl):
    """Synthesise the default K (default ensemble, margin) on Kanayama's features for ``sc``."""
    h = sc.control_period
    s = sc.with_changes(features=Features("tracking_error_kanayama"), feedforward="arc",
                        synthesis={"initial_gain": None, "ensemble": default_ensemble(h),
                                   "spectral_radius_max": stability.SPECTRAL_RADIUS_MAX})
    t0 = time.perf_counter()
    starts = principled_starts(s, textbook=ctrl["kanayama_textbook"]["gains"],
                               tuned=ctrl["kanayama"]["gains"])
    res = synthesize(s, starts=starts)
    pb = Problem.from_scenario(s)
    K = np.asarray(res.K)
    ro = simulate(pb, K)
    return dict(first(summarise(pb, ro)), synthesis_s=time.perf_counter() - t0, problem=pb,
                law=K, rollout=lambda noise, R, K=K, p=pb: simulate(
                    p, np.repeat(K[None], R, axis=0), measurement_noise=noise))


def ratio(J, J_star):
    return None if J_star < JSTAR_ZERO else J / J_star


def best_label(ctrl):
    """Return the lowest-J controller, or the tied ones ('a = b'), or 'all' when every J ~ 0."""
    Jmin = min(ctrl[c]["J"] for c in CONTROLLERS)
    tied = [c for c in CONTROLLERS if ctrl[c]["J"] - Jmin <= max(JSTAR_ZERO, 1e-9 * Jmin)]
    return "all (tie)" if len(tied) == len(CONTROLLERS) else " = ".join(tied)


def noise_rows(case, ctrl, noise, h, names=None):
    """Noise-free gains with odometry noise; the same realisations for every controller."""
    sp, sth = noise["odom_noise"]
    R, seed = int(noise["realisations"]), int(noise["seed"])
    names = CONTROLLERS + [DEFAULT_K] if names is None else names
    pb = ctrl[names[0]]["problem"]  # every controller's problem has the same steps
    n = np.random.default_rng(seed).standard_normal((R, pb.n_steps, 3)) * np.array([sp, sp, sth])
    rows = []
    for name in names:
        c = ctrl[name]
        m = summarise(c["problem"], c["rollout"](n, R))
        rows.append({
            "case": case, "period": h, "controller": name,
            "J": float(np.mean(m["J"])), "J_std": float(np.std(m["J"], ddof=1)),
            "noise_free_J": c["J"], "J_rise": float(np.mean(m["J"])) / c["J"] - 1.0,
            "final_position_error": float(np.mean(m["final_position_error"])),
            "final_position_error_std": float(np.std(m["final_position_error"], ddof=1)),
            "noise_free_final_position_error": c["final_position_error"],
            "E": float(np.mean(m["E"])), "max_wheel_speed": float(np.max(m["max_wheel_speed"])),
            "linearised_spectral_radius": lb.linearised_spectral_radius(c["problem"], c["law"]),
            "odom_noise_sigma": [sp, sp, sth], "realisations": R, "seed": seed})
    return rows


# --------------------------------------------------------------------------- output

def fmt(x, nd=3):
    if x is None:
        return "n/a"
    if x == 0:
        return "0"
    if abs(x) >= 1e5 or abs(x) < 10 ** -nd:
        return f"{x:.2e}"
    return f"{x:.{nd}f}"


def fmt_r(r):
    return "n/a" if r is None else (f"{r:.2f}" if r < 1e3 else f"{r:.1e}")


def plot_trajectory(traj, cases, filename):
    """1 x 3 grid (initial poses) of x-y paths: reference, J* optimum, every controller."""
    from ddmr_lti_controller.plotting import _pyplot
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(cases), figsize=(5.4 * len(cases), 5.8))
    axes = np.atleast_1d(axes)
    styles = ["--", "-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1)), (0, (1, 1)), (0, (4, 2, 1, 2))]
    for ax, (pose_name, case) in zip(axes, cases.items()):
        ref = case["reference"]
        ax.plot(ref[:, 0], ref[:, 1], "k-", lw=2.2, label="desired")
        ax.plot(case["jstar_states"][:, 0], case["jstar_states"][:, 1], "-", color="0.6", lw=3,
                alpha=0.6, label="J* optimum (open loop)")
        lines = [f"J* {case['J_star']:.3g}"]
        for i, name in enumerate(CONTROLLERS):
            p = case["controllers"][name]["states"]
            ax.plot(p[:, 0], p[:, 1], linestyle=styles[i % len(styles)], lw=1.5, color=f"C{i}",
                    label=name)
            lines.append(f"{name} {case['controllers'][name]['J']:.3g}")
        q0 = case["initial_pose"]
        ax.plot(q0[0], q0[1], "ko", ms=5)
        ax.arrow(q0[0], q0[1], 0.08 * np.cos(q0[2]), 0.08 * np.sin(q0[2]), head_width=0.025,
                 color="k")
        # view: the reference, the start and the optimum, 0.3 m margin; paths leaving it are cut
        pts = np.vstack([ref[:, :2], case["jstar_states"][:, :2], q0[None, :2]])
        lo, hi = pts.min(axis=0) - 0.3, pts.max(axis=0) + 0.3
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(f"{traj} / {pose_name} (h = 0.4 s)", fontsize=10)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(alpha=0.3)
        ax.text(0.02, 0.98, "J:\n" + "\n".join(lines), transform=ax.transAxes, va="top",
                ha="left", fontsize=6.5, family="monospace",
                bbox={"facecolor": "white", "alpha": 0.75, "lw": 0})
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=5, fontsize=8)
    fig.suptitle(f"{traj}: x-y paths (view: 0.3 m around the reference and the optimum; "
                 "paths leaving it are cut)", fontsize=10)
    fig.tight_layout(rect=(0, 0.09, 1, 1))
    fig.savefig(filename, dpi=100)
    plt.close(fig)


def goals(summary, noise):
    """Return the goal checks: one dict per (goal, case) with the number and the verdict."""
    out = []
    for s in summary:
        Jek, Jk = s["J"]["lti_error_kanayama"], s["J"]["kanayama"]
        out.append({"goal": "lti_error_kanayama <= tuned kanayama", "case": s["case"],
                    "period": s["period"], "value": Jek / Jk if Jk > 0 else 1.0,
                    "met": Jek <= Jk * (1 + 1e-12) + 1e-15})
        if s["pose"] in ("offset", "heading_90"):
            r = s["ratios"]["lti_error_kanayama"]
            out.append({"goal": f"lti_error_kanayama <= {GOAL_RATIO} J*", "case": s["case"],
                        "period": s["period"], "value": r,
                        "met": r is not None and r <= GOAL_RATIO})
    for r in noise:
        if r["controller"] in ("lti_error_kanayama", DEFAULT_K):
            out.append({"goal": f"noise, {r['controller']}: mean J <= "
                                f"{1 + GOAL_NOISE_RISE:.2f} noise-free J",
                        "case": r["case"], "period": r["period"], "value": 1.0 + r["J_rise"],
                        "met": r["J_rise"] <= GOAL_NOISE_RISE})
    return out


def markdown(rows, summary, noise, checks, meta):
    L = ["# Tracking benchmark", "",
         f"`bench/bench_tracking.py` on {meta['machine']}, total {meta['total_s']:.0f} s.", "",
         "- J: the scenario's cost (discrete (12)); E = int |p - p^d| dt [m s]; final error "
         "|p_N - p^d_N| [m]; max abs(u) [rad/s] (limit 7); synthesis [s]: wall time of the "
         "synthesis or tuning (the LTI rows include their principled starts).",
         "- J*: the optimum of the same J over every wheel-speed sequence with |u| <= u_max, "
         "warm-started from the inputs of the case's best controller and restarted in chunks of "
         f"{JSTAR['chunk_iterations']} L-BFGS-B iterations (2 to {JSTAR['max_chunks']}, stop at a "
         f"relative gain < {JSTAR['rel_stop']:g}): J* <= every J of its case (J/J* >= 1). It is a "
         "local optimum; the true bound may be lower, never higher.",
         f"- J/J* is not given when J* < {JSTAR_ZERO:g} (exact tracking is possible). In the "
         "heading_90 cases at h = 0.4 s, J* ~ 14.8 is almost all the first-sample term "
         "w_0 Q_theta (pi/2)^2 / 2 = 14.80 that no controller can avoid.",
         f"- LTI gains: `lbfgs`, scenario defaults ({default_starts()} starts, 300 iterations); "
         "the error maps' "
         "starts include Kanayama's textbook and tuned laws as gains of the map "
         "(`starts.principled_starts`). Kanayama: `tune_kanayama` "
         f"({KANAYAMA_TUNING['n_starts']} starts, same J); textbook: zeta = {ZETA}, a = {A} "
         "rad/s (raised to 1.25 max|omega_r|; point: v_r = 0, only k_x acts).", ""]
    for h in meta["periods"]:
        L += [f"## Summary at h = {h:g} s (J/J*; J itself where J* ~ 0)", "",
              "| case | best | " + " | ".join(CONTROLLERS) + " | J* |",
              "|---|---|" + "---|" * len(CONTROLLERS) + "---|"]
        for s in (s for s in summary if s["period"] == h):
            cells = [fmt_r(s["ratios"][c]) if s["ratios"][c] is not None
                     else f"J = {fmt(s['J'][c])}" for c in CONTROLLERS]
            L.append(f"| {s['case']} | {s['best']} | " + " | ".join(cells)
                     + f" | {fmt(s['J_star'], 4)} |")
        L.append("")
    L += ["## Goals", "",
          "| goal | h [s] | cases met | worst case | worst value |", "|---|---|---|---|---|"]
    for goal in dict.fromkeys(c["goal"] for c in checks):
        for h in meta["periods"]:
            cs = [c for c in checks if c["goal"] == goal and c["period"] == h]
            if not cs:
                continue
            worst = max(cs, key=lambda c: -np.inf if c["value"] is None else c["value"])
            L.append(f"| {goal} | {h:g} | {sum(c['met'] for c in cs)} of {len(cs)} | "
                     f"{worst['case']} | {fmt(worst['value'])} |")
    missed = [c for c in checks if not c["met"]]
    L += ["", "Missed: " + ("none" if not missed else "; ".join(
        f"{c['goal']} on {c['case']} at h = {c['period']:g} s ({fmt(c['value'])})"
        for c in missed)) + ".", ""]
    L += ["## Odometry noise", "",
          "Offset case of every trajectory, gains synthesised noise-free; "
          "the law sees q_k + n_k, "
          f"n_k ~ N(0, diag({noise[0]['odom_noise_sigma'][0]:g} m, "
          f"{noise[0]['odom_noise_sigma'][1]:g} m, "
          f"{np.degrees(noise[0]['odom_noise_sigma'][2]):g} deg)^2) i.i.d. per step, "
          f"{noise[0]['realisations']} realisations (seed {noise[0]['seed']}), the same for every "
          "controller. Mean J / noise-free J; in brackets the spectral radius of the sampled loop "
          "linearised on the reference at step 10 (> 1: locally unstable).", "",
          "| case | h [s] | " + " | ".join(CONTROLLERS + [DEFAULT_K]) + " |",
          "|---|---|" + "---|" * (len(CONTROLLERS) + 1)]
    for case, h in dict.fromkeys((r["case"], r["period"]) for r in noise):
        by = {r["controller"]: r for r in noise if r["case"] == case and r["period"] == h}
        L.append(f"| {case} | {h:g} | " + " | ".join(
            f"{1 + by[c]['J_rise']:.2f} ({by[c]['linearised_spectral_radius']:.2f})"
            for c in CONTROLLERS + [DEFAULT_K]) + " |")
    sensitive = [r for r in rows if r["controller"] == "kanayama"
                 and r.get("roundoff_rel", 0.0) > 1e-9]
    L += ["", "## Round-off sensitivity of tuned Kanayama", "",
          "The tuning evaluates J in a batch; the kernel's rollouts do not depend on the "
          "batch, so it is the J of the rollout of the gains alone (any relative difference "
          "> 1e-9 is listed below). The tables use the rollout alone.", ""]
    L += ([f"- {r['case']} at h = {r['period']:g} s: {r['roundoff_rel']:.1e} "
           f"(J {fmt(r['J'])} alone, {fmt(r['J_tuning'])} in the tuning's batch)"
           for r in sensitive] or ["- none"])
    L += ["", "## Feed-forward fit", "",
          "Relative least-squares residual of u_ref(t_k) ~ K phi(q_ref(t_k)) over the whole "
          "reference (0: a constant K reproduces the reference's own wheel speeds), "
          "h = 0.4 s.", "",
          "| trajectory | " + " | ".join(n for n, _, _ in LTI) + " |", "|---|" + "---|" * len(LTI)]
    seen = set()
    for s in summary:
        if s["trajectory"] not in seen and s["period"] == meta["periods"][0]:
            seen.add(s["trajectory"])
            L.append(f"| {s['trajectory']} | "
                     + " | ".join(f"{s['ff'][n]:.3f}" for n, _, _ in LTI) + " |")
    L += ["", "## All cases", "",
          "| case | h [s] | controller | J | J* | J/J* | E [m s] | final error [m] | "
          "max abs(u) [rad/s] | synthesis [s] |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r['case']} | {r['period']:g} | {r['controller']} | {fmt(r['J'])} | "
                 f"{fmt(r['J_star'], 4)} | {fmt_r(r['J_over_J_star'])} | {fmt(r['E'])} | "
                 f"{fmt(r['final_position_error'], 4)} | {r['max_wheel_speed']:.2f} | "
                 f"{r['synthesis_s']:.2f} |")
    L += ["", "J* per case: chunks, the relative decrease of the last one, wall time.", "",
          "| case | h [s] | J* | warm start | iterations | J* after each chunk | last decrease | "
          "wall [s] |", "|---|---|---|---|---|---|---|---|"]
    for s in summary:
        L.append(f"| {s['case']} | {s['period']:g} | {fmt(s['J_star'], 4)} | {s['warm_start']} | "
                 f"{s['jstar_iterations']} | " + ", ".join(fmt(v, 4) for v in s["jstar_chunks"])
                 + f" | {s['jstar_last_rel_decrease']:.1e} | {s['jstar_wall_s']:.1f} |")
    L += ["", "Figures: " + ", ".join(f"`tracking_{t}.png`" for t in meta["trajectories"])
          + " (x-y paths of every controller and of the J* optimum at h = 0.4 s).", ""]
    return "\n".join(L)


# --------------------------------------------------------------------------- main

def default_k_only(periods):
    """Redo the default K's noise rows (after a change of the default synthesis) in place."""
    with open(os.path.join(_common.RESULTS, "tracking.json"), encoding="utf-8") as fh:
        data = json.load(fh)
    cases, noise = load_suite()
    redone = []
    for h in periods:
        for traj, (sc0, poses) in cases.items():
            case = f"{traj}/offset"
            sc = at_period(sc0, h).with_changes(initial_pose=poses["offset"])
            pb = Problem.from_scenario(sc)
            textbook = kan.textbook_gains_of(pb, ZETA, A, standstill=True)
            tuned = kan.tune_kanayama(pb, textbook=textbook, **KANAYAMA_TUNING).gains
            ctrl = {"kanayama_textbook": {"gains": textbook}, "kanayama": {"gains": tuned}}
            ctrl[DEFAULT_K] = default_controller(sc, ctrl)
            row = noise_rows(case, ctrl, noise, h, [DEFAULT_K])[0]
            redone.append(row)
            print(f"h={h:g} {case}: default K mean J / noise-free {1 + row['J_rise']:.3f}",
                  flush=True)
    keys = {(r["case"], r["period"]) for r in redone}
    data["noise"] = [r for r in data["noise"] if not (
        r["controller"] == DEFAULT_K and (r["case"], r["period"]) in keys)] + redone
    data["goals"] = goals(data["summary"], data["noise"])
    print("wrote", _common.write_json("tracking.json", data))
    print("wrote", _common.write_text("tracking.md", markdown(
        data["rows"], data["summary"], data["noise"], data["goals"], data["meta"])))
    return data


def main(argv=None):
    ap = argparse.ArgumentParser(description="The tracking benchmark (see the module docstring).")
    ap.add_argument("--periods", type=float, nargs="+", default=list(PERIODS))
    ap.add_argument("--default-k-only", action="store_true",
                    help="synthesise the default K again and redo its noise rows only, the "
                         "rest of bench/results/tracking.json kept")
    args = ap.parse_args(argv)
    if args.default_k_only:
        return default_k_only(args.periods)
    t_start = time.perf_counter()
    cases, noise = load_suite()
    rows, summary, noisy, by_traj = [], [], [], {}
    for h in args.periods:
        for traj, (sc0, poses) in cases.items():
            for pose_name in sorted(poses, key=lambda p: POSE_ORDER.index(p)):
                case = f"{traj}/{pose_name}"
                sc = at_period(sc0, h).with_changes(initial_pose=poses[pose_name])
                t0 = time.perf_counter()
                ctrl = run_controllers(sc)
                best = min(ctrl, key=lambda c: ctrl[c]["J"])
                opt = lb.chunked_lower_bound(sc, ctrl[best]["inputs"], ctrl[best]["J"],
                                             zero=JSTAR_ZERO, **JSTAR)
                for c in CONTROLLERS:
                    d = ctrl[c]
                    rows.append({k: d[k] for k in d if k not in (
                        "problem", "law", "rollout", "states", "inputs")}
                        | {"case": case, "period": h, "trajectory": traj,
                           "initial_pose_name": pose_name,
                           "initial_pose": poses[pose_name].tolist(), "controller": c,
                           "J_star": opt.J_star, "J_over_J_star": ratio(d["J"], opt.J_star)})
                summary.append({
                    "case": case, "period": h, "trajectory": traj, "pose": pose_name,
                    "best": best_label(ctrl), "J_star": opt.J_star, "warm_start": best,
                    "bound_holds": all(opt.J_star <= ctrl[c]["J"] * (1 + 1e-12) + 1e-15
                                       for c in CONTROLLERS),
                    "jstar_iterations": opt.iterations, "jstar_chunks": opt.chunks,
                    "jstar_last_rel_decrease": opt.last_rel_decrease, "jstar_wall_s": opt.wall_s,
                    "J": {c: ctrl[c]["J"] for c in CONTROLLERS},
                    "ratios": {c: ratio(ctrl[c]["J"], opt.J_star) for c in CONTROLLERS},
                    "ff": {n: lb.feedforward_residual(sc, Features(k, o)) for n, k, o in LTI}})
                if pose_name == "offset":
                    ctrl[DEFAULT_K] = default_controller(sc, ctrl)
                    noisy += noise_rows(case, ctrl, noise, h)
                if h == args.periods[0]:
                    by_traj.setdefault(traj, {})[pose_name] = {
                        "controllers": ctrl, "J_star": opt.J_star, "jstar_states": opt.states,
                        "reference": ctrl["lti_pose"]["problem"].reference,
                        "initial_pose": poses[pose_name]}
                print(f"h={h:g} {case:22s} J* = {opt.J_star:9.4f}  " + "  ".join(
                    f"{c} {ctrl[c]['J']:.4g}" + (f" ({ctrl[c]['J'] / opt.J_star:.2f}x)"
                                                 if opt.J_star >= JSTAR_ZERO else "")
                    for c in CONTROLLERS) + f"  [{time.perf_counter() - t0:.0f} s]", flush=True)
    for traj, c in by_traj.items():
        plot_trajectory(traj, c, os.path.join(_common.RESULTS, f"tracking_{traj}.png"))
    checks = goals(summary, noisy)
    meta = {"machine": _common.machine(), "total_s": time.perf_counter() - t_start,
            "trajectories": list(by_traj), "periods": list(args.periods)}
    print("wrote", _common.write_json("tracking.json", {
        "meta": meta, "rows": rows, "summary": summary, "noise": noisy, "goals": checks}))
    print("wrote", _common.write_text("tracking.md", markdown(rows, summary, noisy, checks, meta)))
    for c in checks:
        if not c["met"]:
            print(f"goal missed: {c['goal']} on {c['case']} at h = {c['period']:g} s: "
                  f"{fmt(c['value'])}")
    print(f"total {meta['total_s']:.0f} s")


if __name__ == "__main__":
    main()
