"""
The controller's tracking output for RViz/Foxglove: desired path, driven path, error.

Published when the controller has a source of reference (``scenario_file`` or
``reference_topic``): ``~/desired_path`` (nav_msgs/Path, latched; sent at the first
command and again whenever a new reference replaces the one in force), ``~/driven_path``
(the measured poses the commands answered, while someone subscribes; the law may run at
the pose predicted from them), ``~/driven_pose`` (geometry_msgs/PoseStamped, one per
command: what a recorder keeps; a timer repeats the latest odometry's) and
``~/tracking_error`` (std_msgs/Float64,
the position error [m] to the reference in force at the odometry's stamp; not published
while the reference has not started). Each is sent only while it has a subscriber
(``~/desired_path`` always). A desired path of more than
:data:`MAX_DESIRED_POSES` samples is shown decimated (first and last sample kept), so a
long reference costs the control loop no more than a short one.
"""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from std_msgs.msg import Float64

from . import conversions as cv
from .qos import latched_qos, reliable_qos

#: Longest ``~/driven_path`` [poses]; older poses are dropped.
MAX_PATH_POSES = 10_000
#: Most poses of ``~/desired_path``; a longer reference is shown decimated.
MAX_DESIRED_POSES = 1_000


def decimated(n: int, most: int = MAX_DESIRED_POSES) -> np.ndarray:
    """Return the indices of at most ``most`` of ``n`` samples, evenly spread, ends kept."""
    if n <= most:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, most)).astype(np.int64))


class TrackingOutput:
    """Publishers of the three topics on ``node``."""

    def __init__(self, node):
        self._desired_pub = node.create_publisher(Path, "~/desired_path", latched_qos())
        self._driven_pub = node.create_publisher(Path, "~/driven_path", reliable_qos())
        self._pose_pub = node.create_publisher(PoseStamped, "~/driven_pose", reliable_qos())
        self._error_pub = node.create_publisher(Float64, "~/tracking_error", reliable_qos())
        self._driven = Path()
        self._desired_of = object()  # the reference whose desired path was sent

    def publish(self, pose, stamp_ns: int, first_stamp_ns: int, reference, frame: str) -> None:
        """Publish one commanded pose ``[x, y, theta]`` against ``reference`` (or None)."""
        stamp = cv.ns_to_stamp(stamp_ns)
        if reference is not None and reference is not self._desired_of:
            self._desired_of = reference
            stamps, poses = reference.samples_ns(first_stamp_ns)
            keep = decimated(len(stamps))
            self._desired_pub.publish(cv.reference_path(np.asarray(stamps)[keep],
                                                        np.asarray(poses)[keep], frame))
        # each message is built and sent only while someone listens: a fleet of robots
        # nobody watches costs the control loop no message here
        path_wanted = self._driven_pub.get_subscription_count() > 0
        if path_wanted or self._pose_pub.get_subscription_count() > 0:
            driven = cv.pose_stamped(pose, stamp, frame)
            self._pose_pub.publish(driven)
            if path_wanted:  # the path of the poses since someone subscribed, serialised
                self._driven.header.frame_id, self._driven.header.stamp = frame, stamp
                self._driven.poses.append(driven)
                if len(self._driven.poses) > MAX_PATH_POSES:
                    del self._driven.poses[0]
                self._driven_pub.publish(self._driven)
        if reference is not None and self._error_pub.get_subscription_count() > 0:
            desired = reference.pose(stamp_ns, first_stamp_ns)
            if desired is not None:
                self._error_pub.publish(Float64(data=float(np.hypot(*(pose[:2] - desired[:2])))))
