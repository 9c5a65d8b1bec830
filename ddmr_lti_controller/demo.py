"""``ddmr-demo``: synthesize K, run it over DDS against the simulator, compare with the prediction.

::

    ddmr-demo [SCENARIO] [--json] [--plot PNG] [--realtime] [--gains PATH]

1. Synthesizes K for the scenario (default: the paper scenario
   ``config/scenarios/epuck_line.yaml``) with ``lbfgs`` and writes a gains file (in a
   temporary folder unless ``--gains`` names one).
2. Starts the simulator (:class:`ddmr_sim.sim_node.EpuckSimNode`) and the
   controller (:class:`ddmr_lti_controller.controller_node.LtiControllerNode`,
   loading that gains file) in ONE process and ONE executor, in a fresh
   ``rclpy.Context``, under a namespace unique to the process, and drives the
   whole scenario:

   lockstep (default)
       the simulator advances one control period per command and the
       controller answers every odometry message (``trigger: odom``), so
       ``N = scenario.n_steps`` commands reproduce the offline rollout;
   ``--realtime``
       the simulator steps at 50 Hz of wall time and the controller publishes
       every control period from its latest odometry (``trigger: timer``); the
       run lasts ``duration`` seconds of wall time.

3. Prints the offline prediction (:func:`rollout.metrics`) next to the DDS run:
   J, E, final position error, peak wheel speed, steps, wall time and the largest
   position difference between the two trajectories. The J and E of the DDS run
   are computed by the same :func:`rollout.cost` and
   :func:`rollout.position_error_integral` from the odometry at ``t_k = k h``
   (heading unwrapped).

DDS stays on this machine: before ``rclpy.init`` the demo sets
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and ``ROS_DOMAIN_ID=`` :data:`DEFAULT_DOMAIN_ID`
when they are unset (values already set are respected), and its topics live under
``/ddmr_demo_<pid>`` so that two demos on the same domain do not talk to each other.

Exit codes: 0 success, 1 the synthesis or the DDS run failed, 2 bad input.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field

import numpy as np

from . import model
from .gains_file import Gains, GainsFileError, load_gains
from .resources import scenario_path
from .rollout import Problem, cost, metrics, position_error_integral
from .scenario import Scenario, ScenarioError, load_scenario
from .synthesis import SynthesisError

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
#: ROS_DOMAIN_ID used when the environment does not set one.
DEFAULT_DOMAIN_ID = "42"
#: Simulator step rate [Hz] of the real-time mode.
REALTIME_RATE = 50.0
#: A DDS run is aborted when no new odometry arrived for this long [s] (wall time).
STALL_TIMEOUT = 10.0


def default_scenario_path() -> str:
    """The paper scenario shipped with the package (``config/scenarios/epuck_line.yaml``)."""
    return scenario_path("epuck_line.yaml")


def configure_environment(environ=os.environ) -> dict:
    """Keep DDS on localhost: set discovery range and domain id if unset (before rclpy.init).

    Returns
    -------
    dict
        The two variables as they are now.
    """
    environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    environ.setdefault("ROS_DOMAIN_ID", DEFAULT_DOMAIN_ID)
    return {k: environ[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")}


def scenario_for_gains(scenario: Scenario, gains: Gains) -> Scenario:
    """The scenario as the controller runs it: the gains file's features, saturation and robot."""
    return scenario.with_changes(features=gains.features, saturation=gains.saturation, robot=gains.robot)


@dataclass
class LoopRun:
    """Record of one closed loop over DDS.

    Attributes
    ----------
    mode : {'lockstep', 'realtime'}
    states : ndarray (N+1, 3)
        Odometry pose at ``t_k = k h`` (heading unwrapped), ``k = 0..N``.
    inputs : ndarray (n, 2)
        The first ``n <= N`` wheel-speed commands [rad/s] from ``~/wheel_speeds``.
    odometry : list of tuple
        Every odometry message received: ``(stamp_ns, x, y, yaw, v, omega)``.
    steps : int
        Lockstep: simulator steps recorded (one per command, ``N``); real time: commands
        published by the controller during the run.
    wall_s : float
        Wall time of the run [s] (from the start of the nodes to the last sample).
    """

    mode: str
    states: np.ndarray
    inputs: np.ndarray
    odometry: list = field(repr=False)
    steps: int
    wall_s: float


class LoopError(RuntimeError):
    """The DDS run did not produce the whole trajectory in time."""


