"""
``ddmr-fleet``: run many robots from one fleet file, and report each robot's tracking.

::

    ddmr-fleet FLEET.yaml [--robots N] [--robots-per-process G] [--duration S]
               [--run-dir DIR] [--report REPORT.json]

The fleet file names a robot profile of ``config/robots/`` and lists the robots::

    fleet:
      profile: epuck2            # config/robots/<profile> (or a folder of the same files)
      robots_per_process: 10     # robots per epuck_sim_fleet / lti_controller_fleet process
      start_in: 2.0              # [s] the Paths start this long after every robot connected
      duration: 20.0             # [s] of each Path (default: the profile scenario's)
      max_tracking_error: 0.5    # [m] each controller's divergence guard (0: off)
      robots:
        - namespace: /robot_0
          initial_pose: [0.0, -0.45, 0.2]           # [m, m, rad] in the robot's odom frame
          reference: {shift: [0.0, 0.0]}            # the profile scenario's trajectory,
                                                    # moved by [dx m, dy m]
          simulator: {wheel_radius_scale: [1.02, 0.98]}   # optional epuck_sim parameters
        - namespace: /robot_1
          initial_pose: [1.0, -0.45, 0.2]
          reference: {scenario: my_path.yaml, shift: [1.0, 0.0]}  # another scenario's
        - namespace: /robot_2
          initial_pose: [0.0, 0.0, 0.0]
          reference: {poses: [[0.0, 0.0, 0.0, 0.0], [10.0, 0.5, 0.0, 0.0]]}  # [t s, x, y, th]

It starts ``ceil(N / G)`` ``epuck_sim_fleet`` processes and as many
``lti_controller_fleet`` processes, each hosting G robots, from the profile's simulator
and controller files plus one parameter file per process with each robot's block
(``/robot_0/epuck_sim:``). Playing a real robot instead: leave its namespace out of the
simulators (``--no-simulator`` runs the controllers only). Once every robot's controller
answers its odometry, each robot gets its own Path on ``<ns>/lti_controller/reference``,
stamped from ``start_in`` seconds on. The run ends after the Paths' last stamp plus 1 s,
or at Ctrl-C (not an error): the simulators stop first, then the controllers, and each
simulator's summary (``summary_file``) gives per robot: the commands received, and while it
tracked its Path the longest time without a new command (to a tick), the stops by
``cmd_timeout`` and the late ticks; the position error at the end, and the distance from
the offline prediction of that robot's loop (the one model, from the pose and time the
Path found it: :func:`predicted_deviation`). The report (``--report``) has the same over
the whole run too (connecting and shutting down included).

Every process logs into the run folder (``--run-dir``, default a new temporary folder,
kept). ``--dry-run`` writes the parameter files there and prints the commands that start
the fleet (to run them by hand, or beside real robots). Exit code 0; 1 when a process
ended early or not with 0, or a robot never connected; 2 for a fleet file that is
invalid (the message names the robot and the field). ``kill -USR1`` on the tool's
process prints where each of its threads is (to see what a run that does not end waits
for).
"""
from __future__ import annotations

import argparse
import faulthandler
import functools
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field

import numpy as np
import yaml

from ..constants import EXIT_BAD_INPUT, NS_PER_S

#: Largest fleet file read [bytes].
MAX_FILE_BYTES = 4 * 1024 * 1024
#: Most robots of one fleet.
MAX_ROBOTS = 1000
#: Longest wait [s] for every robot's controller to answer its odometry.
CONNECT_TIMEOUT = 60.0
#: Longest wait [s] for one process to end after SIGTERM (then SIGKILL).
STOP_TIMEOUT = 15.0
#: Seconds past the Paths' last stamp the run goes on by itself.
RUN_PAST_END = 1.0
#: Sample spacing [s] of a Path and of the trajectory the prediction follows.
PREDICTION_SAMPLE = 0.005
SIM_EXE, CTL_EXE = "epuck_sim_fleet", "lti_controller_fleet"
ROBOT_DIR = os.path.join("config", "robots")


class FleetError(ValueError):
    """An invalid fleet file; the message names the robot and the field."""


