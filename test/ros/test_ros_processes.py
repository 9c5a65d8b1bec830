"""
ROS run the way ROS runs it: rcl's own YAML parser, executables as processes, namespaces.

* every parameter file the project ships, and every gains file that ``ddmr-synthesize`` and
  the ``gain_synthesis`` service write, is read by rcl_yaml_param_parser (what
  ``--ros-args --params-file`` uses) exactly as PyYAML reads it, in any namespace;
* every executable starts as its own process from its shipped file, and the parameters it
  reports over DDS are the file's;
* ``gain_synthesis`` as a process answers ``~/synthesize`` from ``ddmr-trigger`` (another
  process), and the ``lti_controller`` process reloads the new K;
* two robot pairs in ``/robot_1`` and ``/robot_2``, started from the shipped files, each
  reproduce their own offline prediction (lockstep), with no cross-talk;
* the README's venv command sequence runs as pasted.

Every process gets a home folder of its own (``~/.ros/...`` paths of the shipped files land
there), the loopback DDS domain of this run and a namespace per test; every wait is bounded.
"""
from __future__ import annotations

import glob
import json
import os
import re

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from ddmr_lti_controller.features import Features  # noqa: E402
from ddmr_lti_controller.gains import Gains, load_gains, write_gains  # noqa: E402
from ddmr_lti_controller.model import RobotParams  # noqa: E402
from ddmr_lti_controller.rollout import Problem, metrics  # noqa: E402
from ddmr_lti_controller.scenario import load_scenario  # noqa: E402
from helpers import PAPER, PARAMS, REPO  # noqa: E402
import numpy_oracle as oracle  # noqa: E402
from ros_helpers import (K_A, SHIPPED_GAINS, START_WAIT, alive, exe,  # noqa: E402
                         parameters_over_dds, plain, rcl_parameters, ros_env, run_tool,
                         spin_until, start, stop_cleanly, write_shipped_gains, yaml_parameters)

SYNTH_WAIT = 180.0  # bound [s] of one synthesis of the paper scenario on a loaded machine


FLEET_DIR = os.path.join(REPO, "config", "fleet")


def shipped_parameter_files(fleet: bool = False) -> list:
    """Return the shipped parameter files: of one node each, or (``fleet``) of the fleets."""
    files = sorted(glob.glob(os.path.join(REPO, "config", "**", "*.yaml"), recursive=True))
    return [f for f in files if "ros__parameters" in open(f, encoding="utf-8").read()
            and f.startswith(FLEET_DIR + os.sep) == fleet]


def sections(path: str) -> list:
    """Node names of the sections of a parameters file (``/**/name`` -> ``name``)."""
    with open(path, encoding="utf-8") as fh:
        doc = yaml.safe_load(fh)
    return [key.rsplit("/", 1)[-1] for key in doc]


def assert_rcl_reads_as_pyyaml(path: str, node_name: str, namespace: str = "/robot_9") -> dict:
    from_rcl = {k: plain(v) for k, v in rcl_parameters(path, node_name, namespace).items()}
    from_yaml = {k: plain(v) for k, v in yaml_parameters(path, node_name).items()}
    assert from_rcl == from_yaml, f"{path}: rcl and PyYAML differ"
    for key, value in from_yaml.items():  # the same types, not only equal values (True == 1)
        assert type(from_rcl[key]) is type(value), (path, key, from_rcl[key], value)
    return from_rcl


# ------------------------------------------------------------------------- rcl's parser

def test_the_project_ships_parameter_files_for_every_node():
    names = {n for f in shipped_parameter_files() for n in sections(f)}
    assert {"epuck_sim", "lti_controller", "gain_synthesis"} <= names


@pytest.mark.parametrize("path", shipped_parameter_files(), ids=os.path.basename)
def test_shipped_parameter_files_are_read_by_rcl_as_by_pyyaml(path):
    with open(path, encoding="utf-8") as fh:
        doc = yaml.safe_load(fh)
    for key in doc:
        assert key.startswith("/**"), f"{path}: key {key!r} would miss a namespaced node"
        node = key.rsplit("/", 1)[-1]
        if node == "**":  # a shipped gains file applies to every node: read as a controller's
            node = "lti_controller"
        for ns in ("/", "/robot_3", "/fleet/robot_7"):
            assert_rcl_reads_as_pyyaml(path, node, ns)


