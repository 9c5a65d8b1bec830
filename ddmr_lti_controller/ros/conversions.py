"""
Messages <-> arrays: the only place where ROS messages are built or read as numbers.

Stamps are integer nanoseconds (``builtin_interfaces/Time`` holds ``sec`` and
``nanosec``); poses are ``[x m, y m, theta rad]`` in the odometry frame (REP 103,
REP 105: ``odom`` -> ``base_link``), the yaw a rotation about +z.
"""
from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry

from rclpy.serialization import serialize_message

from ..constants import NS_PER_S
from .param_table import MAX_NAME_LENGTH
from .path_message import PathMessageError, parse_path
from .. import model
from ..odometry import quaternion_yaws
from ..reference import ReferenceError, TimedReference


def stamp_to_ns(stamp) -> int:
    """``builtin_interfaces/Time`` -> integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    """Integer nanoseconds (>= 0) -> ``builtin_interfaces/Time``."""
    ns = int(ns)
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def seconds_to_ns(t: float) -> int:
    """Seconds -> integer nanoseconds, rounded (``k h`` computed afresh, no accumulation)."""
    return round(float(t) * NS_PER_S)


def odometry_values(msg: Odometry) -> np.ndarray:
    """
    Return the 13 numbers of an odometry message that the controller checks.

    In the order of :data:`ddmr_lti_controller.odometry.ODOMETRY_FIELDS`: position
    (x, y, z) [m], orientation quaternion (x, y, z, w), linear (x, y, z) [m/s] and
    angular (x, y, z) [rad/s] twist.
    """
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    return np.array([p.x, p.y, p.z, o.x, o.y, o.z, o.w, lin.x, lin.y, lin.z, ang.x, ang.y, ang.z],
                    dtype=float)


def odometry_pose(msg: Odometry) -> np.ndarray:
    """``[x, y, yaw]`` of an odometry message (yaw in (-pi, pi]; no checks)."""
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    return np.array([p.x, p.y, model.yaw_from_quaternion(o.x, o.y, o.z, o.w)])


def odometry_twist(msg: Odometry) -> tuple[float, float]:
    """``(v [m/s], omega [rad/s])`` of an odometry message."""
    return float(msg.twist.twist.linear.x), float(msg.twist.twist.angular.z)


def odometry_msg(pose, stamp_ns: int, v: float = 0.0, omega: float = 0.0,
                 frame_id: str = "odom", child_frame_id: str = "base_link",
                 sigma=(0.0, 0.0), quaternion=None) -> Odometry:
    """
    Build ``nav_msgs/Odometry`` for a planar pose and body twist.

    Parameters
    ----------
    pose : sequence (3,)
        ``[x m, y m, theta rad]``; the heading may be continuous (folded by the quaternion).
    stamp_ns : int
        Header stamp [ns].
    v, omega : float
        Body twist [m/s], [rad/s] in ``child_frame_id``.
    frame_id, child_frame_id : str
        Header frame and child frame of the message.
    sigma : sequence (2,)
        ``[sigma_position m, sigma_heading rad]``: the pose covariance diagonal.
    quaternion : sequence (4,) or None
        ``(x, y, z, w)`` in place of the yaw's (tests send odd quaternions).

    """
    msg = Odometry()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id, msg.child_frame_id = frame_id, child_frame_id
    msg.pose.pose.position.x, msg.pose.pose.position.y = float(pose[0]), float(pose[1])
    o = msg.pose.pose.orientation
    quat = model.quaternion_from_yaw(pose[2]) if quaternion is None else quaternion
    o.x, o.y, o.z, o.w = (float(c) for c in quat)
    cov = [0.0] * 36  # row-major (x, y, z, rot x, rot y, rot z)
    cov[0] = cov[7] = float(sigma[0]) ** 2   # [m^2]
    cov[35] = float(sigma[1]) ** 2           # [rad^2]
    msg.pose.covariance = cov
    msg.twist.twist.linear.x, msg.twist.twist.angular.z = float(v), float(omega)
    return msg


def twist_msg(v: float, omega: float, stamp_ns=None, frame_id: str = "base_link"):
    """``Twist`` of ``(v, omega)``; ``TwistStamped`` when ``stamp_ns`` is given."""
    twist = Twist()
    twist.linear.x, twist.angular.z = float(v), float(omega)
    if stamp_ns is None:
        return twist
    msg = TwistStamped()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.twist = twist
    return msg


def twist_values(msg) -> tuple[float, float]:
    """``(v, omega)`` of a ``Twist`` or ``TwistStamped`` command."""
    twist = msg.twist if isinstance(msg, TwistStamped) else msg
    return float(twist.linear.x), float(twist.angular.z)


def pose_stamped(pose, stamp, frame_id: str) -> PoseStamped:
    """``PoseStamped`` of ``[x, y, theta]`` (``stamp`` a ``Time`` message)."""
    ps = PoseStamped()
    ps.header.stamp, ps.header.frame_id = stamp, frame_id
    ps.pose.position.x, ps.pose.position.y = float(pose[0]), float(pose[1])
    o = ps.pose.orientation
    o.x, o.y, o.z, o.w = model.quaternion_from_yaw(pose[2])
    return ps


def path_reference(msg, frame_id: str, max_poses: int = 10_000_000) -> TimedReference:
    """
    Return the :class:`~ddmr_lti_controller.reference.TimedReference` of a nav_msgs/Path.

    ``msg`` is the serialised Path (the bytes of a raw subscription) or a Path message
    (serialised first). One PoseStamped per sample, each with its absolute stamp, all in
    ``frame_id``; at most ``max_poses`` of them. The bytes are read into arrays by
    :func:`path_message.parse_path`, without a Python object per pose.

    Raises
    ------
    ReferenceError
        For malformed bytes or more than ``max_poses`` poses, a frame other than
        ``frame_id`` (the Path's or a pose's), a non-finite position or quaternion, a
        zero-norm quaternion, or what :class:`TimedReference` refuses (fewer than 2
        poses, stamps that do not increase, a position beyond 1e10 m). A quaternion is
        normalised before its yaw is taken, as for odometry.

    """
    data = msg if isinstance(msg, (bytes, bytearray, memoryview)) else serialize_message(msg)
    try:
        path = parse_path(bytes(data), max_poses, MAX_NAME_LENGTH)
    except PathMessageError as exc:
        raise ReferenceError(f"not a valid nav_msgs/Path: {exc}") from None
    if path.frame_id != frame_id:
        raise ReferenceError(f"frame {path.frame_id[:40]!r} is not {frame_id!r}")
    others = [f for f in path.pose_frames if f not in ("", frame_id)]
    if others:
        raise ReferenceError(f"a pose is in frame {others[0][:40]!r}, not {frame_id!r}")
    xy = path.positions[:, :2]
    finite = np.all(np.isfinite(xy), axis=1)
    if not np.all(finite):
        i = int(np.flatnonzero(~finite)[0])
        raise ReferenceError(f"pose {i} has a non-finite position ({xy[i, 0]}, {xy[i, 1]})")
    yaws, bad, reason = quaternion_yaws(path.quaternions)
    if bad is not None:
        raise ReferenceError(f"pose {bad}: {reason}")
    return TimedReference(path.stamps_ns, np.column_stack([xy, yaws]))


def reference_path(stamps_ns, poses, frame_id: str = "odom"):
    """Return a nav_msgs/Path of poses ``[x, y, theta]`` at absolute stamps [ns]."""
    from nav_msgs.msg import Path

    msg = Path()
    msg.header.frame_id = frame_id
    msg.header.stamp = ns_to_stamp(stamps_ns[0])
    msg.poses = [pose_stamped(q, ns_to_stamp(ns), frame_id) for ns, q in zip(stamps_ns, poses)]
    return msg