@dataclass
class Robot:
    """One robot of a fleet: its namespace, start, reference and parameter overrides."""

    namespace: str
    initial_pose: list
    trajectory: object          # trajectory.Trajectory of the reference (t = 0 at its start)
    seed: int
    simulator: dict = field(default_factory=dict)
    controller: dict = field(default_factory=dict)

    @property
    def slug(self) -> str:
        """
        Return the namespace as a file name (``/lab/robot_7`` -> ``lab.robot_7``).

        A ROS name holds no ``.``, so no two namespaces give one file name.
        """
        return self.namespace.strip("/").replace("/", ".")


@dataclass
class Fleet:
    """A validated fleet file (:func:`load_fleet`)."""

    profile_dir: str
    scenario: object            # the profile's Scenario
    robots: list
    robots_per_process: int = 10
    start_in: float = 2.0
    duration: float = 0.0
    max_tracking_error: float = 0.5

    def file(self, name: str) -> str:
        return os.path.join(self.profile_dir, name)


def _number(value, what: str, low=-1e9, high=1e9) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or not low <= value <= high:
        raise FleetError(f"{what} must be a number in [{low:g}, {high:g}], got {value!r}")
    return float(value)


def _numbers(value, what: str, length: int) -> list:
    if not isinstance(value, (list, tuple)) or len(value) != length:
        raise FleetError(f"{what} must be a list of {length} numbers, got {value!r}"[:300])
    return [_number(v, f"{what}[{i}]") for i, v in enumerate(value)]


def _profile_dir(name: str, base: str) -> str:
    from ..resources import resolve_path, share_directory
    try:
        if os.sep in name or name.startswith("package://"):
            folder = resolve_path(name) if name.startswith("package://") else \
                os.path.join(base, name)
        else:
            folder = os.path.join(share_directory(), ROBOT_DIR, name)
    except ValueError as exc:  # ResourceError: a package that is not installed
        raise FleetError(f"fleet.profile {name!r}: {exc}") from None
    for needed in ("scenario.yaml", "gains.yaml", "epuck_sim.yaml", "lti_controller.yaml"):
        if not os.path.isfile(os.path.join(folder, needed)):
            raise FleetError(f"fleet.profile {name!r}: {folder} has no {needed} (a profile "
                             "folder holds scenario.yaml, gains.yaml, epuck_sim.yaml and "
                             "lti_controller.yaml)")
    return folder


def _reference(entry, where: str, base: str, profile_scenario):
    """Return the trajectory of a robot's ``reference`` entry."""
    from ..scenario import ScenarioError, load_scenario
    from ..trajectory import Samples
    entry = {} if entry is None else entry
    if not isinstance(entry, dict) or set(entry) - {"scenario", "shift", "poses"}:
        raise FleetError(f"{where}.reference must be a mapping of scenario, shift or poses, "
                         f"got {entry!r}"[:300])
    if "poses" in entry:
        if set(entry) != {"poses"}:
            raise FleetError(f"{where}.reference: poses stands alone (no scenario or shift)")
        poses = entry["poses"]
        if not isinstance(poses, list) or not 2 <= len(poses) <= 100_000:
            raise FleetError(f"{where}.reference.poses must list 2 to 100000 [t, x, y, theta]")
        rows = np.array([_numbers(p, f"{where}.reference.poses[{i}]", 4)
                         for i, p in enumerate(poses)])
        if np.any(np.diff(rows[:, 0]) <= 0.0) or rows[0, 0] != 0.0:
            raise FleetError(f"{where}.reference.poses: the times must start at 0 and rise")
        return Samples(*(tuple(rows[:, k]) for k in range(4)))
    scenario = profile_scenario
    if "scenario" in entry:
        path = str(entry["scenario"])
        path = path if os.path.isabs(path) or path.startswith("package://") else \
            os.path.join(base, path)
        try:
            from ..resources import resolve_path
            scenario = load_scenario(resolve_path(path))
        except (OSError, ScenarioError) as exc:
            raise FleetError(f"{where}.reference.scenario: {exc}") from None
    shift = _numbers(entry.get("shift", [0.0, 0.0]), f"{where}.reference.shift", 2)
    return Shifted(scenario.trajectory, shift)


class Shifted:
    """A trajectory moved by ``[dx m, dy m]`` (its headings unchanged)."""

    def __init__(self, trajectory, shift):
        self.trajectory, self.shift = trajectory, np.array([shift[0], shift[1], 0.0])

    def pose(self, t):
        return self.trajectory.pose(t) + self.shift


