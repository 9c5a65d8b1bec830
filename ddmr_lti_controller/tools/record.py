"""
``ddmr-record``: record a run into one rosbag2 bag with a single MCAP file.

::

    ddmr-record -o RUN [--controller lti_controller] [--cmd-type auto|twist|stamped]
                [--duration S] [--ros-args -r __ns:=/robot_1]

writes the directory ``RUN`` (rosbag2 metadata and ``RUN.mcap``, written by the
`rosbags <https://pypi.org/project/rosbags/>`_ library: ``ros2 bag info RUN`` and
``ros2 bag play RUN`` read it, Foxglove opens ``RUN/RUN.mcap``) of the topics of one
robot, relative to the namespace:

============================  ==========================  =================================
topic                         type                        what
============================  ==========================  =================================
``odom``                      nav_msgs/Odometry           the driver's (simulator's) pose
``cmd_vel``                   Twist or TwistStamped       the command the robot receives
``<controller>/reference``    nav_msgs/Path (latched)     a reference sent on the topic
``<controller>/desired_path`` nav_msgs/Path (latched)     the reference in force
``<controller>/tracking_error`` std_msgs/Float64          position error [m] per command
``<controller>/wheel_speeds`` std_msgs/Float64MultiArray  ``[u_R, u_L]`` [rad/s]
``<controller>/driven_pose``  geometry_msgs/PoseStamped   the driven path, pose by pose
``<controller>/gains``        std_msgs/String (latched)   the gains file in force, header
============================  ==========================  =================================

Messages are recorded as they arrive (their serialised bytes, stamped with this node's
clock), by a thread of their own, so a slow disk never delays the robot's topics; the
queue between them holds at most :data:`MAX_QUEUED_BYTES`, and a message larger than
:data:`MAX_MESSAGE_BYTES` is not recorded (each drop is counted and said). The bag is
written as ``RUN.partial`` and renamed to ``RUN`` once closed and synced, so ``RUN`` is
never half-written. Ctrl-C, SIGTERM or ``--duration`` end the recording; then
``ddmr-plot RUN -o run.png`` draws it.
"""
from __future__ import annotations

import argparse
import importlib
import os
import queue
import shutil
import sys
import threading

from ..constants import EXIT_BAD_INPUT
from ..gains import atomic_write_text

#: The recorder's topics: (name relative to the namespace, or to the controller with "~",
#: type, latched). ``cmd_vel``'s type is chosen at the start (--cmd-type).
TOPICS = (("odom", "nav_msgs/msg/Odometry", False),
          ("~/reference", "nav_msgs/msg/Path", True),
          ("~/desired_path", "nav_msgs/msg/Path", True),
          ("~/tracking_error", "std_msgs/msg/Float64", False),
          ("~/wheel_speeds", "std_msgs/msg/Float64MultiArray", False),
          ("~/driven_pose", "geometry_msgs/msg/PoseStamped", False),
          ("~/gains", "std_msgs/msg/String", True))
CMD_TYPES = {"twist": "geometry_msgs/msg/Twist", "stamped": "geometry_msgs/msg/TwistStamped"}
#: Largest serialised message [bytes] recorded (a Path of ~190,000 poses).
MAX_MESSAGE_BYTES = 16 * 2**20
#: Most bytes waiting between the subscriptions and the writing thread.
MAX_QUEUED_BYTES = 64 * 2**20
#: Storage of rosbags' writer: the rosbag2 metadata version.
BAG_VERSION = 8
#: Suffix of the bag while it is written (RUN.partial/RUN.partial.mcap).
PARTIAL = ".partial"


