"""
A serialized nav_msgs/msg/Path -> numpy arrays, fast and without rclpy.

The input is what a raw subscription delivers
(``node.create_subscription(Path, topic, cb, qos, raw=True)`` passes ``bytes``), the
same format as ``rclpy.serialization.serialize_message``: plain CDR (XCDR version 1,
final types, as Fast DDS writes it).

Encapsulation
    Bytes 0-1 name the representation: ``00 01`` CDR little endian (what Fast DDS
    writes), ``00 00`` CDR big endian (also read). Any other (parameter lists, XCDR2)
    is refused. Bytes 2-3 are options, ignored (``00 00`` observed).
Body
    Starts at byte 4; every alignment is relative to that byte ("body offset"), so a
    ``float64`` sits at a body offset that is a multiple of 8, i.e. at a byte of the
    message that is 4 modulo 8. Padding bytes are not zeroed by Fast DDS (they hold
    whatever the buffer held) and are never read.

Layout (body offsets; ``L`` is a string's length field, its bytes including the NUL)::

    0    int32   header.stamp.sec
    4    uint32  header.stamp.nanosec
    8    uint32  L, then L bytes: header.frame_id and its NUL
         (padding to 4)
    a    uint32  n, the number of poses
    then n PoseStamped records, each
         int32   header.stamp.sec         (at a multiple of 4; of 8 after the first)
         uint32  header.stamp.nanosec
         uint32  L, then L bytes: header.frame_id and its NUL
         (padding to 8)
         7 x float64  pose.position x, y, z, pose.orientation x, y, z, w

A record after the first starts at a multiple of 8 (the previous one ends with a
``float64``), so records whose frame ids have the same length all have the same size:
``align8(12 + L) + 56`` bytes. The first record starts where the count ends, at a
multiple of 4 only. An empty Path (empty frame id, no poses) is 24 bytes.

:func:`parse_path` checks every length against the bytes actually there before it
reads or allocates anything, and raises :class:`PathMessageError` (a ValueError) for
any byte string that is not such a Path. It reads all records at once with numpy when
the frame ids of the poses after the first all have the same length (the usual case:
all empty or all ``odom``), each record in turn otherwise.

Decisions
    * A string's length field counts its terminating NUL, which must be there; a NUL
      before the end is refused, and the characters must be valid UTF-8. A length of 0
      (no NUL at all, which some CDR writers use for an empty string) is read as ``""``.
    * ``max_frame_length`` counts bytes of the UTF-8 encoding without the NUL (the
      characters, for ASCII frame ids); it also bounds the Path's own frame id.
    * Bytes after the end of the Path are refused: a Path body always ends at a multiple
      of 4, so a writer has no padding to add, and extra bytes mean a wrong count.
    * ``nanosec`` is not required to be below 10**9; a stamp is
      ``sec * 10**9 + nanosec`` in integers, as :class:`rclpy.time.Time` takes it.
"""
from __future__ import annotations

from dataclasses import dataclass
import operator
import struct
from typing import Dict, List, Tuple, Union

import numpy as np

from ..constants import NS_PER_S

__all__ = ["PathArrays", "PathMessageError", "parse_path", "serialized_size_bound"]

ENCAPSULATION_HEADER = 4  # bytes before the CDR body
_REPRESENTATIONS = {b"\x00\x01": "<", b"\x00\x00": ">"}  # CDR_LE, CDR_BE
_KNOWN_OTHERS = {b"\x00\x02": "PL_CDR_BE", b"\x00\x03": "PL_CDR_LE",
                 b"\x00\x06": "CDR2_BE", b"\x00\x07": "CDR2_LE",
                 b"\x00\x08": "D_CDR2_BE", b"\x00\x09": "D_CDR2_LE",
                 b"\x00\x0a": "PL_CDR2_BE", b"\x00\x0b": "PL_CDR2_LE"}
_STAMP_AND_LENGTH = 12  # int32 sec, uint32 nanosec, uint32 string length
_POSE = 56  # 7 float64
_MIN_RECORD = 68  # empty frame id (length 0) in a record at a body offset of 4 mod 8


class PathMessageError(ValueError):
    """The bytes are not a serialized nav_msgs/Path within the limits; the message says why."""


