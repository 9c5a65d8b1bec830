"""
The closed loop over DDS in one process: simulator + controller + a recording probe.

:func:`run_loop` is the harness of ``ddmr-demo``, the loop tests and the DDS
benchmark. It starts :class:`~ddmr_sim.sim_node.EpuckSimNode` and
:class:`~ddmr_lti_controller.ros.controller_node.LtiControllerNode` (loading a gains
file) in one executor, in a namespace of their own, and records ``N = n_steps``
control periods:

lockstep (default)
    the simulator advances one control period per command and the controller answers
    every odometry message with a command stamped with that odometry's stamp, so the N
    commands reproduce the offline rollout to round-off;
real time (``realtime=True``)
    the simulator runs on the wall clock at ``rate`` Hz and the controller on its timer;
    the state at ``t_k`` is the odometry whose stamp is nearest ``t_0 + k h``.

Every wait is bounded: a run with no new odometry for ``stall_timeout`` seconds raises
:class:`LoopError`.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray

from ddmr_sim.sim_node import EpuckSimNode

from .. import model
from ..constants import NS_PER_S
from ..gains import load_gains
from ..ros import conversions as cv
from ..ros.controller_node import LtiControllerNode
from ..ros.qos import reliable_qos

#: Simulator tick rate [Hz] of the real-time mode.
REALTIME_RATE = 50.0
#: A run is aborted when no new odometry arrived for this long [s] (wall time).
STALL_TIMEOUT = 10.0


class LoopError(RuntimeError):
    """The DDS run did not produce the whole trajectory in time."""


@dataclass
class LoopRun:
    """
    Record of one closed loop over DDS.

    Attributes
    ----------
    mode : {'lockstep', 'realtime'}
    states : ndarray (N+1, 3)
        Odometry pose at ``t_k`` (heading unwrapped), ``k = 0..N``.
    inputs : ndarray (n, 2)
        The first ``n <= N`` wheel-speed commands [rad/s] from ``~/wheel_speeds``.
    odometry : list of tuple
        Every odometry message received: ``(stamp_ns, x, y, yaw, v, omega)``.
    steps : int
        Lockstep: simulator steps recorded (``N``); real time: commands the controller
        published during the run.
    wall_s : float
        Wall time of the run [s] (from the start of the nodes to the last sample).

    """

    mode: str
    states: np.ndarray
    inputs: np.ndarray
    odometry: list = field(repr=False)
    steps: int
    wall_s: float


def simulator_parameters(gains, initial_pose, control_period: float, realtime: bool,
                         rate: float = REALTIME_RATE) -> list:
    """
    Return the simulator's parameters for a run.

    The robot is the gains file's, as the controller runs it.
    """
    robot = gains.robot
    return [Parameter("lockstep", value=not realtime),
            Parameter("use_stamped", value=not realtime),
            Parameter("initial_pose", value=[float(v) for v in initial_pose]),
            Parameter("control_period", value=float(control_period)),
            Parameter("rate", value=float(rate)),
            Parameter("wheel_radius", value=float(robot.wheel_radius)),
            Parameter("wheel_base", value=float(robot.wheel_base)),
            Parameter("max_wheel_speed", value=float(robot.max_wheel_speed)),
            Parameter("saturation", value=gains.saturation)]


def controller_parameters(gains_path: str, realtime: bool, scenario_file=None) -> list:
    """
    Return the controller's parameters for a run.

    Lockstep: stamped, one command per odometry.
    """
    params = [Parameter("gains_file", value=gains_path),
              Parameter("trigger", value="timer" if realtime else "odom"),
              Parameter("use_stamped", value=not realtime)]
    if not realtime:
        # lockstep runs on simulated time: the wall-clock watchdog must not inject a zero
        # command (an extra step) during a scheduling hiccup of this process
        params.append(Parameter("odom_timeout", value=5.0))
    if scenario_file:
        params.append(Parameter("scenario_file", value=os.path.abspath(scenario_file)))
    return params


class _Recorder:
    """The probe's record: every odometry message, the first of each lockstep step, commands."""

    def __init__(self, h: float):
        self.h = h
        self.odometry: list = []   # (stamp_ns, x, y, yaw, v, omega)
        self.by_step: dict = {}    # lockstep: step k -> first record with stamp k h
        self.wheels: list = []

    def on_odom(self, msg: Odometry) -> None:
        x, y, yaw = cv.odometry_pose(msg)
        rec = (cv.stamp_to_ns(msg.header.stamp), x, y, yaw, *cv.odometry_twist(msg))
        self.odometry.append(rec)
        self.by_step.setdefault(int(round(rec[0] / (self.h * NS_PER_S))), rec)

    def realtime_start(self):
        """Index of the last stationary odometry before the robot first moves (or None)."""
        for i, rec in enumerate(self.odometry):
            if rec[4] != 0.0 or rec[5] != 0.0:
                return max(i - 1, 0)
        return None

    def complete(self, n_steps: int, realtime: bool) -> bool:
        if realtime:
            i0 = self.realtime_start()
            return (i0 is not None and self.odometry[-1][0]
                    >= self.odometry[i0][0] + cv.seconds_to_ns(n_steps * self.h))
        return (len(self.wheels) >= n_steps
                and all(k in self.by_step for k in range(n_steps + 1)))

    def samples(self, n_steps: int, realtime: bool) -> list:
        """Return the odometry record at each ``t_k``, ``k = 0..N``."""
        if not realtime:
            return [self.by_step[k] for k in range(n_steps + 1)]
        i0 = self.realtime_start()
        stamps = np.array([rec[0] for rec in self.odometry[i0:]], dtype=np.int64)
        wanted = stamps[0] + np.round(np.arange(n_steps + 1) * self.h * NS_PER_S).astype(np.int64)
        idx = np.clip(np.searchsorted(stamps, wanted), 1, stamps.size - 1)
        idx -= (wanted - stamps[idx - 1]) < (stamps[idx] - wanted)  # the nearer neighbour
        return [self.odometry[i0 + int(i)] for i in idx]