@pytest.mark.parametrize("path", shipped_parameter_files(fleet=True), ids=os.path.basename)
def test_shipped_fleet_files_name_their_host_and_robots_and_rcl_reads_them(path):
    """A fleet file: the host's robots, then blocks for all (``/**/node``) or one robot."""
    with open(path, encoding="utf-8") as fh:
        doc = yaml.safe_load(fh)
    hosts = [k for k in doc if k in ("/epuck_sim_fleet", "/lti_controller_fleet")]
    assert len(hosts) == 1, f"{path}: one host block, got {list(doc)}"
    robots = doc[hosts[0]]["ros__parameters"]["robots"]
    node = hosts[0][1:].replace("_fleet", "")
    for key in doc:
        assert key in hosts or key == f"/**/{node}" or (
            key.endswith(f"/{node}") and key.rsplit("/", 1)[0] in robots), (path, key)
    from_rcl = rcl_parameters(path, hosts[0][1:], namespace="/")
    assert plain(from_rcl["robots"]) == robots
    own = f"{robots[-1]}/{node}"
    if own in doc:
        ns = robots[-1]
        values = {k: plain(v) for k, v in rcl_parameters(path, node, ns).items()}
        for name, value in doc[own]["ros__parameters"].items():
            assert values[name] == value, (path, name)


def test_gains_file_of_the_cli_is_read_by_rcl_as_by_pyyaml(tmp_path):
    doc = yaml.safe_load(open(PAPER, encoding="utf-8"))
    doc["duration"], doc["synthesis"] = 8.0, {"n_starts": 2, "ensemble": "none"}
    doc["feedback"] = {"features": "pose_affine", "observed": ["x", "y"], "saturation": "scale"}
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump(doc))
    out = tmp_path / "gains.yaml"
    proc = run_tool([exe("ddmr-synthesize"), scenario, "-o", out, "--quiet"], os.environ)
    assert proc.returncode == 0, proc.stderr
    values = assert_rcl_reads_as_pyyaml(str(out), "lti_controller")
    assert values["observed"] == ["x", "y"] and values["features"] == "pose_affine"
    assert len(values["gain_matrix"]) == 6
    np.testing.assert_array_equal(load_gains(str(out)).K.ravel(), values["gain_matrix"])


def test_unquoted_yaml_1_1_strings_are_what_rcl_refuses(tmp_path):
    """
    Unquoted YAML 1.1 strings are what rcl refuses.

    The class of defect: PyYAML reads ``[x, y, theta]`` as strings, rcl's parser reads the
    ``y`` as a boolean and refuses the file. (What the quoting in every file prevents.)
    """
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**/lti_controller:\n  ros__parameters:\n    observed: [x, y, theta]\n")
    assert yaml_parameters(str(bad), "lti_controller")["observed"] == ["x", "y", "theta"]
    with pytest.raises(Exception, match="bool"):
        rcl_parameters(str(bad), "lti_controller")


# ------------------------------------------------------------------------- processes

@pytest.mark.parametrize("name,node", [("epuck_sim", "epuck_sim"),
                                       ("lti_controller", "lti_controller"),
                                       ("gain_synthesis", "gain_synthesis")])
def test_every_executable_starts_from_its_shipped_parameter_file(ros_context, tmp_path, home,
                                                                 procs, name, node):
    params_file = os.path.join(PARAMS, f"{name}.yaml")
    expected = {k: plain(v) for k, v in yaml_parameters(params_file, node).items()}
    if name == "lti_controller":  # the gains file's values override the parameter file's
        expected.update(plain(load_gains(write_shipped_gains(home)).parameters()))
    ns = f"/start_{name}_{os.getpid()}"
    p = start(procs, tmp_path, name, "--ros-args", "--params-file", params_file, "-r",
              f"__ns:={ns}", env=ros_env(home))
    p.wait_for("ready")
    got = parameters_over_dds(ros_context, f"{ns}/{node}", sorted(expected))
    assert got == expected
    stop_cleanly(p)