@dataclass(frozen=True, eq=False)
class PathArrays:
    """
    The numbers of a nav_msgs/Path, one row per pose (arrays are read-only).

    Attributes
    ----------
    frame_id : str
        The Path's ``header.frame_id``.
    stamp_ns : int
        The Path's ``header.stamp`` [ns]: ``sec * 10**9 + nanosec``.
    stamps_ns : numpy.ndarray
        int64 (n,): each pose's ``header.stamp`` [ns].
    positions : numpy.ndarray
        float64 (n, 3): each pose's ``position`` x, y, z, bit for bit.
    quaternions : numpy.ndarray
        float64 (n, 4): each pose's ``orientation`` in the order x, y, z, w, bit for bit.
    pose_frames : tuple of str
        The distinct ``header.frame_id`` of the poses, sorted (empty without poses).

    """

    frame_id: str
    stamp_ns: int
    stamps_ns: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    pose_frames: Tuple[str, ...]

    def __len__(self) -> int:
        """Return the number of poses."""
        return int(self.stamps_ns.shape[0])


def _align4(offset: int) -> int:
    return offset + (-offset & 3)


def _align8(offset: int) -> int:
    return offset + (-offset & 7)


def serialized_size_bound(max_poses: int, max_frame_length: int) -> int:
    """
    Return the largest size [bytes] of a serialized Path within these limits.

    The size grows with every frame id's length (padding only rounds up), so the largest
    Path has ``max_poses`` poses and all its frame ids, its own included, of
    ``max_frame_length`` bytes; this returns its exact size, encapsulation header
    included. A caller can refuse a longer message before parsing it.

    Parameters
    ----------
    max_poses : int
        Most poses, >= 0.
    max_frame_length : int
        Most bytes of a frame id (UTF-8, without its NUL), >= 0.

    Returns
    -------
    int
        The bound: ``len(serialize_message(path))`` of any such Path is at most this.

    Raises
    ------
    ValueError
        For a negative limit.

    """
    max_poses, max_frame_length = _limits(max_poses, max_frame_length)
    string = max_frame_length + 1  # with its NUL
    count_end = _align4(8 + 4 + string) + 4  # body offset after the pose count
    if max_poses == 0:
        return ENCAPSULATION_HEADER + count_end
    first_end = _align8(count_end + _STAMP_AND_LENGTH + string) + _POSE
    stride = _align8(_STAMP_AND_LENGTH + string) + _POSE
    return ENCAPSULATION_HEADER + first_end + (max_poses - 1) * stride


def parse_path(data: Union[bytes, bytearray, memoryview], max_poses: int,
               max_frame_length: int = 256) -> PathArrays:
    """
    Return the arrays of a serialized nav_msgs/Path (see the module docstring).

    Parameters
    ----------
    data : bytes-like
        The message with its 4-byte encapsulation header, as a raw subscription passes
        it. Any other buffer (bytearray, memoryview, numpy array) is copied first.
    max_poses : int
        Most poses accepted, >= 0; a message declaring more is refused before its
        records are read.
    max_frame_length : int
        Most bytes of any frame id (UTF-8, without its NUL), >= 0.

    Returns
    -------
    PathArrays
        The Path's frame id and stamp, and each pose's stamp, position and quaternion.

    Raises
    ------
    PathMessageError
        For any byte string that is not a complete Path within the limits: truncated,
        an unknown representation, a count above ``max_poses``, a frame id too long,
        without its NUL, with a NUL inside or not UTF-8, bytes after the end. Pose
        indices in the message count from 0; offsets are indices into ``data``.
    TypeError
        If ``data`` is not bytes-like.
    ValueError
        For a negative limit.

    """
    max_poses, max_frame_length = _limits(max_poses, max_frame_length)
    if not isinstance(data, bytes):
        try:
            data = memoryview(data).tobytes()
        except TypeError:
            raise TypeError(f"data must be bytes-like, not {type(data).__name__}") from None
    size = len(data)
    if size < ENCAPSULATION_HEADER:
        raise _truncated("the message", ENCAPSULATION_HEADER, "its encapsulation header", 0,
                         size)
    order = _byte_order(data[:2])
    stamp_length = struct.Struct(order + "iII").unpack_from
    limit = max_frame_length + 1  # largest length field

    off = ENCAPSULATION_HEADER
    if off + _STAMP_AND_LENGTH > size:
        raise _truncated("the header", _STAMP_AND_LENGTH, "its stamp and frame_id length", off,
                         size)
    sec, nanosec, length = stamp_length(data, off)
    off += _STAMP_AND_LENGTH
    frame_id = _string(data, off, length, limit, "the header")
    off = _align4(off + length)
    if off + 4 > size:
        raise _truncated("the Path", 4, "its pose count", off, size)
    (count,) = struct.unpack_from(order + "I", data, off)
    off += 4
    if count > max_poses:
        raise PathMessageError(f"declares {count:,} poses, more than max_poses = {max_poses}")
    if count * _MIN_RECORD > size - off:
        raise PathMessageError(f"truncated: {count:,} poses need at least "
                               f"{count * _MIN_RECORD:,} bytes at offset {off}, message has "
                               f"{size}")

    frames: Dict[bytes, str] = {}  # raw bytes -> text of the poses' frame ids
    starts = np.empty(count, dtype=np.int64)  # offset of each record
    stride = 0
    if count:
        rest = count - 1
        starts[0] = off
        off = _scan(data, order, off, range(0, 1), limit, frames)[1]
        stride = _uniform_stride(data, order, off, rest, limit, frames) if rest else 0
        if stride:
            starts[1:] = np.arange(off, off + rest * stride, stride, dtype=np.int64)
            off += rest * stride
        elif rest:
            starts[1:], off = _scan(data, order, off, range(1, count), limit, frames)
    if off != size:
        raise PathMessageError(f"{size - off:,} bytes after the end of the Path at offset "
                               f"{off} (message has {size}); a wrong pose count?")
    stamps, positions, quaternions = _gather(data, order, starts, stride)
    return PathArrays(frame_id=frame_id, stamp_ns=sec * NS_PER_S + nanosec, stamps_ns=stamps,
                      positions=positions, quaternions=quaternions,
                      pose_frames=tuple(sorted(set(frames.values()))))


