"""
Desired trajectories ``q^d(t) = [x^d, y^d, theta^d]`` and their analytic twist.

Every trajectory gives, for an array of times ``t`` [s], the desired pose with
a *continuous* heading (no jumps of 2 pi) and its analytic body twist
``(v_r, omega_r)``, the one a unicycle needs to follow it exactly in continuous time
(for the docs and the tests; the controller and the synthesis use the twist of the
reference row, the arc between two samples, :func:`step_model.arc_twist`). Headings of
a curve come from its velocity, ``theta^d = atan2(dy/dt, dx/dt)``, unwrapped along it.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass, field

import numpy as np

TRAJECTORY_TYPES = ("line", "circle", "figure_eight", "point", "samples")


class Trajectory:
    """Base class: subclasses implement :meth:`_position_derivatives`."""

    kind = "abstract"

    def _position_derivatives(self, t: np.ndarray):
        """
        Return ``p, dp, ddp`` with shape (T, 2) each.

        Position [m], velocity [m/s] and acceleration [m/s^2] at times ``t``.
        """
        raise NotImplementedError

    def _heading(self, t: np.ndarray, dp: np.ndarray) -> np.ndarray:
        return _unwrap_along(t, np.arctan2(dp[:, 1], dp[:, 0]))

    def pose(self, t) -> np.ndarray:
        """Desired pose ``q^d(t)`` with shape (T, 3) for times ``t`` of shape (T,)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        p, dp, _ = self._position_derivatives(t)
        return np.column_stack([p, self._heading(t, dp)])

    def at(self, t: float):
        """
        Return the reference at one time ``t`` [s].

        The result is ``(q^d (3,), v_r [m/s], omega_r [rad/s])``.
        """
        v, w = self.twist(np.array([t]))
        return self.pose(np.array([t]))[0], float(v[0]), float(w[0])

    def twist(self, t) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the feed-forward body twist.

        ``v_r = |dp/dt|`` [m/s] and
        ``omega_r = (x' y'' - y' x'') / |dp/dt|^2`` [rad/s].
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        _, dp, ddp = self._position_derivatives(t)
        speed2 = np.sum(dp * dp, axis=1)
        v = np.sqrt(speed2)
        cross = dp[:, 0] * ddp[:, 1] - dp[:, 1] * ddp[:, 0]
        w = np.where(speed2 > 1e-18, cross / np.where(speed2 > 1e-18, speed2, 1.0), 0.0)
        return v, w


