"""
Odometry as numbers: the 13 values the controller checks, and the yaw of a quaternion.

:func:`planar_pose` is the one check of an odometry message's numbers (finite, a
usable orientation); :func:`quaternion_yaws` the one rule for the heading of odometry
and of the poses of a reference Path; :func:`planar_odometry` builds the numbers from a
planar pose, as the nodes read them out of ``nav_msgs/Odometry``.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from . import model

#: Names of the 13 numbers of an odometry message, in the order :meth:`measure` takes them.
ODOMETRY_FIELDS = ("position.x", "position.y", "position.z", "orientation.x", "orientation.y",
                   "orientation.z", "orientation.w", "linear.x", "linear.y", "linear.z",
                   "angular.x", "angular.y", "angular.z")
#: A quaternion whose norm is below this is treated as zero (no orientation).
QUATERNION_MIN_NORM = 1e-9


def planar_odometry(pose, v: float = 0.0, omega: float = 0.0) -> np.ndarray:
    """
    Return the 13 numbers of planar odometry (:data:`ODOMETRY_FIELDS`) for a pose.

    ``pose`` is ``[x m, y m, theta rad]``; the twist is ``v`` [m/s] along the body's x and
    ``omega`` [rad/s] about z. What :meth:`controller.ControllerCore.command` takes, without a
    message (the nodes read the same numbers out of nav_msgs/Odometry).
    """
    x, y, theta = (float(c) for c in pose)
    return np.array([x, y, 0.0, *model.quaternion_from_yaw(theta), float(v), 0.0, 0.0,
                     0.0, 0.0, float(omega)])


def planar_pose(values) -> tuple[Optional[np.ndarray], Optional[str]]:
    """
    Return ``([x, y, yaw], None)`` for sane odometry numbers, else ``(None, reason)``.

    Parameters
    ----------
    values : sequence of 13 floats
        In the order of :data:`ODOMETRY_FIELDS`.

    """
    values = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(values)):
        bad = int(np.flatnonzero(~np.isfinite(values))[0])
        return None, f"non-finite odometry ({ODOMETRY_FIELDS[bad]} = {values[bad]})"
    yaw, reason = quaternion_yaw(values[3:7])
    if yaw is None:
        return None, reason
    return np.array([values[0], values[1], yaw]), None


def _distance(pose, position) -> float:
    """``|pose[:2] - position|`` [m]; inf where the difference overflows (a jump)."""
    with np.errstate(over="ignore", invalid="ignore"):  # 1e308 - (-1e308) -> inf
        return float(np.hypot(*(np.asarray(pose[:2]) - position)))


def quaternion_yaw(quat) -> tuple[Optional[float], Optional[str]]:
    """
    Return ``(yaw [rad], None)`` of a quaternion ``(x, y, z, w)``, normalised first.

    ``(None, reason)`` for a non-finite one or one of norm below
    :data:`QUATERNION_MIN_NORM` (no orientation). The rule of :func:`quaternion_yaws`
    for one quaternion (odometry).
    """
    yaws, bad, reason = quaternion_yaws(np.asarray(quat, dtype=float).reshape(1, 4))
    return (None, reason) if bad is not None else (float(yaws[0]), None)


def quaternion_yaws(quats) -> tuple[np.ndarray, Optional[int], Optional[str]]:
    """
    Return ``(yaws [rad] (n,), None, None)`` of quaternions ``(n, 4)`` ``(x, y, z, w)``.

    The one rule for odometry and for the poses of a reference Path: each quaternion is
    normalised first, its norm computed scaled by its largest entry, so that huge or tiny
    entries neither overflow nor underflow. ``(yaws, i, reason)`` names the first
    quaternion ``i`` that is not finite or has a norm below :data:`QUATERNION_MIN_NORM`.
    """
    quats = np.asarray(quats, dtype=float).reshape(-1, 4)
    finite = np.all(np.isfinite(quats), axis=1)
    if not np.all(finite):
        i = int(np.flatnonzero(~finite)[0])
        return np.zeros(0), i, f"non-finite orientation quaternion {quats[i].tolist()}"
    scale = np.max(np.abs(quats), axis=1)
    safe = np.where(scale > 0.0, scale, 1.0)
    unit = quats / safe[:, None]
    root = np.sqrt(np.sum(unit ** 2, axis=1))
    norm = np.where(scale > 0.0, scale * root, 0.0)
    small = ~(norm >= QUATERNION_MIN_NORM)
    if np.any(small):
        i = int(np.flatnonzero(small)[0])
        return np.zeros(0), i, f"zero-norm orientation quaternion (norm {norm[i]:.3g})"
    qx, qy, qz, qw = (unit / root[:, None]).T
    return model.yaw_from_quaternion(qx, qy, qz, qw), None, None