def run_loop(scenario: Scenario, gains_path: str, *, realtime: bool = False, context=None,
             namespace: str = "", rate: float = REALTIME_RATE,
             stall_timeout: float = STALL_TIMEOUT) -> LoopRun:
    """Run simulator + controller in one executor and record ``N = scenario.n_steps`` periods.

    Parameters
    ----------
    scenario : Scenario
        Initial pose, control period and horizon of the run (the robot, features and
        saturation come from the gains file).
    gains_path : str
        Gains file loaded by the controller.
    realtime : bool
        Wall-clock simulator at ``rate`` [Hz] and timer-triggered controller instead
        of lockstep.
    context : rclpy.Context or None
        An initialised context to use (not shut down here); None: a fresh one is
        created and shut down at the end.
    namespace : str
        Namespace of the three nodes (topics ``<ns>/odom``, ``<ns>/cmd_vel``).
    rate : float
        Simulator rate [Hz] in real-time mode.
    stall_timeout : float
        Abort [s] when no new odometry arrives for this long.

    Raises
    ------
    LoopError
        When the run stalls.
    """
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    from ddmr_sim.sim_node import EpuckSimNode

    from .controller_node import LtiControllerNode, stamp_to_ns

    gains = load_gains(gains_path)
    h, n_steps = scenario.control_period, scenario.n_steps
    own_context = context is None
    if own_context:
        context = rclpy.Context()
        rclpy.init(context=context, args=[])
    executor = SingleThreadedExecutor(context=context)
    nodes = []
    odometry: list = []
    wheels: list = []
    try:
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        probe = rclpy.create_node("demo_probe", namespace=namespace, context=context)
        nodes.append(probe)

        # lockstep: first odometry record of each step k (stamp 0 is re-published), kept up to
        # date by on_odom so that the completion check is O(1) per spin, not O(messages)
        by_step: dict = {}

        def on_odom(msg):
            p, o, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
            rec = (stamp_to_ns(msg.header.stamp), p.x, p.y,
                   model.yaw_from_quaternion(o.x, o.y, o.z, o.w), tw.linear.x, tw.angular.z)
            odometry.append(rec)
            by_step.setdefault(int(round(rec[0] / (h * 1e9))), rec)

        probe.create_subscription(Odometry, "odom", on_odom, qos)
        probe.create_subscription(Float64MultiArray, "lti_controller/wheel_speeds",
                                  lambda m: wheels.append(list(m.data)), qos)
        # lockstep: stamped commands, so the simulator steps only on answers to its current odometry
        ctrl_params = [Parameter("gains_file", value=gains_path),
                       Parameter("trigger", value="timer" if realtime else "odom"),
                       Parameter("use_stamped", value=not realtime)]
        if not realtime:
            # lockstep runs on simulated time: the wall-clock watchdog must not inject a zero
            # command (an extra simulator step) during a scheduling hiccup of this process
            ctrl_params.append(Parameter("odom_timeout", value=5.0))
        if scenario.source:
            ctrl_params.append(Parameter("scenario_file", value=os.path.abspath(scenario.source)))
        controller = LtiControllerNode(context=context, namespace=namespace,
                                       parameter_overrides=ctrl_params)
        nodes.append(controller)
        robot = gains.robot
        sim = EpuckSimNode(context=context, namespace=namespace, parameter_overrides=[
            Parameter("lockstep", value=not realtime),
            Parameter("use_stamped", value=not realtime),
            Parameter("initial_pose", value=[float(v) for v in scenario.initial_pose]),
            Parameter("control_period", value=float(h)),
            Parameter("rate", value=float(rate)),
            Parameter("wheel_radius", value=float(robot.wheel_radius)),
            Parameter("wheel_base", value=float(robot.wheel_base)),
            Parameter("max_wheel_speed", value=float(robot.max_wheel_speed)),
            Parameter("saturation", value=gains.saturation)])
        nodes.append(sim)
        for node in nodes:
            executor.add_node(node)
        def lockstep_samples():
            return by_step

        def realtime_start():
            """Index of the last stationary odometry before the robot first moves."""
            for i, rec in enumerate(odometry):
                if rec[4] != 0.0 or rec[5] != 0.0:
                    return max(i - 1, 0)
            return None

        def done():
            if realtime:
                i0 = realtime_start()
                return (i0 is not None
                        and odometry[-1][0] >= odometry[i0][0] + round(n_steps * h * 1e9))
            samples = lockstep_samples()
            return (len(samples) >= n_steps + 1 and len(wheels) >= n_steps
                    and all(k in samples for k in range(n_steps + 1)))

        t_start = time.monotonic()
        last_progress, seen = t_start, 0
        while not done():
            executor.spin_once(timeout_sec=0.01)
            now = time.monotonic()
            if len(odometry) != seen:
                seen, last_progress = len(odometry), now
            elif now - last_progress > stall_timeout:
                raise LoopError(f"no odometry for {stall_timeout} s after {len(odometry)} message(s)")
        wall = time.monotonic() - t_start
        if realtime:
            # the simulator integrates the elapsed time of each tick: sample t_k = t_0 + k h by
            # the stamps, the odometry nearest to each
            i0 = realtime_start()
            stamps = np.array([rec[0] for rec in odometry[i0:]], dtype=np.int64)
            wanted = stamps[0] + np.round(np.arange(n_steps + 1) * h * 1e9).astype(np.int64)
            idx = np.clip(np.searchsorted(stamps, wanted), 1, stamps.size - 1)
            idx -= (wanted - stamps[idx - 1]) < (stamps[idx] - wanted)
            picked = [odometry[i0 + int(i)] for i in idx]
        else:
            samples = lockstep_samples()
            picked = [samples[k] for k in range(n_steps + 1)]
        states = np.empty((n_steps + 1, 3))
        theta = None
        for k, rec in enumerate(picked):
            theta = rec[3] if theta is None else model.unwrap_heading(theta, rec[3])
            states[k] = (rec[1], rec[2], theta)
        # lockstep: one simulator step per command, N of them recorded; real time: every
        # command the controller published during the run
        steps = controller.command_count if realtime else max(lockstep_samples())
        inputs = np.asarray(wheels[:n_steps], dtype=float).reshape(-1, 2)
        return LoopRun("realtime" if realtime else "lockstep", states, inputs, list(odometry),
                       steps, wall)
    finally:
        for node in reversed(nodes):
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        if own_context and context.ok():
            rclpy.shutdown(context=context)


