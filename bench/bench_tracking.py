"""
Tracking benchmark: every suite trajectory x initial pose x controller, against the optimum J*.

For each case of ``config/scenarios/suite/suite.yaml`` (trajectory x initial pose) and each
controller

- ``lti_pose``        u = sat(K q), K 2x3, synthesised by ``lbfgs`` (scenario defaults),
- ``lti_affine``      u = sat(K [q, 1]), K 2x4,
- ``lti_partial_xy``  u = sat(K [x, y]), K 2x2 (heading not observed),
- ``kanayama``        Kanayama's law with gains tuned on the same J
                      (:func:`kanayama.tune_kanayama`),
- ``kanayama_textbook`` Kanayama's law with the textbook gains (zeta 0.7, a 1 rad/s),

it reports J, E, the final position error, the peak wheel speed and the synthesis
(tuning) wall time, and the optimal lower bound J* of the case: the open-loop optimum
over all wheel-speed sequences within the limits (:func:`lower_bound.optimal_lower_bound`),
warm-started from the inputs of the case's best controller, so J* <= every J.

The odometry-noise case (suite ``noise``) evaluates the noise-free gains with
measurement noise (the same seeded realisations for every controller).

Writes bench/results/tracking.json, tracking.md and tracking_<trajectory>.png.
"""
import os
import time

import _common  # noqa: F401  (environment first)
import numpy as np
import yaml

from ddmr_lti_controller import kanayama as kan
from ddmr_lti_controller import lower_bound as lb
from ddmr_lti_controller.features import Features
from ddmr_lti_controller.rollout import Problem, cost, position_error_integral, simulate
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.synthesis import synthesize

SUITE = os.path.join(_common.SCENARIOS, "suite", "suite.yaml")
# (name, features, observed)
LTI = (("lti_pose", "pose", ("x", "y", "theta")),
       ("lti_affine", "pose_affine", ("x", "y", "theta")),
       ("lti_partial_xy", "pose", ("x", "y")))
CONTROLLERS = [name for name, _, _ in LTI] + ["kanayama", "kanayama_textbook"]
POSE_ORDER = ("offset", "on_track", "heading_90")
# J*: L-BFGS-B (lower_bound.optimal_lower_bound) in chunks of `chunk_iterations`, each chunk
# restarted from the previous optimum (a fresh L-BFGS memory: one long run stalls early, e.g. 237
# iterations on line/offset, 38.3 against 31.2 after restarts). At least 2 and at most
# `max_chunks` chunks; stop when a chunk lowers J* by less than `rel_stop` (relative). The last
# chunk's relative decrease is recorded (jstar_last_rel_decrease): how far from converged J* may
# still be.
JSTAR = {"chunk_iterations": 2500, "max_chunks": 6, "rel_stop": 1e-3}
JSTAR_ZERO = 1e-6                  # J* below this is "zero": J/J* is not reported
KANAYAMA_TUNING = {"n_starts": 8, "seed": 0, "max_iterations": 200}
# Kanayama's textbook gains need v_r > 0. For a fixed point (v_r = 0) only k_x acts
# (k_y, k_theta multiply v_r), so the textbook start is k_x = 2 zeta a = 1.4 1/s.
ZETA, A = 0.7, 1.0


# --------------------------------------------------------------------------- suite

def load_suite(path=SUITE):
    """Return the suite: ``{trajectory: (scenario, {pose_name: pose})}`` and the noise block."""
    with open(path, encoding="utf-8") as fh:
        doc = yaml.safe_load(fh)
    base = os.path.dirname(path)
    cases = {}
    for name, spec in doc["cases"].items():
        sc = load_scenario(os.path.join(base, spec["scenario"]))
        cases[name] = (sc, {k: np.asarray(v, float) for k, v in spec["initial_poses"].items()})
    noise = dict(doc["noise"])
    noise["scenario_obj"] = load_scenario(os.path.join(base, noise["scenario"]))
    return cases, noise


