"""
The shipped K of each robot profile on trajectories and robots it never saw.

For each profile of ``config/robots/`` (its ``scenario.yaml`` and the shipped
``gains.yaml`` synthesised from it), :data:`TRAJECTORIES` random trajectories are drawn by
:func:`trajectory_draws.draw_trajectories` from seed :data:`TRAJECTORY_SEED`, stream 1 (the
shipped K trains on seed 0, stream 0; its header's held-out report uses seed 0, stream 1),
each started from the profile scenario's offset from its reference. On each trajectory
:data:`ROBOTS` held-out robots with every plant effect at once (the ranges of
:func:`ensemble.default_ensemble` at the profile's period: radii, wheel base, odometry
noise, latency up to one period, slip, lag, encoders) are drawn from seed
:data:`ROBOT_SEED`, and three controllers are judged on the same robots by their mean J:

- ``shipped K``: the profile's gains file, unchanged;
- ``per-trajectory synthesis``: what ``ddmr-synthesize`` gives on a scenario of that one
  trajectory without ``synthesis.ensemble`` (the default ensemble, CVaR at alpha = 0.1,
  the 0.98 margin), the K a user would synthesise for that path;
- ``Kanayama tuned``: Kanayama's law with its gains tuned on that trajectory's nominal J.

A robot diverges when it ends more than 0.5 m off or its J is not finite.
Goals: the shipped K within 1.15 x the per-trajectory synthesis on at least 90 % of the
trajectories, below tuned Kanayama on at least 90 %, and no divergence.

Writes bench/results/universal.json and universal.md. ``python -m bench.bench_universal
[--profiles epuck2 paper webots_epuck] [--trajectories 50] [--robots 20]``: the profiles
run replace theirs in universal.json, the others are kept. ``--shipped-only`` judges a
new shipped K on the trajectories and robots of the rows in universal.json and keeps
their other two controllers (they do not depend on the shipped K).
"""
import argparse
import json
import os
import time

from bench import _common  # noqa: F401  (environment first)
import numpy as np

from ddmr_lti_controller import kanayama as kan
from ddmr_lti_controller.ensemble import (EnsembleSpec, default_effects, default_ensemble,
                                          distribution, draw_members, evaluate_members)
from ddmr_lti_controller.gains import load_gains
from ddmr_lti_controller.rollout import Problem, metrics
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.synthesis import synthesize
from ddmr_lti_controller.trajectory_draws import draw_trajectories

PROFILES = ("epuck2", "paper", "webots_epuck")
TRAJECTORIES, TRAJECTORY_SEED = 50, 2026
ROBOTS, ROBOT_SEED = 20, 7
RATIO_GOAL, SHARE_GOAL = 1.15, 0.9
ROBOT_DIR = os.path.join(_common.ROOT, "config", "robots")
CONTROLLERS = ("shipped K", "per-trajectory synthesis", "Kanayama tuned")


def robots_spec(h):
    """Return the held-out robots' spec: every plant effect of the default ensemble at ``h``."""
    return EnsembleSpec(members=1, seed=ROBOT_SEED, include_nominal=False,
                        **default_effects(h))


def judged(pb, K, robots):
    """Return the nominal J and the distribution of J over ``robots``."""
    ev = evaluate_members(pb, K, robots)
    return dict(nominal_J=float(metrics(pb, K)["J"]),
                **distribution(ev["J"], ev["final_position_error"]))


