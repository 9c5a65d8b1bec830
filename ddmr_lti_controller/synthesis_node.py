"""Gain-synthesis node ``gain_synthesis``: ``~/synthesize`` runs the offline synthesis on request.

Service ``~/synthesize`` (``std_srvs/Trigger``):

1. loads ``scenario_file`` (every call, so an edited scenario is picked up),
2. runs :func:`ddmr_lti_controller.cli.run_synthesis` with ``method`` and
   ``n_starts`` in a worker thread (the node keeps answering meanwhile: a second
   request while one runs is answered at once with ``success = false``,
   ``message = "busy"``),
3. writes ``gains_file`` atomically (:func:`gains_file.write_gains`; a failed
   synthesis leaves the file exactly as it was),
4. makes the running controller use the new K without a restart by calling its
   ``<controller_node>/reload_gains`` service (asynchronous call, answer awaited
   for at most ``reload_timeout`` seconds). Reloading from the file was chosen over
   setting ``gain_matrix`` remotely because the file also carries the features,
   saturation and robot parameters the K was made for, and the controller checks
   them; its answer is logged. The synthesis counts as successful once the file is
   written, even if no controller is running (a controller started later loads the
   file).

The response carries the result: ``message`` is the JSON summary that
``ddmr-synthesize --json`` prints (including ``gains_file``), or the reason of the
failure.

The service callback waits for its worker, so the node must be spun by a
:class:`rclpy.executors.MultiThreadedExecutor` (as :func:`main` does); the service
and the reload client are in a :class:`ReentrantCallbackGroup`.
"""
from __future__ import annotations

import json
import sys
import threading
from typing import Optional

import numpy as np
import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from std_srvs.srv import Trigger

from .cli import run_synthesis
from .gains_file import GainsFileError
from .scenario import METHODS, ScenarioError, load_scenario
from .synthesis import SynthesisError

NODE_NAME = "gain_synthesis"
BUSY = "busy"
#: Threads of the executor in :func:`main` (service, busy answers, reload reply, parameters).
EXECUTOR_THREADS = 4


def _check_path(value) -> Optional[str]:
    if any(c in value for c in "\0\n"):
        return f"must be a file path, got {value!r}"
    return None


def _check_method(value) -> Optional[str]:
    if value not in METHODS:
        return f"must be one of {list(METHODS)}, got {value!r}"
    return None


def _check_n_starts(value) -> Optional[str]:
    if not 0 <= value <= 4096:
        return f"must be in 0..4096 (0: the scenario's synthesis.n_starts), got {value}"
    return None


def _check_node_name(value) -> Optional[str]:
    if not value.strip() or any(c.isspace() for c in value):
        return f"must be a node name such as 'lti_controller', got {value!r}"
    return None


def _check_timeout(value) -> Optional[str]:
    if not (np.isfinite(value) and value > 0):
        return f"must be a finite number > 0, got {value!r}"
    return None


# name -> (default, description, extra descriptor fields, checker); all may change at runtime
# (they are read at every request).
_PARAMETERS = {
    "scenario_file": ("", "Scenario YAML to synthesize K for (read at every request).", {},
                      _check_path),
    "gains_file": ("", "Gains file to write (atomically) and that the controller reloads.", {},
                   _check_path),
    "method": ("lbfgs", "Synthesis method: lbfgs, paper_gd or paper_vectorized.",
               {"additional_constraints": "one of: " + ", ".join(METHODS)}, _check_method),
    "n_starts": (0, "Starting gains of lbfgs (0: the scenario's synthesis.n_starts).",
                 {"integer_range": [IntegerRange(from_value=0, to_value=4096, step=1)]},
                 _check_n_starts),
    "controller_node": ("lti_controller", "Controller whose ~/reload_gains is called after a "
                        "successful synthesis (relative names resolve in this node's namespace).",
                        {}, _check_node_name),
    "reload_timeout": (5.0, "Longest wait [s] for the controller's reload_gains answer.",
                       {"floating_point_range": [FloatingPointRange(from_value=1e-3, to_value=600.0,
                                                                    step=0.0)]}, _check_timeout),
}


