"""Restarts, load and parameter descriptors of the ROS 2 nodes (in-process, real DDS).

* the simulator restarts mid-run (real time): the controller times out (one zero
  command, then it holds), and resumes with the law on the new simulator's odometry;
* the controller restarts mid-run (lockstep): the new one loads the same K from the
  same gains file and the loop goes on from the simulator's state, exactly as the
  offline rollout predicts;
* a short load test: 500 Hz odometry from a real DDS publisher for 2.5 s, every
  message answered, no backlog, the latency percentiles printed and bounded;
* every numeric parameter of epuck_sim, lti_controller and gain_synthesis has a
  range in its descriptor, and the range is enforced.

(The simulator's cmd_timeout stop and its rejection of non-finite commands are in
test_sim_node.py.) Each test has a fresh context (``ros_context``), every wait is
bounded by a deadline, and teardown is ordered: background spinner joined, nodes
removed and destroyed, executors shut down, then the context.
"""
from __future__ import annotations

import gc
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import TwistStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rcl_interfaces.msg import ParameterType  # noqa: E402
from rclpy.exceptions import InvalidParameterValueException  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from ddmr_lti_controller import model  # noqa: E402
from ddmr_lti_controller.cli import run_synthesis  # noqa: E402
from ddmr_lti_controller.controller_node import LtiControllerNode, stamp_to_ns  # noqa: E402
from ddmr_lti_controller.gains_file import load_gains  # noqa: E402
from ddmr_lti_controller.rollout import Problem, metrics  # noqa: E402
from ddmr_lti_controller.scenario import load_scenario  # noqa: E402
from ddmr_lti_controller.synthesis_node import GainSynthesisNode  # noqa: E402
from ddmr_sim.sim_node import EpuckSimNode  # noqa: E402
from ros_helpers import spin_for, spin_until  # noqa: E402
from test_controller_node import K_A, ROBOT, expected_u, odom_msg, write_scenario  # noqa: E402

WAIT = 10.0     # [s] bound of any single wait for DDS (matching, a few messages)
TOL = 1e-12


class Loop:
    """Probe + nodes in one executor, in a namespace of their own.

    The probe records every odometry message (stamp -> pose with the heading unwrapped
    in arrival order, as the controller unwraps it) and every ``TwistStamped`` command
    on ``cmd_vel`` (in arrival order).
    """

    def __init__(self, context, namespace: str):
        self.context, self.namespace = context, namespace
        self.executor = SingleThreadedExecutor(context=context)
        self.nodes: list = []
        self.probe = rclpy.create_node("restart_probe", namespace=namespace, context=context)
        self.add(self.probe)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.odom: dict = {}        # stamp ns -> (pose (3,), source tag, twist (v, w))
        self.odom_order: list = []  # stamps in arrival order
        self.cmds: list = []        # TwistStamped in arrival order
        self.source = "none"        # tag of the odometry source currently running
        self._heading = None
        self.probe.create_subscription(Odometry, "odom", self._on_odom, qos)
        self.probe.create_subscription(TwistStamped, "cmd_vel", self.cmds.append, qos)

    def _on_odom(self, msg: Odometry) -> None:
        p, o = msg.pose.pose.position, msg.pose.pose.orientation
        yaw = model.yaw_from_quaternion(o.x, o.y, o.z, o.w)
        self._heading = yaw if self._heading is None else model.unwrap_heading(self._heading, yaw)
        stamp = stamp_to_ns(msg.header.stamp)
        tw = msg.twist.twist
        self.odom.setdefault(stamp, (np.array([p.x, p.y, self._heading]), self.source,
                                     (tw.linear.x, tw.angular.z)))
        self.odom_order.append(stamp)

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def remove(self, node) -> None:
        """Take a node out of the loop and destroy it (a crash / stop of that process)."""
        self.nodes.remove(node)
        self.executor.remove_node(node)
        node.destroy_node()

    def spin_until(self, predicate, timeout_s: float = WAIT):
        return spin_until(self.executor, predicate, timeout_s)

    def close(self) -> None:
        for node in reversed(self.nodes):
            self.executor.remove_node(node)
            node.destroy_node()
        self.nodes.clear()
        self.executor.shutdown()


@pytest.fixture
def loop_factory(ros_context):
    loops = []

    def make(namespace: str) -> Loop:
        loops.append(Loop(ros_context, namespace))
        return loops[-1]

    try:
        yield make
    finally:
        for lp in loops:
            lp.close()