def load_fleet(path: str) -> Fleet:
    """Read and validate a fleet file (module docstring); raises :class:`FleetError`."""
    from ..ros.param_table import namespaces_problem
    from ..scenario import load_scenario
    try:
        if os.path.getsize(path) > MAX_FILE_BYTES:
            raise FleetError(f"{path}: larger than {MAX_FILE_BYTES} bytes")
        with open(path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh)
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise FleetError(f"{path}: {exc}") from None
    top = doc.get("fleet") if isinstance(doc, dict) else None
    if not isinstance(top, dict):
        raise FleetError(f"{path}: needs a mapping 'fleet:' (module docstring of ddmr-fleet)")
    known = {"profile", "robots_per_process", "start_in", "duration", "max_tracking_error",
             "robots"}
    if set(top) - known:
        raise FleetError(f"fleet: unknown keys {sorted(set(top) - known)}; known: "
                         f"{sorted(known)}")
    base = os.path.dirname(os.path.abspath(path))
    folder = _profile_dir(str(top.get("profile", "epuck2")), base)
    try:
        scenario = load_scenario(os.path.join(folder, "scenario.yaml"))
    except (OSError, ValueError) as exc:  # ScenarioError
        raise FleetError(f"fleet.profile: {exc}") from None
    listed = top.get("robots")
    if not isinstance(listed, list) or not 1 <= len(listed) <= MAX_ROBOTS:
        raise FleetError(f"fleet.robots must list 1 to {MAX_ROBOTS} robots")
    robots = []
    for i, entry in enumerate(listed):
        where = f"fleet.robots[{i}]"
        keys = {"namespace", "initial_pose", "reference", "seed", "simulator", "controller"}
        if not isinstance(entry, dict) or set(entry) - keys or "namespace" not in entry:
            raise FleetError(f"{where} must be a mapping with namespace and any of "
                             f"{sorted(keys - {'namespace'})}, got {entry!r}"[:300])
        for part in ("simulator", "controller"):
            if not isinstance(entry.get(part, {}), dict):
                raise FleetError(f"{where}.{part} must be a mapping of parameters")
        robots.append(Robot(
            str(entry["namespace"]),
            _numbers(entry.get("initial_pose", list(scenario.initial_pose)),
                     f"{where}.initial_pose", 3),
            _reference(entry.get("reference"), where, base, scenario),
            int(_number(entry.get("seed", i), f"{where}.seed", 0, 2**31 - 1)),
            dict(entry.get("simulator", {})), dict(entry.get("controller", {}))))
    reason = namespaces_problem([r.namespace for r in robots])
    if reason is not None:
        raise FleetError(f"fleet.robots: the namespaces {reason}")
    return Fleet(folder, scenario, robots,
                 int(_number(top.get("robots_per_process", 10), "fleet.robots_per_process",
                             1, 256)),
                 _number(top.get("start_in", 2.0), "fleet.start_in", 0.0, 3600.0),
                 _number(top.get("duration", scenario.duration), "fleet.duration",
                         scenario.control_period, 86400.0),
                 _number(top.get("max_tracking_error", 0.5), "fleet.max_tracking_error", 0.0,
                         1e6))


# --------------------------------------------------------------------------- parameters

def profile_parameters(fleet: Fleet, node: str) -> dict:
    """
    Return the ``/**/<node>`` parameters of the profile's file of ``node``.

    A shallow copy of what is read once per file: change its keys, not its lists.
    """
    path = fleet.file(f"{node}.yaml")
    return dict(_node_block(path, _version(path), node))


def _version(path: str) -> tuple:
    """Return what tells two contents of ``path`` apart for the caches below."""
    try:
        st = os.stat(path)
    except OSError:
        return (None, None)  # the reader names the missing file
    return (st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=16)
def _node_block(path: str, version: tuple, node: str) -> dict:
    """Read the ``/**/<node>`` parameters of ``path`` once (50 robots share one file)."""
    with open(path, encoding="utf-8") as fh:
        doc = yaml.safe_load(fh)
    try:
        return dict(doc[f"/**/{node}"]["ros__parameters"])
    except (KeyError, TypeError):
        raise FleetError(f"{path}: no '/**/{node}: ros__parameters:' block") from None


def _gains(path: str):
    """Load the gains file ``path`` once while it is unchanged (robots share the profile's)."""
    return _load_gains(path, _version(path))


@functools.lru_cache(maxsize=16)
def _load_gains(path: str, version: tuple):
    from ..gains import load_gains
    gains = load_gains(path)
    gains.K.setflags(write=False)  # shared by every robot that reads it
    return gains


