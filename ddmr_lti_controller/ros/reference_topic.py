"""
The controller's ``~/reference`` input: a timed nav_msgs/Path, taken or refused.

One PoseStamped per sample, each with its absolute stamp, in ``odom_frame``; QoS
reliable and transient local, so that a Path published before the controller started
(or restarted) still reaches it. A valid Path replaces the reference in force at once;
a bad one (see :func:`conversions.path_reference` and
:meth:`ControllerCore.take_timed_reference`) is refused with a warning that says why,
and the reference in force stays.
"""
from __future__ import annotations

from typing import Callable

from nav_msgs.msg import Path

from . import conversions as cv
from .qos import latched_qos
from ..reference import ReferenceError


class ReferenceTopic:
    """Subscription of ``node`` to ``~/reference`` feeding ``core``."""

    def __init__(self, node, core, frame: Callable[[], str]):
        self._node, self._core, self._frame = node, core, frame
        self.received = 0  # Paths taken or refused (tests wait on it)
        self._sub = node.create_subscription(Path, "~/reference", self._on_path, latched_qos())

    def _on_path(self, msg: Path) -> None:
        self.received += 1
        log = self._node.get_logger()
        try:
            reference = cv.path_reference(msg, self._frame())
            self._core.take_timed_reference(reference, self._node.get_clock().now().nanoseconds)
        except ReferenceError as exc:
            log.warning(f"~/reference refused, the previous reference stays: {exc}")
            return
        log.info(f"~/reference: {len(msg.poses)} poses from {reference.start_ns / 1e9:.3f} s "
                 f"to {reference.end_ns / 1e9:.3f} s")
