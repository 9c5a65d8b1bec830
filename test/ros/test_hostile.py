"""
A hostile client on the domain: every message it can send, against the nodes as processes.

Each node runs as its own process, started from its shipped parameter file as ``ros2 run``
starts it; the client is a separate participant (this test's context) that sends the real
message. What is checked, one test per attack:

* a malformed or oversized parameter request is answered with a reason and the node lives;
  a fault inside the controller's own law gives a zero command and a log line;
* a Path over ``max_reference_poses`` is refused by its size, one beyond 1e10 m by the number
  rule, and a valid one is taken while every odometry message is answered;
* frame names are bounded and spelled as frame ids;
* the limits that protect the robot cannot be raised at runtime, by a parameter or a reload;
* forged odometry faster than the robot, or stamped years ahead, is refused;
* 50 simultaneous ``synthesize`` calls are all answered;
* a cmd_vel flood does not stop the simulator's odometry;
* the synthesis node removes the temp files a killed writer left, and its gains file applies
  to the controller that loads it, whatever that controller is named.

Figures that depend on load (times, gaps, rates) are measured by ``bench/bench_hostile.py``.
"""
from __future__ import annotations

import os
import sys
import time

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import Twist  # noqa: E402
from nav_msgs.msg import Odometry, Path  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterValue  # noqa: E402
from rcl_interfaces.srv import (DescribeParameters, GetParameters, SetParameters,  # noqa: E402
                                SetParametersAtomically)
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,  # noqa: E402
                       ReliabilityPolicy)
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from ddmr_lti_controller import kanayama as kan  # noqa: E402
from ddmr_lti_controller.features import Features  # noqa: E402
from ddmr_lti_controller.gains import Gains, load_gains, write_gains  # noqa: E402
from ddmr_lti_controller.model import RobotParams  # noqa: E402
from ddmr_lti_controller.ros import conversions as cv  # noqa: E402
from ddmr_lti_controller.ros.qos import latched_qos, reliable_qos  # noqa: E402
from ddmr_lti_controller.constants import NS_PER_S  # noqa: E402
from helpers import PARAMS, write_scenario  # noqa: E402
from ros_helpers import (K_A, RESEND_S, ROBOT, START_WAIT, alive, expected_u,  # noqa: E402
                         parameters_over_dds, ros_env, spin_until, start, stop_cleanly,
                         write_shipped_gains)

SYNTH_WAIT = 240.0  # bound [s] of 50 answered calls around one synthesis, loaded machine
SECONDS_2038 = 2_147_000_000  # [s] a stamp in January 2038


class Client:
    """The hostile participant: one node, one executor, bounded waits."""

    def __init__(self, context):
        self.executor = SingleThreadedExecutor(context=context)
        self.node = rclpy.create_node("hostile_client", context=context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate, timeout=START_WAIT):
        return spin_until(self.executor, predicate, timeout)

    def call(self, srv_type, name: str, request, resend: bool = True):
        """
        Call ``name`` and return its answer (bounded).

        An idempotent request is sent again every RESEND_S until answered: a reply sent
        before the server matched this client's reply reader is lost (Fast DDS).
        """
        client = self.node.create_client(srv_type, name)
        try:
            assert self.spin_until(client.service_is_ready), f"{name} not available"
            deadline = time.monotonic() + START_WAIT
            futures = []
            while not any(f.done() for f in futures) and time.monotonic() < deadline:
                futures.append(client.call_async(request))
                self.spin_until(lambda: any(f.done() for f in futures),
                                RESEND_S if resend else START_WAIT)
            done = [f for f in futures if f.done()]
            assert done, f"{name}: no answer to {len(futures)} requests"
            return done[0].result()
        finally:
            self.node.destroy_client(client)

    def close(self):
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown()


@pytest.fixture
def client(ros_context):
    c = Client(ros_context)
    try:
        yield c
    finally:
        c.close()


def namespace(tag: str) -> str:
    return f"/hostile_{tag}_{os.getpid()}"


def value_msg(name: str, **fields) -> ParameterMsg:
    return ParameterMsg(name=name, value=ParameterValue(**fields))


def string_msg(name: str, text: str) -> ParameterMsg:
    return value_msg(name, type=4, string_value=text)  # PARAMETER_STRING


