"""
Many robots per process, the fleet tool, and discovery through the Fast DDS server.

* :func:`fault_owner` names the node whose callback raised (closed form, no ROS graph);
* in-process: a fleet host of three controllers in one executor, one whose gains file does
  not load; bad odometry, a fault that escapes a callback and a robot far off its
  reference (the divergence guard) each stop their own robot, and the others go on;
* as processes: ``ddmr-fleet`` on the shipped fleet file, robots in namespaces two per
  process, each within :data:`test_robot_profiles.PREDICTION_BOUND` of the offline
  prediction of its own loop (justified there) and converging on its reference;
* two robots through the discovery server, and the same robots with a server address
  nobody serves, which never connect: the discovery goes through the server.
"""
from __future__ import annotations

import json
import math
import os
import socket

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from ddmr_lti_controller.ros import conversions as cv  # noqa: E402
from ddmr_lti_controller.ros.controller_node import LtiControllerNode  # noqa: E402
from ddmr_lti_controller.ros.fleet import FleetHost  # noqa: E402
from ddmr_lti_controller.ros.param_table import namespaces_problem  # noqa: E402
from ddmr_lti_controller.ros.qos import reliable_qos  # noqa: E402
from ddmr_lti_controller.ros.run import fault_owner, spin_guarded  # noqa: E402
from helpers import REPO  # noqa: E402
from ros_helpers import START_WAIT, WAIT, exe, ros_env, run_tool  # noqa: E402
from test_robot_profiles import PREDICTION_BOUND  # noqa: E402

FLEET_FILE = os.path.join(REPO, "config", "fleet", "epuck2_50.yaml")
PROFILE = os.path.join(REPO, "config", "robots", "epuck2")
#: Seconds of the Path of the process runs: several time constants of the e-puck2 loop.
RUN_SECONDS = 8.0


# ------------------------------------------------------------------ which node raised

class _Node:
    def __init__(self, inner=None):
        self.inner = inner

    def callback(self):
        if self.inner is not None:
            return self.inner.callback()
        raise RuntimeError("boom")


def _raised(fn):
    try:
        fn()
    except RuntimeError as exc:
        return exc
    raise AssertionError("no exception")


def test_a_fault_is_charged_to_the_innermost_node_on_its_traceback():
    a, b = _Node(), _Node()
    outer = _Node(inner=b)  # a method of outer calls one of b: b raised
    assert fault_owner(_raised(a.callback), [a, b]) is a
    assert fault_owner(_raised(outer.callback), [a, b, outer]) is b
    assert fault_owner(_raised(outer.callback), [a, outer]) is outer
    assert fault_owner(_raised(a.callback), [b]) is None


def test_the_robots_of_a_fleet_are_distinct_absolute_namespaces():
    assert namespaces_problem(["/robot_0", "/lab/robot_1"]) is None
    assert "at least one" in namespaces_problem([])
    assert "absolute namespace" in namespaces_problem(["robot_0"])
    assert "absolute namespace" in namespaces_problem(["/7robot"])
    assert "more than once" in namespaces_problem(["/a", "/b", "/a"])


# ------------------------------------------------------------------ in one process

def _fleet_params(tmp_path) -> str:
    """Three controllers of the e-puck2 profile: /a and /b drive, /c has no gains file."""
    scenario = os.path.join(PROFILE, "scenario.yaml")
    doc = {
        "/fleet_test": {"ros__parameters": {"robots": ["/a", "/b", "/c"]}},
        "/**/lti_controller": {"ros__parameters": {
            "gains_file": os.path.join(PROFILE, "gains.yaml"), "scenario_file": scenario,
            "wheel_radius": 0.02, "wheel_base": 0.05685, "max_wheel_speed": 7.53,
            "predict_odometry": False, "max_tracking_error": 0.3}},
        "/c/lti_controller": {"ros__parameters": {
            "gains_file": str(tmp_path / "missing_gains.yaml")}},
    }
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(doc))
    return str(path)


