"""
Fleets of 1 to 50 robots in real time: process layout, discovery, timing and tracking.

Each run is ``ddmr-fleet`` (:func:`ddmr_lti_controller.tools.fleet.run`) on a shipped fleet
file: the first N robots of ``config/fleet/epuck2_50.yaml`` (h = 0.064 s, the e-puck2
profile: its driver's 15.625 Hz loop, one loop of latency, 1000-count encoders) or of
``config/fleet/paper_50.yaml`` (h = 0.4 s, a 50 Hz simulator and the controller's timer).
Each robot has its own simulator and controller node, in ``epuck_sim_fleet`` and
``lti_controller_fleet`` processes of G robots each, and tracks its own Path for
:data:`SECONDS` s. Compared in one run of this script:

- N = 1, 10, 25, 50 robots;
- layouts G = 1 (a process per robot and node: 2 N processes), 10 and 50 robots per
  process (G >= N is one simulator and one controller process);
- simple discovery (every participant with every other, on loopback) against the Fast
  DDS discovery server (started by the tool on 127.0.0.1, every process its client).

Measured per run: CPU time of all the fleet's processes over the tracked part (the Path
and 1 s after it), per robot in % of one core; the time from launching the processes until
every robot's controller answered its odometry and every Path had its subscriber
("discovered", which includes starting the processes); while the robots track their Paths,
the worst time any simulator went without a new command (to a tick), the stops by
``cmd_timeout`` (0.5 s) and the late ticks (a tick more than two periods after the
previous one); and each robot's distance from the offline prediction of its own loop
(:func:`tools.fleet.predicted_deviation`), at the end and at worst. The same figures over
the whole run (connecting and shutting down included) are in the JSON (``whole_run``).

Goals, for 50 robots at h = 0.064 s: real time (no late tick), 0 stops, worst command gap
< 0.25 s, every robot within 2 cm of its prediction at the end, all discovered within 10 s.

Writes bench/results/fleet.json and fleet.md (results are written after each run).
``python -m bench.bench_fleet [--periods 0.064 0.4] [--robots 1 10 25 50]
[--layouts 1 10 50] [--discovery simple server] [--seconds 20]``
"""
import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

from bench import _common  # noqa: F401  (environment first)

from ddmr_lti_controller.tools import fleet as ft

FLEETS = {0.064: "epuck2_50.yaml", 0.4: "paper_50.yaml"}
SECONDS = 20.0
ROBOTS = (1, 10, 25, 50)
LAYOUTS = (1, 10, 50)
GOALS = dict(max_gap_s=0.25, prediction_m=0.02, discovered_s=10.0)
#: Longest wait [s] for a fleet to connect: long enough to measure a slow discovery
#: (100 processes starting on 2 cores) rather than cut it off.
CONNECT_TIMEOUT = 240.0
#: Longest run [s] beyond the Path: connecting, starting and stopping the processes.
RUN_TIMEOUT = 600.0
#: Wait [s] for an overdue run to stop its processes and write its report after SIGTERM.
STOP_GRACE = 120.0
#: Problems shown per run in fleet.md (a run of 100 processes can report one per process).
SHOWN_PROBLEMS = 6