def double_msg(name: str, value: float) -> ParameterMsg:
    return value_msg(name, type=3, double_value=float(value))  # PARAMETER_DOUBLE


def set_one(client, node: str, msg) -> tuple:
    """``(successful, reason)`` of one SetParameters request."""
    reply = client.call(SetParameters, f"{node}/set_parameters",
                        SetParameters.Request(parameters=[msg]))
    assert len(reply.results) == 1
    return reply.results[0].successful, reply.results[0].reason


def start_node(procs, tmp_path, home, name: str, ns: str, *overrides) -> object:
    """Start ``name`` from its shipped file in ``ns``; ``overrides`` are ``-p`` values."""
    args = ["--ros-args", "--params-file", os.path.join(PARAMS, f"{name}.yaml"),
            "-r", f"__ns:={ns}"]
    for value in overrides:
        args += ["-p", value]
    p = start(procs, tmp_path, name, *args, env=ros_env(home))
    p.wait_for("ready")
    return p


class Commands:
    """The controller's commands as the client sees them (wheel speeds, in order)."""

    def __init__(self, client, ns: str):
        self.wheels: list = []
        self.odom = client.node.create_publisher(Odometry, f"{ns}/odom", reliable_qos())
        self._sub = client.node.create_subscription(
            Float64MultiArray, f"{ns}/lti_controller/wheel_speeds",
            lambda m: self.wheels.append(np.array(m.data)), reliable_qos(100))
        self.client = client
        assert client.spin_until(lambda: self.odom.get_subscription_count() > 0
                                 and self._sub.get_publisher_count() > 0), "no DDS match"

    def exchange(self, msg) -> np.ndarray:
        n = len(self.wheels)
        self.odom.publish(msg)
        assert self.client.spin_until(lambda: len(self.wheels) > n), "no command"
        return self.wheels[-1]


def odom_at(x: float, y: float, yaw: float, stamp_ns: int) -> Odometry:
    return cv.odometry_msg((x, y, yaw), stamp_ns)


# ------------------------------------------------------------------------- 1. parameters

@pytest.mark.parametrize("name,string_param", [("lti_controller", "odom_frame"),
                                               ("epuck_sim", "odom_frame"),
                                               ("gain_synthesis", "method")])
def test_malformed_parameter_requests_are_answered_and_the_node_lives(
        client, tmp_path, home, procs, name, string_param):
    """One SetParameters of ParameterValue.type 42 used to end the node (exit 1)."""
    write_shipped_gains(home)
    ns = namespace(f"params_{name}")
    p = start_node(procs, tmp_path, home, name, ns)
    node = f"{ns}/{name}"
    bad = value_msg(string_param, type=42)
    ok, reason = set_one(client, node, bad)
    assert not ok and "42 is not a ParameterValue type" in reason, reason
    reply = client.call(SetParametersAtomically, f"{node}/set_parameters_atomically",
                        SetParametersAtomically.Request(parameters=[bad]))
    assert not reply.result.successful and "42" in reply.result.reason
    for msg, fragment in ((string_msg(string_param, "x" * 1_000_000), "longer than 4096"),
                          (string_msg("n" * 10_000, "x"), "longer than 256"),
                          (value_msg(string_param, type=8, double_array_value=[0.0] * 5000),
                           "more than 1024")):
        ok, reason = set_one(client, node, msg)
        assert not ok and fragment in reason, reason
    many = SetParameters.Request(parameters=[string_msg(string_param, "x")] * 100)
    reply = client.call(SetParameters, f"{node}/set_parameters", many)
    assert len(reply.results) == 100 and not any(r.successful for r in reply.results)
    assert "more than 64" in reply.results[0].reason
    # set requests are rate-limited (20 at once, 20/s): 100 sent at once, the excess refused
    valid = {"lti_controller": "base_link", "epuck_sim": "odom", "gain_synthesis": "lbfgs"}[name]
    param = "base_frame" if name == "lti_controller" else string_param
    setter = client.node.create_client(SetParameters, f"{node}/set_parameters",  # keeps all
                                       qos_profile=QoSProfile(depth=1000))  # 100 replies
    assert client.spin_until(setter.service_is_ready)
    futures = [setter.call_async(SetParameters.Request(parameters=[string_msg(param, valid)]))
               for _ in range(100)]
    assert client.spin_until(lambda: all(f.done() for f in futures))
    results = [f.result().results[0] for f in futures]
    refused = [r.reason for r in results if not r.successful]
    # (the requests above took some of the 20 tokens, refilled at 20/s meanwhile)
    assert refused and len(results) - len(refused) >= 10, (len(refused), refused[:2])
    assert all("parameter change requests per second" in r for r in refused), refused[:2]
    described = client.call(DescribeParameters, f"{node}/describe_parameters",
                            DescribeParameters.Request(names=["use_sim_time"] * 5000))
    assert len(described.descriptors) == 0  # answered, empty: too many names
    got = client.call(GetParameters, f"{node}/get_parameters",
                      GetParameters.Request(names=[string_param]))
    assert len(got.values) == 1 and got.values[0].type == 4  # still the string it was
    assert alive(procs)
    stop_cleanly(p)


