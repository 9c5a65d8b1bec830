"""
Tests of :mod:`ddmr_lti_controller.ros.path_message` against rclpy's own serialization.

A Path is described here by a spec ``(frame_id, (sec, nanosec), poses)``, each pose
``(frame_id, (sec, nanosec), (px, py, pz, qx, qy, qz, qw))``. The spec becomes a
nav_msgs/Path (serialized by ``rclpy.serialization.serialize_message``, whose padding
bytes are not zeroed) or, for big-endian and malformed messages, bytes written by
:func:`encode`, a CDR writer of its own that follows the layout of the module docstring.
Floats are compared as their bits (NaN payloads, signed zeros).
"""
from __future__ import annotations

import struct
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from hypothesis import given, settings, strategies as st  # noqa: E402
from nav_msgs.msg import Path  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

from ddmr_lti_controller.ros import path_message as pm  # noqa: E402
from ddmr_lti_controller.ros.path_message import (PathMessageError, parse_path,  # noqa: E402
                                                  serialized_size_bound)
from ros_helpers import spin_until  # noqa: E402

NS = 1_000_000_000
MAX_POSES = 50
EXAMPLES = settings(max_examples=150, deadline=None)


# ------------------------------------------------------------------------- specs and messages

def from_bits(bits: int) -> float:
    """Return the float64 whose bits are ``bits``."""
    return struct.unpack("<d", struct.pack("<Q", bits))[0]


def to_bits(value: float) -> int:
    """Return the bits of the float64 ``value``."""
    return struct.unpack("<Q", struct.pack("<d", value))[0]


def to_msg(spec) -> Path:
    """Return the nav_msgs/Path of a spec."""
    frame_id, (sec, nanosec), poses = spec
    msg = Path()
    msg.header.frame_id, msg.header.stamp = frame_id, Time(sec=sec, nanosec=nanosec)
    for frame, (s, ns), values in poses:
        ps = PoseStamped()
        ps.header.frame_id, ps.header.stamp = frame, Time(sec=s, nanosec=ns)
        p, o = ps.pose.position, ps.pose.orientation
        p.x, p.y, p.z, o.x, o.y, o.z, o.w = values
        msg.poses.append(ps)
    return msg


def encode(spec, order: str = "<", raw: bool = False) -> bytes:
    """
    Return a spec as CDR (zero padding) in byte order ``order`` ("<" or ">").

    With ``raw``, frame ids are bytes written as they are, their length field being
    their length (so a test chooses whether a NUL is there); otherwise str, encoded as
    UTF-8 with a NUL.
    """
    out = bytearray(b"\x00\x01\x00\x00" if order == "<" else b"\x00\x00\x00\x00")

    def align(n):
        out.extend(bytes(-(len(out) - 4) % n))

    def string(text):
        chars = text if raw else text.encode("utf-8") + b"\x00"
        out.extend(struct.pack(order + "I", len(chars)) + chars)

    def header(frame, stamp):
        align(4)
        out.extend(struct.pack(order + "iI", *stamp))
        string(frame)

    frame_id, stamp, poses = spec
    header(frame_id, stamp)
    align(4)
    out.extend(struct.pack(order + "I", len(poses)))
    for frame, pose_stamp, values in poses:
        header(frame, pose_stamp)
        align(8)
        out.extend(struct.pack(order + "7d", *values))
    return bytes(out)


def assert_parsed(result, spec) -> None:
    """Assert that ``result`` holds exactly the numbers and frame ids of ``spec``."""
    frame_id, (sec, nanosec), poses = spec
    n = len(poses)
    assert result.frame_id == frame_id
    assert result.stamp_ns == sec * NS + nanosec
    assert len(result) == n
    assert result.stamps_ns.dtype == np.int64 and result.stamps_ns.shape == (n,)
    assert result.stamps_ns.tolist() == [s * NS + ns for _, (s, ns), _ in poses]
    bits = np.array([[to_bits(v) for v in values] for _, _, values in poses],
                    dtype=np.uint64).reshape(n, 7)
    assert result.positions.dtype == np.float64 and result.positions.shape == (n, 3)
    assert result.quaternions.dtype == np.float64 and result.quaternions.shape == (n, 4)
    np.testing.assert_array_equal(result.positions.view(np.uint64), bits[:, :3])
    np.testing.assert_array_equal(result.quaternions.view(np.uint64), bits[:, 3:])
    assert result.pose_frames == tuple(sorted({frame for frame, _, _ in poses}))