def textbook_for(scenario):
    """Textbook Kanayama gains and a note (the fixed-point case has v_r = 0)."""
    try:
        return kan.scenario_textbook_gains(scenario, ZETA, A), ""
    except ValueError:
        return (np.array([2.0 * ZETA * A, 0.0, 0.0]),
                "v_r = 0: only k_x acts (omega = omega_r + v_r(...) = 0, the law cannot turn)")


# --------------------------------------------------------------------------- evaluation

def summarise(problem, ro):
    """Per-rollout J, E, final position error, peak |u| (arrays of shape (B,))."""
    final = np.linalg.norm(ro.states[:, -1, :2] - problem.reference[-1, :2], axis=1)
    return {"J": cost(problem, ro.states), "E": position_error_integral(problem, ro.states),
            "final_position_error": final,
            "max_wheel_speed": np.max(np.abs(ro.inputs), axis=(1, 2))}


def first(m):
    return {k: float(v[0]) for k, v in m.items()}


def run_controllers(sc):
    """Synthesise / tune every controller on scenario ``sc`` (initial pose included)."""
    out = {}
    for name, kind, observed in LTI:
        s = sc.with_changes(features=Features(kind, observed), synthesis={"initial_gain": None})
        res, pb = synthesize(s)
        ro = simulate(pb, res.K)
        out[name] = dict(first(summarise(pb, ro)), synthesis_s=res.wall_s, rollouts=res.rollouts,
                         iterations=res.iterations, converged=res.converged,
                         gains=np.asarray(res.K).tolist(),
                         features=kind, observed=list(observed), problem=pb, K=np.asarray(res.K),
                         states=ro.states[0], inputs=ro.inputs[0])
    pb = Problem.from_scenario(sc)
    v_ref, w_ref = kan.reference_twist(sc)
    tb, note = textbook_for(sc)
    tune = kan.tune_kanayama(sc, textbook=tb, **KANAYAMA_TUNING)
    for name, gains, extra in (
            ("kanayama", tune.gains, {"synthesis_s": tune.wall_s, "rollouts": tune.rollouts,
                                      "iterations": tune.iterations}),
            ("kanayama_textbook", tb, {"synthesis_s": 0.0, "rollouts": 0, "iterations": 0})):
        ro = kan.simulate_kanayama(pb, v_ref, w_ref, gains)
        out[name] = dict(first(summarise(pb, ro)), **extra, gains=np.asarray(gains).tolist(),
                         gain_names=list(kan.GAIN_NAMES), problem=pb, v_ref=v_ref, w_ref=w_ref,
                         states=ro.states[0], inputs=ro.inputs[0])
        if note:
            out[name]["note"] = note
    assert abs(out["kanayama"]["J"] - tune.J) <= 1e-9 * max(1.0, tune.J)
    return out


def lower_bound(sc, ctrl):
    """J* warm-started from the inputs of the best controller of the case, restarted in chunks."""
    best = min(ctrl, key=lambda c: ctrl[c]["J"])
    opt = lb.chunked_lower_bound(sc, ctrl[best]["inputs"], ctrl[best]["J"], zero=JSTAR_ZERO,
                                 **JSTAR)
    return opt, best


def feedforward_residuals(sc):
    """Feed-forward fit of each LTI feature map (:func:`lower_bound.feedforward_residual`)."""
    return {name: lb.feedforward_residual(sc, Features(kind, observed))
            for name, kind, observed in LTI}


def best_label(ctrl):
    """Return the lowest-J controller, or the tied ones ('a = b'), or 'all' when every J ~ 0."""
    Jmin = min(ctrl[c]["J"] for c in CONTROLLERS)
    tied = [c for c in CONTROLLERS if ctrl[c]["J"] - Jmin <= max(JSTAR_ZERO, 1e-9 * Jmin)]
    if len(tied) == len(CONTROLLERS):
        return "all (tie)"
    return " = ".join(tied)


def ratio(J, J_star):
    return None if J_star < JSTAR_ZERO else J / J_star


def kanayama_spectral_radius(problem, v_ref, w_ref, gains):
    """Spectral radius of the sampled Kanayama loop linearised on the reference (step 10)."""
    law = kan.kanayama_law(problem, v_ref, w_ref, np.asarray(gains, float))
    return lb.linearised_spectral_radius(problem, law)


