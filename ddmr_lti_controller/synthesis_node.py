"""Gain-synthesis node ``gain_synthesis``: ``~/synthesize`` runs the offline synthesis on request.

Service ``~/synthesize`` (``std_srvs/Trigger``):

1. loads ``scenario_file`` (every call, so an edited scenario is picked up),
2. runs :func:`ddmr_lti_controller.cli.run_synthesis` with ``method`` and
   ``n_starts`` in a worker thread (the node keeps answering meanwhile: a second
   request while one runs is answered at once with ``success = false``,
   ``message = "busy"``),
3. writes ``gains_file`` atomically (:func:`gains_file.write_gains`; a failed
   synthesis leaves the file exactly as it was),
4. makes the running controllers use the new K without a restart by calling the
   ``<name>/reload_gains`` service of each name in ``controller_nodes`` (asynchronous
   calls, each answer awaited for at most ``reload_timeout`` seconds). Reloading from the file was chosen over
   setting ``gain_matrix`` remotely because the file also carries the features,
   saturation and robot parameters the K was made for, and the controller checks
   them; its answer is logged. The synthesis counts as successful once the file is
   written, even if no controller is running (a controller started later loads the
   file).

The response carries the result: ``message`` is the JSON summary that
``ddmr-synthesize --json`` prints (including ``gains_file``, plus ``reload``: one
``{controller, success, message}`` per notified controller), or the reason of the
failure.

Paths accept ``package://<pkg>/<path>`` and ``~/`` (:mod:`ddmr_lti_controller.resources`);
the shipped ``config/params/gain_synthesis.yaml`` names the shipped paper scenario and
writes ``~/.ros/ddmr_lti_controller/epuck_line_gains.yaml``.

The service callback waits for its worker, so the node must be spun by a
:class:`rclpy.executors.MultiThreadedExecutor` (as :func:`main` does); the service
and the reload client are in a :class:`ReentrantCallbackGroup`.
"""
from __future__ import annotations

import json
import sys
import threading
from typing import Optional

from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from std_srvs.srv import Trigger

from .cli import run_synthesis
from .gains_file import GainsFileError
from .resources import ResourceError, resolve_path
from .scenario import METHODS, ScenarioError, load_scenario
from .ros_common import (ParamSpec, check_frame, check_positive, choice, choice_field, constraints,
                         declare_all, float_range, int_range, run_node, validate)
from .synthesis import SynthesisError

NODE_NAME = "gain_synthesis"
BUSY = "busy"
#: Threads of the executor in :func:`main` (service, busy answers, reload reply, parameters).
EXECUTOR_THREADS = 4


def _check_path(value) -> Optional[str]:
    if any(c in value for c in "\0\n"):
        return f"must be a file path, got {value!r}"
    return None


def _check_names(value) -> Optional[str]:
    names = list(value)
    if not names:
        return "must name at least one controller node"
    for name in names:
        reason = check_frame(name)
        if reason is not None:
            return f"entry {name!r} {reason}"
    return None


def _check_n_starts(value) -> Optional[str]:
    if not 0 <= value <= 4096:
        return f"must be in 0..4096 (0: the scenario's synthesis.n_starts), got {value}"
    return None


# All may change at runtime (they are read at every request).
_PARAMETERS = {
    "scenario_file": ParamSpec("", "Scenario YAML to synthesize K for (read at every request; "
                               "package://<pkg>/<path> and ~/ are resolved).", False, {}, _check_path),
    "gains_file": ParamSpec("", "Gains file to write (atomically) and that the controllers reload "
                            "(package://<pkg>/<path> and ~/ are resolved).", False, {}, _check_path),
    "method": ParamSpec("lbfgs", "Synthesis method: lbfgs, paper_gd or paper_vectorized.", False,
                        choice_field(METHODS), choice(METHODS)),
    "n_starts": ParamSpec(0, "Starting gains of lbfgs (0: the scenario's synthesis.n_starts).", False,
                          int_range(0, 4096), _check_n_starts),
    "controller_nodes": ParamSpec(["lti_controller"], "Controllers whose ~/reload_gains is called "
                                  "after a successful synthesis (relative names resolve in this node's "
                                  "namespace).", False, constraints("non-empty list of node names"),
                                  _check_names),
    "reload_timeout": ParamSpec(5.0, "Longest wait [s] for the controller's reload_gains answer.", False,
                                float_range(1e-3, 600.0), check_positive),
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
        declare_all(self, _PARAMETERS)
        self._group = ReentrantCallbackGroup()
        self._busy = threading.Lock()
        self._reload_clients: dict = {}  # controller name -> Trigger client
        self._clients_lock = threading.Lock()
        #: ``[(controller, success, message), ...]`` of the last notification (None: never notified)
        self.last_reload: Optional[list] = None
        self._service = self.create_service(Trigger, "~/synthesize", self._on_synthesize,
                                            callback_group=self._group)
        self.get_logger().info(
            f"gain synthesis ready: scenario_file={self._describe_path('scenario_file')}, "
            f"gains_file={self._describe_path('gains_file')}, method={self._param('method')}, "
            f"controller_nodes={list(self._param('controller_nodes'))}")

    def _describe_path(self, name: str) -> str:
        """``'value'``, plus `` (= resolved)`` when the value is a package:// or ~ path."""
        value = str(self._param(name))
        try:
            resolved = resolve_path(value)
        except ResourceError as exc:
            return f"{value!r} (unresolved: {exc})"
        return repr(value) if resolved == value else f"{value!r} (= {resolved})"

    # ------------------------------------------------------------------ parameters

    def _param(self, name: str):
        return self.get_parameter(name).value

    def _on_set_parameters(self, params) -> SetParametersResult:
        return validate(_PARAMETERS, params)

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
        controllers = [str(c) for c in self._param("controller_nodes")]
        try:
            scenario = load_scenario(resolve_path(scenario_file))
            self.get_logger().info(f"synthesizing K for {scenario_file} ({method})...")
            summary, result, _ = run_synthesis(scenario, resolve_path(gains_file), method, n_starts,
                                               node_name=controllers[0])
        except (ScenarioError, ResourceError) as exc:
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
        self.get_logger().info(f"wrote {gains_file}: J = {summary['J']:.6g}, K = {summary['K']}")
        reloads = []
        for name in controllers:
            try:
                ok, message = self._notify_controller(name)
            except Exception as exc:  # noqa: BLE001 - the file is written; report, do not fail
                ok, message = False, f"notifying the controller failed: {type(exc).__name__}: {exc}"
                self.get_logger().error(message)
            reloads.append((name, ok, message))
        self.last_reload = reloads
        summary["reload"] = [{"controller": n, "success": ok, "message": m} for n, ok, m in reloads]
        outcome["success"], outcome["message"] = True, json.dumps(summary)

    def _reload_client(self, name: str):
        with self._clients_lock:
            if name not in self._reload_clients:
                service = f"{name.rstrip('/')}/reload_gains"
                self._reload_clients[name] = self.create_client(Trigger, service,
                                                                callback_group=self._group)
            return self._reload_clients[name]

    def _notify_controller(self, name: str) -> tuple[bool, str]:
        """Ask controller ``name`` to reload the gains file; wait for its answer (bounded)."""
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
    return run_node(NODE_NAME, GainSynthesisNode, args,
                    make_executor=lambda: MultiThreadedExecutor(num_threads=EXECUTOR_THREADS))


if __name__ == "__main__":
    sys.exit(main())