def frame_bytes(spec) -> int:
    """Return the longest frame id of a spec, in UTF-8 bytes."""
    frame_id, _, poses = spec
    return max([len(frame_id.encode())] + [len(frame.encode()) for frame, _, _ in poses])


def pose(frame: str, i: int):
    """Return a simple pose of a spec: stamp ``i`` s, position ``(i, -i, 0.5)``."""
    return (frame, (i, 10 * i), (float(i), -float(i), 0.5, 0.0, 0.0, 0.6, 0.8))


# ------------------------------------------------------------------------- strategies

ALPHABET = "abdmo_/é"  # é: two bytes of UTF-8
frames = st.text(alphabet=ALPHABET, max_size=20)
nans = st.builds(lambda sign, payload: from_bits(sign << 63 | 0x7FF << 52 | payload),
                 st.integers(0, 1), st.integers(1, 2**52 - 1))  # quiet and signalling
doubles = st.floats(width=64) | nans | st.sampled_from([0.0, -0.0, np.inf, -np.inf])
stamps = st.tuples(st.integers(-2**31, 2**31 - 1), st.integers(0, 999_999_999))
pose_values = st.tuples(stamps, st.tuples(*[doubles] * 7))


@st.composite
def path_specs(draw, max_poses: int = MAX_POSES):
    """Draw a spec; its poses share one frame id, or ids of one length, or any ids."""
    n = draw(st.integers(0, max_poses))
    mode = draw(st.sampled_from(["one frame", "one length", "any"]))
    if mode == "one frame":
        pose_frames = [draw(frames)] * n
    elif mode == "one length":
        length = draw(st.integers(0, 20))
        pose_frames = draw(st.lists(st.text("ab", min_size=length, max_size=length),
                                    min_size=n, max_size=n))
    else:
        pose_frames = draw(st.lists(frames, min_size=n, max_size=n))
    values = draw(st.lists(pose_values, min_size=n, max_size=n))
    poses = [(frame, stamp, v) for frame, (stamp, v) in zip(pose_frames, values)]
    return draw(frames), draw(stamps), poses


# ------------------------------------------------------------------------- the numbers

@EXAMPLES
@given(spec=path_specs())
def test_parse_returns_the_numbers_of_the_message(spec):
    data = serialize_message(to_msg(spec))
    assert_parsed(parse_path(data, MAX_POSES), spec)
    # the writer of this file agrees with rclpy on the size, and big endian reads the same
    assert len(encode(spec)) == len(data)
    assert_parsed(parse_path(encode(spec), MAX_POSES), spec)
    assert_parsed(parse_path(encode(spec, ">"), MAX_POSES), spec)
    # the limits: at the limit accepted, below it refused
    n, longest = len(spec[2]), frame_bytes(spec)
    assert_parsed(parse_path(data, n, longest), spec)
    assert len(data) <= serialized_size_bound(n, longest)
    if n:
        with pytest.raises(PathMessageError, match=f"more than max_poses = {n - 1}$"):
            parse_path(data, n - 1)
    if longest:
        with pytest.raises(PathMessageError, match=f"longer than {longest - 1}$"):
            parse_path(data, n, longest - 1)


def test_empty_path_is_24_bytes():
    data = serialize_message(Path())
    assert data[:4] == b"\x00\x01\x00\x00" and len(data) == 24
    result = parse_path(data, 0)
    assert_parsed(result, ("", (0, 0), []))
    assert result.positions.shape == (0, 3) and result.quaternions.shape == (0, 4)


def test_layout_offsets():
    """The layout of the module docstring, on an example with the header frame 'ab'."""
    spec = ("ab", (-5, 7), [pose("", 1), pose("odom", 2)])
    data = serialize_message(to_msg(spec))
    assert data[:4] == b"\x00\x01\x00\x00"
    assert struct.unpack_from("<iII", data, 4) == (-5, 7, 3) and data[16:19] == b"ab\x00"
    assert struct.unpack_from("<I", data, 20) == (2,)  # count at body offset 16
    assert struct.unpack_from("<iII", data, 24) == (1, 10, 1) and data[36] == 0
    assert struct.unpack_from("<7d", data, 44) == spec[2][0][2]  # body offset 40
    assert struct.unpack_from("<iII", data, 100) == (2, 20, 5) and data[112:117] == b"odom\0"
    assert struct.unpack_from("<7d", data, 124) == spec[2][1][2]  # body offset 120
    assert len(data) == 180