class GainSynthesisNode(Node):
    """ROS 2 node offering ``~/synthesize`` (see the module docstring).

    Parameters
    ----------
    **node_kwargs
        Passed to :class:`rclpy.node.Node` (``context=``, ``namespace=``,
        ``parameter_overrides=``); ``node_name`` overrides ``gain_synthesis``.

    Raises
    ------
    rclpy.exceptions.InvalidParameterValueException
        If a parameter value is invalid; the reason starts with its name.
    """

    def __init__(self, **node_kwargs):
        node_name = node_kwargs.pop("node_name", NODE_NAME)
        super().__init__(node_name, **node_kwargs)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        try:
            for name, (default, description, extra, _) in _PARAMETERS.items():
                self.declare_parameter(name, default, ParameterDescriptor(description=description,
                                                                          **extra))
        except Exception:
            self.destroy_node()
            raise
        self._group = ReentrantCallbackGroup()
        self._busy = threading.Lock()
        self._reload_clients: dict = {}  # controller name -> Trigger client
        self._clients_lock = threading.Lock()
        self.last_reload: Optional[tuple] = None  # (success, message) of the last notification
        self._service = self.create_service(Trigger, "~/synthesize", self._on_synthesize,
                                            callback_group=self._group)
        self.get_logger().info(
            f"gain synthesis ready: scenario_file={self._param('scenario_file')!r}, "
            f"gains_file={self._param('gains_file')!r}, method={self._param('method')}, "
            f"controller_node={self._param('controller_node')!r}")

    # ------------------------------------------------------------------ parameters

    def _param(self, name: str):
        return self.get_parameter(name).value

    def _on_set_parameters(self, params) -> SetParametersResult:
        for param in params:
            spec = _PARAMETERS.get(param.name)
            if spec is None:
                continue
            reason = spec[3](param.value)
            if reason is not None:
                return SetParametersResult(successful=False, reason=f"{param.name} {reason}")
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ service

    @property
    def busy(self) -> bool:
        """True while a synthesis runs."""
        return self._busy.locked()

    def _on_synthesize(self, request, response):
        if not self._busy.acquire(blocking=False):
            response.success, response.message = False, BUSY
            return response
        try:
            outcome: dict = {}
            worker = threading.Thread(target=self._work, args=(outcome,), name="gain_synthesis_worker",
                                      daemon=True)
            worker.start()
            worker.join()  # this callback runs in an executor thread; the node keeps answering
            response.success = bool(outcome.get("success", False))
            response.message = str(outcome.get("message", "synthesis worker ended without a result"))
        finally:
            self._busy.release()
        if not response.success:
            self.get_logger().warning(f"synthesis failed: {response.message}")
        return response

    def _work(self, outcome: dict) -> None:
        """Worker thread: synthesize, write, notify. Fills ``outcome`` (success, message)."""
        outcome["success"], outcome["message"] = False, "synthesis did not finish"
        scenario_file = str(self._param("scenario_file"))
        gains_file = str(self._param("gains_file"))
        method = str(self._param("method"))
        n_starts = int(self._param("n_starts")) or None
        if not scenario_file:
            outcome["message"] = "scenario_file is not set"
            return
        if not gains_file:
            outcome["message"] = "gains_file is not set"
            return
        try:
            scenario = load_scenario(scenario_file)
            self.get_logger().info(f"synthesizing K for {scenario_file} ({method})...")
            summary, result, _ = run_synthesis(scenario, gains_file, method, n_starts)
        except ScenarioError as exc:
            outcome["message"] = f"scenario error: {exc}"
            return
        except SynthesisError as exc:
            outcome["message"] = f"synthesis failed: {exc}"
            return
        except (OSError, GainsFileError) as exc:
            outcome["message"] = f"cannot write {gains_file}: {exc}"
            return
        except Exception as exc:  # noqa: BLE001 - never let the worker die silently
            outcome["message"] = f"synthesis failed: {type(exc).__name__}: {exc}"
            return
        outcome["success"], outcome["message"] = True, json.dumps(summary)
        self.get_logger().info(f"wrote {gains_file}: J = {summary['J']:.6g}, K = {summary['K']}")
        try:
            self.last_reload = self._notify_controller()
        except Exception as exc:  # noqa: BLE001 - the file is written; report, do not fail
            self.last_reload = (False, f"notifying the controller failed: {type(exc).__name__}: {exc}")
            self.get_logger().error(self.last_reload[1])

    def _reload_client(self, name: str):
        with self._clients_lock:
            if name not in self._reload_clients:
                service = f"{name.rstrip('/')}/reload_gains"
                self._reload_clients[name] = self.create_client(Trigger, service,
                                                                callback_group=self._group)
            return self._reload_clients[name]

    def _notify_controller(self) -> tuple[bool, str]:
        """Ask the controller to reload the gains file; wait for its answer (bounded)."""
        name = str(self._param("controller_node"))
        timeout = float(self._param("reload_timeout"))  # [s]
        client = self._reload_client(name)
        if not client.wait_for_service(timeout_sec=min(timeout, 1.0)):
            msg = f"controller {name!r} not reachable ({client.service_name}); it will load the file at start"
            self.get_logger().warning(msg)
            return False, msg
        done = threading.Event()
        future = client.call_async(Trigger.Request())
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout):
            client.remove_pending_request(future)
            msg = f"controller {name!r} did not answer reload_gains within {timeout} s"
            self.get_logger().warning(msg)
            return False, msg
        reply = future.result()
        if reply is None or not reply.success:
            msg = f"controller {name!r} refused the new gains: {getattr(reply, 'message', 'no reply')}"
            self.get_logger().warning(msg)
            return False, msg
        self.get_logger().info(f"controller {name!r} reloaded: {reply.message}")
        return True, reply.message


def main(args=None) -> int:
    """Entry point of the ``gain_synthesis`` executable (exit code 2 on invalid parameters)."""
    rclpy.init(args=args)
    node = None
    executor = MultiThreadedExecutor(num_threads=EXECUTOR_THREADS)
    code = 0
    try:
        node = GainSynthesisNode()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterException as exc:
        print(f"gain_synthesis: invalid parameter: {exc}", file=sys.stderr)
        code = 2
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
