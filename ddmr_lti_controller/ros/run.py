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
node spins on. Every node is a :class:`GuardedNode`: every callback of its subscriptions,
timers and services (its helpers' too, such as the parameter services) is wrapped so that
its exception is handled there, by that node (:func:`survive_fault`), and never reaches the
executor; its parameter services check each request before it is used
(:mod:`.parameter_service`).

One process may host many nodes on one executor (:func:`run_nodes`, the fleet
executables of :mod:`.fleet`): one robot's fault then stops that robot, not its
neighbours. What still reaches the executor (a take that fails inside rclpy, before any
callback) is charged to the node whose method is on its traceback
(:func:`fault_owner`), or, naming none, to every node.
"""
from __future__ import annotations

import signal
import sys
import traceback
from typing import Callable, Optional, Sequence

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


class StartError(ValueError):
    """A node that cannot start for a reason its message names (exit code 2, no traceback)."""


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

    # every callback handles its own faults (module docstring)

    def create_subscription(self, msg_type, topic, callback, *args, **kwargs):
        return super().create_subscription(msg_type, topic, self._guarded(callback), *args,
                                           **kwargs)

    def create_timer(self, timer_period_sec, callback, *args, **kwargs):
        return super().create_timer(timer_period_sec, self._guarded(callback), *args,
                                    **kwargs)

    def create_service(self, srv_type, srv_name, callback, *args, **kwargs):
        return super().create_service(srv_type, srv_name, self._guarded(callback, True),
                                      *args, **kwargs)

    def _guarded(self, callback: Callable, service: bool = False) -> Callable:
        """Return ``callback`` whose exception :func:`survive_fault` handles for this node."""
        def guarded(*args):
            try:
                return callback(*args)
            except Exception as exc:  # noqa: BLE001 - no callback ends a node
                survive_fault(self, exc)
                return args[1] if service else None  # a service answers its default response
        return guarded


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


def fault_owner(exc: BaseException, nodes: Sequence) -> Optional[object]:
    """
    Return the node of ``nodes`` whose callback raised ``exc``, or None if none can be named.

    The innermost frame of the traceback whose ``self`` is one of ``nodes`` names it: a
    callback is a method of its node, or runs one (a fault in rclpy's own code after a
    callback returned names no node).
    """
    ids = {id(node): node for node in nodes}
    owner, tb = None, exc.__traceback__
    while tb is not None:
        candidate = tb.tb_frame.f_locals.get("self")
        if id(candidate) in ids and ids[id(candidate)] is candidate:
            owner = candidate
        tb = tb.tb_next
    return owner


def spin_guarded(executor, nodes: Sequence, timeout_sec: float) -> None:
    """
    Spin ``executor`` once; a fault in a callback runs the fail-safe of its node only.

    The node is named by :func:`fault_owner` (with one node, that one); a fault that names
    none runs every node's fail-safe.
    """
    try:
        executor.spin_once(timeout_sec=timeout_sec)
    except (KeyboardInterrupt, ExternalShutdownException):
        raise
    except Exception as exc:  # noqa: BLE001 - no callback ends a node
        owner = fault_owner(exc, nodes) if len(nodes) > 1 else None
        for node in ([owner] if owner is not None else nodes):
            survive_fault(node, exc)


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
    return run_nodes(name, lambda: [make_node()], args, make_executor)


def run_nodes(name: str, make_nodes: Callable, args=None,
              make_executor: Optional[Callable] = None) -> int:
    """
    Run the nodes ``make_nodes()`` returns on one executor, as :func:`run_node` runs one.

    ``make_nodes()`` returns a list of nodes; it may also return ``(nodes, code)``, the
    exit code to return after a clean stop (a fleet with a robot that did not start). A
    fault is charged to the node that raised it (:func:`fault_owner`); one that names
    none runs every node's fail-safe.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = _StopRequest()
    previous_term = signal.signal(signal.SIGTERM, stop)
    # an ignored SIGINT stays ignored (module docstring); otherwise Ctrl-C requests a stop
    previous_int = signal.getsignal(signal.SIGINT)
    if previous_int is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, stop)
    nodes, executor = [], None
    code = 0
    try:
        executor = (make_executor or SingleThreadedExecutor)()
        made = make_nodes()
        if isinstance(made, tuple):
            made, code = made
        nodes = list(made)
        for node in nodes:
            executor.add_node(node)
        while rclpy.ok() and not stop.requested:
            spin_guarded(executor, nodes, SPIN_SLICE)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterException as exc:
        print(f"{name}: invalid parameter: {exc}", file=sys.stderr)
        code = EXIT_BAD_PARAMETER
    except StartError as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        code = EXIT_BAD_PARAMETER
    finally:
        if executor is not None:
            executor.shutdown()
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
        signal.signal(signal.SIGTERM, previous_term)
        if previous_int is not signal.SIG_IGN:
            signal.signal(signal.SIGINT, previous_int)
    return code