def _unwrap_along(t: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Unwrap ``angle`` along increasing ``t`` (the input order is kept)."""
    if angle.size < 2:
        return angle
    order = np.argsort(t, kind="stable")
    out = np.empty_like(angle)
    out[order] = np.unwrap(angle[order])
    return out


@dataclass(frozen=True)
class Line(Trajectory):
    """
    Straight line at constant velocity.

    ``p(t) = start + velocity t``; heading ``atan2(v_y, v_x)`` (paper Sec. IV:
    start (-1, 0), velocity (1/30, 1/30) m/s).
    """

    start: tuple
    velocity: tuple
    kind = "line"

    def _position_derivatives(self, t):
        s, v = np.asarray(self.start, float), np.asarray(self.velocity, float)
        p = s[None, :] + t[:, None] * v[None, :]
        return p, np.broadcast_to(v, p.shape), np.zeros_like(p)

    def _heading(self, t, dp):
        return np.full(t.shape, np.arctan2(self.velocity[1], self.velocity[0]))


@dataclass(frozen=True)
class Circle(Trajectory):
    """
    Circle at constant angular rate.

    ``p(t) = center + R [cos a, sin a]`` with ``a = phase + rate t``;
    heading ``a + sign(rate) pi/2`` (continuous).
    """

    center: tuple
    radius: float
    angular_rate: float
    phase: float = 0.0
    kind = "circle"

    def _position_derivatives(self, t):
        a = self.phase + self.angular_rate * t
        c, s = np.cos(a), np.sin(a)
        R, w = self.radius, self.angular_rate
        p = np.column_stack([self.center[0] + R * c, self.center[1] + R * s])
        dp = np.column_stack([-R * w * s, R * w * c])
        ddp = np.column_stack([-R * w * w * c, -R * w * w * s])
        return p, dp, ddp

    def _heading(self, t, dp):
        return self.phase + self.angular_rate * t + np.sign(self.angular_rate) * np.pi / 2


@dataclass(frozen=True)
class FigureEight(Trajectory):
    """
    Lemniscate of Gerono.

    ``x = c_x + a_x sin(w t)``, ``y = c_y + a_y sin(2 w t)``,
    ``w = 2 pi / period``.
    """

    center: tuple
    amplitude: tuple
    period: float
    kind = "figure_eight"

    def _position_derivatives(self, t):
        w = 2.0 * np.pi / self.period
        ax, ay = self.amplitude
        p = np.column_stack([self.center[0] + ax * np.sin(w * t),
                             self.center[1] + ay * np.sin(2 * w * t)])
        dp = np.column_stack([ax * w * np.cos(w * t), 2 * ay * w * np.cos(2 * w * t)])
        ddp = np.column_stack([-ax * w * w * np.sin(w * t), -4 * ay * w * w * np.sin(2 * w * t)])
        return p, dp, ddp


@dataclass(frozen=True)
class Point(Trajectory):
    """A fixed configuration (stabilisation): ``q^d(t) = pose`` for all t."""

    target: tuple
    kind = "point"

    def _position_derivatives(self, t):
        p = np.broadcast_to(np.asarray(self.target[:2], float), (t.size, 2)).copy()
        return p, np.zeros_like(p), np.zeros_like(p)

    def _heading(self, t, dp):
        return np.full(t.shape, float(self.target[2]))


@dataclass(frozen=True)
class Samples(Trajectory):
    """
    Piecewise-linear interpolation of sampled ``t, x, y`` (and optionally ``theta``).

    The heading is interpolated linearly in time between vertex headings: the given
    ``theta``, or, without it, the mean of the (unwrapped) directions of the two
    segments that meet at a sample (the segment direction at the ends). The
    analytic twist is that of the interpolation itself: ``v_r`` the segment
    speed, signed (negative where the segment runs against the interpolated heading, a
    robot driving backwards), ``omega_r`` the slope of the heading, so that pose and twist
    agree.
    Outside the sample range the first/last sample is held (zero twist). The samples
    are kept as arrays too, so that a look-up is a binary search (``O(log n)``) and
    no conversion of the whole sequence.
    """

    t: tuple
    x: tuple
    y: tuple
    theta: tuple | None = None
    kind = "samples"
    _vertex_heading: np.ndarray = field(init=False, repr=False, compare=False)
    _arrays: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        ts, xs, ys = (np.asarray(v, dtype=float) for v in (self.t, self.x, self.y))
        if self.theta is not None:
            heading = np.unwrap(np.asarray(self.theta, float))
        else:
            dx, dy = np.diff(np.asarray(self.x, float)), np.diff(np.asarray(self.y, float))
            seg = np.arctan2(dy, dx)
            for i in range(1, seg.size):  # a stationary segment keeps the previous direction
                if dx[i] == 0 and dy[i] == 0:
                    seg[i] = seg[i - 1]
            seg = np.unwrap(seg)
            heading = np.concatenate([[seg[0]], 0.5 * (seg[:-1] + seg[1:]), [seg[-1]]])
        object.__setattr__(self, "_vertex_heading", heading)
        seg_w = np.diff(heading) / np.diff(ts)  # [rad/s] slope of the heading per segment
        object.__setattr__(self, "_arrays", (ts, xs, ys, seg_w))

    def _segment(self, t):
        ts = self._arrays[0]
        return np.clip(np.searchsorted(ts, t, side="right") - 1, 0, ts.size - 2)

    def _position_derivatives(self, t):
        ts, xs, ys, _ = self._arrays
        tc = np.clip(t, ts[0], ts[-1])
        p = np.column_stack([np.interp(tc, ts, xs), np.interp(tc, ts, ys)])
        i = self._segment(tc)
        dt = ts[i + 1] - ts[i]
        dp = np.column_stack([(xs[i + 1] - xs[i]) / dt, (ys[i + 1] - ys[i]) / dt])
        return p, dp, np.zeros_like(p)

    def pose(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        p, _, _ = self._position_derivatives(t)
        ts = self._arrays[0]
        heading = np.interp(np.clip(t, ts[0], ts[-1]), ts, self._vertex_heading)
        return np.column_stack([p, heading])

    def twist(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        ts, _, _, seg_w = self._arrays
        _, dp, _ = self._position_derivatives(t)
        heading = self.pose(t)[:, 2]
        along = dp[:, 0] * np.cos(heading) + dp[:, 1] * np.sin(heading)
        v = np.where(along < 0.0, -1.0, 1.0) * np.hypot(dp[:, 0], dp[:, 1])  # [m/s], signed
        w = seg_w[self._segment(np.clip(t, ts[0], ts[-1]))]
        outside = (t < ts[0]) | (t > ts[-1])
        return np.where(outside, 0.0, v), np.where(outside, 0.0, w)


def load_samples_csv(path: str) -> dict:
    """Read a CSV with a header naming columns ``t, x, y`` and optionally ``theta``."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"{path}: no rows")
    missing = [c for c in ("t", "x", "y") if c not in rows[0]]
    if missing:
        raise ValueError(f"{path}: missing column(s) {missing}; "
                         "header must name t, x, y [, theta]")
    columns = ["t", "x", "y"] + (["theta"] if "theta" in rows[0] else [])
    out = {c: [] for c in columns}
    for line, row in enumerate(rows, start=2):
        for c in columns:
            cell = row.get(c)
            try:
                out[c].append(float(cell))
            except (TypeError, ValueError):
                raise ValueError(f"{path}: line {line}: column {c!r} is {cell!r}, "
                                 "not a number") from None
    return out
