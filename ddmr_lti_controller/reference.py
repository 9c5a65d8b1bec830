"""
The reference a running controller tracks: what to ask at odometry time, and since when.

A reference gives, at the stamp of an odometry message [ns], the reference row
``[x_d, y_d, theta_d, v_r, omega_r]`` and the feed-forward wheel speeds
(:mod:`ddmr_lti_controller.feedforward`) over the control period that starts there.

One definition of the row, for every source: the pose is the reference's ``q_d(t)``, and
``(v_r, omega_r)`` is the twist of the exact arc from ``q_d(t)`` to ``q_d(t + h)``
(:func:`step_model.arc_twist`, ``h`` the control period). It depends only on the
reference at those two instants (on a circle it is ``(R omega, omega)``), so a trajectory
given by a scenario file and the same trajectory published as a Path sampled on the
control grid give the same row, and so the same command; the synthesis
(:class:`rollout.Problem`) defines its rows the same way.

:class:`ScenarioReference` (parameter ``scenario_file``)
    The scenario's trajectory, timed from the first odometry the controller accepts
    (``t = 0`` there), over the scenario's ``duration``; after it the pose at ``duration``
    is a point to stabilise at (zero twist), as after a Path's last stamp. A restarted
    controller starts the trajectory again from its own first odometry: the time origin
    is not kept across restarts.
:class:`TimedReference` (topic ``~/reference``, nav_msgs/Path)
    Poses with **absolute** stamps, interpolated as :class:`trajectory.Samples` does
    (positions linearly, headings linearly between vertex headings). Before the first
    stamp the robot holds still (no reference yet); after the last stamp the last pose is
    a point to stabilise at (zero twist and feed-forward). A restarted controller that
    receives the same Path (it is latched) while it has not ended tracks it at the same
    times; once it has ended, it is refused as one in the
    past and the restarted controller holds still.

Both are plain numpy; nothing here imports ROS.
"""
from __future__ import annotations

import hashlib

import numpy as np

from . import step_model as sm
from .constants import NS_PER_S
from .feedforward import row_feedforward
from .trajectory import Samples
from .validation import MAX_MAGNITUDE


class ReferenceError(ValueError):
    """A reference cannot be used; the message says why."""


class Reference:
    """
    Interface of a reference (see the module docstring).

    ``row(stamp_ns)`` is None before the reference starts (the controller then holds).
    """

    def pose(self, stamp_ns: int, first_stamp_ns: int):
        """Return ``q_d`` (3,) at ``stamp_ns``: None before it starts, the last pose after it."""
        raise NotImplementedError

    def row(self, stamp_ns: int, first_stamp_ns: int, h: float):
        """
        Return ``[x_d, y_d, theta_d, v_r, omega_r]`` at ``stamp_ns`` (None before it starts).

        ``(v_r, omega_r)`` is the twist of the arc from ``q_d(t)`` to ``q_d(t + h)``
        (module docstring); after the end both poses are the last one and the twist is 0.
        """
        q0 = self.pose(stamp_ns, first_stamp_ns)
        if q0 is None:
            return None
        q1 = self.pose(int(stamp_ns) + round(h * NS_PER_S), first_stamp_ns)
        # the heading at t + h on the branch of the one at t: poses looked up one at a time
        # need not share a branch (a trajectory's heading is unwrapped along a whole array)
        theta1 = float(q0[2]) + sm.wrap(float(q1[2]) - float(q0[2]))
        v, omega = sm.arc_twist(float(q0[0]), float(q0[1]), float(q0[2]), float(q1[0]),
                                float(q1[1]), theta1, h)
        return np.array([q0[0], q0[1], q0[2], v, omega])

    def time(self, stamp_ns: int, first_stamp_ns: int) -> float:
        """Return the reference time [s] of a stamp (for logs and the tracking output)."""
        raise NotImplementedError

    def same_as(self, other) -> bool:
        """Tell whether ``other`` is this reference (a timed one: the same stamps and poses)."""
        return other is self or (getattr(self, "digest", None) is not None
                                 and getattr(other, "digest", None) == self.digest)

    def samples_ns(self, first_stamp_ns: int):
        """Return ``(stamps [ns], poses (n, 3))`` to show the reference (a desired path)."""
        raise NotImplementedError

    def feedforward(self, mode: str, stamp_ns: int, first_stamp_ns: int, h: float,
                    robot) -> np.ndarray:
        """Return ``u_ff`` [rad/s] (2,) over ``[t, t + h)`` by ``feedforward.row_feedforward``."""
        row = None if mode == "none" else self.row(stamp_ns, first_stamp_ns, h)
        return np.zeros(2) if row is None else np.array(row_feedforward(mode, row, robot))


