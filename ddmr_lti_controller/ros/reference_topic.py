"""
The controller's ``~/reference`` input: a timed nav_msgs/Path, taken or refused.

One PoseStamped per sample, each with its absolute stamp, in ``odom_frame``; QoS
reliable and transient local, so that a Path published before the controller started
(or restarted) still reaches it. A valid Path replaces the reference in force as a
whole; a bad one (see :func:`conversions.path_reference` and
:meth:`ControllerCore.take_timed_reference`) is refused with a warning that says why,
and the reference in force stays.

A Path is hostile until checked, and it never holds the control loop:

* the subscription is raw: the executor thread only receives the serialised bytes and
  compares their size with the largest Path of ``max_reference_poses`` poses
  (:func:`path_message.serialized_size_bound`); a larger one is refused at once, before
  anything is deserialised;
* the bytes are then parsed into arrays (:mod:`.path_message`, no Python object per
  pose) and checked on a worker thread of this input; the new reference is swapped in
  whole under the controller's lock, between two control steps. While a Path is being
  taken, a newer one replaces it in the queue (the newest wins; at most one waits).
* its log lines are throttled (:class:`.throttle.Throttled`): at most one a second for
  the refusals on the executor thread, ten a second for each kind on the worker.
"""
from __future__ import annotations

import threading
from typing import Callable

from nav_msgs.msg import Path

from . import conversions as cv
from .params import MAX_NAME_LENGTH
from .path_message import serialized_size_bound
from .qos import latched_qos
from .throttle import Throttled
from ..reference import ReferenceError


class ReferenceTopic:
    """
    Raw subscription of ``node`` to ``~/reference`` feeding ``core`` (module docstring).

    ``lock`` is the controller's: held while the reference is swapped in. ``frame()``
    gives the frame the Path must be in.
    """

    def __init__(self, node, core, frame: Callable[[], str], lock, max_poses: int):
        self._node, self._core, self._frame, self._lock = node, core, frame, lock
        self.max_poses = int(max_poses)
        self.max_bytes = serialized_size_bound(self.max_poses, MAX_NAME_LENGTH)
        self.received = 0  # Paths taken or refused (tests wait on it)
        self.refused_by_size = 0
        self._pending = None  # bytes waiting for the worker (the newest only)
        self._wake = threading.Condition()
        self._closed = False
        log = node.get_logger()
        self._warn_size, self._warn_superseded = Throttled(log, 1.0), Throttled(log, 1.0)
        self._warn_malformed, self._warn_refused = Throttled(log, 0.1), Throttled(log, 0.1)
        self._info_taken = Throttled(log, 0.1, "info")
        self._worker = threading.Thread(target=self._work, name="reference_input", daemon=True)
        self._worker.start()
        self._sub = node.create_subscription(Path, "~/reference", self._on_bytes, latched_qos(),
                                             raw=True)

    def _on_bytes(self, data: bytes) -> None:
        """Executor thread: refuse by size, or hand the bytes to the worker (O(1))."""
        if len(data) > self.max_bytes:
            self.refused_by_size += 1
            self.received += 1
            self._warn_size(
                f"~/reference refused, the previous reference stays: {len(data)} bytes, more "
                f"than a Path of max_reference_poses = {self.max_poses} poses can have "
                f"({self.max_bytes} bytes)")
            return
        with self._wake:
            superseded = self._pending is not None
            self._pending = data
            self._wake.notify()
        if superseded:
            self.received += 1
            self._warn_superseded("~/reference: a newer Path arrived before the previous one "
                                  "was taken; the newer one is taken")

    def _work(self) -> None:
        while True:
            with self._wake:
                while self._pending is None and not self._closed:
                    self._wake.wait()
                if self._closed:
                    return
                data, self._pending = self._pending, None
            try:
                self._take(data)
            except Exception as exc:  # noqa: BLE001 - a Path never ends the input
                self._warn_refused(f"~/reference refused after an internal error, the previous "
                                   f"reference stays: {type(exc).__name__}: {exc}")
            finally:
                self.received += 1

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
        self._info_taken(f"~/reference: {reference.stamps_ns.size} poses from "
                         f"{reference.start_ns / 1e9:.3f} s to {reference.end_ns / 1e9:.3f} s")

    def close(self) -> None:
        """
        Stop the worker: it takes nothing more, and is waited for (at most 5 s).

        A parse still running after that is abandoned (the thread is a daemon; it checks
        ``_closed`` under the controller's lock before it swaps or logs anything).
        """
        with self._lock, self._wake:
            self._closed = True
            self._wake.notify()
        self._worker.join(timeout=5.0)
