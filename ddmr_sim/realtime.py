"""
The real-time plumbing of ``epuck_sim``: its tick thread and the newest-command hand-off.

Both keep the simulator's ticks off the executor's thread, so that no callback (a flood
of ``cmd_vel`` among them) can delay the odometry:

* :class:`TickThread` calls ``tick()`` every ``period()`` seconds of the steady clock on
  a thread of its own, under the node's lock; a late tick is not made up by a burst (the
  next tick integrates the elapsed time), and a fault in a tick is handed to
  ``on_fault`` and the ticks go on;
* :class:`NewestBytes` keeps only the newest serialised command and its arrival time
  (keep-last 1, as a motor driver takes the newest), put by the executor's callback and
  taken by the tick;
* :class:`SteadyStamps` gives each tick's odometry a ROS stamp that advances exactly with
  the steady clock the tick integrates, so that each pose is the one for its stamp
  however long the thread waited between reading the two clocks;
* :class:`DelayedPublisher` publishes each odometry message a given time after its
  stamp, in order, from a thread of its own: a driver whose odometry arrives late.
"""
from __future__ import annotations

import collections
import threading
import time
from typing import Callable, Optional

from ddmr_lti_controller.constants import NS_PER_S


class NewestBytes:
    """The newest ``(bytes, time.monotonic() [s])`` put, taken at most once."""

    def __init__(self):
        self._lock = threading.Lock()
        self._newest: Optional[tuple] = None

    def put(self, data: bytes) -> None:
        """Keep ``data`` as the newest, with its arrival time (O(1), any thread)."""
        received = (data, time.monotonic())
        with self._lock:
            self._newest = received

    def take(self) -> Optional[tuple]:
        """Return the newest ``(bytes, arrival time)`` since the last take, or None."""
        with self._lock:
            newest, self._newest = self._newest, None
        return newest


class SteadyStamps:
    """
    ROS stamps [ns] on the steady clock: an anchor plus the steady time since it.

    :meth:`stamp` returns ``anchor_ns + round((steady - anchor_steady) 1e9)``; when that
    is more than ``tolerance`` [s] away from the node clock's reading (the clock was set,
    or it drifted that far), it re-anchors on that reading (the simulator then reports
    the jump: :attr:`ddmr_sim.simulator.Tick.clock_jump`).
    """

    def __init__(self, tolerance: float = 0.05):
        self.tolerance_ns = int(round(tolerance * NS_PER_S))
        self._anchor: Optional[tuple] = None  # (steady [s], ROS [ns])

    def stamp(self, steady: float, clock_ns: int) -> int:
        """Return the stamp [ns] at steady time ``steady`` [s]; ``clock_ns``: the node clock."""
        if self._anchor is not None:
            stamp_ns = self._anchor[1] + int(round((steady - self._anchor[0]) * NS_PER_S))
            if abs(stamp_ns - int(clock_ns)) <= self.tolerance_ns:
                return stamp_ns
        self._anchor = (float(steady), int(clock_ns))
        return int(clock_ns)


class TickThread:
    """
    Call ``tick()`` every ``period()`` [s] under ``lock`` until :meth:`stop` (module doc).

    ``ok()`` is checked before every tick (the ROS context); ``on_fault(exc)`` gets an
    exception a tick raised.
    """

    def __init__(self, period: Callable[[], float], tick: Callable[[], None], lock,
                 ok: Callable[[], bool], on_fault: Callable[[Exception], None], name: str):
        self._period, self._tick, self._lock = period, tick, lock
        self._ok, self._on_fault = ok, on_fault
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)

    def start(self) -> None:
        """Start ticking."""
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop: a tick in progress ends first, none starts after this; wait for the thread."""
        with self._lock:
            self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=timeout)

    def _loop(self) -> None:
        due = time.monotonic()
        while True:
            due += self._period()
            delay = due - time.monotonic()
            if delay < 0.0:  # late: the next tick integrates the elapsed time
                due, delay = time.monotonic(), 0.0
            if self._stop.wait(delay) or not self._ok():
                return
            try:
                with self._lock:
                    if self._stop.is_set():  # being stopped
                        return
                    self._tick()
            except Exception as exc:  # noqa: BLE001 - a fault never stops the ticks
                self._on_fault(exc)


class DelayedPublisher:
    """
    Publish each message ``put(due, msg)`` at steady time ``due`` [s], in the order put.

    A message due before the one put before it waits for it (a driver's odometry arrives
    late, never out of order). ``publish(msg)`` runs on this object's thread;
    ``on_fault(exc)`` gets what it raises.
    """

    def __init__(self, publish: Callable, on_fault: Callable[[Exception], None], name: str):
        self._publish, self._on_fault = publish, on_fault
        self._queue: collections.deque = collections.deque()
        self._wake = threading.Condition()
        self._stopped = False
        self._last_due = float("-inf")
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def put(self, due: float, msg) -> None:
        """Publish ``msg`` at ``due`` (``time.monotonic()`` seconds), after those put before."""
        with self._wake:
            self._last_due = max(float(due), self._last_due)
            self._queue.append((self._last_due, msg))
            self._wake.notify()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop; what is not yet due is dropped."""
        with self._wake:
            self._stopped = True
            self._wake.notify()
        if self._thread.is_alive():
            self._thread.join(timeout=timeout)

    def _loop(self) -> None:
        while True:
            with self._wake:
                while not self._stopped and (
                        not self._queue or self._queue[0][0] > time.monotonic()):
                    wait = None if not self._queue else self._queue[0][0] - time.monotonic()
                    self._wake.wait(wait)
                if self._stopped:
                    return
                _, msg = self._queue.popleft()
            try:
                self._publish(msg)
            except Exception as exc:  # noqa: BLE001 - a fault never stops the publication
                self._on_fault(exc)