def noise_case(noise, ctrl, jstar):
    """Noise-free gains evaluated with odometry noise; same realisations for every controller."""
    sc = noise["scenario_obj"]
    sp, sth = noise["odom_noise"]
    R, seed = int(noise["realisations"]), int(noise["seed"])
    N = sc.n_steps
    n = np.random.default_rng(seed).standard_normal((R, N, 3)) * np.array([sp, sp, sth])
    rows = []
    for name in CONTROLLERS:
        c = ctrl[name]
        if name.startswith("lti"):
            ro = simulate(c["problem"], np.repeat(c["K"][None], R, axis=0), measurement_noise=n)
        else:
            ro = kan.simulate_kanayama(c["problem"], c["v_ref"], c["w_ref"],
                                       np.tile(c["gains"], (R, 1)), measurement_noise=n)
        m = summarise(c["problem"], ro)
        rows.append({
            "case": f"{noise['trajectory']}/odometry_noise", "trajectory": noise["trajectory"],
            "initial_pose_name": "odometry_noise",
            "initial_pose": np.asarray(sc.initial_pose).tolist(),
            "controller": name,
            "J": float(np.mean(m["J"])), "J_std": float(np.std(m["J"], ddof=1)),
            "J_star": jstar.J_star,
            "J_over_J_star": ratio(float(np.mean(m["J"])), jstar.J_star),
            "J_star_note": "noise-free J* of the same scenario "
                           "(reference only, not a bound on the noisy J)",
            "E": float(np.mean(m["E"])), "E_std": float(np.std(m["E"], ddof=1)),
            "final_position_error": float(np.mean(m["final_position_error"])),
            "final_position_error_std": float(np.std(m["final_position_error"], ddof=1)),
            "max_wheel_speed": float(np.max(m["max_wheel_speed"])),
            "synthesis_s": c["synthesis_s"], "noise_free_J": c["J"],
            "noise_free_final_position_error": c["final_position_error"],
            "odom_noise_sigma": [sp, sp, sth], "realisations": R, "seed": seed,
            "gains": c["gains"]})
        if not name.startswith("lti"):
            rows[-1]["linearised_spectral_radius"] = kanayama_spectral_radius(
                c["problem"], c["v_ref"], c["w_ref"], np.asarray(c["gains"]))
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


def fmt_ratio(r, J_star):
    return f"{r:.2f}" if r is not None else f"n/a (J* = {J_star:.1e})"


