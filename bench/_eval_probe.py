"""
Time one batched J + dJ/dK evaluation, compiled kernel against the NumPy oracle.

Run by ``bench_scale.py`` as a subprocess per case, so that the first call (the
kernel's load from its cache, or its compilation) is measured in a fresh process. In
that process the compiled evaluation (:func:`kernel.value_and_grad`) and the vectorised
NumPy adjoint of the test suite (``numpy_oracle.numpy_value_and_grad``,
``test/numpy_oracle.py``) are called in turn, alternating, on the same gains. Prints one
JSON object per case.

    PYTHONPATH=test python -m bench._eval_probe SCENARIO FEATURES PERIOD BATCH REPEATS [...]

(the five values repeated for each case; ``numpy_oracle`` is imported from the repository's
``test/`` folder, which ``bench_scale.py`` puts on the probe's ``PYTHONPATH``). It starts no
ROS.
"""
import json
import statistics
import sys
import time

import numpy as np
from numpy_oracle import numpy_value_and_grad

from ddmr_lti_controller.features import Features
from ddmr_lti_controller.kernel import value_and_grad
from ddmr_lti_controller.rollout import Problem
from ddmr_lti_controller.scenario import load_scenario

SEED = 0
OFFSET = np.array([0.1, -0.1, 0.3])  # [m, m, rad] added to the scenario's initial pose


def probe(path: str, features: str, period: float, batch: int, repeats: int) -> dict:
    """Median wall [s] of the kernel and of the oracle for ``batch`` random gains."""
    sc = load_scenario(path)
    # off the reference, so that J is not round-off of a zero error
    start = np.asarray(sc.initial_pose, float) + OFFSET
    sc = sc.with_changes(control_period=period, features=Features(features, sc.features.observed),
                         initial_pose=tuple(start), synthesis={"initial_gain": None})
    problem = Problem.from_scenario(sc)
    rng = np.random.default_rng(SEED)
    K = rng.uniform(-1.0, 1.0, size=(batch, 2, sc.features.dim))
    t0 = time.perf_counter()
    J, G = value_and_grad(problem, K)  # the kernel's first call: its load (or compile)
    first = time.perf_counter() - t0
    J_oracle, G_oracle = numpy_value_and_grad(problem, K)
    times = {"kernel": [], "oracle": []}
    for _ in range(repeats):  # alternating, so that both see the same machine
        for name, fn in (("kernel", value_and_grad), ("oracle", numpy_value_and_grad)):
            t0 = time.perf_counter()
            fn(problem, K)
            times[name].append(time.perf_counter() - t0)
    scale = np.maximum(np.abs(G_oracle), 1.0)
    return {"scenario": path, "features": features, "N": problem.n_steps, "batch": batch,
            "repeats": repeats, "median_s": statistics.median(times["kernel"]),
            "min_s": min(times["kernel"]), "oracle_median_s": statistics.median(times["oracle"]),
            "oracle_min_s": min(times["oracle"]), "first_call_s": first,
            "J_relative_difference": float(np.max(np.abs(J - J_oracle) / np.abs(J_oracle))),
            "gradient_scaled_difference": float(np.max(np.abs(G - G_oracle) / scale))}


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
