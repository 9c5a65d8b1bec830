"""
The controller's tracking output for RViz/Foxglove: desired path, driven path, error.

Published only when the controller has a reference (``scenario_file``):
``~/desired_path`` (nav_msgs/Path, latched, once), ``~/driven_path`` (the poses the
commands were computed from) and ``~/tracking_error`` (std_msgs/Float64, the position
error to the reference at the odometry's reference time [m]).
"""
from __future__ import annotations

import numpy as np
from nav_msgs.msg import Path
from std_msgs.msg import Float64

from . import conversions as cv
from .qos import latched_qos, reliable_qos

#: Longest ``~/driven_path`` [poses]; older poses are dropped.
MAX_PATH_POSES = 10_000


class TrackingOutput:
    """Publishers of the three topics on ``node`` for a scenario's reference."""

    def __init__(self, node, scenario):
        self.scenario = scenario
        self._desired_pub = node.create_publisher(Path, "~/desired_path", latched_qos())
        self._driven_pub = node.create_publisher(Path, "~/driven_path", reliable_qos())
        self._error_pub = node.create_publisher(Float64, "~/tracking_error", reliable_qos())
        self._driven = Path()

    def publish(self, pose, stamp_ns: int, first_stamp_ns: int, frame: str) -> None:
        """Publish one commanded pose ``[x, y, theta]`` (``t = 0`` at ``first_stamp_ns``)."""
        stamp = cv.ns_to_stamp(stamp_ns)
        t = (int(stamp_ns) - int(first_stamp_ns)) / cv.NS_PER_S  # [s], the scenario's time
        if not self._driven.poses:  # first command: the whole desired path, once (latched)
            desired = Path()
            desired.header.frame_id, desired.header.stamp = frame, stamp
            desired.poses = [
                cv.pose_stamped(q, cv.ns_to_stamp(first_stamp_ns + cv.seconds_to_ns(tk)), frame)
                for tk, q in zip(self.scenario.times, self.scenario.reference())]
            self._desired_pub.publish(desired)
        self._driven.header.frame_id, self._driven.header.stamp = frame, stamp
        self._driven.poses.append(cv.pose_stamped(pose, stamp, frame))
        if len(self._driven.poses) > MAX_PATH_POSES:
            del self._driven.poses[0]
        # the whole path is serialised at every publish: skip it when nobody listens
        if self._driven_pub.get_subscription_count() > 0:
            self._driven_pub.publish(self._driven)
        q_ref = self.scenario.trajectory.pose(np.array([t]))[0]
        self._error_pub.publish(Float64(data=float(np.hypot(*(pose[:2] - q_ref[:2])))))
