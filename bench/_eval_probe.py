"""
Time one batched J + dJ/dK evaluation of whichever ``ddmr_lti_controller`` is importable.

Run by ``bench_scale.py`` as a subprocess, once with the current package and once with
the baseline commit's package first on PYTHONPATH, so that the two memory layouts are
timed by the same code on the same machine in one run. Prints one JSON object per case.

    python bench/_eval_probe.py SCENARIO FEATURES PERIOD BATCH REPEATS [...]

(the five values repeated for each case). It imports only the package's public core
(scenario, features, rollout, adjoint), which both commits share, and starts no ROS.
"""
import json
import statistics
import sys
import time

import numpy as np

from ddmr_lti_controller.adjoint import value_and_grad
from ddmr_lti_controller.features import Features
from ddmr_lti_controller.rollout import Problem
from ddmr_lti_controller.scenario import load_scenario

SEED = 0
OFFSET = np.array([0.1, -0.1, 0.3])  # [m, m, rad] added to the scenario's initial pose


def probe(path: str, features: str, period: float, batch: int, repeats: int) -> dict:
    """Median wall [s] of ``value_and_grad`` for ``batch`` random gains (one warm-up call)."""
    sc = load_scenario(path)
    # off the reference, so that J is not round-off of a zero error
    start = np.asarray(sc.initial_pose, float) + OFFSET
    sc = sc.with_changes(control_period=period, features=Features(features, sc.features.observed),
                         initial_pose=tuple(start), synthesis={"initial_gain": None})
    problem = Problem.from_scenario(sc)
    rng = np.random.default_rng(SEED)
    K = rng.uniform(-1.0, 1.0, size=(batch, 2, sc.features.dim))
    t0 = time.perf_counter()
    J, _ = value_and_grad(problem, K)  # warm-up (and every later call is the same work)
    first = time.perf_counter() - t0  # a compiled evaluation's load (or compile) counts here
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        value_and_grad(problem, K)
        times.append(time.perf_counter() - t0)
    return {"scenario": path, "features": features, "N": problem.n_steps, "batch": batch,
            "repeats": repeats, "median_s": statistics.median(times), "min_s": min(times),
            "first_call_s": first,
            "J_sum": float(np.sum(J))}


def main(argv) -> int:
    """Probe every case given on the command line (five values each)."""
    if len(argv) % 5:
        print("usage: _eval_probe.py (SCENARIO FEATURES PERIOD BATCH REPEATS)...", file=sys.stderr)
        return 2
    for i in range(0, len(argv), 5):
        path, features, period, batch, repeats = argv[i:i + 5]
        print(json.dumps(probe(path, features, float(period), int(batch), int(repeats))),
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