def simulator_settings(fleet: Fleet, robot: Robot) -> dict:
    """Return every ``epuck_sim`` parameter of ``robot``: defaults, profile, its own."""
    from ..ros.params import SIMULATOR
    out = {p.name: p.default for p in SIMULATOR}
    out.update(profile_parameters(fleet, "epuck_sim"))
    out.update(robot.simulator)
    out.update(initial_pose=list(robot.initial_pose), seed=robot.seed)
    return out


def parameter_files(fleet: Fleet, group: list, index: int, run_dir: str) -> dict:
    """
    Write the parameter files of process group ``index``; return their paths by node.

    Each file holds the host's ``robots`` (the host renamed ``<exe>_<index>``) and one
    block per robot after the profile's ``/**/`` block, which it overrides.
    """
    paths = {}
    for exe, node in ((SIM_EXE, "epuck_sim"), (CTL_EXE, "lti_controller")):
        doc = {f"/{exe}_{index}": {"ros__parameters": {
            "robots": [r.namespace for r in group]}}}
        for r in group:
            if node == "epuck_sim":
                own = dict(r.simulator, initial_pose=list(r.initial_pose), seed=r.seed,
                           summary_file=os.path.join(run_dir, f"{r.slug}.json"))
            else:
                own = dict({"reference_topic": True,
                            "max_tracking_error": fleet.max_tracking_error}, **r.controller)
            doc[f"{r.namespace}/{node}"] = {"ros__parameters": own}
        paths[node] = os.path.join(run_dir, f"{node}_{index}.yaml")
        with open(paths[node], "w", encoding="utf-8") as fh:
            yaml.safe_dump(doc, fh, sort_keys=False)
    return paths


def executable(name: str) -> str:
    """
    Return the path of the package's executable ``name``.

    Looked up beside this tool (``lib/ddmr_lti_controller/`` in a colcon install, the
    venv's ``bin``), beside the Python that runs it, then on ``PATH``.
    """
    for folder in (os.path.dirname(os.path.abspath(sys.argv[0])),
                   os.path.dirname(sys.executable)):
        path = os.path.join(folder, name)
        if os.path.isfile(path) and os.access(path, os.X_OK):
            return path
    found = shutil.which(name)
    if found is None:
        raise FleetError(f"{name} not found beside {sys.argv[0]}, {sys.executable} or on PATH "
                         "(install the package: make venv, or colcon build)")
    return found


def commands(fleet: Fleet, robots: list, per_process: int, run_dir: str,
             simulators: bool = True) -> list:
    """Return ``(name, argv)`` of every process of the run, simulators first."""
    groups = [robots[i:i + per_process] for i in range(0, len(robots), per_process)]
    out = {SIM_EXE: [], CTL_EXE: []}
    for g, group in enumerate(groups):
        files = parameter_files(fleet, group, g, run_dir)
        for exe, node in ((SIM_EXE, "epuck_sim"), (CTL_EXE, "lti_controller")):
            argv = [executable(exe), "--ros-args", "-r",
                    f"{exe}:__node:={exe}_{g}", "--params-file", fleet.file(f"{node}.yaml"),
                    "--params-file", files[node]]
            out[exe].append((f"{exe}_{g}", argv))
    return (out[SIM_EXE] if simulators else []) + out[CTL_EXE]


# --------------------------------------------------------------------------- the report