class BagSink:
    """
    The writing side, without ROS: ``put()`` from any thread, one thread writes the bag.

    Parameters
    ----------
    path : str
        The bag directory to create; it must not exist. Written as ``path + '.partial'``
        and renamed by :meth:`close`.

    Raises
    ------
    OSError
        When the bag cannot be created (it exists, or its folder is missing or unwritable).

    """

    def __init__(self, path: str):
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        self.path = os.path.abspath(path)
        self.partial = self.path + PARTIAL
        if os.path.lexists(self.path):
            raise FileExistsError(f"{path} exists: give another name, or remove it")
        folder = os.path.dirname(self.path)
        if not os.path.isdir(folder):
            raise FileNotFoundError(f"{path}: its folder {folder} does not exist")
        if not os.access(folder, os.W_OK | os.X_OK):
            raise PermissionError(f"{path}: its folder {folder} is not writable")
        if os.path.lexists(self.partial):  # the leftover of a recording that was killed
            shutil.rmtree(self.partial)
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        self._writer = Writer(self.partial, version=BAG_VERSION,
                              storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections: dict = {}
        self._queue: queue.Queue = queue.Queue()
        self._queued = 0  # bytes in the queue
        self._lock = threading.Lock()
        self.dropped = {"too large": 0, "queue full": 0}
        self.written = 0
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="ddmr_record_writer",
                                        daemon=True)
        self._thread.start()

    def put(self, topic: str, msgtype: str, stamp_ns: int, data: bytes) -> bool:
        """Queue one serialised message; False (and counted) when it is dropped."""
        size = len(data)
        if size > MAX_MESSAGE_BYTES:
            self.dropped["too large"] += 1
            return False
        with self._lock:
            if self._queued + size > MAX_QUEUED_BYTES:
                self.dropped["queue full"] += 1
                return False
            self._queued += size
        self._queue.put((topic, msgtype, int(stamp_ns), bytes(data)))
        return True

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            topic, msgtype, stamp_ns, data = item
            with self._lock:
                self._queued -= len(data)
            if self.error is not None:
                continue
            try:
                conn = self._connections.get(topic)
                if conn is None:
                    conn = self._writer.add_connection(topic, msgtype,
                                                       typestore=self._typestore)
                    self._connections[topic] = conn
                self._writer.write(conn, stamp_ns, data)
                self.written += 1
            except Exception as exc:  # noqa: BLE001 - said at close, the robot goes on
                self.error = exc

    def close(self) -> str:
        """Write what is queued, close the bag, sync it and rename it; return its path."""
        self._queue.put(None)
        self._thread.join()
        self._writer.close()
        for name in os.listdir(self.partial):
            with open(os.path.join(self.partial, name), "rb") as fh:
                os.fsync(fh.fileno())
        base = os.path.basename(self.path)
        for name in os.listdir(self.partial):  # RUN.partial.mcap -> RUN.mcap
            if name.startswith(base + PARTIAL):
                os.replace(os.path.join(self.partial, name),
                           os.path.join(self.partial, base + name[len(base + PARTIAL):]))
        self._rename_in_metadata(base)
        os.replace(self.partial, self.path)
        fd = os.open(os.path.dirname(self.path), os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        if self.error is not None:
            raise OSError(f"writing {self.path} failed: {self.error}")
        return self.path

    def _rename_in_metadata(self, base: str) -> None:
        """Name the storage file ``RUN.mcap`` in the metadata too (it was written partial)."""
        meta = os.path.join(self.partial, "metadata.yaml")
        with open(meta, encoding="utf-8") as fh:
            text = fh.read()
        atomic_write_text(meta, text.replace(base + PARTIAL + ".", base + "."))


def make_node(sink: BagSink, controller: str, cmd_type: str, duration: float | None):
    """Create the recording node: raw subscriptions into ``sink`` (module docstring)."""
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    def get_message(kind: str):
        """Return the message class of ``pkg/msg/Name``."""
        package, _, name = kind.split("/")
        return getattr(importlib.import_module(f"{package}.msg"), name)

    class Recorder(Node):
        """The node of :func:`make_node`."""

        def __init__(self):
            super().__init__("ddmr_record")
            self._subs = []
            self._heard: set = set()  # topics with a message so far
            self.cmd_type = None
            topics = [(name.replace("~", controller, 1), kind, latched)
                      for name, kind, latched in TOPICS]
            for name, kind, latched in topics:
                self._subscribe(name, kind, latched)
            self._cmd_timer = None
            if cmd_type == "auto":
                self._cmd_timer = self.create_timer(0.2, self._choose_cmd_type)
            else:
                self._subscribe_cmd(CMD_TYPES[cmd_type])
            if duration is not None:
                self._end = self.create_timer(float(duration), self._on_end)
            self.get_logger().info(f"recording into {sink.partial} (renamed {sink.path} at "
                                   "the end): " + ", ".join(t for t, _, _ in topics))

        def _qos(self, latched: bool) -> QoSProfile:
            return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1 if latched else 100,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                          else DurabilityPolicy.VOLATILE))

        def _subscribe(self, name: str, kind: str, latched: bool) -> None:
            topic = self.resolve_topic_name(name)  # namespace and remapping applied

            def on_message(data: bytes) -> None:
                stamp = self.get_clock().now().nanoseconds
                if topic not in self._heard:
                    self._heard.add(topic)
                    self.get_logger().info(f"first message on {topic}")
                sink.put(topic, kind, stamp, data)

            self._subs.append(self.create_subscription(get_message(kind), name, on_message,
                                                       self._qos(latched), raw=True))

        def _subscribe_cmd(self, kind: str) -> None:
            self.cmd_type = kind
            self._subscribe("cmd_vel", kind, False)
            self.get_logger().info(f"cmd_vel recorded as {kind}")

        def _choose_cmd_type(self) -> None:
            """--cmd-type auto: take cmd_vel's type from its publishers, or its subscribers."""
            topic = self.resolve_topic_name("cmd_vel")
            found = [i.topic_type for i in self.get_publishers_info_by_topic(topic)]
            found = found or [i.topic_type for i in self.get_subscriptions_info_by_topic(topic)
                              if i.node_name != self.get_name()]
            kinds = [k for k in found if k in CMD_TYPES.values()]
            if kinds:
                self._cmd_timer.cancel()
                self._subscribe_cmd(kinds[0])

        def _on_end(self) -> None:
            self.get_logger().info(f"--duration {duration} s reached: ending the recording")
            self._end.cancel()
            self.context.try_shutdown()

    return Recorder()


