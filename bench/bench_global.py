"""
Global quality of the default synthesis, on scenarios nobody tuned for.

:data:`N_SCENARIOS` random scenarios (seeded): every trajectory type (line, circle,
figure-eight, point, samples) crossed with every feature map (``pose``, ``pose_affine``,
``pose`` observing x, y only, ``tracking_error``, ``tracking_error_kanayama``), with
random trajectory parameters, initial poses, weights ``P`` and ``Q`` and control periods
from 0.064 to 0.4 s. For each:

- the default synthesis (:func:`synthesis.synthesize` as ``ddmr-synthesize`` runs it:
  :func:`synthesis.default_starts` starts, 1024 here, the principled ones of :mod:`starts`
  included);
- a wide search with the same box: :data:`WIDE_STARTS` starts in one batched L-BFGS
  (random gains at log-spread scales, the principled starts and perturbations of them),
  pruned late and gently (:data:`WIDE_PRUNE_AFTER`, :data:`WIDE_PRUNE_RATIO`).
  It is run once and stored in ``bench/results/global_wide.json`` (keyed by a hash of the
  scenario); ``--refresh`` recomputes it.

The ratio J_default / J_best, with J_best the lower of the two, is reported per scenario.
Goals: <= 1.01 on at least 95 % of the scenarios, <= 1.10 on all. Writes
bench/results/global.json and global.md. Two worker processes (the machine's cores).
"""
import hashlib
import json
import os
import sys
import time
from multiprocessing import get_context

from bench import _common  # noqa: F401  (environment first)
import numpy as np
import yaml

WIDE_FILE = "global_wide.json"
N_SCENARIOS, SEED = 50, 2026
WIDE_STARTS, WIDE_ITERATIONS = 512, 300
#: the wide search prunes late and gently (the default synthesis: after 10 iterations, 2x)
WIDE_PRUNE_AFTER, WIDE_PRUNE_RATIO = 60, 5.0
FEATURES = (("pose", None), ("pose_affine", None), ("pose", ["x", "y"]),
            ("tracking_error", None), ("tracking_error_kanayama", None))
TRAJECTORIES = ("line", "circle", "figure_eight", "point", "samples")
GOAL_RATIO, GOAL_SHARE, GOAL_ALL = 1.01, 0.95, 1.10


def random_trajectory(kind, rng):
    """Return ``(trajectory mapping, reference pose at t = 0 as [x, y, theta])``."""
    speed = rng.uniform(0.02, 0.06)  # [m/s], within the e-puck's 0.14 m/s
    if kind == "line":
        a = rng.uniform(-np.pi, np.pi)
        start = rng.uniform(-1.0, 1.0, 2)
        return ({"type": "line", "start": start.tolist(),
                 "velocity": [speed * np.cos(a), speed * np.sin(a)]}, [*start, a])
    if kind == "circle":
        radius = rng.uniform(0.3, 0.8)
        rate = speed / radius * rng.choice([-1.0, 1.0])
        phase = rng.uniform(-np.pi, np.pi)
        center = rng.uniform(-0.5, 0.5, 2)
        p0 = center + radius * np.array([np.cos(phase), np.sin(phase)])
        return ({"type": "circle", "center": center.tolist(), "radius": radius,
                 "angular_rate": rate, "phase": phase},
                [*p0, phase + np.sign(rate) * np.pi / 2])
    if kind == "figure_eight":
        ax, ay = rng.uniform(0.4, 0.8), rng.uniform(0.2, 0.4)
        period = float(2 * np.pi * np.hypot(ax, 2 * ay) / speed)
        center = rng.uniform(-0.5, 0.5, 2)
        return ({"type": "figure_eight", "center": center.tolist(), "amplitude": [ax, ay],
                 "period": period}, [*center, float(np.arctan2(2 * ay, ax))])
    if kind == "point":
        pose = [*rng.uniform(-0.5, 0.5, 2), rng.uniform(-np.pi, np.pi)]
        return {"type": "point", "pose": pose}, pose
    # samples: a sinusoid along a random direction, 0.5 s apart
    a = rng.uniform(-np.pi, np.pi)
    amp, wave = rng.uniform(0.05, 0.2), rng.uniform(0.6, 1.5)
    t = np.arange(0.0, 40.0 + 1e-9, 0.5)
    s = speed * t
    lat = amp * np.sin(2 * np.pi * s / wave)
    x, y = s * np.cos(a) - lat * np.sin(a), s * np.sin(a) + lat * np.cos(a)
    heading = float(np.arctan2(y[1] - y[0], x[1] - x[0]))
    return ({"type": "samples", "t": t.tolist(), "x": x.tolist(), "y": y.tolist()},
            [0.0, 0.0, heading])