def compare(scenario: Scenario, gains: Gains, run: LoopRun) -> dict:
    """Offline prediction against a DDS run, with the same cost functions.

    Returns
    -------
    dict
        ``offline`` and ``ros`` (each J, E, final_position_error, max_wheel_speed),
        ``max_trajectory_deviation`` [m], ``steps``, ``wall_s`` and, for the
        plot, ``reference``/``predicted``/``driven`` position arrays.
    """
    problem = Problem.from_scenario(scenario_for_gains(scenario, gains))
    t0 = time.perf_counter()
    m = metrics(problem, gains.K)
    offline_wall = time.perf_counter() - t0
    states = run.states[None]
    ros = {"J": float(cost(problem, states)[0]),
           "E": float(position_error_integral(problem, states)[0]),
           "final_position_error": float(np.linalg.norm(run.states[-1, :2] - problem.reference[-1, :2])),
           "max_wheel_speed": float(np.max(np.abs(run.inputs))) if run.inputs.size else 0.0}
    offline = {k: float(m[k]) for k in ("J", "E", "final_position_error", "max_wheel_speed")}
    deviation = float(np.max(np.linalg.norm(run.states[:, :2] - m["states"][:, :2], axis=1)))
    return {"mode": run.mode, "offline": offline, "ros": ros, "max_trajectory_deviation": deviation,
            "steps": int(run.steps), "n_steps": int(problem.n_steps), "wall_s": float(run.wall_s),
            "offline_wall_s": offline_wall,
            "reference": problem.reference[:, :2], "predicted": m["states"][:, :2],
            "driven": run.states[:, :2]}


def _plot(result: dict, filename: str, title: str) -> None:
    paths = {"offline prediction": result["predicted"], f"DDS run ({result['mode']})": result["driven"]}
    try:
        from .plotting import plot_paths
    except ImportError:  # pragma: no cover - plotting module is optional
        plot_paths = None
    if plot_paths is not None:
        plot_paths(result["reference"], paths, filename, title)
        return
    import matplotlib  # pragma: no cover
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.0, 5.0))
    ax.plot(*result["reference"].T, "k-", label="desired")
    for label, path in paths.items():
        ax.plot(*np.asarray(path).T, "--", label=label)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend()
    ax.set_title(title)
    fig.savefig(filename, dpi=110)
    plt.close(fig)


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
    """``ddmr-demo [SCENARIO] [--json] [--plot PNG] [--realtime] [--gains PATH]``; returns the exit code."""
    ap = argparse.ArgumentParser(prog="ddmr-demo", description=(
        "Synthesize K, run the controller against the simulator over DDS (one process) and compare "
        "with the offline prediction."))
    ap.add_argument("scenario", nargs="?", default=None,
                    help="scenario YAML (default: the paper scenario config/scenarios/epuck_line.yaml)")
    ap.add_argument("--json", action="store_true", help="print one JSON object to stdout")
    ap.add_argument("--plot", help="write an x-y plot (reference, prediction, DDS run) to this PNG")
    ap.add_argument("--realtime", action="store_true",
                    help=f"simulator at {REALTIME_RATE:g} Hz wall clock, timer-triggered controller")
    ap.add_argument("--gains", help="write the gains file here (default: a temporary folder)")
    args = ap.parse_args(argv)
    configure_environment()
    path = args.scenario or default_scenario_path()
    try:
        scenario = load_scenario(path)
    except ScenarioError as exc:
        print(f"ddmr-demo: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    from .cli import run_synthesis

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
            print(f"synthesized K = {np.array2string(gains.K, precision=6)} (J = {summary['J']:.6g}, "
                  f"{summary['wall_s']:.2f} s); running {scenario.n_steps} steps over DDS "
                  f"({'real time' if args.realtime else 'lockstep'}, ROS_DOMAIN_ID="
                  f"{os.environ['ROS_DOMAIN_ID']})...", flush=True)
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
            out = {k: result[k] for k in ("mode", "offline", "ros", "max_trajectory_deviation", "steps",
                                          "wall_s")}
            out["K"] = gains.K.tolist()
            if args.gains:
                out["gains_file"] = args.gains
            print(json.dumps(out))
        else:
            _print_table(result, args.gains or "(temporary)")
    return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