def test_nanosec_above_one_second_and_extreme_seconds():
    spec = ("", (-2**31, 2**32 - 1), [("", (2**31 - 1, 2**32 - 1), (1.0,) * 7)])
    assert_parsed(parse_path(serialize_message(to_msg(spec)), 1), spec)


def test_empty_string_of_length_zero_is_read_as_empty():
    spec = (b"", (0, 0), [(b"", (1, 2), (1.0,) * 7), (b"odom\x00", (3, 4), (2.0,) * 7)])
    result = parse_path(encode(spec, raw=True), 2)
    assert result.frame_id == "" and result.pose_frames == ("", "odom")
    assert result.stamps_ns.tolist() == [NS + 2, 3 * NS + 4]


def test_result_is_read_only():
    result = parse_path(serialize_message(to_msg(("odom", (0, 0), [pose("", 1)]))), 1)
    for array in (result.stamps_ns, result.positions, result.quaternions):
        with pytest.raises(ValueError):
            array[0] = 0
    with pytest.raises(AttributeError):
        result.frame_id = "map"


def test_bytes_like_inputs_and_bad_arguments():
    data = serialize_message(to_msg(("odom", (1, 2), [pose("odom", 1)])))
    for buffer in (bytearray(data), memoryview(data), np.frombuffer(data, np.uint8)):
        assert parse_path(buffer, 1).frame_id == "odom"
    for bad in ("text", None, 12):
        with pytest.raises(TypeError):
            parse_path(bad, 1)
    with pytest.raises(ValueError, match="limits must be >= 0"):
        parse_path(data, -1)
    with pytest.raises(ValueError, match="limits must be >= 0"):
        serialized_size_bound(1, -1)


# ------------------------------------------------------------------------- refused messages

@pytest.mark.parametrize("pose_frames", [["odom"] * 3, ["", "odom", "x"]],
                         ids=["one frame", "mixed lengths"])
def test_every_truncation_is_refused(pose_frames):
    spec = ("map", (3, 4), [pose(frame, i) for i, frame in enumerate(pose_frames)])
    data = serialize_message(to_msg(spec))
    assert_parsed(parse_path(data, 3), spec)
    for size in range(len(data)):
        with pytest.raises(PathMessageError, match="^truncated: "):
            parse_path(data[:size], 3)


def test_truncation_names_the_pose():
    data = serialize_message(to_msg(("", (0, 0), [pose("", i) for i in range(10)])))
    # records: pose 0 at 24 (76 bytes: it starts at a body offset of 4 mod 8), then 72 each
    assert len(data) == 24 + 76 + 9 * 72
    with pytest.raises(PathMessageError, match=r"^truncated: pose 9 needs 56 bytes for its "
                       r"position and orientation at offset 692, message has 740$"):
        parse_path(data[:740], 10)
    # fewer than 68 bytes (the smallest record) per declared pose: refused before reading
    with pytest.raises(PathMessageError, match=r"^truncated: 10 poses need at least 680 bytes "
                       r"at offset 24, message has 680$"):
        parse_path(data[:680], 10)


def test_trailing_bytes_are_refused():
    data = serialize_message(to_msg(("odom", (0, 0), [pose("odom", 1), pose("odom", 2)])))
    for extra in (b"\x00", bytes(4), bytes(72)):
        with pytest.raises(PathMessageError, match="bytes after the end of the Path"):
            parse_path(data + extra, 10)
    with pytest.raises(PathMessageError, match="bytes after the end of the Path"):
        parse_path(serialize_message(Path()) + bytes(8), 10)


def test_huge_declared_count_is_refused_at_once():
    data = b"\x00\x01\x00\x00" + struct.pack("<iII", 0, 0, 1) + bytes(4)
    data += struct.pack("<I", 2**32 - 1) + bytes(16)
    with pytest.raises(PathMessageError, match=r"^declares 4,294,967,295 poses, more than "
                       r"max_poses = 100000$"):
        parse_path(data, 100_000)
    with pytest.raises(PathMessageError, match=r"^truncated: 4,294,967,295 poses need at least"):
        parse_path(data, 2**32)  # no limit: refused because the bytes are not there


