"""
Restarts of the ROS 2 nodes (in-process, real DDS).

* the simulator restarts mid-run (real time): the controller times out (one zero
  command, then it holds), and resumes with the law on the new simulator's odometry;
* the controller restarts mid-run (lockstep): the new one loads the same K from the
  same gains file and the loop goes on from the simulator's state, exactly as the
  offline rollout predicts.

(Load and latency are benchmarks: ``bench/bench_load.py``, ``bench/bench_dds.py``.) Each
test has a fresh context, every wait is bounded by a deadline, and teardown is ordered:
nodes removed and destroyed, executors shut down, then the context.
"""
from __future__ import annotations

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import TwistStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from ddmr_lti_controller import model  # noqa: E402
from ddmr_lti_controller import step_model as sm  # noqa: E402
from ddmr_lti_controller.gains import load_gains  # noqa: E402
from ddmr_lti_controller.ros.controller_node import LtiControllerNode  # noqa: E402
from ddmr_lti_controller.ros.conversions import stamp_to_ns  # noqa: E402
from ddmr_lti_controller.ros.qos import reliable_qos  # noqa: E402
from ddmr_lti_controller.rollout import Problem, metrics  # noqa: E402
from ddmr_lti_controller.scenario import load_scenario  # noqa: E402
from ddmr_lti_controller.synthesis import run_synthesis  # noqa: E402
from ddmr_sim.sim_node import EpuckSimNode  # noqa: E402
from helpers import write_scenario  # noqa: E402
from ros_helpers import K_A, ROBOT, TOL, WAIT, expected_u, spin_until  # noqa: E402


class Loop:
    """
    Probe + nodes in one executor, in a namespace of their own.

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
        qos = reliable_qos()
        self.odom: dict = {}        # stamp ns -> (pose (3,), source tag, twist (v, w))
        self.odom_count: dict = {}  # stamp ns -> messages received with that stamp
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
        self.odom_count[stamp] = self.odom_count.get(stamp, 0) + 1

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
    v, w = sm.wheels_to_twist(u[0], u[1], robot.wheel_radius, robot.wheel_base)
    return float(v), float(w)


def assert_law_answer(loop: Loop, cmd: TwistStamped, K, **law) -> tuple:
    """``cmd`` answers an odometry message the probe saw, with the law's twist for its pose."""
    stamp = stamp_to_ns(cmd.header.stamp)
    # the probe takes odometry and commands from two topics: the odometry a command answers
    # may reach it after the command (the simulator publishes from its own tick thread)
    assert loop.spin_until(lambda: stamp in loop.odom), \
        f"command stamped {stamp} ns answers no odometry"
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
    ctrl = loop.add(LtiControllerNode(
        context=ros_context, namespace=loop.namespace, parameter_overrides=[
            Parameter("gain_matrix", value=[float(v) for v in K_A.ravel()]),
            Parameter("trigger", value="odom"), Parameter("use_stamped", value=True),
            Parameter("odom_timeout", value=timeout), Parameter("max_pose_jump", value=0.5),
            # each command is checked against the law at its odometry's own pose
            Parameter("predict_odometry", value=False)]))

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
    ticks = ctrl.watchdog_ticks + 20  # 1 s of watchdog periods while holding: nothing more
    assert loop.spin_until(lambda: ctrl.watchdog_ticks >= ticks, 10 * WAIT)
    after = loop.cmds[n0:]
    assert after, "no zero command after the odometry timeout"
    zero = after[-1]
    # it answers no odometry: the watchdog's
    assert stamp_to_ns(zero.header.stamp) not in loop.odom
    assert zero.twist.linear.x == 0.0 and zero.twist.angular.z == 0.0
    assert ctrl.output.last_command.reason == "odometry timeout"
    for cmd in after[:-1]:  # answers already in flight when the simulator stopped
        assert_law_answer(loop, cmd, K_A)
    assert ctrl.holding and ctrl.output.command_count == len(loop.cmds)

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

def test_controller_restart_loads_same_gains_and_loop_continues(loop_factory, ros_context,
                                                                tmp_path):
    # 30 steps of 0.4 s
    scenario = load_scenario(write_scenario(tmp_path, duration=12.0, n_starts=2))
    gains_path = str(tmp_path / "gains.yaml")
    run_synthesis(scenario, gains_path, "lbfgs", n_starts=2)
    gains = load_gains(gains_path)
    law = dict(features=gains.features, umax=gains.robot.max_wheel_speed,
               saturation=gains.saturation, robot=gains.robot)
    h = scenario.control_period
    loop = loop_factory("/restart_ctrl")

    def controller():
        return loop.add(LtiControllerNode(
            context=ros_context, namespace=loop.namespace, parameter_overrides=[
                Parameter("gains_file", value=gains_path), Parameter("trigger", value="odom"),
                Parameter("use_stamped", value=True), Parameter("odom_timeout", value=5.0)]))

    ctrl1 = controller()
    sim = loop.add(EpuckSimNode(
        context=ros_context, namespace=loop.namespace, parameter_overrides=[
            Parameter("lockstep", value=True), Parameter("use_stamped", value=True),
            Parameter("control_period", value=h),
            Parameter("initial_pose", value=[float(v) for v in scenario.initial_pose])]))
    np.testing.assert_array_equal(ctrl1.K, gains.K)
    assert loop.spin_until(lambda: sim.steps >= 5), f"lockstep stuck at step {sim.steps}"
    K1 = ctrl1.K
    loop.remove(ctrl1)

    # without a controller the simulator keeps its state (no step, no reset): it re-publishes
    # its current step after each second without an answer; two re-publications of the same
    # step prove it stood still in between (answers in flight may have landed before)
    def republished(times):
        stamp = round(sim.steps * h * 1e9)
        return loop.odom_count.get(stamp, 0) >= times

    assert loop.spin_until(lambda: republished(2), 10 * WAIT)
    k_stop, pose_stop = sim.steps, sim.pose
    assert loop.spin_until(lambda: republished(3), 10 * WAIT)
    assert sim.steps == k_stop and np.array_equal(sim.pose, pose_stop)
    assert 5 <= k_stop < scenario.n_steps

    ctrl2 = controller()
    np.testing.assert_array_equal(ctrl2.K, K1)   # the same K, from the same file
    n_before = len(loop.cmds)
    assert loop.spin_until(lambda: sim.steps >= k_stop + 5), \
        f"the loop did not continue after the restart (step {sim.steps}, stopped at {k_stop})"
    answered = {round(k * h * 1e9) for k in range(k_stop, k_stop + 5)}  # by the new controller
    assert loop.spin_until(lambda: {stamp_to_ns(c.header.stamp) for c in loop.cmds[n_before:]}
                           >= answered), "the probe missed commands of the new controller"
    for cmd in loop.cmds:  # before and after the restart: sat(K phi(q)) of the odometry answered
        assert_law_answer(loop, cmd, gains.K, **law)
    # and the whole run, across the restart, is the offline closed loop (the heading stays in
    # (-pi, pi], so the new controller's first heading is the continuous one)
    loop.remove(ctrl2)
    k_end = sim.steps
    step_stamps = [round(k * h * 1e9) for k in range(k_end + 1)]
    assert loop.spin_until(lambda: all(s in loop.odom for s in step_stamps)), \
        f"odometry of steps {[k for k, s in enumerate(step_stamps) if s not in loop.odom]} missing"
    offline = metrics(Problem.from_scenario(scenario), gains.K)["states"]
    for k, stamp in enumerate(step_stamps):
        np.testing.assert_allclose(loop.odom[stamp][0], offline[k], atol=1e-9, err_msg=f"step {k}")