def law_twist(K, pose, features=None, umax=ROBOT.max_wheel_speed, saturation="clip", robot=ROBOT):
    """Body twist (v, omega) of sat(K phi(q))."""
    kwargs = {} if features is None else {"features": features}
    u = expected_u(K, pose, umax=umax, mode=saturation, **kwargs)
    v, w = model.wheels_to_twist(u, robot)
    return float(v), float(w)


def assert_law_answer(loop: Loop, cmd: TwistStamped, K, **law) -> tuple:
    """``cmd`` answers an odometry message the probe saw, with the law's twist for its pose."""
    stamp = stamp_to_ns(cmd.header.stamp)
    assert stamp in loop.odom, f"command stamped {stamp} ns answers no odometry"
    pose, source, _ = loop.odom[stamp]
    v, w = law_twist(K, pose, **law)
    assert cmd.twist.linear.x == pytest.approx(v, abs=TOL) and \
        cmd.twist.angular.z == pytest.approx(w, abs=TOL), (stamp, pose, cmd.twist, (v, w))
    return stamp, source


# ------------------------------------------------------------------------- a. simulator restart

def _realtime_sim(initial_pose) -> list:
    return [Parameter("rate", value=50.0), Parameter("use_stamped", value=True),
            Parameter("cmd_timeout", value=0.5),
            Parameter("initial_pose", value=[float(v) for v in initial_pose])]


def test_simulator_restart_controller_times_out_holds_and_resumes(loop_factory, ros_context):
    timeout = 0.3  # [s] odom_timeout of the controller
    loop = loop_factory("/restart_sim")
    ctrl = loop.add(LtiControllerNode(context=ros_context, namespace=loop.namespace, parameter_overrides=[
        Parameter("gain_matrix", value=[float(v) for v in K_A.ravel()]),
        Parameter("trigger", value="odom"), Parameter("use_stamped", value=True),
        Parameter("odom_timeout", value=timeout), Parameter("max_pose_jump", value=0.5)]))

    # --- first simulator: the loop runs (real time, 50 Hz)
    loop.source = "sim1"
    sim1 = loop.add(EpuckSimNode(context=ros_context, namespace=loop.namespace,
                                 parameter_overrides=_realtime_sim([-1.5, 0.0, 0.0])))
    assert loop.spin_until(lambda: len(loop.cmds) >= 25), f"only {len(loop.cmds)} commands"
    moving = [tw for pose, src, tw in loop.odom.values() if src == "sim1" and tw[0] != 0.0]
    assert moving, "the first simulator never applied a command"
    pose_before = sim1.pose

    # --- the simulator goes away: at most the answers in flight, then ONE zero command, then hold
    n0 = len(loop.cmds)
    loop.remove(sim1)
    assert loop.spin_until(lambda: ctrl.holding, timeout + WAIT), "no odometry timeout"
    spin_for(loop.executor, 2 * timeout + 0.2)  # several watchdog periods: nothing more
    after = loop.cmds[n0:]
    assert after, "no zero command after the odometry timeout"
    zero = after[-1]
    assert stamp_to_ns(zero.header.stamp) not in loop.odom  # it answers no odometry: the watchdog's
    assert zero.twist.linear.x == 0.0 and zero.twist.angular.z == 0.0
    assert ctrl.last_command.reason == "odometry timeout"
    for cmd in after[:-1]:  # answers already in flight when the simulator stopped
        assert_law_answer(loop, cmd, K_A)
    assert ctrl.holding and ctrl.command_count == len(loop.cmds)

    # --- a new simulator, far from the last accepted position (> max_pose_jump: accepted only
    #     because the timeout cleared the jump reference)
    restart_pose = [-0.5, 0.4, 0.3]
    assert np.hypot(*(np.array(restart_pose[:2]) - pose_before[:2])) > 0.5
    loop.source = "sim2"
    n1 = len(loop.cmds)
    sim2 = loop.add(EpuckSimNode(context=ros_context, namespace=loop.namespace,
                                 parameter_overrides=_realtime_sim(restart_pose)))
    assert loop.spin_until(lambda: len(loop.cmds) >= n1 + 25), \
        f"controller did not resume: {len(loop.cmds) - n1} command(s)"
    assert not ctrl.holding
    resumed = loop.cmds[n1:]
    for cmd in resumed:  # every command again the law on the NEW simulator's odometry
        _, source = assert_law_answer(loop, cmd, K_A)
        assert source == "sim2"
    assert any(tw[0] != 0.0 for _, src, tw in loop.odom.values() if src == "sim2")
    assert np.linalg.norm(sim2.pose[:2] - np.array(restart_pose[:2])) > 0.0  # the new robot moves