def _limits(max_poses: int, max_frame_length: int) -> Tuple[int, int]:
    """Return the limits as ints; raise ValueError for a negative one."""
    max_poses, max_frame_length = operator.index(max_poses), operator.index(max_frame_length)
    if max_poses < 0 or max_frame_length < 0:
        raise ValueError(f"limits must be >= 0: max_poses = {max_poses}, "
                         f"max_frame_length = {max_frame_length}")
    return max_poses, max_frame_length


def _byte_order(representation: bytes) -> str:
    """Return the struct/numpy byte order of a representation id; refuse the others."""
    order = _REPRESENTATIONS.get(representation)
    if order is None:
        name = _KNOWN_OTHERS.get(representation, "unknown")
        raise PathMessageError(f"encapsulation {representation.hex(' ')} ({name}) is not plain "
                               f"CDR: expected 00 01 (CDR_LE) or 00 00 (CDR_BE)")
    return order


def _truncated(who: str, needed: int, what: str, offset: int, size: int) -> PathMessageError:
    return PathMessageError(f"truncated: {who} needs {needed:,} bytes for {what} at offset "
                            f"{offset}, message has {size}")


def _string(data: bytes, offset: int, length: int, limit: int, owner: str) -> str:
    """Return the frame id of ``owner`` whose chars start at ``offset``, or raise."""
    if length > limit:
        raise PathMessageError(f"frame_id of {owner} is {length - 1:,} bytes, longer than "
                               f"{limit - 1}")
    if offset + length > len(data):
        raise _truncated(owner, length, "its frame_id", offset, len(data))
    return _decode(data[offset:offset + length], owner)


def _decode(raw: bytes, owner: str) -> str:
    """Return the text of a CDR string's bytes (with its NUL), or raise."""
    if not raw:
        return ""
    if raw[-1] != 0:
        raise PathMessageError(f"frame_id of {owner} lacks its terminating NUL (its last byte "
                               f"is 0x{raw[-1]:02x})")
    text = raw[:-1]
    inner = text.find(b"\x00")
    if inner >= 0:
        raise PathMessageError(f"frame_id of {owner} has a NUL at byte {inner} of "
                               f"{len(text)}, before its end")
    try:
        return text.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise PathMessageError(f"frame_id of {owner} is not valid UTF-8 ({exc.reason} at "
                               f"byte {exc.start})") from None


def _scan(data: bytes, order: str, off: int, poses: range, limit: int,
          frames: Dict[bytes, str]) -> Tuple[List[int], int]:
    """
    Check the records ``poses`` one by one from ``off``: return their offsets and the end.

    Each distinct frame id is decoded once, into ``frames`` (raw bytes -> text).
    """
    size = len(data)
    length_at = struct.Struct(order + "I").unpack_from
    starts: List[int] = []
    append = starts.append
    k = poses.start
    try:
        for k in poses:
            (length,) = length_at(data, off + 8)  # struct.error if off + 12 > size
            chars = off + _STAMP_AND_LENGTH
            end = chars + length
            if length > limit or end > size:
                _string(data, chars, length, limit, f"pose {k}")  # raises
            raw = data[chars:end]
            if raw not in frames:
                frames[raw] = _decode(raw, f"pose {k}")
            append(off)
            first = end + ((ENCAPSULATION_HEADER - end) & 7)  # position.x
            off = first + _POSE
            if off > size:
                raise _truncated(f"pose {k}", _POSE, "its position and orientation", first,
                                 size)
    except struct.error:
        raise _truncated(f"pose {k}", _STAMP_AND_LENGTH, "its stamp and frame_id length", off,
                         size) from None
    return starts, off