def free_udp_port() -> int:
    """Return a UDP port of 127.0.0.1 nobody uses now (for a discovery server)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def one_run(period: float, n: int, per: int, discovery: str, seconds: float) -> dict:
    """
    Run N robots at ``period``, ``per`` per process, and return the run's figures.

    Each run is the ``ddmr-fleet`` command in a process of its own: Fast DDS reads
    ``ROS_DISCOVERY_SERVER`` once per process, so runs with and without the server cannot
    share one.
    """
    path = os.path.join(_common.ROOT, "config", "fleet", FLEETS[period])
    fleet = ft.load_fleet(path)
    run_dir = tempfile.mkdtemp(prefix="bench-fleet-")
    report_file = os.path.join(run_dir, "report.json")
    argv = [os.path.join(os.path.dirname(sys.executable), "ddmr-fleet"), path, "--robots",
            str(n), "--robots-per-process", str(per), "--duration", str(seconds),
            "--run-dir", run_dir, "--report", report_file,
            "--connect-timeout", str(CONNECT_TIMEOUT)]
    if discovery == "server":
        argv += ["--discovery-server", str(free_udp_port())]
    wall = time.monotonic()
    tool_log = os.path.join(run_dir, "ddmr-fleet.log")
    overdue = []
    try:
        with open(tool_log, "wb") as out:
            tool = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT)
            try:
                tool.wait(RUN_TIMEOUT + seconds)
            except subprocess.TimeoutExpired:
                overdue = stop_overdue(tool, tool_log)
        try:
            with open(report_file, encoding="utf-8") as fh:
                report = json.load(fh)
        except OSError:
            report = dict(robots=[], processes=[], connected_s=None, problems=[])
        report["problems"] = overdue + report["problems"]
    finally:
        shutil.rmtree(run_dir, ignore_errors=True)
    rows = report["robots"] or [{} for _ in range(n)]
    window = fleet.start_in + seconds + ft.RUN_PAST_END  # what the CPU times cover
    cpu = [p["cpu_s"] for p in report["processes"]]
    total_cpu = sum(c for c in cpu if c is not None)

    def worst(key):
        values = [r[key] for r in rows if r.get(key) is not None]
        return max(values) if len(values) == len(rows) else None

    out = dict(period_s=period, robots=n, robots_per_process=per, discovery=discovery,
               processes=len(report["processes"]), seconds=seconds,
               cpu_percent_of_one_core_per_robot=100.0 * total_cpu / window / n,
               cpu_percent_of_machine=100.0 * total_cpu / window / os.cpu_count(),
               discovered_s=report.get("connected_s"),
               discovered_robots=report.get("connected_robots"),
               max_command_gap_s=worst("on_path_max_gap_s"),
               stale_stops=sum(r.get("on_path_stops", 0) for r in rows),
               late_ticks=sum(r.get("on_path_late_ticks", 0) for r in rows),
               whole_run=dict(max_command_gap_s=worst("max_command_gap_s"),
                              stale_stops=sum(r.get("stale_stops", 0) for r in rows),
                              late_ticks=sum(r.get("late_ticks", 0) for r in rows)),
               prediction_final_max_m=worst("prediction_final_m"),
               prediction_max_m=worst("prediction_max_m"),
               final_error_max_m=worst("final_error_m"),
               problems=report["problems"], wall_s=time.monotonic() - wall)
    out["goals_met"] = goals_met(out)
    return out


def stop_overdue(tool, tool_log: str) -> list:
    """
    Stop a ``ddmr-fleet`` run that did not end in time; return what it was waiting for.

    SIGUSR1 first (the tool prints its threads' stacks), then SIGTERM (it stops its
    processes and writes its report), then, after :data:`STOP_GRACE` s, SIGKILL.
    """
    tool.send_signal(signal.SIGUSR1)
    time.sleep(2.0)
    with open(tool_log, "rb") as fh:
        text = fh.read().decode("utf-8", "replace")
    stack = [line.strip() for line in text.splitlines() if line.strip().startswith("File ")]
    tool.terminate()
    try:
        tool.wait(STOP_GRACE)
        how = "stopped by SIGTERM"
    except subprocess.TimeoutExpired:
        tool.kill()
        tool.wait()
        how = f"killed {STOP_GRACE:g} s after SIGTERM"
    where = f"; it waited in: {' < '.join(stack[:4])}" if stack else ""
    return [f"the run did not end within its Path + {RUN_TIMEOUT:g} s of its launch "
            f"({how}){where}"]


def goals_met(r: dict) -> bool:
    """Tell whether a run meets every goal of the module docstring."""
    return (not r["problems"] and r["late_ticks"] == 0 and r["stale_stops"] == 0
            and r["max_command_gap_s"] is not None and r["max_command_gap_s"] < GOALS["max_gap_s"]
            and r["prediction_final_max_m"] is not None
            and r["prediction_final_max_m"] <= GOALS["prediction_m"]
            and r["discovered_s"] is not None and r["discovered_s"] <= GOALS["discovered_s"])


def plan(periods, counts, layouts, discoveries) -> list:
    """Return the runs ``(period, N, G, discovery)``, the 50 robots at 0.064 s first."""
    runs = []
    for period in periods:
        for n in sorted(counts, reverse=True):
            shown = sorted({min(g, n) for g in layouts})
            for g in shown:
                for d in discoveries:
                    runs.append((period, n, g, d))
    return runs


def _key(r: dict) -> tuple:
    """Return the ``(period, N, G, discovery)`` of a result row (as :func:`plan` has them)."""
    return (r["period_s"], r["robots"], r["robots_per_process"], r["discovery"])


def discovered(r: dict) -> str:
    """Return the discovery time, or how many robots connected when not all did."""
    if r["discovered_s"] is not None:
        return format(r["discovered_s"], ".1f")
    if r.get("discovered_robots") is not None:
        return f"{r['discovered_robots']} of {r['robots']} in {CONNECT_TIMEOUT:g} s"
    return "-"


def _order(r: dict) -> tuple:
    """Sort key of a result row: as :func:`plan` runs the whole grid."""
    return (r["period_s"], -r["robots"], r["robots_per_process"], r["discovery"] != "simple")


def _fmt(v, fmt):
    return "-" if v is None else format(v, fmt)


def markdown(results: dict) -> str:
    rows = ["# Fleets in real time: layouts, discovery, timing and tracking", "",
            f"Machine: {results['machine']}. Command: `python -m bench.bench_fleet`. "
            f"Each robot tracks its own Path for {results['seconds']:g} s; CPU is of all the "
            "fleet's processes over that part, per robot in % of one core. Goals for 50 "
            "robots at h = 0.064 s: no late tick, 0 stops, worst command gap < 0.25 s, every "
            "robot within 2 cm of its offline prediction at the end, discovered within 10 s.",
            "",
            "| h [s] | robots | per process | processes | discovery | CPU / robot [% core] "
            "| machine [%] | discovered [s] | worst gap [s] | stops | late ticks "
            "| vs prediction end / worst [mm] | goals |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results["runs"]:
        pred = (f"{_fmt(r['prediction_final_max_m'] and 1e3 * r['prediction_final_max_m'], '.1f')}"
                f" / {_fmt(r['prediction_max_m'] and 1e3 * r['prediction_max_m'], '.1f')}")
        rows.append(
            f"| {r['period_s']:g} | {r['robots']} | {r['robots_per_process']} | "
            f"{r['processes']} | {r['discovery']} | "
            f"{r['cpu_percent_of_one_core_per_robot']:.1f} | {r['cpu_percent_of_machine']:.0f} | "
            f"{discovered(r)} | {_fmt(r['max_command_gap_s'], '.3f')} | "
            f"{r['stale_stops']} | {r['late_ticks']} | {pred} | "
            f"{'met' if r['goals_met'] else 'missed'} |")
    problems = [r for r in results["runs"] if r["problems"]]
    if problems:
        rows += ["", f"Problems the runs reported (at most {SHOWN_PROBLEMS} per run here, all "
                 "in fleet.json):", ""]
    for r in problems:
        where = (f"- h {r['period_s']:g}, {r['robots']} robots, {r['robots_per_process']} per "
                 f"process, {r['discovery']}: ")
        rows += [where + p for p in r["problems"][:SHOWN_PROBLEMS]]
        if len(r["problems"]) > SHOWN_PROBLEMS:
            rows.append(where + f"and {len(r['problems']) - SHOWN_PROBLEMS} more")
    return "\n".join(rows) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--periods", type=float, nargs="+", default=sorted(FLEETS),
                    choices=sorted(FLEETS))
    ap.add_argument("--robots", type=int, nargs="+", default=list(ROBOTS))
    ap.add_argument("--layouts", type=int, nargs="+", default=list(LAYOUTS))
    ap.add_argument("--discovery", nargs="+", default=["simple", "server"],
                    choices=["simple", "server"])
    ap.add_argument("--seconds", type=float, default=SECONDS)
    ap.add_argument("--append", action="store_true",
                    help="keep the runs of bench/results/fleet.json that this one does not redo")
    args = ap.parse_args(argv)
    runs = plan(args.periods, args.robots, args.layouts, args.discovery)
    results = dict(machine=_common.machine(), seconds=args.seconds, runs=[])
    kept = []
    if args.append and os.path.exists(os.path.join(_common.RESULTS, "fleet.json")):
        with open(os.path.join(_common.RESULTS, "fleet.json"), encoding="utf-8") as fh:
            kept = [r for r in json.load(fh)["runs"] if _key(r) not in set(runs)]
    done = []
    for period, n, g, d in runs:
        r = one_run(period, n, g, d, args.seconds)
        done.append(r)
        results["runs"] = sorted(kept + done, key=_order)
        per_robot = r["cpu_percent_of_one_core_per_robot"]
        print(f"h={period:g} N={n} G={g} {d}: CPU/robot {per_robot:.1f} % core, discovered "
              f"{_fmt(r['discovered_s'], '.1f')} s, gap "
              f"{_fmt(r['max_command_gap_s'], '.3f')} s, stops {r['stale_stops']}, late "
              f"{r['late_ticks']}, prediction end {_fmt(r['prediction_final_max_m'], '.4f')} m"
              f" -> {'met' if r['goals_met'] else 'missed'} ({r['wall_s']:.0f} s)", flush=True)
        _common.write_json("fleet.json", results)
        _common.write_text("fleet.md", markdown(results))


if __name__ == "__main__":
    main()
