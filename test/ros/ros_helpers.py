"""
Helpers of the ROS tests: bounded waits, message builders, a controller harness, processes.

Every wait here has a deadline. Nothing here waits a fixed time to "prove" that nothing
arrives: a test that needs that sends a sentinel message and waits for its answer
(messages of one publisher arrive in order), or waits for a counter of the node.
"""
from __future__ import annotations

import array
import os
import signal
import subprocess
import sys
import time
from typing import Callable, TypeVar

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray

from ddmr_lti_controller import model
from ddmr_lti_controller.features import Features
from ddmr_lti_controller.gains import Gains, write_gains
from ddmr_lti_controller.ros import conversions as cv
from ddmr_lti_controller.ros.controller_node import LtiControllerNode
from ddmr_lti_controller.ros.qos import reliable_qos
from ddmr_lti_controller.ros.run import default_sigint
from helpers import REPO
import numpy_oracle as oracle

T = TypeVar("T")
ROBOT = model.RobotParams()  # e-puck defaults, the nodes' defaults too
K_A = np.array([[-1.0, 0.5, -0.3], [-0.8, 0.4, 0.6]])  # a moderate 2x3 gain
K_B = np.array([[-2.0, 1.5, 0.7], [-1.1, -0.4, 0.2]])
WAIT = 10.0  # bound [s] of a single exchange over DDS on a loaded machine
TOL = 1e-12


def spin_until(executor, predicate: Callable[[], T], timeout_s: float) -> T:
    """
    Spin ``executor`` until ``predicate()`` is truthy or ``timeout_s`` [s] have passed.

    Returns the last value of ``predicate()`` (falsy when the deadline passed first).
    """
    deadline = time.monotonic() + timeout_s
    result = predicate()
    while not result and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
        result = predicate()
    return result


def odom_msg(x: float, y: float, yaw: float, t: float = 0.0, v: float = 0.0, w: float = 0.0,
             quaternion=None) -> Odometry:
    """Odometry at pose (x m, y m, yaw rad), stamped t [s]; ``quaternion`` overrides the yaw."""
    return cv.odometry_msg((x, y, yaw), cv.seconds_to_ns(t), v, w, quaternion=quaternion)


def expected_u(K, q, features: Features = Features(), umax: float = ROBOT.max_wheel_speed,
               mode: str = "clip") -> np.ndarray:
    """``sat(K phi(q))`` [rad/s], saturated by the test oracle's copy of the rule."""
    z = np.asarray(K, float) @ features.value(np.asarray(q, float))
    return oracle.saturate_with_jacobian(z, umax, mode, jacobian=False)[0]


def gains_params(K) -> list:
    """``gain_matrix`` as a parameter override."""
    return [Parameter("gain_matrix", value=[float(v) for v in np.ravel(K)])]


def twist_of(cmd) -> tuple:
    """``(v, omega)`` of a Twist or TwistStamped command."""
    return cv.twist_values(cmd)


class ControllerHarness:
    """Controller(s) + probe (odometry publisher, cmd_vel and wheel_speeds recorder)."""

    def __init__(self, context, executor=None):
        self.context = context
        self.executor = executor or SingleThreadedExecutor(context=context)
        self.nodes = []
        self.probe = rclpy.create_node("controller_probe", context=context)
        self.add(self.probe)
        self.qos = reliable_qos()
        self.odom_pub = self.probe.create_publisher(Odometry, "odom", self.qos)
        self.cmds: list = []
        self.wheels: list = []
        self.controller = None

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def start(self, stamped: bool = False, node_name: str = "lti_controller", **params):
        """
        Start a controller with ``params`` as overrides.

        The speed guard is off unless a test sets ``speed_margin``: the law's tests send
        poses that no robot could reach in the time between their stamps; the guard has
        tests of its own (``test_hostile.py``, ``test/core/test_controller.py``).
        """
        params.setdefault("speed_margin", 0.0)
        overrides = [p if isinstance(p, Parameter) else Parameter(k, value=p)
                     for k, p in params.items() if k != "extra"] + list(params.get("extra", []))
        if stamped:
            overrides.append(Parameter("use_stamped", value=True))
        node = self.add(LtiControllerNode(context=self.context, node_name=node_name,
                                          parameter_overrides=overrides))
        if self.controller is None:
            self.controller = node
            self.probe.create_subscription(TwistStamped if stamped else Twist, "cmd_vel",
                                           self.cmds.append, self.qos)
            self.probe.create_subscription(Float64MultiArray, f"/{node_name}/wheel_speeds",
                                           lambda m: self.wheels.append(np.array(m.data)),
                                           self.qos)
            assert spin_until(self.executor, lambda: (
                self.odom_pub.get_subscription_count() > 0
                and node.output.matched()), WAIT), "no DDS match"
        return node

    def exchange(self, msg: Odometry) -> tuple:
        """Publish one odometry message and wait for the one command it produces."""
        n = len(self.wheels)
        self.odom_pub.publish(msg)
        assert spin_until(self.executor,
                          lambda: len(self.wheels) > n and len(self.cmds) > n, WAIT), "no command"
        return self.wheels[-1], self.cmds[-1]

    def call(self, srv_type, name: str, request, timeout: float = WAIT):
        """Call a service and wait (at most ``timeout`` [s]) for the answer."""
        client = self.probe.create_client(srv_type, name)
        try:
            assert spin_until(self.executor, client.service_is_ready, WAIT), \
                f"{name} not available"
            future = client.call_async(request)
            assert spin_until(self.executor, future.done, timeout), f"{name} did not answer"
            return future.result()
        finally:
            self.probe.destroy_client(client)

    def close(self):
        for node in reversed(self.nodes):
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()