# ------------------------------------------------------------------------- b. controller restart

def test_controller_restart_loads_same_gains_and_loop_continues(loop_factory, ros_context, tmp_path):
    scenario = load_scenario(write_scenario(tmp_path, duration=12.0, n_starts=2))  # 30 steps of 0.4 s
    gains_path = str(tmp_path / "gains.yaml")
    run_synthesis(scenario, gains_path, "lbfgs", n_starts=2)
    gains = load_gains(gains_path)
    law = dict(features=gains.features, umax=gains.robot.max_wheel_speed,
               saturation=gains.saturation, robot=gains.robot)
    h = scenario.control_period
    loop = loop_factory("/restart_ctrl")

    def controller():
        return loop.add(LtiControllerNode(context=ros_context, namespace=loop.namespace,
                                          parameter_overrides=[
            Parameter("gains_file", value=gains_path), Parameter("trigger", value="odom"),
            Parameter("use_stamped", value=True), Parameter("odom_timeout", value=5.0)]))

    ctrl1 = controller()
    sim = loop.add(EpuckSimNode(context=ros_context, namespace=loop.namespace, parameter_overrides=[
        Parameter("lockstep", value=True), Parameter("use_stamped", value=True),
        Parameter("control_period", value=h),
        Parameter("initial_pose", value=[float(v) for v in scenario.initial_pose])]))
    np.testing.assert_array_equal(ctrl1.K, gains.K)
    assert loop.spin_until(lambda: sim._steps >= 5), f"lockstep stuck at step {sim._steps}"
    K1 = ctrl1.K
    loop.remove(ctrl1)

    # without a controller the simulator keeps its state (no step, no reset)
    spin_for(loop.executor, 0.3)  # answers that were in flight may still land
    k_stop, pose_stop = sim._steps, sim.pose
    spin_for(loop.executor, 0.3)
    assert sim._steps == k_stop and np.array_equal(sim.pose, pose_stop)
    assert 5 <= k_stop < scenario.n_steps

    ctrl2 = controller()
    np.testing.assert_array_equal(ctrl2.K, K1)   # the same K, from the same file
    n_before = len(loop.cmds)
    assert loop.spin_until(lambda: sim._steps >= k_stop + 5), \
        f"the loop did not continue after the restart (step {sim._steps}, stopped at {k_stop})"
    answered = {round(k * h * 1e9) for k in range(k_stop, k_stop + 5)}  # by the new controller
    assert loop.spin_until(lambda: {stamp_to_ns(c.header.stamp) for c in loop.cmds[n_before:]}
                           >= answered), "the probe missed commands of the new controller"
    for cmd in loop.cmds:  # before and after the restart: sat(K phi(q)) of the odometry answered
        assert_law_answer(loop, cmd, gains.K, **law)
    # and the whole run, across the restart, is the offline closed loop (the heading stays in
    # (-pi, pi], so the new controller's first heading is the continuous one)
    loop.remove(ctrl2)
    k_end = sim._steps
    step_stamps = [round(k * h * 1e9) for k in range(k_end + 1)]
    assert loop.spin_until(lambda: all(s in loop.odom for s in step_stamps)), \
        f"odometry of steps {[k for k, s in enumerate(step_stamps) if s not in loop.odom]} missing"
    offline = metrics(Problem.from_scenario(scenario), gains.K)["states"]
    for k, stamp in enumerate(step_stamps):
        np.testing.assert_allclose(loop.odom[stamp][0], offline[k], atol=1e-9, err_msg=f"step {k}")


# ------------------------------------------------------------------------- c. load

LOAD_RATE = 500.0      # [Hz]
LOAD_SECONDS = 2.5     # [s] -> 1250 messages
#: p99 bound [s] of odometry publish -> command receipt. Measured p99: 1-6 ms with the
#: 2 cores otherwise idle, 6-16 ms while another engineer's benchmarks keep them busy (load
#: average ~1.8), ~30 ms in the worst run seen (load average 2.4; p50 then 3 ms). The
#: controller's odometry reader keeps LOAD_QUEUE_DEPTH messages: a controller that falls
#: further behind drops messages, which the count check reports, so the latency bound
#: need not be tight to catch a backlog; it has to allow for the probe's own scheduling
#: delay (publish and receipt are timed on the main thread, which shares 2 cores with the
#: controller thread and other processes: the kernel can keep a runnable thread waiting
#: for several 4-6 ms time slices) since p99 of 1,250 messages is only the 13th-worst.
LOAD_P99_BOUND = 0.050
#: p50 bound [s]: a systematically slow path (not scheduling noise) shows here first.
LOAD_P50_BOUND = 0.010
#: the answer to the last odometry message must arrive within this [s] (no backlog).
LOAD_LAST_BOUND = 0.25
#: queue depth of the odometry writer and of the controller (``odom_queue_depth``)
#: [messages]: 100 ms at 500 Hz, the configuration the README gives for high-rate
#: odometry. With the default 10 (20 ms) a scheduling stall of this shared 2-core
#: machine (up to ~80 ms seen, the probe and the controller share one GIL here) loses
#: messages, which is what the count check below would report.
LOAD_QUEUE_DEPTH = 50