def run_profile(profile, count, n_robots):
    """Judge the three controllers on ``count`` held-out trajectories of ``profile``."""
    sc = load_scenario(os.path.join(ROBOT_DIR, profile, "scenario.yaml"))
    shipped = load_gains(os.path.join(ROBOT_DIR, profile, "gains.yaml")).K
    h = sc.control_period
    offset = np.asarray(sc.initial_pose, float) - Problem.from_scenario(sc).reference[0]
    spec = robots_spec(h)
    rows = []
    for name, trajectory in draw_trajectories(count, TRAJECTORY_SEED, 1, sc.robot,
                                              sc.duration):
        start = trajectory.pose(np.array([0.0]))[0]
        one = sc.with_changes(trajectory=trajectory, initial_pose=start + offset,
                              synthesis={"initial_gain": None,
                                         "ensemble": default_ensemble(h)})
        pb = Problem.from_scenario(one)
        robots = draw_members(spec, pb, n_robots, stream=1)
        t0 = time.perf_counter()
        own = synthesize(one)
        wall = time.perf_counter() - t0
        textbook = kan.textbook_gains_of(pb, standstill=True)
        tuned = kan.tune_kanayama(pb, textbook=textbook).gains
        pk = kan.kanayama_problem(pb)
        row = {"trajectory": name, "synthesis_s": wall,
               "shipped K": judged(pb, shipped, robots),
               "per-trajectory synthesis": judged(pb, own.K, robots),
               "Kanayama tuned": dict(judged(pk, kan.kanayama_gain_matrix(tuned, pb.robot),
                                             robots), gains=np.asarray(tuned).tolist())}
        row["over_synthesis"] = (row["shipped K"]["mean_J"]
                                 / row["per-trajectory synthesis"]["mean_J"])
        row["over_kanayama"] = row["shipped K"]["mean_J"] / row["Kanayama tuned"]["mean_J"]
        rows.append(row)
        print(f"  {profile} {name}: shipped/own {row['over_synthesis']:.3f}, "
              f"shipped/Kanayama {row['over_kanayama']:.3f}, "
              f"{row['shipped K']['divergences']} diverged (synthesis {wall:.0f} s)",
              flush=True)
    return {"scenario": f"config/robots/{profile}/scenario.yaml", "control_period": h,
            "N": sc.n_steps, "robots_per_trajectory": n_robots, "rows": rows,
            "shipped_K": np.asarray(shipped).tolist(), "summary": summary(rows)}


def rejudge_shipped(profile, previous):
    """Judge the profile's shipped K again on the rows of ``previous`` (``--shipped-only``)."""
    sc = load_scenario(os.path.join(ROBOT_DIR, profile, "scenario.yaml"))
    shipped = load_gains(os.path.join(ROBOT_DIR, profile, "gains.yaml")).K
    h = sc.control_period
    offset = np.asarray(sc.initial_pose, float) - Problem.from_scenario(sc).reference[0]
    rows = previous["rows"]
    drawn = draw_trajectories(len(rows), TRAJECTORY_SEED, 1, sc.robot, sc.duration)
    for row, (name, trajectory) in zip(rows, drawn):
        if row["trajectory"].split()[:2] != name.split()[:2]:  # the same index and kind
            raise SystemExit(f"--shipped-only: {profile} row {row['trajectory']!r} is not the "
                             f"drawn {name!r}; rerun the profile whole")
        row["trajectory"] = name  # (its description may have been corrected since)
        start = trajectory.pose(np.array([0.0]))[0]
        pb = Problem.from_scenario(sc.with_changes(trajectory=trajectory,
                                                   initial_pose=start + offset))
        robots = draw_members(robots_spec(h), pb, previous["robots_per_trajectory"], stream=1)
        row["shipped K"] = judged(pb, shipped, robots)
        row["over_synthesis"] = (row["shipped K"]["mean_J"]
                                 / row["per-trajectory synthesis"]["mean_J"])
        row["over_kanayama"] = row["shipped K"]["mean_J"] / row["Kanayama tuned"]["mean_J"]
    previous["shipped_K"] = np.asarray(shipped).tolist()
    previous["summary"] = summary(rows)
    return previous


def summary(rows):
    """Return the goal figures of one profile's rows."""
    n = len(rows)
    within = sum(r["over_synthesis"] <= RATIO_GOAL for r in rows)
    beats = sum(r["over_kanayama"] < 1.0 for r in rows)
    return {"trajectories": n, "within_1.15": within, "beats_kanayama": beats,
            "shipped_divergences": sum(r["shipped K"]["divergences"] for r in rows),
            "synthesis_divergences": sum(r["per-trajectory synthesis"]["divergences"]
                                         for r in rows),
            "kanayama_divergences": sum(r["Kanayama tuned"]["divergences"] for r in rows),
            "median_over_synthesis": float(np.median([r["over_synthesis"] for r in rows])),
            "worst_over_synthesis": float(max(r["over_synthesis"] for r in rows)),
            "median_over_kanayama": float(np.median([r["over_kanayama"] for r in rows])),
            "goals_met": bool(within >= SHARE_GOAL * n and beats >= SHARE_GOAL * n
                              and sum(r["shipped K"]["divergences"] for r in rows) == 0)}