def process_cpu_seconds(pid: int):
    """Return the user + system CPU time [s] of process ``pid`` (Linux /proc), or None."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def predicted_deviation(fleet: Fleet, robot: Robot, ticks: np.ndarray, start_ns: int,
                        seconds: float):
    """
    Return ``(final, max)`` distance [m] of the robot from the offline prediction of its loop.

    The prediction is the rollout of the profile's K, features and feed-forward by the one
    model (:func:`rollout.simulate`), with the simulator's plant of this robot
    (:meth:`Simulator.offline_plant`), from the first law run on the Path (its true pose,
    and the reference from that instant on), compared with the ticks over ``seconds``:

    * trigger ``odom``: the law runs on the odometry of each tick, so the first law run
      on the Path is the first tick at or after its start ``start_ns`` (exact);
    * trigger ``timer``: the law runs on the controller's own timer (its pose predicted to
      that instant): the first command on the Path acts within the first tick whose wheel
      speeds are not zero, ``actuation_latency`` after the law ran, so the law ran half
      a tick before that tick's stamp minus the latency (known to half a tick).

    The plant effects without random draws (wheel radii and base, latency, lag, encoders)
    are replayed exactly; with ``wheel_slip`` the rollout draws the factors from the
    simulator's seed as from its first tick, not from the tick the Path found, and the
    odometry noise is not replayed, so the prediction is then approximate. A robot's own
    ``gains_file`` is used when its ``controller`` entry sets one. None when no law ran on
    the Path.
    """
    from ..rollout import Problem, simulate
    from ..trajectory import Samples
    from ddmr_sim.simulator import Simulator

    settings = simulator_settings(fleet, robot)
    sim = Simulator.from_settings(settings)
    trigger = dict(profile_parameters(fleet, "lti_controller"), **robot.controller).get(
        "trigger", "odom")
    if trigger == "odom":
        after = np.nonzero(ticks[:, 0] >= start_ns)[0]
        if after.size < 2:
            return None
        j = int(after[0])
        law_ns, pose0 = ticks[j, 0], ticks[j, 1:4]
    else:
        moving = np.nonzero((ticks[:, 0] >= start_ns) & np.any(ticks[:, 4:6] != 0.0, axis=1))[0]
        if moving.size < 2 or moving[0] == 0:
            return None
        j = int(moving[0])
        law_ns = ticks[j, 0] - (0.5 / float(settings["rate"]) + sim.actuation_latency) * NS_PER_S
        pose0 = ticks[j - 1, 1:4]  # at rest until the first command acted
    phase = (law_ns - start_ns) / NS_PER_S
    h = fleet.scenario.control_period
    n = int(round(seconds / h))
    t = np.arange(0.0, seconds + 2 * h, PREDICTION_SAMPLE)
    pose = robot.trajectory.pose(np.minimum(t + phase, fleet.duration))
    shifted = Samples(tuple(t), tuple(pose[:, 0]), tuple(pose[:, 1]), tuple(pose[:, 2]))
    pb = Problem.from_scenario(fleet.scenario.with_changes(
        trajectory=shifted, duration=n * h, initial_pose=np.array(pose0)))
    from ..resources import resolve_path
    own = robot.controller.get("gains_file")
    gains = _gains(resolve_path(own) if own else fleet.file("gains.yaml"))
    X = simulate(pb, gains.K, plant=sim.offline_plant(n)).states[0]
    later = ticks[ticks[:, 0] >= law_ns]
    rel = (later[:, 0] - law_ns) / NS_PER_S
    inside = rel <= n * h + 1e-9
    times = np.arange(X.shape[0]) * h
    px, py = (np.interp(rel[inside], times, X[:, k]) for k in (0, 1))
    dev = np.hypot(later[inside, 1] - px, later[inside, 2] - py)
    return float(dev[-1]), float(np.max(dev))


def robot_report(fleet: Fleet, robot: Robot, summary, start_ns, end_ns) -> dict:
    """Return the per-robot figures of the report from its simulator's summary."""
    row = {"namespace": robot.namespace}
    if summary is None:
        return dict(row, error="no summary (its simulator did not stop cleanly)")
    ticks = np.array(summary["ticks"], dtype=float).reshape(-1, len(summary["columns"]))
    row.update(commands=summary["commands"], max_command_gap_s=summary["max_command_gap_s"],
               stale_stops=summary["stale_stops"], late_ticks=summary["late_ticks"])
    if start_ns is None or ticks.shape[0] == 0:
        return row
    # while the robot tracks its Path (not while the fleet connects or shuts down)
    on = ticks[(ticks[:, 0] >= start_ns) & (ticks[:, 0] <= end_ns)]
    fresh = np.concatenate(([start_ns], on[on[:, 6] > 0.0, 0], [end_ns]))
    row.update(on_path_max_gap_s=float(np.max(np.diff(fresh))) / NS_PER_S,
               on_path_stops=int(on[:, 8].sum()), on_path_late_ticks=int(on[:, 7].sum()))
    within = ticks[ticks[:, 0] <= end_ns]
    if within.shape[0]:
        last = within[-1]
        ref = robot.trajectory.pose(np.array([min((last[0] - start_ns) / NS_PER_S,
                                                  fleet.duration)]))[0]
        row["final_error_m"] = float(np.hypot(last[1] - ref[0], last[2] - ref[1]))
    predicted = predicted_deviation(fleet, robot, ticks, start_ns, fleet.duration)
    if predicted is not None:
        row["prediction_final_m"], row["prediction_max_m"] = predicted
    return row