FAULTY_CONTROLLER = """
import sys
from ddmr_lti_controller.controller import ControllerCore
from ddmr_lti_controller.ros import controller_node

def law(self, pose, stamp_ns=0, now_ns=None):
    raise RuntimeError("injected fault in the law")

ControllerCore.law = law
sys.exit(controller_node.main(sys.argv))
"""


def test_a_fault_in_the_control_path_gives_a_zero_command_and_a_log_line(client, tmp_path,
                                                                         home, procs):
    """The node's own law raising: zero command, the traceback logged, the node goes on."""
    from ros_helpers import NodeProcess

    write_shipped_gains(home)
    ns = namespace("fault")
    p = NodeProcess([sys.executable, "-c", FAULTY_CONTROLLER, "--ros-args", "--params-file",
                     os.path.join(PARAMS, "lti_controller.yaml"), "-p", "trigger:=odom",
                     "-r", f"__ns:={ns}"], ros_env(home), tmp_path / "faulty.log")
    procs.append(p)
    p.wait_for("ready")
    commands = Commands(client, ns)
    for k in range(3):
        u = commands.exchange(odom_at(0.01 * k, 0.0, 0.0, (10 + k) * NS_PER_S))
        np.testing.assert_array_equal(u, [0.0, 0.0])
    out = p.wait_for("injected fault in the law")
    assert "a callback failed (RuntimeError: injected fault in the law)" in out
    assert alive(procs)
    assert p.stop() == 0, p.output()[-3000:]


# ------------------------------------------------------------------------- 2, 3. Paths

def tracking_gains(folder) -> str:
    """Kanayama's law as a K of tracking_error_kanayama with the arc feed-forward."""
    path = str(folder / "tracking_gains.yaml")
    K = kan.kanayama_gain_matrix([1.4, 450.0, 29.7], ROBOT)
    write_gains(path, Gains(K, Features("tracking_error_kanayama"), "clip", ROBOT, 0.4, "arc"))
    return path


def line_path(n: int, t0_ns: int, dt_s: float = 0.1) -> Path:
    """Return a straight Path of ``n`` poses along x at 0.02 m/s, stamps from ``t0_ns``."""
    t = np.arange(n) * dt_s
    poses = np.column_stack([0.02 * t, np.zeros(n), np.zeros(n)])
    return cv.reference_path([t0_ns + round(s * NS_PER_S) for s in t], poses)


