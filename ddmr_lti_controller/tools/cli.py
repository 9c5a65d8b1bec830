"""
Command-line tools: ``ddmr-synthesize`` and ``ddmr-evaluate``.

Exit codes: 0 success, 1 the synthesis failed (non-finite, diverged), 2 bad
input (scenario, gains file or arguments). On failure nothing is written.
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys

import numpy as np

from ..constants import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK
from ..gains import GainsFileError, load_gains
from ..rollout import Problem, metrics
from ..scenario import METHODS, ScenarioError, load_scenario
from ..synthesis import SynthesisError, run_synthesis


class Progress:
    """
    Synthesis progress as ONE line that rewrites itself (carriage return) on a terminal.

    Nothing is written when ``stream`` is not a terminal (a log file, a pipe, CI), so
    ``--json`` output and logs stay clean. :meth:`close` ends the line.
    """

    def __init__(self, stream):
        self.stream = stream
        self.enabled = bool(getattr(stream, "isatty", lambda: False)())
        self._width = 0

    def __call__(self, iteration, J, rollouts):
        if not self.enabled:
            return
        text = f"iteration {iteration:5d}  J = {J:.6g}  rollouts = {rollouts}"
        self.stream.write("\r" + text.ljust(self._width))
        self.stream.flush()
        self._width = max(self._width, len(text))

    def close(self):
        if self.enabled and self._width:
            self.stream.write("\n")
            self.stream.flush()
            self._width = 0


def _print_summary(summary: dict, as_json: bool):
    if as_json:
        print(json.dumps(summary))
        return
    for key in ("method", "J", "initial_J", "E", "final_position_error", "max_wheel_speed",
                "iterations", "rollouts", "wall_s", "converged"):
        if key in summary:
            print(f"{key:22s} {summary[key]}")
    print(f"{'K':22s} {np.array2string(np.asarray(summary['K']), precision=6)}")
    for line in robustness_lines(summary):
        print(line)


def robustness_lines(summary: dict) -> list:
    """
    Lines on what K is worth on robots it was not fitted to, from a synthesis summary.

    The nominal J; with an ensemble, the held-out members' mean, 95th percentile and worst
    J and divergences; the spectral radius of the nominal loop linearised along the
    reference, and a warning when it is above the bound the synthesis was given.
    """
    out = [f"{'nominal J':22s} {summary['J']:.6g}"]
    held = (summary.get("ensemble") or {}).get("held_out")
    if held:
        out.append(f"{'held-out robots':22s} {held['members']} (seed {held['seed']}, stream "
                   f"{held['stream']}): mean J {held['mean_J']:.6g}, p95 {held['p95_J']:.6g}, "
                   f"worst {held['worst_J']:.6g}, {held['divergences']} diverged")
        names = held.get("held_out_trajectories")
        if names:
            out.append(f"{'held-out trajectories':22s} {len(names)}, never trained on: "
                       + "; ".join(names))
    rho = summary.get("spectral_radius")
    if rho is not None:
        out.append(f"{'spectral radius':22s} {rho:.4g}"
                   + (f" (WARNING: above spectral_radius_max = {summary['spectral_radius_max']})"
                      if summary.get("spectral_radius_exceeded") else ""))
    return out


def synthesize_main(argv=None) -> int:
    """``ddmr-synthesize SCENARIO [-o GAINS.yaml] [--method M] [--json] [--plot PNG]``."""
    ap = argparse.ArgumentParser(prog="ddmr-synthesize",
                                 description="Synthesize the constant gain K of a scenario.")
    ap.add_argument("scenario", help="scenario YAML file")
    ap.add_argument("-o", "--output", help="write the gains as a ROS 2 parameters file")
    ap.add_argument("--method", choices=METHODS, help="override synthesis.method")
    ap.add_argument("--starts", type=int, help="override synthesis.n_starts (lbfgs)")
    ap.add_argument("--json", action="store_true", help="print one JSON object to stdout")
    ap.add_argument("--plot", help="write the Fig. 3 style plot to this PNG")
    ap.add_argument("--quiet", action="store_true",
                    help="no progress line on stderr "
                         "(there is none either when stderr is not a terminal)")
    args = ap.parse_args(argv)
    if args.starts is not None and args.starts < 1:
        print("ddmr-synthesize: --starts must be >= 1", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f"ddmr-synthesize: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    progress = None if args.quiet else Progress(sys.stderr)
    try:
        try:
            made_by = " ".join(shlex.quote(a) for a in
                               ["ddmr-synthesize"] + list(sys.argv[1:] if argv is None else argv))
            summary, result, problem = run_synthesis(scenario, args.output, args.method,
                                                     args.starts, progress, command=made_by)
        finally:
            if progress is not None:
                progress.close()  # end the progress line before any other output
    except SynthesisError as exc:
        print(f"ddmr-synthesize: synthesis failed: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except OSError as exc:
        print(f"ddmr-synthesize: cannot write {args.output}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.plot:
        from ..plotting import plot_synthesis
        label = "batched evaluation (all starts)" if result.method == "lbfgs" else "iteration"
        plot_synthesis(problem, result.K, result.cost_history, args.plot,
                       title=f"{scenario.source or ''} ({result.method})", history_label=label)
    _print_summary(summary, args.json)
    return EXIT_OK


def evaluate_main(argv=None) -> int:
    """``ddmr-evaluate SCENARIO --gains GAINS.yaml [--json] [--plot PNG]``."""
    ap = argparse.ArgumentParser(prog="ddmr-evaluate",
                                 description="J, E and limits of a gains file on a scenario.")
    ap.add_argument("scenario")
    ap.add_argument("--gains", required=True, help="gains file written by ddmr-synthesize")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--plot")
    args = ap.parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
        gains = load_gains(args.gains)
        # the gains file carries its own features, saturation and robot: evaluate what the
        # controller would run
        scenario = gains.apply_to(scenario)
    except (ScenarioError, GainsFileError) as exc:
        print(f"ddmr-evaluate: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if abs(gains.control_period - scenario.control_period) > 1e-12:
        print(f"ddmr-evaluate: warning: gains were made for control_period "
              f"{gains.control_period} s, scenario uses {scenario.control_period} s",
              file=sys.stderr)
    problem = Problem.from_scenario(scenario)
    m = metrics(problem, gains.K)
    summary = {k: m[k] for k in ("J", "E", "final_position_error", "max_wheel_speed")}
    summary.update({"K": gains.K.tolist(), "features": gains.features.kind,
                    "observed": list(gains.features.observed), "saturation": gains.saturation})
    if args.plot:
        from ..plotting import plot_synthesis
        plot_synthesis(problem, gains.K, None, args.plot, title=f"{args.gains}")
    _print_summary(summary, args.json)
    return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(synthesize_main())