def test_huge_declared_frame_length_is_refused():
    header = b"\x00\x01\x00\x00" + struct.pack("<iII", 0, 0, 2**32 - 1) + bytes(20)
    with pytest.raises(PathMessageError, match=r"^frame_id of the header is 4,294,967,294 "
                       r"bytes, longer than 256$"):
        parse_path(header, 10)
    data = bytearray(serialize_message(to_msg(("", (0, 0), [pose("", 0), pose("", 1)]))))
    struct.pack_into("<I", data, 24 + 8, 2**32 - 1)  # pose 0's frame length
    with pytest.raises(PathMessageError, match=r"^frame_id of pose 0 is 4,294,967,294 bytes, "
                       r"longer than 256$"):
        parse_path(bytes(data), 10)
    with pytest.raises(PathMessageError, match=r"^truncated: pose 0 needs 4,294,967,295 bytes "
                       r"for its frame_id at offset 36"):
        parse_path(bytes(data), 10, max_frame_length=2**40)


@pytest.mark.parametrize("bad, reason", [
    (b"odom", "lacks its terminating NUL"),
    (b"od\x00m\x00", "has a NUL at byte 2 of 4, before its end"),
    (b"od\xffm\x00", r"is not valid UTF-8 \(invalid start byte at byte 2\)"),
    (b"o\xc3\x00", r"is not valid UTF-8"),
    (b"x" * 300 + b"\x00", "is 300 bytes, longer than 256"),
])
def test_bad_frame_ids_are_refused(bad, reason):
    good = b"od_m\x00"  # as long as most bad ones: the records keep one size
    header = (b"map\x00", (0, 0))

    def spec(header_frame, frames):
        return header_frame, (0, 0), [(f, (i, 0), (0.0,) * 7) for i, f in enumerate(frames)]

    with pytest.raises(PathMessageError, match=f"^frame_id of the header {reason}"):
        parse_path(encode(spec(bad, [good]), raw=True), 5)
    for k in range(4):  # pose 0 (read alone), 1 (first of the rest), 3 (last)
        frames = [good] * 4
        frames[k] = bad
        with pytest.raises(PathMessageError, match=f"^frame_id of pose {k} {reason}"):
            parse_path(encode(spec(header[0], frames), raw=True), 5)


@pytest.mark.parametrize("encapsulation, name", [
    (b"\x00\x07", "CDR2_LE"), (b"\x00\x03", "PL_CDR_LE"), (b"\x12\x34", "unknown")])
def test_other_representations_are_refused(encapsulation, name):
    data = encapsulation + serialize_message(Path())[2:]
    with pytest.raises(PathMessageError, match=rf"\({name}\) is not plain CDR"):
        parse_path(data, 1)


@EXAMPLES
@given(spec=path_specs(max_poses=6),
       changes=st.lists(st.tuples(st.booleans(), st.integers(0, 10**6),
                                  st.sampled_from([1, 2, 0x80, 0xFF, 0x7FFFFFFF, 0xFFFFFFFF,
                                                   2**31, 3, 16, 300])),
                        min_size=1, max_size=4),
       max_poses=st.integers(0, 8), max_frame_length=st.integers(0, 40))
