"""
``ddmr-demo``: synthesize K, drive it over DDS against the simulator, compare with the prediction.

::

    ddmr-demo [SCENARIO] [--json] [--plot PNG] [--realtime] [--gains PATH]

1. Synthesizes K for the scenario (default: the paper's, ``config/scenarios/epuck_line.yaml``)
   with ``lbfgs`` and writes a gains file (in a temporary folder unless ``--gains`` names one).
2. Runs the simulator and the controller (loading that file) in one process and one
   executor, in a fresh context and a namespace of the process
   (:func:`ddmr_lti_controller.tools.loop.run_loop`): lockstep by default (the DDS run
   reproduces the offline rollout to round-off), or ``--realtime`` (50 Hz wall-clock
   simulator, timer-triggered controller, ``duration`` seconds of wall time).
3. Prints the offline prediction (:func:`rollout.metrics`) beside the DDS run: J, E,
   final position error, peak wheel speed, steps, wall time and the largest position
   difference between the two trajectories, all by the same cost functions.

DDS stays on this machine (:func:`ddmr_lti_controller.ros.environment.configure_environment`
sets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a ``ROS_DOMAIN_ID`` where unset,
before rclpy is imported). Exit codes: 0 success, 1 the synthesis or the DDS run
failed, 2 bad input.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np

from ..constants import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK
from ..gains import Gains, GainsFileError, load_gains
from ..resources import scenario_path
from ..ros.environment import configure_environment
from ..rollout import Problem, cost, metrics, position_error_integral
from ..scenario import Scenario, ScenarioError, load_scenario
from ..synthesis import SynthesisError, run_synthesis


def compare(scenario: Scenario, gains: Gains, run) -> dict:
    """
    Offline prediction against a DDS run, with the same cost functions.

    Returns
    -------
    dict
        ``offline`` and ``ros`` (each J, E, final_position_error, max_wheel_speed),
        ``max_trajectory_deviation`` [m], ``steps``, ``wall_s`` and, for the
        plot, ``reference``/``predicted``/``driven`` position arrays.

    """
    problem = Problem.from_scenario(gains.apply_to(scenario))
    t0 = time.perf_counter()
    m = metrics(problem, gains.K)
    offline_wall = time.perf_counter() - t0
    states = run.states[None]
    ros = {"J": float(cost(problem, states)[0]),
           "E": float(position_error_integral(problem, states)[0]),
           "final_position_error": float(np.linalg.norm(run.states[-1, :2]
                                                        - problem.reference[-1, :2])),
           "max_wheel_speed": float(np.max(np.abs(run.inputs))) if run.inputs.size else 0.0}
    offline = {k: float(m[k]) for k in ("J", "E", "final_position_error", "max_wheel_speed")}
    deviation = float(np.max(np.linalg.norm(run.states[:, :2] - m["states"][:, :2], axis=1)))
    return {"mode": run.mode, "offline": offline, "ros": ros,
            "max_trajectory_deviation": deviation,
            "steps": int(run.steps), "n_steps": int(problem.n_steps), "wall_s": float(run.wall_s),
            "offline_wall_s": offline_wall,
            "reference": problem.reference[:, :2], "predicted": m["states"][:, :2],
            "driven": run.states[:, :2]}


def _plot(result: dict, filename: str, title: str) -> None:
    from ..plotting import plot_paths

    paths = {"offline prediction": result["predicted"],
             f"DDS run ({result['mode']})": result["driven"]}
    plot_paths(result["reference"], paths, filename, title)


def _print_table(result: dict, gains_path: str) -> None:
    rows = [("J", "J"), ("E [m s]", "E"), ("final position error [m]", "final_position_error"),
            ("max wheel speed [rad/s]", "max_wheel_speed")]
    print(f"gains file: {gains_path}")
    print(f"{'':28s} {'offline':>16s} {'ROS 2 (' + result['mode'] + ')':>20s}")
    for label, key in rows:
        print(f"{label:28s} {result['offline'][key]:16.9g} {result['ros'][key]:20.9g}")
    print(f"{'steps':28s} {result['n_steps']:16d} {result['steps']:20d}")
    print(f"{'wall time [s]':28s} {result['offline_wall_s']:16.3f} {result['wall_s']:20.3f}")
    print(f"largest position difference between the trajectories: "
          f"{result['max_trajectory_deviation']:.3g} m")


def main(argv=None) -> int:
    """
    ``ddmr-demo [SCENARIO] [--json] [--plot PNG] [--realtime] [--gains PATH]``.

    Returns the exit code.
    """
    ap = argparse.ArgumentParser(prog="ddmr-demo", description=(
        "Synthesize K, run the controller against the simulator over DDS (one process) and "
        "compare with the offline prediction."))
    ap.add_argument("scenario", nargs="?", default=None,
                    help="scenario YAML "
                         "(default: the paper scenario config/scenarios/epuck_line.yaml)")
    ap.add_argument("--json", action="store_true", help="print one JSON object to stdout")
    ap.add_argument("--plot",
                    help="write an x-y plot (reference, prediction, DDS run) to this PNG")
    ap.add_argument("--realtime", action="store_true",
                    help="simulator at 50 Hz wall clock, timer-triggered controller")
    ap.add_argument("--gains", help="write the gains file here (default: a temporary folder)")
    args = ap.parse_args(argv)
    configure_environment()
    path = args.scenario or scenario_path("epuck_line.yaml")
    try:
        scenario = load_scenario(path)
    except ScenarioError as exc:
        print(f"ddmr-demo: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    with tempfile.TemporaryDirectory(prefix="ddmr_demo_") as tmp:
        gains_path = args.gains or os.path.join(tmp, "gains.yaml")
        try:
            summary, _, _ = run_synthesis(scenario, gains_path, "lbfgs")
            gains = load_gains(gains_path)
        except SynthesisError as exc:
            print(f"ddmr-demo: synthesis failed: {exc}", file=sys.stderr)
            return EXIT_FAILED
        except (OSError, GainsFileError) as exc:
            print(f"ddmr-demo: cannot write/read {gains_path}: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        if not args.json:
            print(f"synthesized K = {np.array2string(gains.K, precision=6)} "
                  f"(J = {summary['J']:.6g}, {summary['wall_s']:.2f} s); "
                  f"running {scenario.n_steps} steps over DDS "
                  f"({'real time' if args.realtime else 'lockstep'}, ROS_DOMAIN_ID="
                  f"{os.environ['ROS_DOMAIN_ID']})...", flush=True)
        from .loop import LoopError, run_loop  # rclpy only after configure_environment()

        try:
            run = run_loop(scenario, gains_path, realtime=args.realtime,
                           namespace=f"/ddmr_demo_{os.getpid()}")
        except LoopError as exc:
            print(f"ddmr-demo: DDS run failed: {exc}", file=sys.stderr)
            return EXIT_FAILED
        result = compare(scenario, gains, run)
        if args.plot:
            _plot(result, args.plot, f"{os.path.basename(path)}: offline vs ROS 2 ({run.mode})")
        if args.json:
            out = {k: result[k] for k in ("mode", "offline", "ros", "max_trajectory_deviation",
                                          "steps", "wall_s")}
            out["K"] = gains.K.tolist()
            if args.gains:
                out["gains_file"] = args.gains
            print(json.dumps(out))
        else:
            _print_table(result, args.gains or "(temporary)")
    return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