def plot_trajectory(traj, cases, filename):
    """1 x 3 grid (initial poses) of x-y paths: reference, J* optimum, every controller."""
    from ddmr_lti_controller.plotting import _pyplot
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(cases), figsize=(5.2 * len(cases), 5.4))
    axes = np.atleast_1d(axes)
    styles = ["--", "-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1))]
    for ax, (pose_name, case) in zip(axes, cases.items()):
        ref = case["reference"]
        ax.plot(ref[:, 0], ref[:, 1], "k-", lw=2.2, label="desired")
        ax.plot(case["jstar_states"][:, 0], case["jstar_states"][:, 1], "-", color="0.6", lw=3,
                alpha=0.6, label="J* optimum (open loop)")
        lines = [f"J* {case['J_star']:.3g}"]
        for i, name in enumerate(CONTROLLERS):
            p = case["controllers"][name]["states"]
            ax.plot(p[:, 0], p[:, 1], linestyle=styles[i], lw=1.5, color=f"C{i}", label=name)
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
        ax.set_title(f"{traj} / {pose_name}", fontsize=10)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(alpha=0.3)
        ax.text(0.02, 0.98, "J:\n" + "\n".join(lines), transform=ax.transAxes, va="top",
                ha="left", fontsize=6.5, family="monospace",
                bbox={"facecolor": "white", "alpha": 0.75, "lw": 0})
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8)
    fig.suptitle(f"{traj}: x-y paths (view: 0.3 m around the reference and the optimum; "
                 "paths leaving it are cut)",
                 fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.savefig(filename, dpi=100)
    plt.close(fig)


def fmt_r(r):
    return "n/a" if r is None else (f"{r:.2f}" if r < 1e3 else f"{r:.1e}")


def markdown(rows, summary, noise_rows, meta):
    L = ["# Tracking benchmark", "",
         f"`bench/bench_tracking.py` on {meta['machine']}, total {meta['total_s']:.0f} s "
         f"(timings noisy unless the machine was quiet).", "",
         "- J: the scenario's cost (discrete (12)); E = int |p - p^d| dt [m s]; final error "
         "|p_N - p^d_N| [m]; max abs(u): peak wheel speed [rad/s] (limit 7); synthesis: wall time "
         "of the synthesis or tuning [s] (textbook Kanayama: closed form, 0).",
         "- J*: the optimum of the same J over every wheel-speed sequence with |u| <= u_max "
         "(`lower_bound.optimal_lower_bound`), warm-started from the inputs of the case's best "
         "controller and restarted from its own result in chunks of "
         f"{JSTAR['chunk_iterations']} L-BFGS-B iterations "
         f"(2 to {JSTAR['max_chunks']} chunks, stop when a chunk gains < "
         f"{JSTAR['rel_stop']:g} relative). "
         "J* <= every J of its case by construction (J/J* >= 1). It is a local optimum: the true "
         "lower bound may be lower still, never higher, so the ratios are, if anything, "
         "optimistic for the controllers.",
         f"- J/J* is not given when J* < {JSTAR_ZERO:g} (a controller tracks exactly). "
         "Where J* is small (on_track cases) large ratios can mean millimetre errors: read J and "
         "the final error there. In the heading_90 cases J* ~ 14.8 is almost all the unavoidable "
         "first-sample term w_0 Q_theta (pi/2)^2 / 2 = 0.2 * 60 * 2.467 / 2 = 14.80, so J - J* "
         "is the informative number.",
         f"- LTI gains: `lbfgs`, scenario defaults (16 starts, 300 iterations), K0 = 1e-6. "
         f"Kanayama: `tune_kanayama` ({KANAYAMA_TUNING['n_starts']} starts, same J); "
         f"textbook: zeta = {ZETA}, a = {A} rad/s (raised to 1.25 max|omega_r|). "
         f"point has v_r = 0: Kanayama's angular feedback vanishes, only k_x acts "
         f"(textbook k_x = 1.4 1/s).", "",
         "## Summary (J/J*; J itself where J* ~ 0)", "",
         "| case | best | " + " | ".join(CONTROLLERS) + " | J* |",
         "|---|---|" + "---|" * len(CONTROLLERS) + "---|"]
    for s in summary:
        cells = []
        for c in CONTROLLERS:
            r = s["ratios"][c]
            cells.append(fmt_r(r) if r is not None else f"J = {fmt(s['J'][c])}")
        L.append(f"| {s['case']} | {s['best']} | " + " | ".join(cells)
                 + f" | {fmt(s['J_star'], 4)} |")
    L += ["", "Feed-forward fit: the relative least-squares residual of "
          "u_ref(t_k) ~ K phi(q_ref(t_k)) "
          "over the whole reference (0: a constant K reproduces the reference's own wheel speeds; "
          "1: no K does better than u = 0).", "",
          "| trajectory | " + " | ".join(n for n, _, _ in LTI) + " |", "|---|" + "---|" * len(LTI)]
    seen = set()
    for s in summary:
        if s["trajectory"] not in seen:
            seen.add(s["trajectory"])
            L.append(f"| {s['trajectory']} | "
                     + " | ".join(f"{s['ff'][n]:.3f}" for n, _, _ in LTI) + " |")
    L += ["", "## All cases", "",
          "| case | controller | J | J* | J/J* | J - J* | E [m s] | final error [m] | "
          "max abs(u) [rad/s] | "
          "synthesis [s] |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r['case']} | {r['controller']} | {fmt(r['J'])} | {fmt(r['J_star'], 4)} | "
                 f"{fmt_r(r['J_over_J_star'])} | {fmt(r['J_minus_J_star'])} | {fmt(r['E'])} | "
                 f"{fmt(r['final_position_error'], 4)} | {r['max_wheel_speed']:.2f} | "
                 f"{r['synthesis_s']:.2f} |")
    L += ["", "J* per case: iterations, chunks, relative decrease in the last chunk (how far from "
          "converged it may still be), wall time.", "",
          "| case | J* | warm start | iterations | J* after each chunk | last decrease | "
          "wall [s] |",
          "|---|---|---|---|---|---|---|"]
    for s in summary:
        r = next(r for r in rows if r["case"] == s["case"])
        L.append(f"| {s['case']} | {fmt(s['J_star'], 4)} | {r['jstar_warm_start']} | "
                 f"{r['jstar_iterations']} | "
                 + ", ".join(fmt(v, 4) for v in r["jstar_chunks"]) +
                 f" | {r['jstar_last_rel_decrease']:.1e} | {r['jstar_wall_s']:.1f} |")
    if noise_rows:
        nr = noise_rows[0]
        L += ["", "## Odometry noise", "",
              f"{nr['trajectory']} scenario (initial pose {nr['initial_pose']}), "
              f"gains synthesised noise-free; "
              f"the law sees q_k + n_k, n_k ~ N(0, diag({nr['odom_noise_sigma'][0]:g} m, "
              f"{nr['odom_noise_sigma'][0]:g} m, "
              f"{np.degrees(nr['odom_noise_sigma'][2]):g} deg)^2) i.i.d. "
              f"per step, {nr['realisations']} realisations "
              f"(seed {nr['seed']}, the same for every controller). "
              f"J* = {nr['J_star']:.4f} is the noise-free optimum of the scenario, a reference "
              f"only (not a bound for the noisy J). Mean +- std (sample std) over the "
              f"realisations.", "",
              "| controller | J (noisy) | J noise-free | J/J* (mean) | final error [m] | "
              "final error noise-free [m] | E [m s] | max abs(u) [rad/s] |",
              "|---|---|---|---|---|---|---|---|"]
        for r in noise_rows:
            L.append(f"| {r['controller']} | {r['J']:.3f} +- {r['J_std']:.3f} | "
                     f"{r['noise_free_J']:.3f} | "
                     f"{fmt_ratio(r['J_over_J_star'], r['J_star'])} | "
                     f"{r['final_position_error']:.4f} +- "
                     f"{r['final_position_error_std']:.4f} | "
                     f"{r['noise_free_final_position_error']:.4f} | "
                     f"{r['E']:.3f} +- {r['E_std']:.3f} | {r['max_wheel_speed']:.2f} |")
    L += ["Figures: " + ", ".join(f"`tracking_{t}.png`" for t in meta["trajectories"]) +
          " (x-y paths of every controller and of the J* optimum, one panel per initial pose).",
          ""]
    return "\n".join(L)


# --------------------------------------------------------------------------- main

def main():
    t_start = time.perf_counter()
    cases, noise = load_suite()
    rows, summary, by_traj, cache = [], [], {}, {}
    for traj, (sc0, poses) in cases.items():
        by_traj[traj] = {}
        for pose_name in sorted(poses,
                                key=lambda p: POSE_ORDER.index(p) if p in POSE_ORDER else 99):
            pose = poses[pose_name]
            case = f"{traj}/{pose_name}"
            sc = sc0.with_changes(initial_pose=pose)
            t0 = time.perf_counter()
            ctrl = run_controllers(sc)
            ff = feedforward_residuals(sc)
            opt, seed_from = lower_bound(sc, ctrl)
            cache[(sc0.source, tuple(pose))] = (ctrl, opt)
            bound_holds = all(opt.J_star <= ctrl[c]["J"] * (1 + 1e-12) + 1e-15
                              for c in CONTROLLERS)
            jstar_info = {"jstar_iterations": opt.iterations, "jstar_converged": opt.converged,
                          "jstar_wall_s": opt.wall_s, "jstar_chunks": opt.chunks,
                          "jstar_last_rel_decrease": opt.last_rel_decrease,
                          "jstar_settings": dict(JSTAR),
                          "jstar_warm_start": seed_from, "jstar_evaluations": opt.evaluations}
            for c in CONTROLLERS:
                d = ctrl[c]
                row = {"case": case, "trajectory": traj, "initial_pose_name": pose_name,
                       "initial_pose": pose.tolist(), "controller": c, "J": d["J"],
                       "J_star": opt.J_star,
                       "J_over_J_star": ratio(d["J"], opt.J_star),
                       "J_minus_J_star": d["J"] - opt.J_star,
                       "E": d["E"],
                       "final_position_error": d["final_position_error"],
                       "max_wheel_speed": d["max_wheel_speed"],
                       "synthesis_s": d["synthesis_s"], "rollouts": d["rollouts"],
                       "iterations": d["iterations"],
                       "gains": d["gains"]}
                if c in ff:
                    row["feedforward_residual"] = ff[c]
                for k in ("features", "observed", "converged", "gain_names", "note"):
                    if k in d:
                        row[k] = d[k]
                row.update(jstar_info)
                rows.append(row)
            best = best_label(ctrl)
            summary.append({"case": case, "trajectory": traj, "pose": pose_name, "best": best,
                            "J_star": opt.J_star, "jstar_converged": opt.converged,
                            "bound_holds": bound_holds,
                            "jstar_last_rel_decrease": opt.last_rel_decrease, "ff": ff,
                            "jstar_chunks": opt.chunks,
                            "J": {c: ctrl[c]["J"] for c in CONTROLLERS},
                            "ratios": {c: ratio(ctrl[c]["J"], opt.J_star) for c in CONTROLLERS}})
            by_traj[traj][pose_name] = {"controllers": ctrl, "J_star": opt.J_star,
                                        "jstar_states": opt.states,
                                        "reference": ctrl["lti_pose"]["problem"].reference,
                                        "initial_pose": pose}
            print(f"{case:24s} J* = {opt.J_star:10.4f} "
                  f"({opt.iterations} it in {len(opt.chunks)} chunks, "
                  f"last -{opt.last_rel_decrease:.1e}, {opt.wall_s:.1f} s)  " + "  ".join(
                      f"{c} {ctrl[c]['J']:.3g}"
                      + (f" ({ctrl[c]['J'] / opt.J_star:.2f}x)"
                         if opt.J_star >= JSTAR_ZERO else "")
                      for c in CONTROLLERS) + f"  [{time.perf_counter() - t0:.1f} s]", flush=True)

    # odometry noise: reuse the noise-free controllers of the matching case, else synthesise them
    nsc = noise["scenario_obj"]
    key = (nsc.source, tuple(np.asarray(nsc.initial_pose, float)))
    if key not in cache:
        ctrl = run_controllers(nsc)
        cache[key] = (ctrl, lower_bound(nsc, ctrl)[0])
    ctrl, opt = cache[key]
    noise["trajectory"] = next((t for t, (s, _) in cases.items() if s.source == nsc.source),
                               os.path.splitext(os.path.basename(noise["scenario"]))[0])
    noise_rows = noise_case(noise, ctrl, opt)
    for r in noise_rows:
        print(f"{r['case']:24s} {r['controller']:18s} J = {r['J']:.3f} +- {r['J_std']:.3f} "
              f"(noise-free {r['noise_free_J']:.3f}), "
              f"final error {r['final_position_error'] * 100:.2f} +- "
              f"{r['final_position_error_std'] * 100:.2f} cm")

    for traj, c in by_traj.items():
        plot_trajectory(traj, c, os.path.join(_common.RESULTS, f"tracking_{traj}.png"))
    total = time.perf_counter() - t_start
    meta = {"machine": _common.machine(), "total_s": total, "trajectories": list(by_traj)}
    for r in rows + noise_rows:
        r["machine"] = meta["machine"]
    print("wrote", _common.write_json("tracking.json", rows + noise_rows))
    md = markdown(rows, summary, noise_rows, meta)
    print("wrote", _common.write_text("tracking.md", md))
    print(f"total {total:.1f} s")
    return rows + noise_rows


if __name__ == "__main__":
    main()
