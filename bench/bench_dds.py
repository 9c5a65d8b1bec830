"""
The closed loop over DDS: lockstep speed and accuracy, real-time odometry -> command latency.

(a) The paper scenario (``config/scenarios/epuck_line.yaml``) with ``control_period = 0.05 s``
    (60 s, 1,200 steps). K is synthesized for that scenario with ``lbfgs``
    (:data:`N_STARTS` starts instead of the scenario's 16, to keep the benchmark short),
    then :func:`ddmr_lti_controller.tools.loop.run_loop` drives simulator and controller in
    lockstep over DDS (one process, one executor, the controller with the scenario file,
    i.e. with its tracking outputs). Prints the wall time of the DDS run alone (goal
    < 2 s; median of :data:`DDS_RUNS` runs) and the largest position deviation from the
    offline prediction (:func:`rollout.metrics`).
(b) Odometry -> command latency in real-time mode: a probe publishes ``--messages``
    odometry messages (default 10,000) at ``--rate`` Hz (default 500) into the controller
    (``trigger: odom``), publish -> receipt timed with ``time.perf_counter`` in this
    process (the machinery of ``bench_load.py``; the controller runs as its own process,
    ``--controller thread`` puts it on a thread of this one). Prints p50 and p99.

Writes ``bench/results/dds.json``.

``python -m bench.bench_dds [--messages 10000] [--rate 500] [--runs 3]
[--controller process|thread]``
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

from bench import _common  # noqa: F401  (environment first)
import numpy as np

from bench import bench_load
from ddmr_lti_controller.gains import load_gains
from ddmr_lti_controller.tools.loop import run_loop
from ddmr_lti_controller.scenario import load_scenario
from ddmr_lti_controller.synthesis import run_synthesis
from ddmr_lti_controller.tools.demo import compare

CONTROL_PERIOD = 0.05  # [s]
N_STARTS = 4           # lbfgs starts of the synthesis for the 0.05 s scenario
DDS_RUNS = 3
WALL_GOAL_S = 2.0


def scenario_with_period(folder: str, h: float) -> str:
    """
    Return a copy of the paper scenario file with ``control_period: h``.

    (So that the controller's ``scenario_file`` and the run agree.)
    """
    src = os.path.join(_common.SCENARIOS, "epuck_line.yaml")
    with open(src, encoding="utf-8") as fh:
        text = fh.read()
    assert "control_period: 0.4" in text, (
        "config/scenarios/epuck_line.yaml changed: update bench_dds.py")
    path = os.path.join(folder, f"epuck_line_h{h:g}.yaml")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text.replace("control_period: 0.4", f"control_period: {h!r}"))
    return path


def lockstep(runs: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench_dds_") as tmp:
        scenario = load_scenario(scenario_with_period(tmp, CONTROL_PERIOD))
        gains_path = os.path.join(tmp, "gains.yaml")
        t0 = time.perf_counter()
        summary, _, _ = run_synthesis(scenario, gains_path, "lbfgs", n_starts=N_STARTS)
        synth_wall = time.perf_counter() - t0
        gains = load_gains(gains_path)
        results = []
        for i in range(runs):
            run = run_loop(scenario, gains_path, namespace=f"/bench_dds_{os.getpid()}_{i}")
            results.append(compare(scenario, gains, run))
    walls = [r["wall_s"] for r in results]
    devs = [r["max_trajectory_deviation"] for r in results]
    best = results[int(np.argsort(walls)[len(walls) // 2])]  # the median run
    return {
        "scenario": "config/scenarios/epuck_line.yaml with control_period 0.05 s",
        "n_steps": int(scenario.n_steps), "control_period_s": CONTROL_PERIOD,
        "synthesis": {"method": "lbfgs", "n_starts": N_STARTS, "J": summary["J"],
                      "iterations": summary.get("iterations"), "wall_s": synth_wall,
                      "K": gains.K.tolist()},
        "dds_wall_s_median": statistics.median(walls), "dds_wall_s_runs": walls,
        "wall_goal_s": WALL_GOAL_S, "goal_met": statistics.median(walls) < WALL_GOAL_S,
        "steps_per_s": scenario.n_steps / statistics.median(walls),
        "max_trajectory_deviation_m": max(devs), "max_trajectory_deviation_m_runs": devs,
        "steps": [r["steps"] for r in results],
        "offline": best["offline"], "ros": best["ros"], "offline_wall_s": best["offline_wall_s"],
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description="Lockstep DDS speed/accuracy and real-time latency.")
    ap.add_argument("--messages", type=int, default=10_000,
                    help="odometry messages of the latency measurement (default 10000)")
    ap.add_argument("--rate", type=float, default=500.0, help="their rate [Hz] (default 500)")
    ap.add_argument("--runs", type=int, default=DDS_RUNS, help="lockstep DDS runs (default 3)")
    ap.add_argument("--controller", choices=("process", "thread"), default="process",
                    help="(b): the controller as its own process (default) "
                         "or a thread of this one")
    args = ap.parse_args(argv)
    print(f"machine: {_common.machine()}, ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')}")

    ls = lockstep(max(1, args.runs))
    syn = ls["synthesis"]
    print(f"(a) lockstep, paper scenario at h = {CONTROL_PERIOD} s ({ls['n_steps']} steps); "
          f"K by lbfgs "
          f"with {syn['n_starts']} starts: J = {syn['J']:.6g} ({syn['wall_s']:.1f} s)")
    print(f"    DDS run wall time: {ls['dds_wall_s_median']:.3f} s median of "
          f"{len(ls['dds_wall_s_runs'])} "
          f"({', '.join(f'{w:.3f}' for w in ls['dds_wall_s_runs'])}); "
          f"goal < {WALL_GOAL_S:g} s: {'met' if ls['goal_met'] else 'NOT met'}; "
          f"{ls['steps_per_s']:.0f} steps/s")
    print(f"    largest deviation from the offline prediction: "
          f"{ls['max_trajectory_deviation_m']:.3g} m; "
          f"J offline {ls['offline']['J']:.9g}, over DDS {ls['ros']['J']:.9g}")

    lat = bench_load.run_load(args.messages, args.rate, controller=args.controller)
    print(f"(b) real time, {lat['sent']} odometry messages at {args.rate:g} Hz -> controller "
          f"(trigger odom, {args.controller}): {lat['answers_received']} answered, "
          f"{lat['lost']} lost; latency "
          f"p50 {lat['latency']['p50_ms']:.3f} ms, p99 {lat['latency']['p99_ms']:.3f} ms "
          f"(p95 {lat['latency']['p95_ms']:.3f}, max {lat['latency']['max_ms']:.3f} ms)")
    out = {"machine": _common.machine(), "ros_domain_id": os.environ.get("ROS_DOMAIN_ID"),
           "lockstep": ls, "latency": lat, "load_average_1min_end": os.getloadavg()[0]}
    print("wrote", _common.write_json("dds.json", out))
    return out


if __name__ == "__main__":
    main()