def markdown(data):
    """Return universal.md from the JSON results."""
    out = ["# The shipped K of each robot profile on held-out trajectories", "",
           f"Machine: {data['machine']}. Command: `python -m bench.bench_universal`.", "",
           f"Held-out trajectories: seed {TRAJECTORY_SEED}, stream 1 (the shipped K trained "
           f"on seed 0, stream 0). Robots: seed {ROBOT_SEED}, every plant effect at once. "
           "Ratios are of the mean J over the same robots; goal: shipped / per-trajectory "
           f"synthesis <= {RATIO_GOAL} on >= {SHARE_GOAL:.0%} of the trajectories, shipped "
           f"below tuned Kanayama on >= {SHARE_GOAL:.0%}, no divergence.", "",
           "| profile | h [s] | trajectories x robots | within 1.15x | beats Kanayama | "
           "median / worst shipped / own | median shipped / Kanayama | divergences shipped, "
           "own, Kanayama | goals |",
           "|---|---|---|---|---|---|---|---|---|"]
    for profile, res in data["profiles"].items():
        s = res["summary"]
        out.append(f"| {profile} | {res['control_period']} | {s['trajectories']} x "
                   f"{res['robots_per_trajectory']} | {s['within_1.15']} | "
                   f"{s['beats_kanayama']} | {s['median_over_synthesis']:.3f} / "
                   f"{s['worst_over_synthesis']:.3f} | {s['median_over_kanayama']:.3f} | "
                   f"{s['shipped_divergences']}, {s['synthesis_divergences']}, "
                   f"{s['kanayama_divergences']} | {'met' if s['goals_met'] else 'missed'} |")
    for profile, res in data["profiles"].items():
        out += ["", f"## {profile}", "",
                "| trajectory | shipped mean J | own mean J | Kanayama mean J | shipped / own "
                "| shipped / Kanayama | shipped diverged |", "|---|---|---|---|---|---|---|"]
        for r in res["rows"]:
            out.append(f"| {r['trajectory']} | {r['shipped K']['mean_J']:.4g} | "
                       f"{r['per-trajectory synthesis']['mean_J']:.4g} | "
                       f"{r['Kanayama tuned']['mean_J']:.4g} | {r['over_synthesis']:.3f} | "
                       f"{r['over_kanayama']:.3f} | {r['shipped K']['divergences']} |")
    return "\n".join(out) + "\n"


def main(argv=None):
    """Run the benchmark (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profiles", nargs="+", choices=PROFILES, default=list(PROFILES))
    ap.add_argument("--trajectories", type=int, default=TRAJECTORIES)
    ap.add_argument("--robots", type=int, default=ROBOTS)
    ap.add_argument("--shipped-only", action="store_true",
                    help="judge the shipped K again on the rows in universal.json")
    args = ap.parse_args(argv)
    path = os.path.join(_common.RESULTS, "universal.json")
    data = {"profiles": {}}
    if os.path.exists(path):
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    data["machine"] = _common.machine()
    for profile in args.profiles:
        t0 = time.perf_counter()
        if args.shipped_only:
            if profile not in data["profiles"]:
                raise SystemExit(f"--shipped-only: universal.json has no rows of {profile}")
            data["profiles"][profile] = rejudge_shipped(profile, data["profiles"][profile])
            data["profiles"][profile]["shipped_rejudged_s"] = time.perf_counter() - t0
        else:
            data["profiles"][profile] = run_profile(profile, args.trajectories, args.robots)
            data["profiles"][profile]["wall_s"] = time.perf_counter() - t0
        _common.write_json("universal.json", data)  # after each profile: a stop keeps it
        _common.write_text("universal.md", markdown(data))
        print(f"{profile}: {data['profiles'][profile]['summary']}", flush=True)


if __name__ == "__main__":
    main()