class _Robots:
    """Odometry publishers and command subscribers of robots ``namespaces`` (a test node)."""

    def __init__(self, context, executor, namespaces):
        self.node = rclpy.create_node("fleet_probe", context=context)
        executor.add_node(self.node)
        self.executor, self.context = executor, context
        self.odom = {ns: self.node.create_publisher(Odometry, f"{ns}/odom", reliable_qos())
                     for ns in namespaces}
        self.commands = {ns: [] for ns in namespaces}
        self._subs = [self.node.create_subscription(
            Twist, f"{ns}/cmd_vel", lambda m, ns=ns: self.commands[ns].append(cv.twist_values(m)),
            reliable_qos(100)) for ns in namespaces]

    def spin_until(self, nodes, predicate, timeout=WAIT):
        import time
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            spin_guarded(self.executor, nodes, 0.01)
        return predicate()

    def exchange(self, nodes, ns, pose, **kw):
        """Publish odometry at ``pose`` to ``ns`` and return the command that answers it."""
        count = len(self.commands[ns])
        now = self.node.get_clock().now().nanoseconds
        self.odom[ns].publish(cv.odometry_msg(pose, now, **kw))
        assert self.spin_until(nodes, lambda: len(self.commands[ns]) > count), ns
        return self.commands[ns][count]


def _events_executor(context):
    from rclpy.experimental import EventsExecutor  # what the fleet executables spin
    return EventsExecutor(context=context)


@pytest.mark.parametrize("make_executor", [
    lambda context: SingleThreadedExecutor(context=context), _events_executor],
    ids=["single_threaded", "events"])
def test_a_fault_of_one_robot_stops_that_robot_and_leaves_the_others(tmp_path, make_executor):
    context = rclpy.Context()
    rclpy.init(context=context, args=["--ros-args", "--params-file", _fleet_params(tmp_path)])
    executor = make_executor(context)
    fleet = probe = None
    try:
        fleet = FleetHost("fleet_test", LtiControllerNode, "lti_controller", context=context)
        # the gains file that does not load: that robot is left out and named
        assert sorted(fleet.robots) == ["/a", "/b"]
        assert "missing_gains.yaml" in fleet.failed["/c"]
        nodes = [fleet] + list(fleet.robots.values())
        for node in nodes:
            executor.add_node(node)
        assert [n.get_fully_qualified_name() for n in nodes[1:]] == \
            ["/a/lti_controller", "/b/lti_controller"]
        probe = _Robots(context, executor, ["/a", "/b"])
        assert probe.spin_until(nodes, lambda: all(
            p.get_subscription_count() > 0 for p in probe.odom.values()), START_WAIT)
        start = (-0.05, -0.45, 0.2)  # 7 cm off the circle's start: the law drives
        for ns in ("/a", "/b"):
            assert np.hypot(*probe.exchange(nodes, ns, start)) > 0.0
        # bad odometry on /a: a zero command for /a, /b drives on
        assert probe.exchange(nodes, "/a", (math.nan, 0.0, 0.0)) == (0.0, 0.0)
        assert np.hypot(*probe.exchange(nodes, "/b", start)) > 0.0
        assert np.hypot(*probe.exchange(nodes, "/a", start)) > 0.0  # and /a resumes
        # a fault that escapes /a's callback: /a's fail-safe only
        a, b = fleet.robots["/a"], fleet.robots["/b"]

        def broken(*args, **kwargs):
            raise RuntimeError("injected fault in the law of /a")
        a._core.law = broken
        assert probe.exchange(nodes, "/a", start) == (0.0, 0.0)
        assert (a.faults, b.faults, fleet.faults) == (1, 0, 0)
        assert np.hypot(*probe.exchange(nodes, "/b", start)) > 0.0
        # /b far off its reference (a K that diverged): stopped and held; /a is not
        off = (0.35, -0.45, 0.2)  # 0.4 m from the start of the circle, > 0.3 m
        b._core.max_pose_jump, b._core.speed_limit = 1.0, None  # the guards of a jump off
        errors, logger = [], b.get_logger()
        log_error = logger.error
        logger.error = lambda msg, **kw: errors.append(msg) or log_error(msg, **kw)
        assert probe.exchange(nodes, "/b", off) == (0.0, 0.0)
        assert "max_tracking_error" in b.core.stopped
        assert probe.exchange(nodes, "/b", start) == (0.0, 0.0)  # held until a new reference
        assert probe.exchange(nodes, "/b", off) == (0.0, 0.0)
        stops = [m for m in errors if "max_tracking_error" in m]
        assert len(stops) == 1 and stops[0].startswith(b.core.stopped)  # said once, as error
        del a._core.law  # the instance attribute: the class's law again
        assert np.hypot(*probe.exchange(nodes, "/a", start)) > 0.0
    finally:
        executor.shutdown()
        if probe is not None:
            probe.node.destroy_node()
        if fleet is not None:
            for node in list(fleet.robots.values()) + [fleet]:
                node.destroy_node()
        context.try_shutdown()