# --------------------------------------------------------------------------- processes

BIN = os.path.dirname(sys.executable)
#: bound [s] for a process to start (Python start-up, DDS discovery) on a loaded machine
START_WAIT = 60.0


def ros_env(home: str, **extra) -> dict:
    """
    Return the environment of a node process.

    This test run's loopback DDS domain, a home folder of the test's own
    (``~/.ros`` paths and ROS logs land there), unbuffered output.
    """
    env = dict(os.environ, HOME=str(home), ROS_HOME=os.path.join(str(home), ".ros"),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", RCUTILS_LOGGING_BUFFERED_STREAM="0",
               PYTHONUNBUFFERED="1")
    env.update({k: str(v) for k, v in extra.items()})
    return env


class NodeProcess:
    """An executable run as its own process (what ``ros2 run`` starts), output in a file."""

    def __init__(self, argv, env: dict, log_path: str, cwd: str = REPO):
        self.argv = [str(a) for a in argv]
        self.log_path = str(log_path)
        self._log = open(self.log_path, "wb")
        # SIGINT at its default as in a terminal, even when the test run is a background job
        self.proc = subprocess.Popen(self.argv, stdout=self._log, stderr=subprocess.STDOUT,
                                     env=env, cwd=cwd, start_new_session=True,
                                     preexec_fn=default_sigint)

    def output(self) -> str:
        with open(self.log_path, encoding="utf-8", errors="replace") as fh:
            return fh.read()

    def wait_for(self, text: str, timeout: float = START_WAIT) -> str:
        """Wait until ``text`` appears in the output (bounded); fail with the output if not."""
        deadline = time.monotonic() + timeout
        while True:
            out = self.output()
            if text in out:
                return out
            if self.proc.poll() is not None:
                raise AssertionError(f"{self.argv[0]} exited ({self.proc.returncode}) before "
                                     f"printing {text!r}:\n{out[-3000:]}")
            if time.monotonic() > deadline:
                raise AssertionError(f"{self.argv[0]}: no {text!r} within {timeout} s:\n"
                                     f"{out[-3000:]}")
            time.sleep(0.05)

    def stop(self, timeout: float = 30.0) -> int:
        """SIGINT (Ctrl-C), wait (bounded); SIGKILL the group if it does not end. Exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.kill()
                raise AssertionError(f"{self.argv[0]} ignored SIGINT for {timeout} s:\n"
                                     f"{self.output()[-3000:]}")
        self._log.close()
        return self.proc.returncode

    def kill(self) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.proc.wait(timeout=10)
        if not self._log.closed:
            self._log.close()


def run_tool(argv, env: dict, timeout: float = START_WAIT, cwd: str = REPO):
    """Run a command-line tool to completion (bounded); return the CompletedProcess."""
    return subprocess.run([str(a) for a in argv], env=env, cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, check=False)


def rcl_parameters(params_file: str, node_name: str, namespace: str = "/rcl_check") -> dict:
    """
    Return the parameters that rcl's own YAML parser gives node ``node_name`` from ``params_file``.

    The file goes through ``rclpy.Context.init(['--ros-args', '--params-file', F])``, i.e.
    rcl_yaml_param_parser, exactly as ``ros2 run ... --ros-args --params-file F``; a node in
    ``namespace`` declares whatever the file sets for it. Raises on a file rcl refuses.
    """
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    ctx.init(["--ros-args", "--params-file", str(params_file)])
    try:
        node = rclpy.create_node(node_name, namespace=namespace, context=ctx,
                                 automatically_declare_parameters_from_overrides=True,
                                 start_parameter_services=False)
        try:
            return {name: node.get_parameter(name).value for name in node._parameters
                    if name not in ("use_sim_time", "start_type_description_service")}
        finally:
            node.destroy_node()
    finally:
        ctx.try_shutdown()


def yaml_parameters(params_file: str, node_name: str) -> dict:
    """Return what PyYAML reads for ``node_name`` in a parameters file (exact or wildcard key)."""
    import yaml

    with open(params_file, encoding="utf-8") as fh:
        doc = yaml.safe_load(fh)
    for key in (f"/**/{node_name}", node_name, f"/{node_name}", "/**"):
        if key in doc:
            return dict(doc[key]["ros__parameters"])
    raise KeyError(f"{params_file}: no section for {node_name}")


# --------------------------------------------------------------------------- executables

#: where the shipped lti_controller.yaml looks for its gains file (under ``~``)
SHIPPED_GAINS = os.path.join(".ros", "ddmr_lti_controller", "epuck_line_gains.yaml")
RESEND_S = 5.0  # [s] between requests of an idempotent service call with no answer yet


def exe(name: str) -> str:
    path = os.path.join(BIN, name)
    if not os.access(path, os.X_OK):
        pytest.skip(f"{name} is not installed next to this interpreter")
    return path


def plain(value):
    """Parameter values as plain Python (rcl gives array.array / tuples for sequences)."""
    if isinstance(value, (list, tuple, array.array)):
        return [plain(v) for v in value]
    return value


def start(procs, tmp_path, name, *args, env) -> NodeProcess:
    p = NodeProcess([exe(name), *args], env, tmp_path / f"{name}_{len(procs)}.log")
    procs.append(p)
    return p


def alive(procs) -> bool:
    """
    Return True while every process runs.

    A process that ended fails the test with its output.
    """
    for p in procs:
        if p.proc.poll() is not None:
            raise AssertionError(f"{p.argv[0]} ended ({p.proc.returncode}):\n{p.output()[-3000:]}")
    return True


def stop_cleanly(p: NodeProcess) -> None:
    code = p.stop()
    out = p.output()
    assert code == 0, out[-3000:]
    assert "Traceback" not in out, out[-3000:]


def parameters_over_dds(context, node_name: str, names: list) -> dict:
    """Ask a running node for its parameters through its parameter services."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient

    probe = rclpy.create_node("param_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    try:
        client = AsyncParameterClient(probe, node_name)
        assert spin_until(executor, client.services_are_ready, START_WAIT), \
            f"{node_name}: parameter services not available"
        # a reply can be lost when the server answers before it has matched this client's
        # reply reader (Fast DDS waits 100 ms for that; a loaded machine can take longer):
        # the request is idempotent, so ask again every RESEND_S until one is answered
        deadline = time.monotonic() + START_WAIT
        futures = []
        while not any(f.done() for f in futures) and time.monotonic() < deadline:
            futures.append(client.get_parameters(names))
            spin_until(executor, lambda: any(f.done() for f in futures),
                       min(RESEND_S, max(0.0, deadline - time.monotonic())))
        answered = [f for f in futures if f.done()]
        assert answered, f"{node_name}: no answer to {len(futures)} requests"
        values = answered[0].result().values
        return {n: plain(parameter_value_to_python(v)) for n, v in zip(names, values)}
    finally:
        executor.remove_node(probe)
        probe.destroy_node()
        executor.shutdown()


def write_shipped_gains(home, K=K_A) -> str:
    """Write a gains file where the shipped lti_controller.yaml looks for it (under ``home``)."""
    path = str(home / SHIPPED_GAINS)
    write_gains(path, Gains(np.asarray(K, float), Features(), "clip", model.RobotParams(), 0.4))
    return path
