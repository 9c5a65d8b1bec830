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
  stamp, in order, from a thread of its own: a driver whose odometry arrives late;
* :class:`RunLog` keeps what a run did for its summary file (``summary_file``): each
  tick's true pose and wheel speeds, the longest gap between two commands, the stops.
"""
from __future__ import annotations

import array
import collections
import json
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


class RunLog:
    """
    The summary of a real-time run: ticks, commands received and the stops they caused.

    :meth:`command` is called on each ``cmd_vel`` arrival (executor thread, O(1)),
    :meth:`tick` on each tick (tick thread) with its stamp, the true pose and the wheel
    speeds that acted. At most :data:`MAX_TICKS` ticks are kept (then ``truncated``).
    """

    #: Most ticks kept: 3.6 h at 15.625 Hz, 1.1 h at 50 Hz (72 bytes each, 14.4 MB).
    MAX_TICKS = 200_000
    #: Per tick: its stamp, the true pose, the wheel speeds that acted, whether a command
    #: arrived since the previous tick, whether the tick was late, whether it stopped the
    #: robot by cmd_timeout (1.0 or 0.0).
    COLUMNS = ("stamp_ns", "x", "y", "theta", "u_R", "u_L", "fresh", "late", "stopped")

    def __init__(self):
        self._lock = threading.Lock()
        #: [stamp ns, x m, y m, theta rad, u_R rad/s, u_L rad/s] per tick, flat (doubles)
        self.rows = array.array("d")
        self.truncated = False
        self.commands = 0        # cmd_vel messages received
        self.first_command: Optional[float] = None  # time.monotonic() [s] of the first
        self._last_command: Optional[float] = None
        self.max_command_gap = 0.0  # [s] longest time between two commands received
        self.stale_stops = 0     # times cmd_timeout stopped the robot after a first command
        self.late_ticks = 0
        self._counted = 0        # commands counted at the previous tick

    def command(self, arrived: float) -> None:
        """Count a command received at ``arrived`` (``time.monotonic()`` [s])."""
        with self._lock:
            if self._last_command is None:
                self.first_command = arrived
            else:
                self.max_command_gap = max(self.max_command_gap, arrived - self._last_command)
            self._last_command = arrived
            self.commands += 1

    def tick(self, stamp_ns: int, pose, u, late: bool, went_stale: bool) -> None:
        """Keep one tick: its stamp [ns], the true pose, the wheel speeds [rad/s], events."""
        with self._lock:
            fresh, self._counted = self.commands != self._counted, self.commands
        stopped = went_stale and self.first_command is not None
        if len(self.rows) < self.MAX_TICKS * len(self.COLUMNS):  # a stamp is exact in a double
            self.rows.extend((float(stamp_ns), float(pose[0]), float(pose[1]), float(pose[2]),
                              float(u[0]), float(u[1]), float(fresh), float(late),
                              float(stopped)))  # to 2**53 ns: 104 days
        else:
            self.truncated = True
        self.late_ticks += int(late)
        self.stale_stops += int(stopped)

    def to_json(self, **about) -> str:
        """Return the summary as JSON, with the ``about`` entries first."""
        with self._lock:
            gap = self.max_command_gap
        n = len(self.COLUMNS)
        flat = self.rows.tolist()
        ticks = [[int(flat[i])] + flat[i + 1:i + n] for i in range(0, len(flat), n)]
        return json.dumps(dict(about, commands=self.commands, max_command_gap_s=gap,
                               stale_stops=self.stale_stops, late_ticks=self.late_ticks,
                               truncated=self.truncated, columns=list(self.COLUMNS),
                               ticks=ticks))