def main(argv=None) -> int:
    """Entry point of ``ddmr-record``; returns the exit code."""
    from rclpy.utilities import remove_ros_args

    from ..ros.run import run_node

    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="ddmr-record", description=(
        "Record odom, cmd_vel and the controller's reference, tracking error, wheel speeds, "
        "gains and driven path into one rosbag2 bag with an MCAP file."))
    ap.add_argument("-o", "--output", required=True,
                    help="bag directory to create (must not exist); holds OUTPUT.mcap")
    ap.add_argument("--controller", default="lti_controller",
                    help="the controller's node name (its ~/ topics; default lti_controller)")
    ap.add_argument("--cmd-type", choices=("auto",) + tuple(CMD_TYPES), default="auto",
                    help="cmd_vel's type: auto (from the graph), twist or stamped")
    ap.add_argument("--duration", type=float, default=None,
                    help="end the recording after this many seconds (default: at Ctrl-C)")
    args = ap.parse_args(remove_ros_args(["ddmr-record"] + argv)[1:])
    if args.duration is not None and not (args.duration > 0 and args.duration < 1e7):
        print(f"ddmr-record: --duration must be a positive number of seconds, got "
              f"{args.duration}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not args.controller or any(c in args.controller for c in "~{} "):
        print(f"ddmr-record: --controller must be a node name, got {args.controller!r}",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        sink = BagSink(args.output)
    except OSError as exc:
        print(f"ddmr-record: cannot record: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    code = run_node("ddmr-record", lambda: make_node(sink, args.controller, args.cmd_type,
                                                     args.duration),
                    args=["ddmr-record"] + argv)
    try:
        path = sink.close()
    except Exception as exc:  # noqa: BLE001 - rosbags' WriterError too: said, exit code 2
        print(f"ddmr-record: closing {args.output} failed: {type(exc).__name__}: {exc}",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    drops = {k: v for k, v in sink.dropped.items() if v}
    print(f"ddmr-record: {sink.written} messages in {path}"
          + (f"; not recorded: {drops}" if drops else ""), file=sys.stderr)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