def test_changed_bytes_parse_or_raise_path_message_error(spec, changes, max_poses,
                                                         max_frame_length):
    data = bytearray(serialize_message(to_msg(spec)))
    for word, at, value in changes:
        if word:  # a 4-byte field (counts, lengths, stamps) set to a chosen value
            struct.pack_into("<I", data, 4 + (at % ((len(data) - 4) // 4)) * 4, value)
        else:
            data[at % len(data)] ^= value & 0xFF or 1
    try:
        result = parse_path(bytes(data), max_poses, max_frame_length)
    except PathMessageError:
        return
    n = len(result)
    assert n <= max_poses and len(data) <= serialized_size_bound(n, max_frame_length)
    assert result.positions.shape == (n, 3) and result.quaternions.shape == (n, 4)
    assert all(len(frame.encode()) <= max_frame_length for frame in result.pose_frames)


@EXAMPLES
@given(body=st.binary(max_size=400), big_endian=st.booleans())
def test_random_bytes_parse_or_raise_path_message_error(body, big_endian):
    try:
        parse_path((b"\x00\x00\x00\x00" if big_endian else b"\x00\x01\x00\x00") + body, 10)
    except PathMessageError:
        pass


# ------------------------------------------------------------------------- the size bound

@pytest.mark.parametrize("n", [0, 1, 2, 3, 7])
def test_size_bound_is_the_size_with_the_longest_frame_ids(n):
    for length in range(0, 24):
        spec = ("h" * length, (0, 0), [pose("p" * length, i) for i in range(n)])
        size = len(serialize_message(to_msg(spec)))
        assert serialized_size_bound(n, length) == size, length


@EXAMPLES
@given(n=st.integers(0, 20), length=st.integers(0, 40), data=st.data())
def test_size_bound_holds_and_is_tight(n, length, data):
    # frame ids shorter by up to 7 bytes: each saves at most 8 bytes of padding and chars
    lengths = st.integers(max(0, length - 7), length)
    spec = ("h" * data.draw(lengths), (0, 0),
            [pose("p" * data.draw(lengths), i) for i in range(n)])
    size = len(serialize_message(to_msg(spec)))
    bound = serialized_size_bound(n, length)
    assert size <= bound <= size + 16 * (n + 1)


# ------------------------------------------------------------------------- many poses

def test_100k_poses_both_ways(monkeypatch):
    n = 100_000
    i = np.arange(n)
    secs, nanosecs = i - n // 2, (i * 7919) % NS
    x, y, qz, qw = i * 0.25, -1e-3 * i, np.sin(i * 1e-4), np.cos(i * 1e-4)
    poses = []
    for k in range(n):
        ps = PoseStamped()
        ps.header.frame_id = "odom"
        ps.header.stamp = Time(sec=int(secs[k]), nanosec=int(nanosecs[k]))
        p, o = ps.pose.position, ps.pose.orientation
        p.x, p.y, o.z, o.w = float(x[k]), float(y[k]), float(qz[k]), float(qw[k])
        poses.append(ps)
    msg = Path()
    msg.header.frame_id = "odom"
    msg.poses = poses
    zeros = np.zeros(n)
    positions, quaternions = np.c_[x, y, zeros], np.c_[zeros, zeros, qz, qw]
    calls = []

    def spy(*args):
        calls.append(args[3])  # the poses read one by one
        return scan(*args)

    scan = pm._scan
    monkeypatch.setattr(pm, "_scan", spy)
    for pose_frames, one_by_one in ((("odom",), [range(0, 1)]),
                                    (("", "odom"), [range(0, 1), range(1, n)])):
        if len(pose_frames) == 2:
            for ps in msg.poses[::3]:
                ps.header.frame_id = ""  # other lengths: read one by one
        calls.clear()
        data = serialize_message(msg)
        started = time.perf_counter()
        result = parse_path(data, n)
        elapsed = time.perf_counter() - started  # shown by pytest -rA, never asserted
        print(f"{pose_frames}: {n} poses parsed in {elapsed * 1e3:.1f} ms")
        assert calls == one_by_one
        assert result.frame_id == "odom" and result.pose_frames == pose_frames
        np.testing.assert_array_equal(result.stamps_ns, secs * NS + nanosecs)
        np.testing.assert_array_equal(result.positions, positions)
        np.testing.assert_array_equal(result.quaternions, quaternions)
        assert len(data) <= serialized_size_bound(n, 4)
        with pytest.raises(PathMessageError, match="more than max_poses"):
            parse_path(data, n - 1)


# ------------------------------------------------------------------------- over DDS

def test_raw_subscription_bytes_parse(ros_context):
    spec = ("odom", (12, 34), [pose(frame, i) for i, frame in enumerate(["", "odom", "odom"])])
    node = rclpy.create_node("path_message_probe", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    try:
        executor.add_node(node)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        received = []
        node.create_subscription(Path, "path_message_test", received.append, qos, raw=True)
        publisher = node.create_publisher(Path, "path_message_test", qos)
        assert spin_until(executor, lambda: publisher.get_subscription_count() > 0, 10.0)
        publisher.publish(to_msg(spec))
        assert spin_until(executor, lambda: received, 10.0)
        assert isinstance(received[0], bytes)
        assert_parsed(parse_path(received[0], 3), spec)
    finally:
        executor.shutdown()
        node.destroy_node()