def test_synthesis_process_answers_another_process_and_controller_process_reloads(
        ros_context, tmp_path, home, procs):
    ns = f"/synth_{os.getpid()}"
    env = ros_env(home)
    gains_path = write_shipped_gains(home)
    ctrl = start(procs, tmp_path, "lti_controller", "--ros-args", "--params-file",
                 os.path.join(PARAMS, "lti_controller.yaml"), "-r", f"__ns:={ns}", env=env)
    synth = start(procs, tmp_path, "gain_synthesis", "--ros-args", "--params-file",
                  os.path.join(PARAMS, "gain_synthesis.yaml"), "-r", f"__ns:={ns}", env=env)
    ctrl.wait_for("ready")
    synth.wait_for("ready")
    call = run_tool([exe("ddmr-trigger"), f"{ns}/gain_synthesis/synthesize",
                     "--timeout", SYNTH_WAIT], env, timeout=SYNTH_WAIT + 60)
    assert call.returncode == 0, call.stdout + call.stderr
    assert call.stdout.startswith("success: true"), call.stdout
    summary = json.loads(call.stdout.split("message: ", 1)[1])
    assert summary["reload"] == [{"controller": "lti_controller", "success": True,
                                  "message": summary["reload"][0]["message"]}], summary["reload"]
    K_new = np.array(summary["K"])
    # the file the service wrote: rcl reads it as PyYAML does, and it holds the new K
    values = assert_rcl_reads_as_pyyaml(gains_path, "lti_controller")
    np.testing.assert_array_equal(values["gain_matrix"], K_new.ravel())
    assert not np.allclose(K_new, K_A)
    # the controller process runs the new K
    got = parameters_over_dds(ros_context, f"{ns}/lti_controller", ["gain_matrix"])
    np.testing.assert_array_equal(got["gain_matrix"], K_new.ravel())
    stop_cleanly(synth)
    stop_cleanly(ctrl)


