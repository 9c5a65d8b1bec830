"""
The controller's ``~/reference`` input: a timed nav_msgs/Path, taken or refused.

One PoseStamped per sample, each with its absolute stamp, in ``odom_frame``; QoS
reliable and transient local, so that a Path published before the controller started
(or restarted) still reaches it. A valid Path replaces the reference in force as a
whole; a bad one (see :func:`conversions.path_reference` and
:meth:`ControllerCore.take_timed_reference`) is refused with a warning that says why,
and the reference in force stays.

A Path is hostile until checked, and it never holds the control loop:

* the subscription is taken by this input's own thread, outside Python's GIL
  (:class:`.serialized_take.SerializedTake`; rclpy's take would hold the GIL, and with
  it the control loop, while the middleware copies the message out, about 0.23 s for
  80 MB). It polls every ``POLL_S``; the subscription's depth of 1 keeps the newest
  Path, so a Path superseded before it is taken is never seen;
* the length of the serialised bytes is compared with that of the largest Path of
  ``max_reference_poses`` poses (:func:`path_message.serialized_size_bound`); a longer
  one is refused at once, before anything is deserialised or copied into Python;
* the bytes are then parsed into arrays (:mod:`.path_message`, no Python object per
  pose) and checked on the same thread; the new reference is swapped in whole under
  the controller's lock, between two control steps;
* its log lines are throttled (:class:`.throttle.Throttled`): at most one a second for
  the refusals by size, ten a second for each other kind.

The subscription is in a callback group that no Python executor takes from
(:class:`.serialized_take.NeverExecuted`). An executor that ignores callback groups
(``rclpy.experimental.EventsExecutor``, which runs the robots of a fleet process) would
take it all the same, so with ``own_node`` the subscription belongs to a node of this
input's own instead (``<controller>_reference_input`` in the controller's namespace, on
the topic the controller's ``~/reference`` resolves to, remaps applied), which no executor
spins; the subscription's QoS events (an incompatible publisher) are then not reported.
Where rcl cannot be bound (:func:`.serialized_take.available`), rclpy's raw take on the
controller's executor thread is used instead, with a warning at start: then a Path far
over the limit still holds the loop while it is copied, though it is refused as above.
"""
from __future__ import annotations

import threading
from typing import Callable

import rclpy
from nav_msgs.msg import Path
from rclpy.parameter import Parameter

from . import conversions as cv
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from . import serialized_take
from .param_table import MAX_NAME_LENGTH
from .path_message import serialized_size_bound
from .qos import latched_qos
from .throttle import Throttled
from ..constants import NS_PER_S
from ..reference import ReferenceError

POLL_S = 0.01  # [s] how often the input looks for a new Path