def _uniform_stride(data: bytes, order: str, off: int, n: int, limit: int,
                    frames: Dict[bytes, str]) -> int:
    """
    Check the last ``n`` records at once if they all have the same size: return it, or 0.

    The records start at ``off``, a body offset multiple of 8, so their size follows from
    the first one's frame id length. That holds only if every record declares that length
    and they end exactly at the end of ``data``, which is checked for all of them. Frame
    ids are checked and decoded (into ``frames``) once per distinct value. 0 means: check
    them one by one, which also finds the precise fault if there is one.
    """
    size = len(data)
    if off + _STAMP_AND_LENGTH > size:
        return 0
    (length,) = struct.unpack_from(order + "I", data, off + 8)
    if length > limit:
        return 0
    stride = _align8(_STAMP_AND_LENGTH + length) + _POSE
    if off + n * stride != size:
        return 0

    def field(dtype, at):
        return np.ndarray(shape=(n,), dtype=dtype, buffer=data, offset=off + at,
                          strides=(stride,))

    if not np.all(field(order + "u4", 8) == length):
        return 0
    found = {b"": ""}
    if length:
        chars = field(np.dtype((np.void, length)), _STAMP_AND_LENGTH)
        if np.all(chars == chars[0]):
            distinct = [bytes(chars[0])]
        else:
            distinct = [bytes(value) for value in np.unique(chars)]
        found = {}
        for raw in distinct:
            if raw not in frames:
                try:
                    found[raw] = _decode(raw, "a pose")
                except PathMessageError:
                    return 0
    frames.update(found)
    return stride


def _gather(data: bytes, order: str, starts: np.ndarray, stride: int):
    """
    Return the stamps [ns], positions and quaternions of the checked records at ``starts``.

    With a ``stride`` (> 0), the records after the first are that far apart and are read
    as strided views of ``data``. Otherwise each field is gathered from a view of the body
    as 4- or 8-byte words: every field is at a body offset that is a multiple of its size.
    The float64 are copied as their bits.
    """
    n = starts.shape[0]
    stamps = np.empty(n, dtype=np.int64)
    positions = np.empty((n, 3), dtype=np.uint64)
    quaternions = np.empty((n, 4), dtype=np.uint64)
    picked = slice(0, 1) if stride and n > 1 else slice(0, n)
    if n:
        body = len(data) - ENCAPSULATION_HEADER
        words4 = np.frombuffer(data, dtype=order + "u4", offset=ENCAPSULATION_HEADER,
                               count=body // 4)
        words8 = np.frombuffer(data, dtype=order + "u8", offset=ENCAPSULATION_HEADER,
                               count=body // 8)
        at = (starts[picked] - ENCAPSULATION_HEADER) >> 2
        stamps[picked] = words4.view(order + "i4")[at]
        stamps[picked] *= NS_PER_S
        stamps[picked] += words4[at + 1]
        first = starts[picked] + _STAMP_AND_LENGTH + words4[at + 2]  # after the frame id
        first += (ENCAPSULATION_HEADER - first) & 7
        at = (first - ENCAPSULATION_HEADER) >> 3
        for j in range(7):
            (positions[picked, j] if j < 3 else quaternions[picked, j - 3])[...] = words8[at + j]
    if picked.stop < n:
        off, m = int(starts[1]), n - 1
        (length,) = struct.unpack_from(order + "I", data, off + 8)
        first = _align8(_STAMP_AND_LENGTH + length)

        def field(dtype, at, columns=None):
            shape, strides = ((m,), (stride,)) if columns is None else ((m, columns), (stride, 8))
            return np.ndarray(shape=shape, dtype=dtype, buffer=data, offset=off + at,
                              strides=strides)

        rest = stamps[1:]
        rest[...] = field(order + "i4", 0)
        rest *= NS_PER_S
        rest += field(order + "u4", 4)
        positions[1:] = field(order + "u8", first, 3)
        quaternions[1:] = field(order + "u8", first + 24, 4)
    positions, quaternions = positions.view(np.float64), quaternions.view(np.float64)
    for array in (stamps, positions, quaternions):
        array.flags.writeable = False
    return stamps, positions, quaternions