# ------------------------------------------------------------------ as processes

def _fleet(tmp_path, home, *args, env_extra=None, timeout=START_WAIT + 120):
    env = ros_env(home, **(env_extra or {}))
    report = tmp_path / "report.json"
    done = run_tool([exe("ddmr-fleet"), FLEET_FILE, "--duration", str(RUN_SECONDS),
                     "--run-dir", tmp_path / "run", "--report", report, *args], env,
                    timeout=timeout)
    return done, (json.loads(report.read_text()) if report.exists() else None)


def _assert_tracked(done, report, count, run_dir):
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert report["problems"] == [], report["problems"]
    robots = report["robots"]
    assert [r["namespace"] for r in robots] == [f"/robot_{k}" for k in range(count)]
    with open(FLEET_FILE, encoding="utf-8") as fh:
        fleet = yaml.safe_load(fh)["fleet"]["robots"]
    start, end = report["path_start_ns"], report["path_end_ns"]
    for k, (r, entry) in enumerate(zip(robots, fleet)):
        summary = json.loads((run_dir / f"robot_{k}.json").read_text())
        ticks = np.array(summary["ticks"], dtype=float)
        on_path = ticks[(ticks[:, 0] >= start) & (ticks[:, 0] <= end)]
        driven = np.count_nonzero(np.any(on_path[:, 4:6] != 0.0, axis=1))
        assert driven >= 0.9 * RUN_SECONDS / 0.064, (r, driven)  # the law drove every tick
        assert r["prediction_max_m"] <= PREDICTION_BOUND, r
        shift = np.array(entry["reference"]["shift"])
        offset = np.hypot(*(np.array(entry["initial_pose"][:2]) - shift - [0.0, -0.4]))
        assert r["final_error_m"] < 0.2 * offset, (r, offset)


def test_the_fleet_tool_runs_robots_two_per_process_from_the_shipped_files(tmp_path, home):
    done, report = _fleet(tmp_path, home, "--robots", "3", "--robots-per-process", "2")
    _assert_tracked(done, report, 3, tmp_path / "run")
    names = sorted(p["name"] for p in report["processes"])
    assert names == ["epuck_sim_fleet_0", "epuck_sim_fleet_1", "lti_controller_fleet_0",
                     "lti_controller_fleet_1"]
    assert all(p["exit_code"] == 0 for p in report["processes"])
    # each robot's nodes have the names a one-robot process in its namespace would have
    for k in range(3):
        summary = json.loads((tmp_path / "run" / f"robot_{k}.json").read_text())
        assert summary["node"] == f"/robot_{k}/epuck_sim"
    log = (tmp_path / "run" / "lti_controller_fleet_0.log").read_text()
    assert "2 of 2 robots started" in log and "[robot_1.lti_controller]" in log


def test_the_fleet_tool_stops_cleanly_on_ctrl_c_and_still_reports(tmp_path, home, procs):
    from ros_helpers import start
    report = tmp_path / "report.json"
    tool = start(procs, tmp_path, "ddmr-fleet", FLEET_FILE, "--robots", "2",
                 "--duration", "600", "--run-dir", tmp_path / "run", "--report", report,
                 env=ros_env(home))
    tool.wait_for("Paths published")
    assert tool.stop() == 0, tool.output()[-3000:]  # SIGINT
    out = tool.output()
    assert "Traceback" not in out and "/robot_1" in out, out[-3000:]
    doc = json.loads(report.read_text())
    assert doc["stopped_early"] is True and doc["problems"] == []
    assert all(p["exit_code"] == 0 for p in doc["processes"]), doc["processes"]
    assert all(r["commands"] > 0 for r in doc["robots"]), doc["robots"]