class ReferenceTopic:
    """
    Subscription of ``node`` to ``~/reference`` feeding ``core`` (module docstring).

    ``lock`` is the controller's: held while the reference is swapped in. ``frame()``
    gives the frame the Path must be in. ``own_node``: the subscription on a node of its
    own, for an executor that ignores callback groups (module docstring).
    """

    def __init__(self, node, core, frame: Callable[[], str], lock, max_poses: int,
                 own_node: bool = False):
        self._node, self._core, self._frame, self._lock = node, core, frame, lock
        self.max_poses = int(max_poses)
        self.max_bytes = serialized_size_bound(self.max_poses, MAX_NAME_LENGTH)
        self.received = 0  # Paths taken or refused (tests wait on it)
        self.refused_by_size = 0
        self._pending = None  # bytes from rclpy's take waiting for the worker (fallback)
        self._wake = threading.Condition()
        self._closed = False
        log = node.get_logger()
        self._input_node = None  # the node of the subscription, when not the controller
        self._warn_size, self._warn_take = Throttled(log, 1.0), Throttled(log, 1.0)
        self._warn_malformed, self._warn_refused = Throttled(log, 0.1), Throttled(log, 0.1)
        self._info_taken = Throttled(log, 0.1, "info")
        unavailable = serialized_take.available()
        if unavailable:
            log.warning(f"~/reference is taken by rclpy on the executor thread ({unavailable}): "
                        f"a Path far over max_reference_poses holds the control loop while "
                        f"the middleware copies it")
            self._sub = node.create_subscription(Path, "~/reference", self._on_bytes,
                                                 latched_qos(), raw=True)
            self._taker = None
        elif not own_node:
            self._sub = node.create_subscription(
                Path, "~/reference", self._on_bytes, latched_qos(), raw=True,
                callback_group=serialized_take.NeverExecuted())
            self._taker = serialized_take.SerializedTake(self._sub, self.max_bytes)
        else:
            topic = node.resolve_topic_name("~/reference")  # the controller's, remapped
            self._input_node = rclpy.create_node(
                f"{node.get_name()}_reference_input", namespace=node.get_namespace(),
                context=node.context, use_global_arguments=False, enable_rosout=False,
                start_parameter_services=False,
                parameter_overrides=[Parameter("start_type_description_service", value=False)])
            self._sub = self._input_node.create_subscription(
                Path, topic, self._on_bytes, latched_qos(), raw=True,
                callback_group=serialized_take.NeverExecuted())
            self._taker = serialized_take.SerializedTake(self._sub, self.max_bytes)
        self._worker = threading.Thread(target=self._work, name="reference_input", daemon=True)
        self._worker.start()

    def _on_bytes(self, data: bytes) -> None:
        """Executor thread (only when rclpy takes, module docstring): to the worker, O(1)."""
        with self._wake:
            self._pending = data
            self._wake.notify()

    def _take_next(self):
        """
        Return the next Path as ``(length, data or None)``, or ``None`` if there is none.

        Bytes that rclpy took come first, then this input's own take (``data`` None: over
        the size bound).
        """
        with self._wake:
            data, self._pending = self._pending, None
        if data is not None:
            return len(data), (data if len(data) <= self.max_bytes else None)
        return None if self._taker is None else self._taker.take()

    def _work(self) -> None:
        while True:
            with self._wake:
                if self._closed:
                    return
                self._wake.wait(POLL_S)
                if self._closed:
                    return
            try:
                taken = self._take_next()
            except _rclpy.InvalidHandle:  # the subscription is gone: nothing more to take
                return
            except Exception as exc:  # noqa: BLE001 - the input goes on
                self._warn_take(f"~/reference: taking a Path failed: {exc}")
                continue
            if taken is None:
                continue
            try:
                self._handle(*taken)
            except Exception as exc:  # noqa: BLE001 - a Path never ends the input
                self._warn_refused(f"~/reference refused after an internal error, the previous "
                                   f"reference stays: {type(exc).__name__}: {exc}")
            self.received += 1

    def _handle(self, length: int, data) -> None:
        if data is None:
            self.refused_by_size += 1
            self._warn_size(
                f"~/reference refused, the previous reference stays: {length} bytes, more "
                f"than a Path of max_reference_poses = {self.max_poses} poses can have "
                f"({self.max_bytes} bytes)")
        else:
            self._take(data)

    def _take(self, data: bytes) -> None:
        try:
            reference = cv.path_reference(data, self._frame(), self.max_poses)
        except ReferenceError as exc:
            warn = self._warn_malformed if "nav_msgs/Path" in str(exc) else self._warn_refused
            warn(f"~/reference refused, the previous reference stays: {exc}")
            return
        with self._lock:
            if self._closed:  # the node is going: nothing more to take or to log
                return
            try:
                self._core.take_timed_reference(reference,
                                                self._node.get_clock().now().nanoseconds)
            except ReferenceError as exc:
                self._warn_refused(f"~/reference refused, the previous reference stays: {exc}")
                return
        start_s, end_s = reference.start_ns / NS_PER_S, reference.end_ns / NS_PER_S
        self._info_taken(f"~/reference: {reference.stamps_ns.size} poses from {start_s:.3f} s "
                         f"to {end_s:.3f} s")

    def close(self) -> None:
        """
        Stop the worker: it takes nothing more, and is waited for (at most 5 s).

        A parse still running after that is abandoned (the thread is a daemon; it checks
        ``_closed`` under the controller's lock before it swaps or logs anything).
        The subscription's buffer is released once the worker has stopped.
        """
        with self._lock, self._wake:
            self._closed = True
            self._wake.notify()
        self._worker.join(timeout=5.0)
        if not self._worker.is_alive() and self._taker is not None:
            self._taker.close()
            if self._input_node is not None:
                self._input_node.destroy_node()
