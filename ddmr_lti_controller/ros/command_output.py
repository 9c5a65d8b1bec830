"""
The controller's command output: ``cmd_vel`` and ``~/wheel_speeds``.

``cmd_vel`` is geometry_msgs/Twist, or TwistStamped (frame ``base_frame``) with
``use_stamped``; reliable, keep-last ``odom_queue_depth``. ``~/wheel_speeds`` is
std_msgs/Float64MultiArray ``[u_R, u_L]`` [rad/s]. Every command comes from
:class:`~ddmr_lti_controller.controller.ControllerCore`, which guarantees it finite and
within ``+-max_wheel_speed``.
"""
from __future__ import annotations

from typing import Callable, Optional

from geometry_msgs.msg import Twist, TwistStamped
from std_msgs.msg import Float64MultiArray

from . import conversions as cv
from .qos import reliable_qos
from ..controller import Command


#: Characters of a name from the ROS graph (another participant's) a log line shows at most.
NAME_SHOWN = 64


def shown(text: str) -> str:
    """Return ``text`` from another participant as a log line may show it: quoted, bounded."""
    return repr(text[:NAME_SHOWN]) + ("..." if len(text) > NAME_SHOWN else "")


def endpoint_name(info) -> str:
    """Return the node of a graph endpoint as ``/namespace/name``, or that it is unknown."""
    if not info.node_name or info.node_name == "_NODE_NAME_UNKNOWN_":
        return "(a participant without a ROS node)"
    return info.node_namespace.rstrip("/") + "/" + info.node_name


class CommandOutput:
    """Publishers of ``node``'s commands, with the counters the tests and tools read."""

    def __init__(self, node, stamped: bool, depth: int, base_frame: Callable[[], str]):
        self._node, self._stamped, self._base_frame = node, stamped, base_frame
        self._cmd_pub = node.create_publisher(TwistStamped if stamped else Twist, "cmd_vel",
                                              reliable_qos(depth))
        self._wheel_pub = node.create_publisher(Float64MultiArray, "~/wheel_speeds",
                                                reliable_qos())
        self.command_count = 0  # commands published (keep-alives not counted)
        self.keepalive_count = 0  # keep-alive re-publications (trigger timer)
        self.last_command: Optional[Command] = None

    @property
    def message_type(self) -> str:
        """Name the type this controller publishes on ``cmd_vel`` (``pkg/msg/Type``)."""
        return "geometry_msgs/msg/TwistStamped" if self._stamped else "geometry_msgs/msg/Twist"

    def other_type_subscribers(self) -> list:
        """
        Return ``(node, type)`` of every ``cmd_vel`` subscriber that takes another type.

        Such a subscriber (a Jazzy diff_drive_controller wants TwistStamped, the e-puck2
        driver Twist) shares the topic name but never matches, so it receives nothing.
        """
        out = []
        for info in self._node.get_subscriptions_info_by_topic(self._cmd_pub.topic_name):
            if info.topic_type != self.message_type:
                out.append((endpoint_name(info), info.topic_type))
        return out

    def matched(self) -> bool:
        """Tell whether both topics have at least one subscriber (DDS discovery done)."""
        return (self._cmd_pub.get_subscription_count() > 0
                and self._wheel_pub.get_subscription_count() > 0)

    def publish(self, cmd: Command, stamp_ns: Optional[int] = None,
                keepalive: bool = False) -> None:
        """Publish ``cmd``; a TwistStamped carries ``stamp_ns`` (default: the node's clock)."""
        if self._stamped:
            stamp = stamp_ns if stamp_ns is not None else self._node.get_clock().now().nanoseconds
            msg = cv.twist_msg(cmd.v, cmd.omega, stamp, self._base_frame())
        else:
            msg = cv.twist_msg(cmd.v, cmd.omega)
        self._cmd_pub.publish(msg)
        if keepalive:
            self.keepalive_count += 1
            return
        if self._wheel_pub.get_subscription_count() > 0:  # no message built for nobody
            self._wheel_pub.publish(Float64MultiArray(data=[float(cmd.u[0]), float(cmd.u[1])]))
        self.command_count += 1
        self.last_command = cmd