def test_a_dry_run_writes_parameter_files_that_rcl_reads(tmp_path, home):
    from ros_helpers import rcl_parameters
    done = run_tool([exe("ddmr-fleet"), FLEET_FILE, "--robots", "3", "--robots-per-process",
                     "2", "--dry-run", "--run-dir", tmp_path], ros_env(home))
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert len(lines) == 4 and all("--params-file" in line for line in lines)
    sim = rcl_parameters(tmp_path / "epuck_sim_1.yaml", "epuck_sim", namespace="/robot_2")
    assert list(sim["initial_pose"]) == [2.35, -0.45, 0.2] and sim["seed"] == 2
    host = rcl_parameters(tmp_path / "lti_controller_1.yaml", "lti_controller_fleet_1",
                          namespace="/")
    assert list(host["robots"]) == ["/robot_2"]


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_robots_track_through_the_discovery_server_and_not_without_it(tmp_path, home):
    port = _free_udp_port()
    done, report = _fleet(tmp_path, home, "--robots", "2", "--robots-per-process", "1",
                          "--discovery-server", str(port))
    _assert_tracked(done, report, 2, tmp_path / "run")
    assert report["discovery"] == f"127.0.0.1:{port}"
    assert "Server is running" in (tmp_path / "run" / "discovery_server.log").read_text()
    # the same robots, told of a server nobody runs: they never find each other
    other = tmp_path / "unserved"
    other.mkdir()
    done, report = _fleet(other, home, "--robots", "2", "--robots-per-process", "1",
                          "--connect-timeout", "5",
                          env_extra={"ROS_DISCOVERY_SERVER": f"127.0.0.1:{_free_udp_port()}"})
    assert done.returncode == 1
    assert any("never connected" in p for p in report["problems"]), report["problems"]
    assert all(r["commands"] == 0 for r in report["robots"])


def test_a_fleet_process_refuses_a_renaming_of_all_its_nodes(tmp_path, home):
    env = ros_env(home)
    done = run_tool([exe("lti_controller_fleet"), "--ros-args", "-p", "robots:=['/a']",
                     "-p", "gain_matrix:=[-1.0, 0.5, -0.3, -0.8, 0.4, 0.6]",
                     "-r", "__ns:=/all"], env)
    assert done.returncode == 2, done.stdout + done.stderr
    assert "renames every node" in done.stderr and "Traceback" not in done.stderr
    done = run_tool([exe("lti_controller_fleet"), "--ros-args"], env)
    assert done.returncode == 2 and "needs the parameter robots" in done.stderr


def test_the_fleet_tool_names_what_is_wrong_in_a_fleet_file(tmp_path, home):
    env = ros_env(home)
    cases = {
        "fleet: {robots: []}": "fleet.robots must list",
        "fleet: {robots: [{namespace: robot_0}]}": "absolute namespace",
        "fleet: {robots: [{namespace: /a, initial_pose: [0, 0]}]}":
            "fleet.robots[0].initial_pose must be a list of 3",
        "fleet: {profile: nowhere, robots: [{namespace: /a}]}": "fleet.profile 'nowhere'",
        "fleet: {robots: [{namespace: /a, reference: {poses: [[1, 0, 0, 0], [2, 1, 0, 0]]}}]}":
            "the times must start at 0",
        "fleet: {robotz: []}": "unknown keys",
    }
    for text, expected in cases.items():
        path = tmp_path / "bad.yaml"
        path.write_text(text)
        done = run_tool([exe("ddmr-fleet"), path], env)
        assert done.returncode == 2, (text, done.stderr)
        assert expected in done.stderr, (text, done.stderr)


def test_the_shipped_ten_robot_files_start_both_fleet_processes(tmp_path, home, procs):
    """``ros2 run`` of both fleet executables from the shipped files, as docs/fleet.md has it."""
    from ros_helpers import start, stop_cleanly
    env = ros_env(home)
    fleet_dir = os.path.join(REPO, "config", "fleet")
    sim = start(procs, tmp_path, "epuck_sim_fleet", "--ros-args", "--params-file",
                os.path.join(PROFILE, "epuck_sim.yaml"), "--params-file",
                os.path.join(fleet_dir, "epuck2_10_epuck_sim.yaml"), env=env)
    ctl = start(procs, tmp_path, "lti_controller_fleet", "--ros-args", "--params-file",
                os.path.join(PROFILE, "lti_controller.yaml"), "--params-file",
                os.path.join(fleet_dir, "epuck2_10_lti_controller.yaml"), env=env)
    sim.wait_for("10 of 10 robots started")
    ctl.wait_for("10 of 10 robots started")
    ctl.wait_for("[robot_9.lti_controller]: no reference yet")  # its odometry came
    for p in (ctl, sim):
        stop_cleanly(p)
    line = next(li for li in sim.output().splitlines() if "[robot_9.epuck_sim]: e-puck" in li)
    assert "initial pose=[-0.05, -0.45, 0.2]" in line  # the profile's, shared by all