def test_load_500hz_every_odometry_answered_without_backlog(ros_context):
    """A probe publishes odometry at 500 Hz on a fixed schedule from the main thread (and
    receives the commands there); the controller spins in its own executor on a second
    thread, as it would in its own process."""
    namespace = "/load_test"
    qos = QoSProfile(depth=LOAD_QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
    ctrl = LtiControllerNode(context=ros_context, namespace=namespace, parameter_overrides=[
        Parameter("gain_matrix", value=[float(v) for v in K_A.ravel()]),
        Parameter("trigger", value="odom"), Parameter("use_stamped", value=True),
        Parameter("odom_queue_depth", value=LOAD_QUEUE_DEPTH)])
    probe = rclpy.create_node("load_probe", namespace=namespace, context=ros_context)
    ctrl_exec = SingleThreadedExecutor(context=ros_context)
    probe_exec = SingleThreadedExecutor(context=ros_context)
    ctrl_exec.add_node(ctrl)
    probe_exec.add_node(probe)
    received: dict = {}  # stamp ns -> (perf_counter at receipt, v, w)

    def on_cmd(msg):
        received.setdefault(stamp_to_ns(msg.header.stamp),
                            (time.perf_counter(), msg.twist.linear.x, msg.twist.angular.z))

    pub = probe.create_publisher(Odometry, "odom", qos)  # reliable, LOAD_QUEUE_DEPTH
    # the probe's reader is measuring equipment: deep enough never to drop an answer itself
    probe.create_subscription(TwistStamped, "cmd_vel", on_cmd,
                              QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    stop = threading.Event()

    def spin_controller():
        while not stop.is_set():
            ctrl_exec.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin_controller, name="controller_executor", daemon=True)
    spinner.start()
    try:
        assert spin_until(probe_exec, lambda: pub.get_subscription_count() > 0
                          and ctrl._cmd_pub.get_subscription_count() > 0, WAIT), "no DDS match"
        # warm-up, not measured (stamps < 1 s): the first callbacks of both sides are slow
        for k in range(10):
            pub.publish(odom_msg(0.2, -0.1, 0.3, t=0.1 + 0.01 * k))
            assert spin_until(probe_exec, lambda: len(received) > k, WAIT), "no warm-up answer"
        received.clear()
        count0 = ctrl.command_count
        n = int(LOAD_RATE * LOAD_SECONDS)
        period = 1.0 / LOAD_RATE
        sent = np.empty(n)
        poses = [(0.2 + 1e-4 * i, -0.1 + 5e-5 * i, 0.3 + 1e-4 * i) for i in range(n)]  # slow drift
        msgs = [odom_msg(*q, t=1.0 + i * period) for i, q in enumerate(poses)]
        # The probe and the controller share this process and its GIL. In the full suite the
        # process holds every earlier test's objects, and a full garbage collection then
        # stalls both threads for ~100 ms (seen in CI: 80-90 ms publish delays). A deployed
        # controller is its own process (bench_load.py measures that); here the collector is
        # paused for the 2.5 s measured window so the test measures the controller.
        gc.collect()
        gc.disable()
        t0 = time.perf_counter()
        due = t0 + period * np.arange(n)  # fixed schedule: a late publish does not shift the others
        for i, msg in enumerate(msgs):
            while (now := time.perf_counter()) < due[i]:
                probe_exec.spin_once(timeout_sec=due[i] - now)
            sent[i] = time.perf_counter()
            pub.publish(msg)
        publish_s = time.perf_counter() - t0
        stamps = [stamp_to_ns(m.header.stamp) for m in msgs]
        spin_until(probe_exec, lambda: len(received) >= n, LOAD_LAST_BOUND + WAIT)
    finally:
        gc.enable()
        stop.set()
        spinner.join(timeout=WAIT)
        probe_exec.remove_node(probe)
        ctrl_exec.remove_node(ctrl)
        probe.destroy_node()
        ctrl.destroy_node()
        probe_exec.shutdown()
        ctrl_exec.shutdown()
    assert not spinner.is_alive()
    got = [s for s in stamps if s in received]
    latency = np.array([received[s][0] - sent[i] for i, s in enumerate(stamps) if s in received])
    p50, p95, p99, worst = np.percentile(latency, [50, 95, 99, 100]) if latency.size else [np.nan] * 4
    last = received[stamps[-1]][0] - sent[-1] if stamps[-1] in received else float("nan")
    commands = ctrl.command_count - count0
    late = float(np.max(sent - due))  # the probe's own worst publish delay: a starved host shows here
    print(f"\nload: {n} odometry messages at {LOAD_RATE:g} Hz in {publish_s:.3f} s (probe's worst "
          f"publish delay {late * 1e3:.1f} ms), {len(got)} answered ({commands} commands published); "
          f"latency p50 {p50 * 1e3:.3f} ms, p95 {p95 * 1e3:.3f} ms, p99 {p99 * 1e3:.3f} ms, max "
          f"{worst * 1e3:.3f} ms; last answer {last * 1e3:.3f} ms after the last odometry")
    assert publish_s < LOAD_SECONDS + 0.5, publish_s  # the probe did keep (about) 500 Hz
    assert len(got) == n and commands == n, (len(got), commands, n, f"worst publish delay {late} s")
    assert len(received) == n  # nothing else on cmd_vel (no zero command, no duplicate)
    assert last < LOAD_LAST_BOUND, last
    assert p99 < LOAD_P99_BOUND and p50 < LOAD_P50_BOUND, (p50, p99)
    for i in range(0, n, 50):  # the answers are the law, not zeros
        v, w = law_twist(K_A, poses[i])
        assert received[stamps[i]][1:] == pytest.approx((v, w), abs=TOL)


# ------------------------------------------------------------------------- parameter descriptors

NUMERIC = {ParameterType.PARAMETER_INTEGER: "integer_range",
           ParameterType.PARAMETER_DOUBLE: "floating_point_range"}
NUMERIC_ARRAYS = (ParameterType.PARAMETER_INTEGER_ARRAY, ParameterType.PARAMETER_DOUBLE_ARRAY)
NODE_CLASSES = [EpuckSimNode, LtiControllerNode, GainSynthesisNode]


@pytest.mark.parametrize("cls", NODE_CLASSES, ids=lambda c: c.__name__)
def test_every_numeric_parameter_has_an_enforced_range(ros_context, cls):
    """Scalar numbers: a range in the descriptor, containing the default, enforced at runtime
    (writable) or at start (read-only). Number arrays (rclpy applies no range to arrays):
    their constraints are stated in ``additional_constraints`` and checked by the node."""
    base = ([Parameter("gain_matrix", value=[float(v) for v in K_A.ravel()])]
            if cls is LtiControllerNode else [])  # a controller needs a gain to start
    node = cls(context=ros_context, parameter_overrides=base)
    checked = []
    try:
        for name in node.list_parameters([], 0).names:
            desc = node.describe_parameter(name)
            value = node.get_parameter(name).value
            if desc.type in NUMERIC_ARRAYS:
                assert desc.additional_constraints, f"{cls.__name__}.{name}: unconstrained array"
                continue
            if desc.type not in NUMERIC:
                continue
            field = NUMERIC[desc.type]
            ranges = getattr(desc, field)
            assert len(ranges) == 1, f"{cls.__name__}.{name}: no {field} in its descriptor"
            low, high = ranges[0].from_value, ranges[0].to_value
            assert low < high and low <= value <= high, (name, low, high, value)
            beyond = high + 1 if desc.type == ParameterType.PARAMETER_INTEGER else high * 2.0 + 1.0
            if not desc.read_only:
                result = node.set_parameters([Parameter(name, value=beyond)])[0]
                assert not result.successful, f"{cls.__name__}.{name} = {beyond} accepted"
                assert node.get_parameter(name).value == value
            checked.append((name, desc.read_only, beyond))
    finally:
        node.destroy_node()
    assert checked, f"{cls.__name__} declares no numeric parameter?"
    for name, read_only, beyond in checked:  # every one (read-only too) is enforced at start
        with pytest.raises(InvalidParameterValueException) as info:
            cls(context=ros_context, parameter_overrides=base + [Parameter(name, value=beyond)])
        assert name in str(info.value)
    print(f"\n{cls.__name__}: ranges checked for {[c[0] for c in checked]}")
