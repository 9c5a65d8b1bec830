"""
The ``gain_synthesis`` node: ``~/synthesize`` runs the offline synthesis on request.

Service ``~/synthesize`` (std_srvs/Trigger):

1. loads ``scenario_file`` (at every call, so an edited scenario is picked up);
2. runs :func:`ddmr_lti_controller.synthesis.run_synthesis` (what ``ddmr-synthesize``
   runs) with ``method`` and ``n_starts`` in a worker thread at a lower CPU priority
   (nice + :data:`WORKER_NICENESS`, so that it never starves a control loop on the same
   machine); the node keeps answering meanwhile, and a request while one runs gets
   ``success: false``, ``busy`` at once. The request queue holds
   :data:`REQUEST_QUEUE_DEPTH` requests, and answers leave at most one every
   :data:`REPLY_SPACING` seconds, so every caller of a burst gets an answer (every
   client's reply reader receives every reply and keeps only its last 10 by default:
   50 replies sent at once reached about 25 of 50 default clients here, paced all 50);
3. writes ``gains_file`` atomically (a failed synthesis leaves it byte for byte); the
   temporary files a writer killed mid-write left beside it are removed at start;
4. calls ``<name>/reload_gains`` of every name in ``controller_nodes`` (each answer
   awaited at most ``reload_timeout`` s, the request re-sent every 1 s meanwhile, since
   a reply lost to discovery never comes), so the running controllers use the new K. The
   file, not a remote ``gain_matrix``, carries the features, saturation and robot the K
   was made for, which the controller checks. The synthesis succeeds once the file is
   written, even with no controller running (one started later loads the file).

The answer's ``message`` is the JSON summary of ``ddmr-synthesize --json`` (with
``gains_file``, and ``reload``: one ``{controller, success, message}`` per controller),
or the reason of the failure. Paths accept ``package://<pkg>/<path>`` and ``~/``.
Parameters: :data:`ddmr_lti_controller.ros.params.SYNTHESIS`. The service callback waits
for its worker, so :func:`main` spins a MultiThreadedExecutor; the service and the reload
clients share a ReentrantCallbackGroup.
"""
from __future__ import annotations

import json
import os
import sys
import threading
import time
from typing import Optional

import numpy as np
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from .params import SYNTHESIS
from .run import GuardedNode, run_node
from ..gains import GainsFileError, remove_stale_temp_files
from ..resources import ResourceError, resolve_confined, resolve_path
from ..scenario import ScenarioError, load_scenario
from ..synthesis import SynthesisError, run_synthesis

NODE_NAME = "gain_synthesis"
BUSY = "busy"
#: Threads of the executor in :func:`main` (service, busy answers, reload reply, parameters).
EXECUTOR_THREADS = 4
#: Wait [s] for a reload_gains answer before the (idempotent) request is sent again.
RELOAD_RESEND_PERIOD = 1.0
#: Requests of ``~/synthesize`` the service keeps while it answers (rclpy's default is 10:
#: a burst of 50 callers left 39 unanswered).
REQUEST_QUEUE_DEPTH = 1000
#: Niceness added to the synthesis worker thread (Linux: per thread).
WORKER_NICENESS = 10
#: Shortest interval [s] between two answers of ``~/synthesize`` (module docstring).
REPLY_SPACING = 0.01