def test_paths_are_bounded_by_size_and_number_and_never_hold_the_loop(client, tmp_path, home,
                                                                      procs):
    ns = namespace("path")
    p = start_node(procs, tmp_path, home, "lti_controller", ns,
                   f"gains_file:={tracking_gains(tmp_path)}", "reference_topic:=true",
                   "trigger:=odom", "max_reference_poses:=2000", "speed_margin:=0.0")
    commands = Commands(client, ns)
    pub = client.node.create_publisher(Path, f"{ns}/lti_controller/reference", latched_qos())
    assert client.spin_until(lambda: pub.get_subscription_count() > 0), "no DDS match"
    now = client.node.get_clock().now().nanoseconds

    def answered_while(text: str) -> None:
        """Answer odometry (each message one command) until ``text`` is in the log."""
        deadline = time.monotonic() + START_WAIT
        while text not in p.output():
            assert time.monotonic() < deadline, f"no {text!r}:\n{p.output()[-3000:]}"
            commands.exchange(odom_at(0.0, 0.0, 0.0, client.node.get_clock().now().nanoseconds))

    pub.publish(line_path(10_000, now))  # larger than 2000 poses of any frame can be
    answered_while("more than a Path of max_reference_poses = 2000 poses can have")
    pub.publish(line_path(2001, now))  # within that size: its pose count, read first
    answered_while("declares 2,001 poses, more than max_poses = 2000")
    pub.publish(line_path(2000, now))
    answered_while("~/reference: 2000 poses")
    far = line_path(50, now)
    far.poses[7].pose.position.x = 1e300
    pub.publish(far)
    answered_while("pose 7 is beyond 1e+10 m")
    u = commands.exchange(odom_at(0.0, 0.0, 0.0, client.node.get_clock().now().nanoseconds))
    assert np.any(u != 0.0)  # the 2000-pose line is still in force: the robot follows it
    assert alive(procs)
    stop_cleanly(p)


# ------------------------------------------------------------------------- 4, 5. limits

@pytest.mark.parametrize("name", ["lti_controller", "epuck_sim"])
def test_frame_names_are_bounded_and_spelled_as_frame_ids(client, tmp_path, home, procs, name):
    write_shipped_gains(home)
    ns = namespace(f"frames_{name}")
    p = start_node(procs, tmp_path, home, name, ns)
    node = f"{ns}/{name}"
    for param in ("odom_frame", "base_frame"):
        for text, fragment in (("f" * 10_000_000, "longer than 4096"),
                               ("f" * 129, "at most 128 characters"),
                               ("my frame", "frame id"), ("", "frame id")):
            ok, reason = set_one(client, node, string_msg(param, text))
            assert not ok and fragment in reason, (param, text[:20], reason)
        ok, reason = set_one(client, node, string_msg(param, "robot_2/odom-a.b"))
        assert ok, reason
        # a DDS string ends at its first NUL: what the node receives is the text before it
        set_one(client, node, string_msg(param, "odom_b\x00evil"))
        got = parameters_over_dds(client.node.context, node, [param])[param]
        assert got in ("odom_b", "robot_2/odom-a.b"), repr(got)
    stop_cleanly(p)
    bad = start(procs, tmp_path, name, "--ros-args", "--params-file",
                os.path.join(PARAMS, f"{name}.yaml"), "-p", "odom_frame:=a b",
                "-r", f"__ns:={ns}_bad", env=ros_env(home))
    bad.proc.wait(timeout=START_WAIT)
    assert bad.proc.returncode == 2 and "odom_frame" in bad.output(), bad.output()[-2000:]


def test_limits_that_protect_the_robot_cannot_be_raised_at_runtime(
        client, tmp_path, home, procs):
    gains = write_shipped_gains(home)
    ns = namespace("limits")
    ctrl = start_node(procs, tmp_path, home, "lti_controller", ns)
    sim = start_node(procs, tmp_path, home, "epuck_sim", ns)
    node = f"{ns}/lti_controller"
    ok, reason = set_one(client, node, double_msg("max_wheel_speed", 10_000.0))
    assert not ok and "not raised above its value at start (7.0)" in reason, reason
    for param, value in (("odom_timeout", 3600.0), ("max_pose_jump", 1e6),
                         ("speed_margin", 0.0), ("max_stamp_lead", 3600.0),
                         ("max_position_noise", 10.0)):
        ok, reason = set_one(client, node, double_msg(param, value))
        assert not ok and "read-only" in reason, (param, reason)
    ok, reason = set_one(client, f"{ns}/epuck_sim", double_msg("cmd_timeout", 3600.0))
    assert not ok and "read-only" in reason, reason
    ok, reason = set_one(client, f"{ns}/epuck_sim", double_msg("max_wheel_speed", 100.0))
    assert not ok and "not raised above" in reason, reason
    assert set_one(client, node, double_msg("max_wheel_speed", 3.0))[0]  # lowering: allowed
    # a reload restores the file's limit, never more than the limit at start
    K = load_gains(gains).K
    write_gains(gains, Gains(K, Features(), "clip", RobotParams(0.0205, 0.052, 9.0), 0.4))
    reply = client.call(Trigger, f"{node}/reload_gains", Trigger.Request())
    assert not reply.success and "max_wheel_speed" in reply.message, reply.message
    write_gains(gains, Gains(K, Features(), "clip", ROBOT, 0.4))
    reply = client.call(Trigger, f"{node}/reload_gains", Trigger.Request())
    assert reply.success, reply.message
    got = parameters_over_dds(client.node.context, node, ["max_wheel_speed", "odom_timeout"])
    assert got == {"max_wheel_speed": 7.0, "odom_timeout": 0.5}
    stop_cleanly(ctrl)
    stop_cleanly(sim)