def test_two_namespaced_robot_pairs_track_without_cross_talk(ros_context, tmp_path, home, procs):
    """
    Two pairs (simulator + controller) from the shipped files in /robot_1 and /robot_2.

    Lockstep: each robot's odometry is its own offline closed loop to 1e-9 m, which an
    answer from the other robot's controller would break.
    """
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from ddmr_lti_controller import model

    scenario = load_scenario(PAPER)
    h, N = scenario.control_period, scenario.n_steps
    tag = os.getpid()
    robots = {
        f"/robot_1_{tag}": (np.array([-1.5, 0.0, 0.0]), home / "robot_1_gains.yaml"),
        f"/robot_2_{tag}": (np.array([-1.2, 0.4, 0.8]), home / "robot_2_gains.yaml"),
    }
    synth = run_tool([exe("ddmr-synthesize"), PAPER, "-o", robots[f"/robot_1_{tag}"][1],
                      "--quiet"], os.environ, timeout=SYNTH_WAIT)
    assert synth.returncode == 0, synth.stderr
    write_gains(str(robots[f"/robot_2_{tag}"][1]),
                Gains(K_A, Features(), "clip", RobotParams(), h))  # another K for robot 2
    env = ros_env(home)
    probe = rclpy.create_node("pair_probe", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(probe)
    # ns -> step k -> (x, y, yaw). The lockstep loops run as fast as the two processes can:
    # on a loaded machine this probe may fall behind and miss a message (the simulator's
    # writer keeps the last 10), so it compares whatever steps it receives, up to a step >= N.
    seen = {ns: {} for ns in robots}
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    horizon = 3 * N  # the loops go on beyond the scenario: predict that far too

    def recorder(ns):
        def on_odom(msg):
            k = round((msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec) / (h * 1e9))
            if k not in seen[ns] and k <= horizon:
                o = msg.pose.pose.orientation
                seen[ns][k] = (msg.pose.pose.position.x, msg.pose.pose.position.y,
                               model.yaw_from_quaternion(o.x, o.y, o.z, o.w))
        return on_odom

    try:
        for ns in robots:
            probe.create_subscription(Odometry, f"{ns}/odom", recorder(ns), qos)
        for ns, (pose, gains) in robots.items():
            start(procs, tmp_path, "epuck_sim", "--ros-args", "--params-file",
                  os.path.join(PARAMS, "epuck_sim.yaml"), "-r", f"__ns:={ns}",
                  "-p", "lockstep:=true", "-p", "use_stamped:=true",
                  "-p", "initial_pose:=[" + ", ".join(repr(float(v)) for v in pose) + "]", env=env)
        # the probe receives each simulator's initial odometry (re-published until the first
        # command) before any controller exists: no step can be missed
        assert spin_until(executor, lambda: alive(procs) and all(0 in s for s in seen.values()),
                          START_WAIT + 60.0)
        for ns, (pose, gains) in robots.items():
            start(procs, tmp_path, "lti_controller", "--ros-args", "--params-file",
                  os.path.join(PARAMS, "lti_controller.yaml"), "-r", f"__ns:={ns}",
                  "-p", "trigger:=odom", "-p", "use_stamped:=true", "-p", f"gains_file:={gains}",
                  env=env)
        # until each robot passed step N and the probe saw more than half of N steps (a
        # loaded probe misses some; the loops go on to the horizon, so it can catch up)
        done = spin_until(executor, lambda: alive(procs) and all(
            max(s) >= N and len(s) > N // 2 for s in seen.values()), START_WAIT + 120.0)
        assert done, {ns: (max(s), len(s)) for ns, s in seen.items()}

        def counts():
            return {ns: (probe.count_publishers(f"{ns}/odom"),
                         probe.count_publishers(f"{ns}/cmd_vel"),
                         probe.count_subscribers(f"{ns}/cmd_vel")) for ns in robots}

        # one simulator and one controller on each robot's topics; the probe's own view of
        # the graph may lag the data that already flows between the others, so wait for it
        spin_until(executor, lambda: all(c == (1, 1, 1) for c in counts().values()), START_WAIT)
        assert all(c == (1, 1, 1) for c in counts().values()), counts()
    finally:
        executor.remove_node(probe)
        probe.destroy_node()
        executor.shutdown()
    for ns, (pose, gains) in robots.items():
        g = load_gains(str(gains))
        steps = sorted(seen[ns])
        assert len(steps) > N // 2, (ns, len(steps))  # most steps were seen
        longer = scenario.with_changes(initial_pose=pose, duration=horizon * h)
        offline = metrics(Problem.from_scenario(longer), g.K)["states"][steps]
        driven = np.array([seen[ns][k] for k in steps])
        np.testing.assert_allclose(driven[:, :2], offline[:, :2], rtol=0, atol=1e-9, err_msg=ns)
        np.testing.assert_allclose(oracle.wrap_angle(driven[:, 2] - offline[:, 2]), 0.0, atol=1e-9)
        assert steps[-1] >= N and np.linalg.norm(driven[-1, :2] - driven[0, :2]) > 0.5
    for p in procs:
        stop_cleanly(p)


# ------------------------------------------------------------------------- the README

def readme_block(marker: str) -> str:
    """Return the fenced code block that follows ``<!-- marker -->`` in README.md."""
    text = open(os.path.join(REPO, "README.md"), encoding="utf-8").read()
    match = re.search(rf"<!-- {re.escape(marker)} -->\s*```bash\n(.*?)```", text, re.S)
    assert match, f"README.md has no bash block after <!-- {marker} -->"
    return match.group(1)


def test_readme_venv_sequence_runs_as_pasted(tmp_path, home):
    """
    The README's venv lines, pasted into bash in the repository, run.

    The nodes start from the shipped files, both service calls succeed and the
    second one reloads the running controller.
    """
    script = tmp_path / "pasted.sh"
    block = readme_block("venv-sequence")
    domain = os.environ.get("ROS_DOMAIN_ID", "42")
    # the block exports its own (documented) domain: keep this run's instead
    block = re.sub(r"ROS_DOMAIN_ID=\d+", f"ROS_DOMAIN_ID={domain}", block)
    script.write_text("set -e\n" + block)
    env = ros_env(home)
    proc = run_tool(["bash", str(script)], env, timeout=2 * SYNTH_WAIT + 3 * START_WAIT)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    answers = re.findall(r"^success: (\w+)\nmessage: (.*)$", proc.stdout, re.M)
    assert [a[0] for a in answers] == ["true", "true", "true"], out[-4000:]
    reload_reply = json.loads(answers[2][1])["reload"]
    assert reload_reply[0]["success"], reload_reply
    assert os.path.isfile(home / SHIPPED_GAINS)
