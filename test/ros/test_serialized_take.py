"""
The GIL-free take of ``~/reference`` (:mod:`ddmr_lti_controller.ros.serialized_take`).

* rcl can be bound in this venv, so the controller uses this take and not rclpy's;
* nothing to take gives ``None``; a message gives its exact serialised bytes, the same
  bytes rclpy's own raw take gives; a message over the bound gives its length and no
  bytes, and the buffer is released;
* no executor runs a callback of the subscription: only this take reads it;
* the ``~/reference`` of a controller node is served this way.
"""
from __future__ import annotations

import time

import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.msg import Path  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

from ddmr_lti_controller.ros import serialized_take as st  # noqa: E402
from ddmr_lti_controller.ros.qos import latched_qos  # noqa: E402
from ros_helpers import WAIT, write_shipped_gains  # noqa: E402


def path_bytes(n: int) -> bytes:
    """Return a Path of ``n`` distinct poses, serialised."""
    msg = Path()
    msg.header.frame_id = "odom"
    for k in range(n):
        ps = PoseStamped()
        ps.header.frame_id = "odom"
        ps.pose.position.x = 0.01 * k
        msg.poses.append(ps)
    return serialize_message(msg)


def take_within(taker, deadline_s: float = WAIT):
    """Poll ``taker.take()`` until it gives something (deadline ``deadline_s``)."""
    deadline = time.monotonic() + deadline_s
    while time.monotonic() < deadline:
        taken = taker.take()
        if taken is not None:
            return taken
        time.sleep(0.005)
    raise AssertionError("nothing taken before the deadline")


@pytest.fixture
def pair(ros_context):
    """Yield (publisher, subscription in NeverExecuted, executor spinning the node)."""
    node = rclpy.create_node("serialized_take_test", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    ran = []
    sub = node.create_subscription(Path, "taken", ran.append, latched_qos(), raw=True,
                                   callback_group=st.NeverExecuted())
    pub = node.create_publisher(Path, "taken", latched_qos())
    try:
        yield pub, sub, executor, ran
    finally:
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown()


def test_rcl_is_bound_here():
    assert st.available() == ""


def test_take_gives_nothing_then_the_exact_bytes_then_nothing(pair):
    pub, sub, executor, ran = pair
    taker = st.SerializedTake(sub, max_bytes=1 << 20)
    assert taker.take() is None
    data = path_bytes(50)
    pub.publish(data)
    length, got = take_within(taker)
    assert (length, got) == (len(data), data)
    assert taker.take() is None  # depth 1, taken once
    for _ in range(20):  # an executor never runs the subscription's callback
        executor.spin_once(timeout_sec=0.01)
    assert ran == []
    taker.close()
    taker.close()  # idempotent


def test_a_message_over_the_bound_is_dropped_uncopied_and_the_buffer_released(pair):
    pub, sub, _, _ = pair
    small, large = path_bytes(3), path_bytes(5000)
    taker = st.SerializedTake(sub, max_bytes=len(small))
    pub.publish(large)
    length, got = take_within(taker)
    assert (length, got) == (len(large), None)
    assert taker._array.buffer_capacity == 0  # the large buffer is gone
    pub.publish(small)  # the same taker goes on taking
    assert take_within(taker) == (len(small), small)
    taker.close()


def test_the_bytes_are_those_of_rclpys_own_raw_take(ros_context):
    node = rclpy.create_node("serialized_take_twin", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    by_rclpy = []
    node.create_subscription(Path, "twin", by_rclpy.append, latched_qos(), raw=True)
    ours = node.create_subscription(Path, "twin", lambda _b: None, latched_qos(), raw=True,
                                    callback_group=st.NeverExecuted())
    pub = node.create_publisher(Path, "twin", latched_qos())
    try:
        taker = st.SerializedTake(ours, max_bytes=1 << 20)
        pub.publish(path_bytes(7))
        _, got = take_within(taker)
        deadline = time.monotonic() + WAIT
        while not by_rclpy and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        assert by_rclpy == [got]
        taker.close()
    finally:
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown()


def test_the_controllers_reference_is_taken_this_way(harness, tmp_path):
    node = harness.start(gains_file=write_shipped_gains(tmp_path), reference_topic=True)
    reference = node._reference_input
    assert isinstance(reference._taker, st.SerializedTake)
    assert isinstance(reference._sub.callback_group, st.NeverExecuted)


def test_the_subscriptions_qos_event_handlers_still_run(pair):
    _, sub, _, _ = pair
    assert sub.event_handlers  # rclpy put them in the subscription's group
    for handler in sub.event_handlers:
        assert sub.callback_group.can_execute(handler)
    assert not sub.callback_group.can_execute(sub)


def test_under_an_executor_that_ignores_groups_paths_still_reach_the_input(ros_context):
    """The EventsExecutor of rclpy takes the Paths itself: the input gets them by callback."""
    import threading

    from rclpy.experimental import EventsExecutor

    from ddmr_lti_controller.ros.reference_topic import ReferenceTopic

    node = rclpy.create_node("reference_input_events", context=ros_context)
    client = rclpy.create_node("reference_input_client", context=ros_context)
    executor = EventsExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(client)
    reference = ReferenceTopic(node, core=None, frame=lambda: "odom", lock=threading.RLock(),
                               max_poses=10)
    pub = client.create_publisher(Path, "/reference_input_events/reference", latched_qos())
    try:
        pub.publish(path_bytes(1000))  # over the size bound of 10 poses
        deadline = time.monotonic() + WAIT
        while reference.received == 0 and time.monotonic() < deadline:  # counted last
            executor.spin_once(timeout_sec=0.01)
        assert reference.refused_by_size == 1 and reference.received == 1
    finally:
        reference.close()
        executor.remove_node(client)
        executor.remove_node(node)
        client.destroy_node()
        node.destroy_node()
        executor.shutdown()