# ------------------------------------------------------------------------- 6, 7. odometry

def test_forged_odometry_faster_than_the_robot_does_not_move_the_believed_pose(
        client, tmp_path, home, procs):
    """Twenty messages 0.49 m apart in 0.6 s moved the believed pose 9.8 m before."""
    write_shipped_gains(home)
    ns = namespace("speed")
    p = start_node(procs, tmp_path, home, "lti_controller", ns, "trigger:=odom")
    commands = Commands(client, ns)
    t0, x0 = 50 * NS_PER_S, 0.2
    # the law answers the robot at x0 (a zero that came before it, e.g. a fail-safe on a
    # loaded machine, is not its answer: the same pose is sent again, 1 ms later)
    deadline = time.monotonic() + START_WAIT
    while not np.any(commands.exchange(odom_at(x0, 0.0, 0.0, t0)) != 0.0):
        assert time.monotonic() < deadline, p.output()[-3000:]
        t0 += 1_000_000
    for k in range(1, 21):
        u = commands.exchange(odom_at(x0 + 0.49 * k, 0.0, 0.0, t0 + k * 30_000_000))
        np.testing.assert_array_equal(u, [0.0, 0.0])
    p.wait_for("more than the robot can")
    # the believed pose never left x0: a pose 1 mm away is accepted and driven from
    q = (x0 + 0.001, 0.0, 0.0)
    u = commands.exchange(odom_at(*q, t0 + 700_000_000))
    np.testing.assert_allclose(u, expected_u(K_A, q), rtol=0, atol=1e-12)
    stop_cleanly(p)


def test_an_odometry_stamp_years_ahead_does_not_become_the_time_base(
        client, tmp_path, home, procs):
    """After one message stamped in 2038, a valid Path was refused as "in the past"."""
    ns = namespace("stamp")
    p = start_node(procs, tmp_path, home, "lti_controller", ns,
                   f"gains_file:={tracking_gains(tmp_path)}", "reference_topic:=true",
                   "trigger:=odom")
    commands = Commands(client, ns)
    now = client.node.get_clock().now().nanoseconds
    commands.exchange(odom_at(0.0, 0.0, 0.0, now))
    u = commands.exchange(odom_at(0.0, 0.0, 0.0, SECONDS_2038 * NS_PER_S))
    np.testing.assert_array_equal(u, [0.0, 0.0])
    p.wait_for("ahead of the node's clock")
    pub = client.node.create_publisher(Path, f"{ns}/lti_controller/reference", latched_qos())
    pub.publish(line_path(200, now + NS_PER_S))
    p.wait_for("~/reference: 200 poses")
    assert "in the past" not in p.output()
    stop_cleanly(p)


# ------------------------------------------------------------------------- 8. synthesize

