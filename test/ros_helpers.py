"""Helpers shared by the in-process ROS 2 tests (every wait is bounded)."""
from __future__ import annotations

import time
from typing import Callable, TypeVar

T = TypeVar("T")


def spin_until(executor, predicate: Callable[[], T], timeout_s: float) -> T:
    """Spin ``executor`` until ``predicate()`` is truthy or ``timeout_s`` [s] have passed.

    Parameters
    ----------
    executor : rclpy.executors.Executor
        Executor holding the nodes under test.
    predicate : callable
        Checked before every ``spin_once(timeout_sec=0.01)``.
    timeout_s : float
        Deadline [s] (wall time, monotonic clock).

    Returns
    -------
    The last value of ``predicate()`` (falsy when the deadline passed first).
    """
    deadline = time.monotonic() + timeout_s
    result = predicate()
    while not result and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
        result = predicate()
    return result


def spin_for(executor, duration_s: float) -> None:
    """Spin ``executor`` for ``duration_s`` [s] of wall time."""
    deadline = time.monotonic() + duration_s
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)


# --------------------------------------------------------------------------- processes

import os  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.dirname(sys.executable)
#: bound [s] for a process to start (Python start-up, DDS discovery) on a loaded machine
START_WAIT = 60.0


def ros_env(home: str, **extra) -> dict:
    """The environment of a node process: this test run's loopback DDS domain, a home
    folder of the test's own (``~/.ros`` paths and ROS logs land there), unbuffered output."""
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
        self.proc = subprocess.Popen(self.argv, stdout=self._log, stderr=subprocess.STDOUT, env=env,
                                     cwd=cwd, start_new_session=True)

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
                raise AssertionError(f"{self.argv[0]}: no {text!r} within {timeout} s:\n{out[-3000:]}")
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
    """The parameters that rcl's own YAML parser gives node ``node_name`` from ``params_file``.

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
    """What PyYAML reads for ``node_name`` in a parameters file (exact or wildcard key)."""
    import yaml

    with open(params_file, encoding="utf-8") as fh:
        doc = yaml.safe_load(fh)
    for key in (f"/**/{node_name}", node_name, f"/{node_name}", "/**"):
        if key in doc:
            return dict(doc[key]["ros__parameters"])
    raise KeyError(f"{params_file}: no section for {node_name}")
