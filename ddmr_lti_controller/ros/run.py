"""
``main()`` of every node: init, spin, and always destroy the node and shut down.

Ctrl-C (SIGINT) and SIGTERM end a node cleanly, exit code 0. They are handled by
Python, not by rclpy's signal handlers: rclpy's deferred signal thread triggers the
executors' guard conditions while the main thread, woken by the same signal, is already
destroying them in ``executor.shutdown()`` (a race that segfaulted ``epuck_sim`` in about
3 % of immediate Ctrl-Cs on this machine, rclpy 7.1.6). Without that thread, the executor
is spun in slices of :data:`SPIN_SLICE` seconds so that the signal is seen between them.
The handlers only set a flag: an exception raised from a handler lands wherever the main
thread happens to be, and inside rclpy's ``take_message`` pybind11 turned it into
"RuntimeError: Unable to convert call argument" (exit code 1 in 1 of 14 runs of a
loaded two-robot test here).

A process that starts with SIGINT *ignored* keeps ignoring it (Python installs no
handler then): that is what a non-interactive shell does to its background jobs (``cmd
&`` in a script), and their children inherit it. SIGTERM still ends such a node cleanly.
A harness that wants Ctrl-C semantics whatever it runs in passes
:func:`default_sigint` as ``preexec_fn``.

No callback ends a node. An exception that escapes a callback (a bug, or a malformed
message that rclpy itself does not survive) is logged with its traceback, the node's
:meth:`GuardedNode.fail_safe` runs (the controller publishes a zero command), and the
node spins on. Every node is a :class:`GuardedNode`: its parameter services check each
request before it is used (:mod:`.parameter_service`).
"""
from __future__ import annotations

import signal
import sys
import traceback
from typing import Callable, Optional

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from ..constants import EXIT_BAD_INPUT
from .parameter_service import ChangeRate, start_parameter_services
from .throttle import Throttled

#: Exit code of a node whose parameters are invalid (as for a bad command line).
EXIT_BAD_PARAMETER = EXIT_BAD_INPUT  # an invalid parameter at start
#: Longest wait [s] of one spin: the latency of Ctrl-C / SIGTERM when the node is idle.
SPIN_SLICE = 0.1
#: Minimum interval [s] between two logged tracebacks of callback faults.
FAULT_LOG_THROTTLE = 1.0


def default_sigint() -> None:
    """Reset SIGINT to its default in a child before exec (``subprocess.Popen(preexec_fn=)``)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class GuardedNode(Node):
    """
    Base of the project's nodes: guarded parameter services and a fail-safe hook.

    ``start_parameter_services`` is taken over: the node serves its parameters through
    :class:`~.parameter_service.GuardedParameterService` unless it is False.
    """

    def __init__(self, node_name: str, **node_kwargs):
        services = node_kwargs.pop("start_parameter_services", True)
        super().__init__(node_name, start_parameter_services=False, **node_kwargs)
        #: requests from outside that change the node (parameters, the controller's reload)
        self.change_rate = ChangeRate()
        if services:
            start_parameter_services(self, self.change_rate)
        #: callback faults survived (:func:`run_node`; tests wait on it)
        self.faults = 0

    def fail_safe(self, reason: str) -> None:
        """Put the robot in a safe state after a fault in a callback (override)."""


def survive_fault(node, exc: BaseException) -> None:
    """
    Log a fault that escaped a callback of ``node`` and run its :meth:`~GuardedNode.fail_safe`.

    The traceback is logged at most once every :data:`FAULT_LOG_THROTTLE` seconds; the
    count of faults is logged each time.
    """
    node.faults = getattr(node, "faults", 0) + 1
    reason = f"{type(exc).__name__}: {str(exc)[:300]}"
    if getattr(node, "_fault_log", None) is None:
        node._fault_log = Throttled(node.get_logger(), FAULT_LOG_THROTTLE, "error")
    node._fault_log(lambda: f"a callback failed ({reason}); fault {node.faults} survived, the "
                    "node goes on\n" + "".join(traceback.format_exception(exc))[-4000:])
    try:
        node.fail_safe(reason)
    except Exception as inner:  # noqa: BLE001 - the fail-safe must not end the node either
        node._fault_log(f"fail-safe after the fault failed too: {type(inner).__name__}: {inner}")


class _StopRequest:
    """Set by SIGINT / SIGTERM; the spin loop ends at its next slice."""

    def __init__(self):
        self.requested = False

    def __call__(self, signum, frame):
        self.requested = True


def run_node(name: str, make_node: Callable, args=None,
             make_executor: Optional[Callable] = None) -> int:
    """
    Run one node until Ctrl-C, SIGTERM or shutdown; return the process exit code.

    ``make_executor()`` builds the executor (default: a SingleThreadedExecutor) *after*
    ``rclpy.init``: an executor binds to the default context when it is created, so one
    made before ``init`` cannot spin. On Jazzy this is a try/finally (``with
    rclpy.init()`` is newer).

    Returns 0, or :data:`EXIT_BAD_PARAMETER` when a parameter is invalid (the message,
    which names the parameter, goes to stderr). A fault in a callback while the node spins
    does not end it (:func:`survive_fault`).
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = _StopRequest()
    previous_term = signal.signal(signal.SIGTERM, stop)
    # an ignored SIGINT stays ignored (module docstring); otherwise Ctrl-C requests a stop
    previous_int = signal.getsignal(signal.SIGINT)
    if previous_int is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, stop)
    node = executor = None
    code = 0
    try:
        executor = (make_executor or SingleThreadedExecutor)()
        node = make_node()
        executor.add_node(node)
        while rclpy.ok() and not stop.requested:
            try:
                executor.spin_once(timeout_sec=SPIN_SLICE)
            except (KeyboardInterrupt, ExternalShutdownException):
                raise
            except Exception as exc:  # noqa: BLE001 - no callback ends a node
                survive_fault(node, exc)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterException as exc:
        print(f"{name}: invalid parameter: {exc}", file=sys.stderr)
        code = EXIT_BAD_PARAMETER
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        signal.signal(signal.SIGTERM, previous_term)
        if previous_int is not signal.SIG_IGN:
            signal.signal(signal.SIGINT, previous_int)
    return code