def test_fifty_simultaneous_synthesize_calls_are_all_answered(client, tmp_path, home, procs):
    """
    Fifty callers at once: the server answers every one (a queue of 10 requests did not).

    Each caller keeps up to 100 replies: every client's reply reader receives every reply
    and drops the oldest beyond its depth, and a loaded test process may read them later
    than the server's 10 ms pacing; what a caller loses that way is the caller's queue,
    not the server's (``bench/bench_hostile.py`` measures callers with the default 10).
    """
    ns = namespace("synth")
    scenario = write_scenario(tmp_path, duration=8.0, n_starts=16)
    p = start_node(procs, tmp_path, home, "gain_synthesis", ns, f"scenario_file:={scenario}",
                   f"gains_file:={tmp_path / 'gains.yaml'}")
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,  # the services' default, deeper
                     reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    clients = [client.node.create_client(Trigger, f"{ns}/gain_synthesis/synthesize",
                                         qos_profile=qos) for _ in range(50)]
    assert client.spin_until(lambda: all(c.service_is_ready() for c in clients))
    client.spin_until(lambda: False, 1.0)  # let the server match every reply reader too
    futures = [c.call_async(Trigger.Request()) for c in clients]
    assert client.spin_until(lambda: all(f.done() for f in futures), SYNTH_WAIT), \
        f"{sum(f.done() for f in futures)} of 50 answered:\n{p.output()[-3000:]}"
    replies = [f.result() for f in futures]
    succeeded = [r for r in replies if r.success]
    assert succeeded and all(r.message == "busy" for r in replies if not r.success)
    assert load_gains(str(tmp_path / "gains.yaml")).K.shape == (2, 3)
    stop_cleanly(p)


# ------------------------------------------------------------------------- 9. cmd_vel flood

def test_a_cmd_vel_flood_does_not_stop_the_simulator_odometry(client, tmp_path, home, procs):
    ns = namespace("flood")
    p = start_node(procs, tmp_path, home, "epuck_sim", ns)
    odom = []
    client.node.create_subscription(Odometry, f"{ns}/odom", odom.append, reliable_qos(100))
    pub = client.node.create_publisher(Twist, f"{ns}/cmd_vel", reliable_qos())
    assert client.spin_until(lambda: pub.get_subscription_count() > 0 and len(odom) > 0)
    flood, last = Twist(), Twist()
    flood.linear.x, last.linear.x = 0.01, 0.05
    before, sent, end = len(odom), 0, time.monotonic() + 2.0
    while time.monotonic() < end:  # about 2 s of flood, as fast as this process can send
        for _ in range(200):
            pub.publish(flood)
        sent += 200
        client.executor.spin_once(timeout_sec=0.0)
    during = len(odom) - before
    pub.publish(last)  # the newest command is the one applied
    assert client.spin_until(lambda: abs(odom[-1].twist.twist.linear.x - 0.05) < 1e-12), \
        "the last command of the flood was not applied"
    assert during >= 5, f"{during} odometry messages during a flood of {sent} commands"
    stop_cleanly(p)


# ------------------------------------------------------------------------- 10, 11. files

def test_the_synthesis_node_removes_temp_files_a_killed_writer_left_and_writes_for_any_name(
        client, tmp_path, home, procs):
    ns = namespace("files")
    gains = tmp_path / "out" / "gains.yaml"
    gains.parent.mkdir()
    stale = gains.parent / f".gains.yaml.{'0a' * 6}.tmp"
    stale.write_text("/**:\n  ros__parameters:\n    gain_matrix: [1.0, ")  # killed mid-write
    old = time.time() - 60.0
    os.utime(stale, (old, old))
    scenario = write_scenario(tmp_path, duration=8.0, n_starts=4)
    p = start_node(procs, tmp_path, home, "gain_synthesis", ns, f"scenario_file:={scenario}",
                   f"gains_file:={gains}", "controller_nodes:=['renamed_controller']")
    p.wait_for(f"removed {stale}")
    assert not stale.exists()
    reply = client.call(Trigger, f"{ns}/gain_synthesis/synthesize", Trigger.Request(),
                        resend=False)
    assert reply.success, reply.message
    assert list(yaml.safe_load(gains.read_text())) == ["/**"]
    assert not list(gains.parent.glob(".*.tmp"))
    # the file as --params-file of a controller of any name (no gains_file)
    ctrl = start(procs, tmp_path, "lti_controller", "--ros-args", "--params-file",
                 os.path.join(PARAMS, "lti_controller.yaml"), "--params-file", str(gains),
                 "-p", "gains_file:=''", "-r", "__node:=renamed_controller", "-r",
                 f"__ns:={ns}", env=ros_env(home))
    ctrl.wait_for("ready")
    got = parameters_over_dds(client.node.context, f"{ns}/renamed_controller", ["gain_matrix"])
    np.testing.assert_array_equal(got["gain_matrix"], load_gains(str(gains)).K.ravel())
    stop_cleanly(ctrl)
    stop_cleanly(p)