class GainSynthesisNode(GuardedNode):
    """The node of the module docstring; ``node_kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, **node_kwargs):
        node_name = node_kwargs.pop("node_name", NODE_NAME)
        super().__init__(node_name, **node_kwargs)
        self.add_on_set_parameters_callback(lambda params: SYNTHESIS.validate(params))
        try:
            SYNTHESIS.declare(self)
        except Exception:
            self.destroy_node()
            raise
        self._group = ReentrantCallbackGroup()
        self._busy = threading.Lock()
        self._reply_lock = threading.Lock()
        self._last_reply = 0.0  # time.monotonic() of the last answer
        self._reload_clients: dict = {}  # controller name -> Trigger client
        self._clients_lock = threading.Lock()
        #: ``[(controller, success, message), ...]`` of the last notification
        #: (None: never notified)
        self.last_reload: Optional[list] = None
        self._service = self.create_service(
            Trigger, "~/synthesize", self._on_synthesize, callback_group=self._group,
            qos_profile=QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=REQUEST_QUEUE_DEPTH,
                                   reliability=ReliabilityPolicy.RELIABLE,
                                   durability=DurabilityPolicy.VOLATILE))
        self._remove_stale_temp_files()
        # load the compiled kernel now, not in the first request (about 1 s in a fresh process)
        threading.Thread(target=self._warm_up, name="gain_synthesis_warm_up", daemon=True).start()
        for name in self._param("controller_nodes"):  # discovery runs while the node waits
            self._reload_client(str(name))
        self.get_logger().info(
            f"gain synthesis ready: scenario_file={self._describe_path('scenario_file')}, "
            f"gains_file={self._describe_path('gains_file')}, method={self._param('method')}, "
            f"controller_nodes={list(self._param('controller_nodes'))}")

    def _warm_up(self) -> None:
        """Evaluate J once for the scenario's K0 = 0, so that the kernel is loaded and ready."""
        try:
            from ..kernel import value_and_grad
            from ..rollout import Problem

            scenario = load_scenario(resolve_confined(str(self._param("scenario_file")),
                                                      "scenario_file"))
            problem = Problem.from_scenario(scenario)
            value_and_grad(problem, np.zeros((2, problem.features.dim)))
        except Exception as exc:  # noqa: BLE001 - a request reports any real problem
            self.get_logger().debug(f"warm-up skipped: {type(exc).__name__}: {exc}")

    def _remove_stale_temp_files(self) -> None:
        """Remove the temp files that a writer of ``gains_file`` killed mid-write left."""
        value = str(self._param("gains_file"))
        if not value:
            return
        try:
            path = resolve_confined(value, "gains_file")
        except ResourceError:
            return  # reported at the first request, as before
        for tmp in remove_stale_temp_files(path):
            self.get_logger().warning(f"removed {tmp}, left by a writer of gains_file that was "
                                      "killed before it finished")

    def _describe_path(self, name: str) -> str:
        """``'value'``, plus `` (= resolved)`` when the value is a package:// or ~ path."""
        value = str(self._param(name))
        try:
            resolved = resolve_path(value)
        except ResourceError as exc:
            return f"{value!r} (unresolved: {exc})"
        return repr(value) if resolved == value else f"{value!r} (= {resolved})"

    def _param(self, name: str):
        return self.get_parameter(name).value

    # ------------------------------------------------------------------ service

    @property
    def busy(self) -> bool:
        """Return True while a synthesis runs."""
        return self._busy.locked()

    def _paced(self, response):
        """Return ``response`` no sooner than REPLY_SPACING after the previous answer."""
        with self._reply_lock:
            wait = self._last_reply + REPLY_SPACING - time.monotonic()
            if wait > 0.0:
                time.sleep(wait)
            self._last_reply = time.monotonic()
        return response

    def _on_synthesize(self, request, response):
        if not self._busy.acquire(blocking=False):
            response.success, response.message = False, BUSY
            return self._paced(response)
        try:
            outcome: dict = {}
            worker = threading.Thread(target=self._work, args=(outcome,),
                                      name="gain_synthesis_worker", daemon=True)
            worker.start()
            worker.join()  # this callback runs in an executor thread; the node keeps answering
            response.success = bool(outcome.get("success", False))
            response.message = str(outcome.get("message", "the synthesis worker gave no result"))
        finally:
            self._busy.release()
        if not response.success:
            self.get_logger().warning(f"synthesis failed: {response.message}")
        return self._paced(response)

    def _work(self, outcome: dict) -> None:
        """Worker thread: synthesize, write, notify. Fills ``outcome`` (success, message)."""
        outcome["success"], outcome["message"] = False, "synthesis did not finish"
        try:  # this thread only (Linux); the executor threads keep their priority
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(),
                           os.getpriority(os.PRIO_PROCESS, 0) + WORKER_NICENESS)
        except (AttributeError, OSError):
            pass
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
        try:  # both paths fixed at start; a link out of their folder is refused
            gains_path = resolve_confined(gains_file, "gains_file")
            scenario_path = resolve_confined(scenario_file, "scenario_file")
        except ResourceError as exc:
            outcome["message"] = str(exc)
            return
        try:
            scenario = load_scenario(scenario_path)
            self.get_logger().info(f"synthesizing K for {scenario_file} ({method})...")
            summary, _, _ = run_synthesis(scenario, gains_path, method, n_starts)
        except ScenarioError as exc:
            outcome["message"] = f"scenario_file: scenario error: {exc}"
            return
        except SynthesisError as exc:
            outcome["message"] = f"synthesis failed: {exc}"
            return
        except (OSError, GainsFileError) as exc:
            outcome["message"] = f"gains_file: cannot write {gains_file}: {exc}"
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
                ok, message = False, f"notifying {name} failed: {type(exc).__name__}: {exc}"
                self.get_logger().error(message)
            reloads.append((name, ok, message))
        self.last_reload = reloads
        summary["reload"] = [{"controller": n, "success": ok, "message": m}
                             for n, ok, m in reloads]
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
        deadline = time.monotonic() + timeout
        client = self._reload_client(name)
        if not client.wait_for_service(timeout_sec=timeout):
            msg = (f"controller {name!r} not reachable ({client.service_name}); it will load the "
                   "file at start")
            self.get_logger().warning(msg)
            return False, msg
        # A reply can be lost, not just late: right after discovery the controller may not
        # yet see this client's response reader and drops its answer ("failed to send
        # response (timeout)" in its log). Reloading is idempotent, so the request is sent
        # again every RELOAD_RESEND_PERIOD until an answer arrives or the timeout is spent.
        future = None
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                msg = f"controller {name!r} did not answer reload_gains within {timeout} s"
                self.get_logger().warning(msg)
                return False, msg
            if future is not None:
                client.remove_pending_request(future)
                self.get_logger().info(f"no answer from {name!r} yet; sending reload_gains again")
            done = threading.Event()
            future = client.call_async(Trigger.Request())
            future.add_done_callback(lambda _, d=done: d.set())
            if done.wait(min(remaining, RELOAD_RESEND_PERIOD)):
                break
        reply = future.result()
        if reply is None or not reply.success:
            msg = (f"controller {name!r} refused the new gains: "
                   f"{getattr(reply, 'message', 'no reply')}")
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