class ScenarioReference(Reference):
    """
    A scenario's trajectory, ``t = 0`` at the first accepted odometry.

    Parameters
    ----------
    trajectory : Trajectory
    duration : float, optional
        End of the reference [s]; after it the pose at ``duration`` with zero twist
        (None: the trajectory goes on).

    """

    def __init__(self, trajectory, duration=None, times=None):
        self.trajectory = trajectory
        self.duration = None if duration is None else float(duration)
        self.times = None if times is None else np.asarray(times, dtype=float)

    @classmethod
    def from_scenario(cls, scenario) -> "ScenarioReference":
        """Return the reference of a scenario: its trajectory over its duration."""
        return cls(scenario.trajectory, scenario.duration, scenario.times)

    def samples_ns(self, first_stamp_ns):
        times = self.times if self.times is not None else np.arange(
            0.0, (self.duration or 0.0) + 0.05, 0.1)
        stamps = [int(first_stamp_ns) + round(float(t) * NS_PER_S) for t in times]
        return stamps, self.trajectory.pose(times)

    def time(self, stamp_ns, first_stamp_ns):
        return (int(stamp_ns) - int(first_stamp_ns)) / NS_PER_S

    def pose(self, stamp_ns, first_stamp_ns):
        t = self.time(stamp_ns, first_stamp_ns)
        if self.duration is not None and t > self.duration:
            t = self.duration
        return self.trajectory.pose(np.array([t]))[0]


class TimedReference(Reference):
    """
    Poses at absolute stamps (from a nav_msgs/Path).

    Parameters
    ----------
    stamps_ns : sequence of int
        Absolute stamps [ns], strictly increasing, at least two.
    poses : array_like (n, 3)
        ``[x, y, yaw]`` [m, m, rad]; yaws in any branch (they are unwrapped along the path).

    Raises
    ------
    ReferenceError
        For fewer than 2 poses, stamps that do not increase, a non-finite number, or a
        position beyond :data:`~ddmr_lti_controller.validation.MAX_MAGNITUDE` [m].

    """

    def __init__(self, stamps_ns, poses):
        stamps = (stamps_ns.astype(np.int64) if isinstance(stamps_ns, np.ndarray)
                  and stamps_ns.dtype.kind in "iu" else
                  np.asarray([int(s) for s in stamps_ns], dtype=np.int64))
        poses = np.asarray(poses, dtype=float)
        if stamps.size < 2 or poses.shape != (stamps.size, 3):
            raise ReferenceError(f"a reference needs at least 2 poses, got {stamps.size}")
        if np.any(np.diff(stamps) <= 0):
            i = int(np.flatnonzero(np.diff(stamps) <= 0)[0])
            raise ReferenceError(
                f"stamps must increase: pose {i + 1} is stamped "
                f"{stamps[i + 1] / NS_PER_S:.9f} s, after {stamps[i] / NS_PER_S:.9f} s")
        if not np.all(np.isfinite(poses)):
            i = int(np.flatnonzero(~np.all(np.isfinite(poses), axis=1))[0])
            raise ReferenceError(f"pose {i} is not finite: {poses[i].tolist()}")
        if np.any(np.abs(poses[:, :2]) > MAX_MAGNITUDE):
            i = int(np.flatnonzero(np.any(np.abs(poses[:, :2]) > MAX_MAGNITUDE, axis=1))[0])
            raise ReferenceError(f"pose {i} is beyond {MAX_MAGNITUDE:g} m (not a physical "
                                 f"position here): {poses[i, :2].tolist()}")
        self.start_ns, self.end_ns = int(stamps[0]), int(stamps[-1])
        self.stamps_ns = stamps  # int64 array [ns]
        #: the stamps and poses as one digest: a re-delivered Path is the same reference
        self.digest = hashlib.blake2b(stamps.tobytes() + np.ascontiguousarray(poses).tobytes(),
                                      digest_size=16).digest()
        t = (stamps - stamps[0]) / NS_PER_S  # [s] from the first stamp, exact offsets
        self.samples = Samples(tuple(t.tolist()), tuple(poses[:, 0].tolist()),
                               tuple(poses[:, 1].tolist()), tuple(np.unwrap(poses[:, 2]).tolist()))
        self._last = np.array([poses[-1, 0], poses[-1, 1], self.samples.pose(t[-1])[0, 2]])

    def time(self, stamp_ns, first_stamp_ns):
        return (int(stamp_ns) - self.start_ns) / NS_PER_S

    def samples_ns(self, first_stamp_ns):
        return self.stamps_ns.copy(), self.samples.pose(self.samples._arrays[0])

    def pose(self, stamp_ns, first_stamp_ns):
        if int(stamp_ns) < self.start_ns:
            return None
        if int(stamp_ns) >= self.end_ns:
            return self._last.copy()
        return self.samples.pose(np.array([self.time(stamp_ns, first_stamp_ns)]))[0]

    def ends_before(self, now_ns: int) -> bool:
        """Tell whether the last stamp is before ``now_ns`` (a reference wholly in the past)."""
        return self.end_ns < int(now_ns)
