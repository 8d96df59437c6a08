"""Serialized messages <-> numbers, without building rclpy message objects.

The lockstep loop publishes ten messages and receives eight per step. Through rclpy each one
is converted between a Python message object and C (an Odometry carries two 36-double
covariances, which become numpy arrays on every receive); that conversion, not DDS, was most
of the loop's cost: an Odometry publish + receive takes 65 us as objects and 9 us as bytes
(docs/ros.md). So the nodes publish the CDR bytes directly (``Publisher.publish`` takes
``bytes``) and subscribe raw, decoding only the numbers they use.

The encoding is the standard one, OMG CDR (XCDR1) little endian, as rmw_fastrtps writes it: a
4-byte encapsulation header ``00 01 00 00``, then the fields in order, each primitive aligned
to its size relative to the end of the header, strings as a uint32 length (with the NUL) and
the bytes, sequences as a uint32 count and the elements. A message in any other encapsulation
(big endian, XCDR2) is decoded by rclpy's own deserializer instead, so every standard
publisher works. test/test_cdr.py checks every codec against rclpy's serializer both ways.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

from geometry_msgs.msg import AccelStamped, TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

LITTLE = b"\x00\x01\x00\x00"      # CDR_LE encapsulation

_SIZE = {"i": 4, "I": 4, "d": 8}


class Malformed(ValueError):
    """A serialized message too short or inconsistent for its type."""


def _format(*parts) -> tuple[struct.Struct, tuple]:
    """The struct of a message whose strings are all fixed: ``parts`` are type codes (``"i"``,
    ``"I"``, ``"3d"``, ...) and ``str`` constants. Returns the struct and, per string, the
    (length, bytes) it packs, in order."""
    fmt, offset, constants = ["<4s"], 0, []

    def put(code: str, count: int):
        nonlocal offset
        size = _SIZE[code]
        pad = -offset % size
        if pad:
            fmt.append(f"{pad}x")
        fmt.append(f"{count}{code}" if count != 1 else code)
        offset += pad + size * count

    for part in parts:
        if isinstance(part, bytes):            # a string field
            text = part + b"\0"
            put("I", 1)
            fmt.append(f"{len(text)}s")
            offset += len(text)
            constants.append((len(text), text))
        else:
            count = int(part[:-1] or 1)
            put(part[-1], count)
    return struct.Struct("".join(fmt)), tuple(constants)


def _aligned(offset: int, size: int) -> int:
    return offset + (-offset % size)


def _string_end(data: bytes, offset: int) -> int:
    """The payload offset just after the string at ``offset`` (payload offsets exclude the
    encapsulation header)."""
    offset = _aligned(offset, 4)
    (n,) = struct.unpack_from("<I", data, 4 + offset)
    end = offset + 4 + n
    if n == 0 or 4 + end > len(data):
        raise Malformed(f"a string of {n} bytes at offset {offset} runs past the message "
                        f"({len(data)} bytes)")
    return end


def _cdr_le(data: bytes) -> bool:
    return data[:2] == LITTLE[:2]


# --- encoders: fixed frames, one struct.pack per message ------------------------------------

class Encoder:
    """Packs one message type with fixed frame ids: ``encode(sec, nanosec, values)`` -> bytes."""

    def __init__(self, kind: type, frame: str = "base_link",
                 child_frame: str = "base_link") -> None:
        self.kind = kind
        f, c = frame.encode(), child_frame.encode()
        if kind is Odometry:
            self.struct, strings = _format("i", "I", f, c, "7d", "36d", "6d", "36d")
        elif kind is JointState:
            names = [b"rotor_1", b"rotor_2", b"rotor_3", b"rotor_4"]
            self.struct, strings = _format("i", "I", f, "I", *names, "I", "I", "I", "4d")
        elif kind is Vector3Stamped:
            self.struct, strings = _format("i", "I", f, "3d")
        elif kind in (AccelStamped, TwistStamped):
            self.struct, strings = _format("i", "I", f, "6d")
        elif kind is Clock:
            self.struct, strings = _format("i", "I")
        else:
            raise TypeError(f"no fast encoder for {kind.__name__}")
        self.head = tuple(v for s in strings[:1] for v in s)      # the header's frame_id
        self.rest = tuple(v for s in strings[1:] for v in s)
        self.pack = self.struct.pack

    def encode(self, sec: int, nanosec: int, values: Sequence[float]) -> bytes:
        kind = self.kind
        if kind is Odometry:            # values: position 3, quaternion 4, body velocity 3, rates 3
            return self.pack(LITTLE, sec, nanosec, *self.head, *self.rest, *values[:7], *_ZEROS36,
                             *values[7:13], *_ZEROS36)
        if kind is JointState:          # values: the four efforts
            return self.pack(LITTLE, sec, nanosec, *self.head, 4, *self.rest, 0, 0, 4, *values)
        if kind is Clock:
            return self.pack(LITTLE, sec, nanosec)
        return self.pack(LITTLE, sec, nanosec, *self.head, *values)


_ZEROS36 = (0.0,) * 36


# --- decoders: the numbers a node uses, any frame ids --------------------------------------

def stamp_of(data: bytes) -> tuple[int, int]:
    """(sec, nanosec) of any little-endian message that starts with a std_msgs/Header (or is
    a Clock)."""
    stamp = struct.unpack_from("<iI", data, 4)
    if stamp[1] >= 1_000_000_000:
        raise Malformed(f"a stamp with nanosec = {stamp[1]} (must be below 1e9)")
    return stamp


def stamp_ns(data: bytes, default: int) -> int:
    """The stamp of a Header-first message (or a Clock) in ns; ``default`` when the bytes are
    not little-endian CDR or too short to hold one."""
    if not _cdr_le(data):
        return default
    try:
        sec, nanosec = stamp_of(data)
    except (struct.error, Malformed):
        return default
    return sec * 1_000_000_000 + nanosec


def _after_header(data: bytes) -> int:
    return _string_end(data, 8)


def odometry(data: bytes) -> tuple[tuple[int, int], tuple, tuple]:
    """nav_msgs/Odometry -> (stamp, pose 7 (position, quaternion x y z w), twist 6 (linear,
    angular))."""
    if not _cdr_le(data):
        return _slow_odometry(data)
    try:
        stamp = stamp_of(data)
        pos = _aligned(_string_end(data, _after_header(data)), 8)
        pose = struct.unpack_from("<7d", data, 4 + pos)
        twist = struct.unpack_from("<6d", data, 4 + pos + 8 * 43)
    except struct.error as exc:
        raise Malformed(f"nav_msgs/Odometry: {exc}") from None
    return stamp, pose, twist


def efforts(data: bytes) -> tuple[tuple[int, int], tuple]:
    """sensor_msgs/JointState -> (stamp, effort)."""
    if not _cdr_le(data):
        msg = deserialize_message(data, JointState)
        return (msg.header.stamp.sec, msg.header.stamp.nanosec), tuple(msg.effort)
    try:
        stamp = stamp_of(data)
        start = _after_header(data)
        # the fields before effort repeat from message to message (the rotor names, empty
        # position and velocity): when they are the bytes last seen, effort is where it was
        known = _last_joints.get(start)
        if known is not None and data[4 + start:4 + known[0]] == known[1]:
            return stamp, struct.unpack_from(known[2], data, 4 + known[3])
        pos = _aligned(start, 4)
        (names,) = struct.unpack_from("<I", data, 4 + pos)
        pos += 4
        for _ in range(names):
            pos = _string_end(data, pos)
        for _ in range(2):                          # position, velocity
            pos = _aligned(pos, 4)
            (n,) = struct.unpack_from("<I", data, 4 + pos)
            pos = _aligned(pos + 4, 8) + 8 * n if n else pos + 4
        pos = _aligned(pos, 4)
        (n,) = struct.unpack_from("<I", data, 4 + pos)
        at = _aligned(pos + 4, 8)
        effort = struct.unpack_from(f"<{n}d", data, 4 + at) if n else ()
        _last_joints[start] = (pos + 4, data[4 + start:4 + pos + 4], f"<{n}d", at)
    except struct.error as exc:
        raise Malformed(f"sensor_msgs/JointState: {exc}") from None
    return stamp, effort


#: header length -> (end of the effort count, the bytes from the header to there, the effort
#: format, its offset): the layout of the last JointState parsed with that header
_last_joints: dict[int, tuple] = {}


def vector(data: bytes, count: int = 3) -> tuple[tuple[int, int], tuple]:
    """geometry_msgs/Vector3Stamped (count 3) or AccelStamped/TwistStamped (count 6) ->
    (stamp, values)."""
    if not _cdr_le(data):
        if count == 3:
            msg = deserialize_message(data, Vector3Stamped)
            v = msg.vector
            return (msg.header.stamp.sec, msg.header.stamp.nanosec), (v.x, v.y, v.z)
        msg = deserialize_message(data, AccelStamped)      # TwistStamped has the same layout
        a = msg.accel
        return ((msg.header.stamp.sec, msg.header.stamp.nanosec),
                (a.linear.x, a.linear.y, a.linear.z, a.angular.x, a.angular.y, a.angular.z))
    try:
        stamp = stamp_of(data)
        values = struct.unpack_from(f"<{count}d", data, 4 + _aligned(_after_header(data), 8))
    except struct.error as exc:
        raise Malformed(f"{count}-vector message: {exc}") from None
    return stamp, values


def clock(data: bytes) -> tuple[int, int]:
    """rosgraph_msgs/Clock -> (sec, nanosec)."""
    if not _cdr_le(data):
        msg = deserialize_message(data, Clock)
        return msg.clock.sec, msg.clock.nanosec
    try:
        return stamp_of(data)
    except struct.error as exc:
        raise Malformed(f"rosgraph_msgs/Clock: {exc}") from None


def _slow_odometry(data: bytes):
    msg = deserialize_message(data, Odometry)
    p, o, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    return ((msg.header.stamp.sec, msg.header.stamp.nanosec), (p.x, p.y, p.z, o.x, o.y, o.z, o.w),
            (tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.x, tw.angular.y, tw.angular.z))