def scenario_docs():
    """Return the :data:`N_SCENARIOS` scenario documents (seeded, plain YAML-able dicts)."""
    rng = np.random.default_rng(SEED)
    docs = []
    for i in range(N_SCENARIOS):
        kind = TRAJECTORIES[(i // len(FEATURES)) % len(TRAJECTORIES)]
        features, observed = FEATURES[i % len(FEATURES)]
        trajectory, ref0 = random_trajectory(kind, rng)
        h = float(rng.uniform(0.064, 0.4))
        duration = h * round(rng.uniform(15.0, 30.0) / h)
        offset = rng.uniform(0.1, 0.6)
        direction = rng.uniform(-np.pi, np.pi)
        pose = [ref0[0] + offset * np.cos(direction), ref0[1] + offset * np.sin(direction),
                ref0[2] + rng.uniform(-np.pi / 2, np.pi / 2)]
        feedback = {"features": features, "saturation": "clip"}
        if observed:
            feedback["observed"] = observed
        docs.append({"name": f"global_{i:02d}_{kind}_{features}{'_xy' if observed else ''}",
                     "robot": {"wheel_radius": 0.0205, "wheel_base": 0.052,
                               "max_wheel_speed": 7.0},
                     "trajectory": trajectory, "initial_pose": [float(v) for v in pose],
                     "duration": float(duration), "control_period": h,
                     "weights": {"P": np.exp(rng.uniform(0.0, np.log(100.0), 3)).tolist(),
                                 "Q": np.exp(rng.uniform(0.0, np.log(100.0), 3)).tolist()},
                     "feedback": feedback,
                     "synthesis": {"method": "lbfgs", "ensemble": "none"}})
    return json.loads(json.dumps(docs, default=float))  # plain floats, for YAML and hashing


def doc_key(doc) -> str:
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


def wide_search(doc):
    """Run the wide search of one scenario (in a worker)."""
    from ddmr_lti_controller.rollout import Problem
    from ddmr_lti_controller.scenario import loads_scenario
    from ddmr_lti_controller.starts import principled_starts
    from ddmr_lti_controller.synthesis import lbfgs_synthesis, start_box

    sc = loads_scenario(yaml.safe_dump(doc))
    pb = Problem.from_scenario(sc)
    rng = np.random.default_rng(int(doc_key(doc), 16) % 2**32)
    labelled = principled_starts(sc)
    starts = [K for _, K in labelled]
    bound, _ = start_box(sc, labelled)  # the box of the default synthesis
    m = 2 * sc.features.dim
    extra = []
    each = max(1, (WIDE_STARTS // 4) // max(1, 2 * len(starts)))  # a quarter of the starts
    for K in starts:  # perturbations of the principled starts, two spreads
        for spread in (0.3, 1.0):
            for _ in range(each):
                extra.append(np.ravel(K) * np.exp(rng.normal(0.0, spread, m)))
    n_random = WIDE_STARTS - len(extra) - len(starts) - 1
    scales = 10.0 ** rng.uniform(-1.0, np.log10(bound / 10.0), size=(n_random, 1))
    extra += list(rng.uniform(-1.0, 1.0, size=(n_random, m)) * scales)
    t0 = time.perf_counter()
    res = lbfgs_synthesis(pb, sc.initial_gain(), n_starts=1, gain_bound=bound,
                          max_iterations=WIDE_ITERATIONS, prune_after=WIDE_PRUNE_AFTER,
                          prune_ratio=WIDE_PRUNE_RATIO,
                          extra_starts=[np.reshape(K, (2, -1)) for K in starts + extra])
    return {"key": doc_key(doc), "name": doc["name"], "J": res.J, "K": np.asarray(res.K).tolist(),
            "starts": 1 + len(starts) + len(extra), "bound": bound,
            "wall_s": time.perf_counter() - t0, "rollouts": res.rollouts}


def default_synthesis(doc):
    """Run the default synthesis of one scenario (in a worker)."""
    from ddmr_lti_controller.scenario import loads_scenario
    from ddmr_lti_controller.synthesis import synthesize

    sc = loads_scenario(yaml.safe_dump(doc))
    t0 = time.perf_counter()
    res = synthesize(sc)
    return {"key": doc_key(doc), "name": doc["name"], "J": res.J, "K": np.asarray(res.K).tolist(),
            "wall_s": time.perf_counter() - t0, "rollouts": res.rollouts,
            "best_start": res.message.split(";")[0], "start_labels": res.start_labels}


def load_wide():
    path = os.path.join(_common.RESULTS, WIDE_FILE)
    if not os.path.exists(path):
        return {}
    with open(path, encoding="utf-8") as fh:
        return {r["key"]: r for r in json.load(fh)["rows"]}


def main(argv):
    docs = scenario_docs()
    wide = {} if "--refresh" in argv else load_wide()
    todo = [d for d in docs if doc_key(d) not in wide]
    ctx = get_context("spawn")
    with ctx.Pool(2) as pool:
        if todo:
            print(f"wide search of {len(todo)} scenario(s), {WIDE_STARTS} starts each...",
                  flush=True)
            for r in pool.imap_unordered(wide_search, todo):
                wide[r["key"]] = r
                print(f"  wide {r['name']}: J = {r['J']:.6g} ({r['wall_s']:.0f} s)", flush=True)
            rows = [wide[doc_key(d)] for d in docs]
            _common.write_json(WIDE_FILE, {"machine": _common.machine(), "seed": SEED,
                                           "starts": WIDE_STARTS, "rows": rows})
        defaults = list(pool.imap(default_synthesis, docs))
    rows = []
    for doc, d in zip(docs, defaults):
        w = wide[doc_key(doc)]
        best = min(d["J"], w["J"])
        rows.append({"name": doc["name"], "trajectory": doc["trajectory"]["type"],
                     "features": doc["feedback"]["features"]
                     + ("[x,y]" if "observed" in doc["feedback"] else ""),
                     "control_period": doc["control_period"],
                     "N": round(doc["duration"] / doc["control_period"]),
                     "J_default": d["J"], "J_wide": w["J"], "ratio": d["J"] / best,
                     "default_wall_s": d["wall_s"], "default_best_start": d["best_start"],
                     "wide_wall_s": w["wall_s"]})
        print(f"{doc['name']:>42}: default {d['J']:.6g}, wide {w['J']:.6g}, "
              f"ratio {d['J'] / best:.4f} ({d['wall_s']:.1f} s)", flush=True)
    ratios = np.array([r["ratio"] for r in rows])
    share = float(np.mean(ratios <= GOAL_RATIO))
    summary = {"scenarios": len(rows), "share_within_1pct": share,
               "worst_ratio": float(np.max(ratios)), "median_ratio": float(np.median(ratios)),
               "goal_share_met": share >= GOAL_SHARE,
               "goal_all_met": bool(np.max(ratios) <= GOAL_ALL),
               "default_better_than_wide": int(np.sum([r["J_default"] < r["J_wide"]
                                                       for r in rows]))}
    print(f"ratio <= {GOAL_RATIO} on {100 * share:.0f} % of {len(rows)} scenarios (goal >= "
          f"{100 * GOAL_SHARE:.0f} %: {'met' if summary['goal_share_met'] else 'NOT met'}); "
          f"worst {summary['worst_ratio']:.4f} (goal <= {GOAL_ALL}: "
          f"{'met' if summary['goal_all_met'] else 'NOT met'})")
    L = ["| scenario | trajectory | features | h [s] | N | J default | J wide | ratio |",
         "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r['name']} | {r['trajectory']} | {r['features']} | "
                 f"{r['control_period']:.3f} | {r['N']} | {r['J_default']:.6g} | "
                 f"{r['J_wide']:.6g} | {r['ratio']:.4f} |")
    _common.write_text("global.md", "\n".join(L) + "\n")
    out = {"machine": _common.machine(), "seed": SEED, "wide_starts": WIDE_STARTS,
           "summary": summary, "rows": rows}
    print("wrote", _common.write_json("global.json", out))
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