def run_loop(scenario, gains_path: str, *, realtime: bool = False, context=None,
             namespace: str = "", rate: float = REALTIME_RATE,
             stall_timeout: float = STALL_TIMEOUT, simulator_overrides: dict | None = None
             ) -> LoopRun:
    """
    Run simulator + controller in one executor and record ``scenario.n_steps`` periods.

    Parameters
    ----------
    scenario : Scenario
        Initial pose, control period and horizon (robot, features and saturation come
        from the gains file).
    gains_path : str
        Gains file loaded by the controller.
    realtime : bool
        Wall-clock simulator at ``rate`` Hz and timer-triggered controller.
    context : rclpy.Context or None
        An initialised context (not shut down here); None: a fresh one, shut down at the end.
    namespace : str
        Namespace of the nodes (topics ``<ns>/odom``, ``<ns>/cmd_vel``).
    rate : float
        Simulator tick rate [Hz] of the real-time mode.
    stall_timeout : float
        The run is aborted when no new odometry arrived for this long [s] (wall time).
    simulator_overrides : dict, optional
        More simulator parameters by name, e.g. ``{"wheel_base_scale": 1.095}`` for a
        robot that differs from the one the gains were made for.

    Raises
    ------
    LoopError
        When the run stalls.

    """
    gains = load_gains(gains_path)
    h, n_steps = scenario.control_period, scenario.n_steps
    own_context = context is None
    if own_context:
        context = rclpy.Context()
        rclpy.init(context=context, args=[])
    executor = SingleThreadedExecutor(context=context)
    record = _Recorder(h)
    nodes = []
    try:
        probe = rclpy.create_node("loop_probe", namespace=namespace, context=context)
        nodes.append(probe)
        probe.create_subscription(Odometry, "odom", record.on_odom, reliable_qos())
        probe.create_subscription(Float64MultiArray, "lti_controller/wheel_speeds",
                                  lambda m: record.wheels.append(list(m.data)), reliable_qos())
        controller = LtiControllerNode(context=context, namespace=namespace, parameter_overrides=(
            controller_parameters(gains_path, realtime, scenario.source)))
        nodes.append(controller)
        nodes.append(EpuckSimNode(context=context, namespace=namespace, parameter_overrides=(
            simulator_parameters(gains, scenario.initial_pose, h, realtime, rate)
            + [Parameter(name, value=value)
               for name, value in (simulator_overrides or {}).items()])))
        for node in nodes:
            executor.add_node(node)
        t_start = time.monotonic()
        last_progress, seen = t_start, 0
        while not record.complete(n_steps, realtime):
            executor.spin_once(timeout_sec=0.01)
            now = time.monotonic()
            if len(record.odometry) != seen:
                seen, last_progress = len(record.odometry), now
            elif now - last_progress > stall_timeout:
                raise LoopError(f"no odometry for {stall_timeout} s after "
                                f"{len(record.odometry)} message(s)")
        wall = time.monotonic() - t_start
        states = np.empty((n_steps + 1, 3))
        theta = None
        for k, rec in enumerate(record.samples(n_steps, realtime)):
            theta = rec[3] if theta is None else model.unwrap_heading(theta, rec[3])
            states[k] = (rec[1], rec[2], theta)
        steps = controller.output.command_count if realtime else max(record.by_step)
        inputs = np.asarray(record.wheels[:n_steps], dtype=float).reshape(-1, 2)
        return LoopRun("realtime" if realtime else "lockstep", states, inputs,
                       list(record.odometry), steps, wall)
    finally:
        for node in reversed(nodes):
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        if own_context and context.ok():
            rclpy.shutdown(context=context)