def format_report(rows: list) -> str:
    """Return the per-robot table of the report (text; gaps, stops, late: on the Path)."""
    def f(v, fmt):
        return "-" if v is None else format(v, fmt)
    lines = [f"{'robot':<16} {'commands':>8} {'max gap [s]':>11} {'stops':>5} "
             f"{'late':>5} {'final err [m]':>13} {'vs prediction [m] final/max':>27}"]
    for r in rows:
        if "error" in r:
            lines.append(f"{r['namespace']:<16} {r['error']}")
            continue
        lines.append(f"{r['namespace']:<16} {r.get('commands', 0):>8} "
                     f"{f(r.get('on_path_max_gap_s'), '.3f'):>11} "
                     f"{f(r.get('on_path_stops'), 'd'):>5} "
                     f"{f(r.get('on_path_late_ticks'), 'd'):>5} "
                     f"{f(r.get('final_error_m'), '.4f'):>13} "
                     f"{f(r.get('prediction_final_m'), '.4f'):>13} / "
                     f"{f(r.get('prediction_max_m'), '.4f'):<11}")
    return "\n".join(lines)


# --------------------------------------------------------------------------- the run

class _Stop:
    def __init__(self):
        self.requested = False

    def __call__(self, signum, frame):
        self.requested = True


def run(fleet: Fleet, robots: list, per_process: int, run_dir: str,
        simulators: bool = True, log=print, connect_timeout: float = CONNECT_TIMEOUT,
        discovery_port=None) -> dict:
    """
    Run the fleet (module docstring) and return the report (a JSON-able dict).

    With ``discovery_port``, a discovery server (:mod:`.discovery`) is started on
    ``127.0.0.1:discovery_port`` first and every process of the run (this one too) finds
    the others through it (``ROS_DISCOVERY_SERVER``); it is stopped last. Fast DDS reads
    that variable once per process, so a process runs one fleet (the command does).

    The report has ``robots`` (:func:`robot_report` each), ``processes`` (name, exit code,
    CPU seconds over the tracked part), ``connected_s`` (launch to every robot's first
    command at the tool), ``connected_robots`` (how many did), ``tracked_s``,
    ``stopped_early`` (by Ctrl-C or SIGTERM) and ``problems`` (a robot that never
    connected, a process that ended early or not with 0).
    """
    import rclpy
    from geometry_msgs.msg import Twist, TwistStamped
    from nav_msgs.msg import Path
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from ..ros import conversions as cv
    from ..ros.qos import latched_qos, reliable_qos

    server, server_env = None, os.environ.get("ROS_DISCOVERY_SERVER")
    stop = _Stop()
    previous = {}
    for signum in (signal.SIGINT, signal.SIGTERM):  # an ignored SIGINT stays ignored
        if signal.getsignal(signum) is not signal.SIG_IGN:
            previous[signum] = signal.signal(signum, stop)
    procs, problems = [], []
    report = {"robots": [], "processes": [], "problems": problems, "run_dir": run_dir,
              "stopped_early": False, "connected_s": None, "tracked_s": 0.0}
    node = executor = None
    start_ns = end_ns = tracked_from = None
    cpu_at_start, cpu_at_end = {}, {}
    initialised = False
    try:
        if discovery_port is not None:
            from .discovery import start_server
            server = start_server("127.0.0.1", discovery_port,
                                  os.path.join(run_dir, "discovery_server.log"))
            os.environ["ROS_DISCOVERY_SERVER"] = f"127.0.0.1:{discovery_port}"
            log(f"ddmr-fleet: discovery server on 127.0.0.1:{discovery_port}")
        report["discovery"] = os.environ.get("ROS_DISCOVERY_SERVER") or "simple"
        launched = time.monotonic()
        for name, argv in commands(fleet, robots, per_process, run_dir, simulators):
            out = open(os.path.join(run_dir, f"{name}.log"), "wb")
            try:
                procs.append((name, subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT,
                                                     start_new_session=True), out))
            except BaseException:
                out.close()
                raise
        log(f"ddmr-fleet: {len(robots)} robots in {len(procs)} processes; logs in {run_dir}")
        rclpy.init(args=["ddmr-fleet"], signal_handler_options=SignalHandlerOptions.NO)
        initialised = True
        node = rclpy.create_node("ddmr_fleet")
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        settings = profile_parameters(fleet, "lti_controller")
        stamped = bool(settings.get("use_stamped", False))
        seen = {}
        subs = [node.create_subscription(
            TwistStamped if stamped else Twist, f"{r.namespace}/cmd_vel",
            lambda msg, ns=r.namespace: seen.setdefault(ns, time.monotonic()),
            reliable_qos(1)) for r in robots]
        paths = [node.create_publisher(Path, f"{r.namespace}/lti_controller/reference",
                                       latched_qos()) for r in robots]
        deadline = launched + connect_timeout
        while (len(seen) < len(robots) or any(p.get_subscription_count() == 0 for p in paths)) \
                and time.monotonic() < deadline and not stop.requested and _alive(procs):
            executor.spin_once(timeout_sec=0.05)
        for sub in subs:
            node.destroy_subscription(sub)
        missing = [r.namespace for r in robots if r.namespace not in seen]
        if missing and not stop.requested:
            problems.append(f"never connected within {connect_timeout:g} s: "
                            f"{', '.join(missing[:10])}"
                            + (f" and {len(missing) - 10} more" if len(missing) > 10 else ""))
        report["connected_robots"] = len(seen)
        if len(seen) == len(robots):
            report["connected_s"] = max(seen.values()) - launched
        if not stop.requested and _alive(procs):
            h = fleet.scenario.control_period
            n = int(math.ceil(fleet.duration / h - 1e-9))
            t = np.minimum(np.arange(n + 1) * h, fleet.duration)
            start_ns = node.get_clock().now().nanoseconds + round(fleet.start_in * NS_PER_S)
            stamps = [start_ns + round(float(tk) * NS_PER_S) for tk in t]
            end_ns = stamps[-1]
            for r, pub in zip(robots, paths):
                frame = dict(settings, **r.controller).get("odom_frame", "odom")
                pub.publish(cv.reference_path(stamps, r.trajectory.pose(t), frame))
            log(f"ddmr-fleet: {len(robots)} Paths published, from {fleet.start_in:g} s on, "
                f"{fleet.duration:g} s long (connected after {report['connected_s']} s)")
            report["path_start_ns"], report["path_end_ns"] = start_ns, end_ns
            cpu_at_start = {name: process_cpu_seconds(p.pid) for name, p, _ in procs}
            tracked_from = time.monotonic()
            finish = tracked_from + fleet.start_in + fleet.duration + RUN_PAST_END
            while time.monotonic() < finish and not stop.requested and _alive(procs):
                executor.spin_once(timeout_sec=0.1)
            report["tracked_s"] = max(0.0, time.monotonic() - tracked_from - fleet.start_in)
        cpu_at_end = {name: process_cpu_seconds(p.pid) for name, p, _ in procs}
        report["stopped_early"] = stop.requested  # Ctrl-C or SIGTERM: not a problem
    finally:
        # this participant first, while the others live: destroyed after them, its reliable
        # graph writer can wait for acknowledgements of readers that are gone (Fast DDS
        # 2.14 held the destruction of this node for minutes after 100 processes ended)
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        if initialised:
            rclpy.try_shutdown()
        # all simulators at once, then all controllers: no robot sees its controller go
        for group in ([x for x in procs if x[0].startswith(SIM_EXE)],
                      [x for x in procs if not x[0].startswith(SIM_EXE)]):
            problems.extend(_stop_all(group))
        if server is not None:
            server.terminate()
            try:
                server.wait(STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()
        if server_env is None:
            os.environ.pop("ROS_DISCOVERY_SERVER", None)
        else:
            os.environ["ROS_DISCOVERY_SERVER"] = server_env
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    for name, p, _ in procs:
        before, after = cpu_at_start.get(name), cpu_at_end.get(name)
        report["processes"].append({"name": name, "exit_code": p.returncode,
                                    "cpu_s": None if before is None or after is None
                                    else after - before})
        if p.returncode != 0:
            problems.append(f"{name} exited with code {p.returncode} (see {name}.log)")
    for r in robots:
        summary = None
        try:
            with open(os.path.join(run_dir, f"{r.slug}.json"), encoding="utf-8") as fh:
                summary = json.load(fh)
        except (OSError, ValueError):
            pass
        report["robots"].append(robot_report(fleet, r, summary, start_ns, end_ns) if
                                simulators else {"namespace": r.namespace})
    return report


def _stop_all(group) -> list:
    """SIGTERM every process of ``group`` at once, wait for them (bounded), kill the rest."""
    for _, p, _ in group:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline, problems = time.monotonic() + STOP_TIMEOUT, []
    for name, p, out in group:
        try:
            p.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
            problems.append(f"{name} did not stop within {STOP_TIMEOUT:g} s: killed")
        out.close()
    return problems


def _alive(procs) -> bool:
    return all(p.poll() is None for _, p, _ in procs)


def main(argv=None) -> int:
    """Entry point of ``ddmr-fleet``; returns the exit code."""
    ap = argparse.ArgumentParser(prog="ddmr-fleet", description=(
        "Run the robots of a fleet file (simulators and controllers, G robots per process), "
        "give each its Path, and report each robot's tracking at the end."))
    ap.add_argument("fleet", help="fleet YAML (see the module docstring)")
    ap.add_argument("--robots", type=int, default=None, help="run the first N robots only")
    ap.add_argument("--robots-per-process", type=int, default=None,
                    help="robots per process (default: the file's robots_per_process)")
    ap.add_argument("--duration", type=float, default=None,
                    help="seconds of each Path (default: the file's duration)")
    ap.add_argument("--no-simulator", action="store_true",
                    help="start the controllers only (the robots are real, or run elsewhere)")
    ap.add_argument("--dry-run", action="store_true",
                    help="write the parameter files into the run folder and print the "
                         "commands that start the fleet, without running them")
    ap.add_argument("--run-dir", default=None, help="folder of the logs, parameter files and "
                    "summaries (default: a new temporary folder)")
    ap.add_argument("--report", default=None, help="write the report as JSON here")
    ap.add_argument("--discovery-server", type=int, nargs="?", const=11811, default=None,
                    metavar="PORT", help="start a Fast DDS discovery server on 127.0.0.1:PORT "
                    "(default 11811) and run every process as its client")
    ap.add_argument("--connect-timeout", type=float, default=CONNECT_TIMEOUT,
                    help=f"longest wait [s] for every robot to connect (default "
                         f"{CONNECT_TIMEOUT:g})")
    args = ap.parse_args(argv)
    if hasattr(signal, "SIGUSR1"):  # `kill -USR1 <pid>` prints where the tool waits
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    try:
        fleet = load_fleet(args.fleet)
        robots = fleet.robots[:args.robots] if args.robots is not None else fleet.robots
        if args.robots is not None and not 1 <= args.robots <= len(fleet.robots):
            raise FleetError(f"--robots must be 1 to {len(fleet.robots)}, got {args.robots}")
        per = fleet.robots_per_process if args.robots_per_process is None \
            else args.robots_per_process
        if not 1 <= per <= 256:
            raise FleetError(f"--robots-per-process must be 1 to 256, got {per}")
        if args.duration is not None:
            fleet.duration = _number(args.duration, "--duration",
                                     fleet.scenario.control_period, 86400.0)
        _number(args.connect_timeout, "--connect-timeout", 0.1, 3600.0)
        run_dir = args.run_dir or tempfile.mkdtemp(prefix="ddmr-fleet-")
        os.makedirs(run_dir, exist_ok=True)
    except (FleetError, OSError, ValueError, KeyError) as exc:  # ScenarioError, ResourceError
        print(f"ddmr-fleet: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.dry_run:
        for _, argv in commands(fleet, robots, per, run_dir, not args.no_simulator):
            print(" ".join(argv))
        return 0
    try:
        report = run(fleet, robots, per, run_dir, simulators=not args.no_simulator,
                     connect_timeout=args.connect_timeout,
                     discovery_port=args.discovery_server)
    except (FleetError, OSError, RuntimeError, ValueError, KeyError) as exc:
        print(f"ddmr-fleet: the fleet did not run: {type(exc).__name__}: {exc} (logs in "
              f"{run_dir})", file=sys.stderr)
        return 1
    print(format_report(report["robots"]))
    for text in report["problems"]:
        print(f"ddmr-fleet: {text}", file=sys.stderr)
    if args.report:
        from ..gains import atomic_write_text
        try:
            atomic_write_text(args.report, json.dumps(report, indent=1))
        except OSError as exc:
            print(f"ddmr-fleet: --report {args.report} not written: {exc}", file=sys.stderr)
            return 1
    return 1 if report["problems"] else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
