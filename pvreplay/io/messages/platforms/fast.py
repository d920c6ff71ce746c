"""Hand-written parsers of the small standard types platform profiles read at 50-400 Hz.

DJI's node alone publishes some 350 messages a second of ``QuaternionStamped``,
``Vector3Stamped``, ``PointStamped``, ``Imu`` and ``Float32``; the generic rosbags
deserializer costs about 80 us each, which made assembling the odometry several per cent of a
replay. These read the header stamp and the float64 run a profile needs straight from the
bytes (ROS 1 or CDR), for topics whose definition is the standard one (ROS 1: its md5sum;
CDR: its field layout); any other topic keeps the generic path.
"""

from __future__ import annotations

import struct
from typing import Any

from pvreplay.errors import DecodeError
from pvreplay.records import RawMessage, TopicInfo

_NAME, _BASE, _ARRAY = 2, 1, 3
_F64 = (_BASE, ("float64", 0))
_XYZ = [("x", _F64), ("y", _F64), ("z", _F64)]
_HEADER = ("header", (_NAME, "std_msgs/msg/Header"))
_COV9 = (_ARRAY, (_F64, 9))
_COV36 = (_ARRAY, (_F64, 36))

#: Nested layouts the parsers assume (CDR check), type -> fields.
_NESTED: dict[str, list[tuple[str, Any]]] = {
    "geometry_msgs/msg/Vector3": _XYZ,
    "geometry_msgs/msg/Point": _XYZ,
    "geometry_msgs/msg/Quaternion": [*_XYZ, ("w", _F64)],
    "geometry_msgs/msg/Pose": [
        ("position", (_NAME, "geometry_msgs/msg/Point")),
        ("orientation", (_NAME, "geometry_msgs/msg/Quaternion")),
    ],
    "geometry_msgs/msg/Twist": [
        ("linear", (_NAME, "geometry_msgs/msg/Vector3")),
        ("angular", (_NAME, "geometry_msgs/msg/Vector3")),
    ],
    "geometry_msgs/msg/PoseWithCovariance": [
        ("pose", (_NAME, "geometry_msgs/msg/Pose")),
        ("covariance", _COV36),
    ],
}

#: type -> (ROS 1 md5sum, top-level fields, float64s skipped after the header, float64s read).
LAYOUTS: dict[str, tuple[str, list[tuple[str, Any]], int, int]] = {
    "geometry_msgs/msg/QuaternionStamped": (
        "e57f1e547e0e1fd13504588ffc8334e2",
        [_HEADER, ("quaternion", (_NAME, "geometry_msgs/msg/Quaternion"))],
        0,
        4,
    ),
    "geometry_msgs/msg/Vector3Stamped": (
        "7b324c7325e683bf02a9b14b01090ec7",
        [_HEADER, ("vector", (_NAME, "geometry_msgs/msg/Vector3"))],
        0,
        3,
    ),
    "geometry_msgs/msg/PointStamped": (
        "c63aecb41bfdfd6b7e1fac37c7cbe7bf",
        [_HEADER, ("point", (_NAME, "geometry_msgs/msg/Point"))],
        0,
        3,
    ),
    "geometry_msgs/msg/PoseStamped": (
        "d3812c3cbc69362b77dc0b19b345f8f5",
        [_HEADER, ("pose", (_NAME, "geometry_msgs/msg/Pose"))],
        0,
        7,
    ),
    "geometry_msgs/msg/TwistStamped": (
        "98d34b0043a2093cf9d9345ab6eef12e",
        [_HEADER, ("twist", (_NAME, "geometry_msgs/msg/Twist"))],
        0,
        6,
    ),
    "sensor_msgs/msg/Imu": (
        "6a62c6daae103f4ff57a132d6f95cec2",
        [
            _HEADER,
            ("orientation", (_NAME, "geometry_msgs/msg/Quaternion")),
            ("orientation_covariance", _COV9),
            ("angular_velocity", (_NAME, "geometry_msgs/msg/Vector3")),
            ("angular_velocity_covariance", _COV9),
            ("linear_acceleration", (_NAME, "geometry_msgs/msg/Vector3")),
            ("linear_acceleration_covariance", _COV9),
        ],
        13,  # orientation (4) and its covariance (9), then the angular velocity
        3,
    ),
}
FLOAT32 = "std_msgs/msg/Float32"
_FLOAT32_MD5 = "73fcbf46b49191e672908e50842a83d4"
_FLOAT32_FIELDS = [("data", (_BASE, ("float32", 0)))]

_U32x3 = struct.Struct("<III")
_STAMP = {True: struct.Struct("<iII"), False: struct.Struct(">iII")}
_F32 = {True: struct.Struct("<f"), False: struct.Struct(">f")}
_DOUBLES = {
    (n, little): struct.Struct(("<" if little else ">") + f"{n}d")
    for n in range(1, 8)
    for little in (True, False)
}


def _key(fields: list[tuple[str, Any]] | None) -> list[tuple[str, Any]] | None:
    return None if fields is None else [(n.lower(), (int(d[0]), d[1])) for n, d in fields]


def is_standard(topic: TopicInfo, typename: str, types: Any) -> bool:
    """True when the hand-written parser may read ``topic`` (its definition is the standard one)."""
    layout = LAYOUTS.get(typename)
    if layout is None and typename != FLOAT32:
        return False
    if topic.encoding == "ros1":
        return topic.md5sum == (_FLOAT32_MD5 if layout is None else layout[0])
    if topic.encoding != "cdr":
        return False
    fields = _FLOAT32_FIELDS if layout is None else layout[1]
    if _key(types.fields(typename, "cdr")) != _key(fields):
        return False
    if layout is None:
        return True
    for name, (_, ref) in fields:
        if name == "header":
            if not types.matches_default("std_msgs/msg/Header", "cdr"):
                return False
        elif isinstance(ref, str) and not _nested_ok(ref, types):
            return False
    return True


def _nested_ok(name: str, types: Any) -> bool:
    expected = _NESTED.get(name)
    if expected is None or _key(types.fields(name, "cdr")) != _key(expected):
        return False
    return all(_nested_ok(ref, types) for _, (kind, ref) in expected if kind == _NAME)


def parse(raw: RawMessage, typename: str) -> tuple[int, tuple[float, ...]]:
    """(header stamp ns or 0, the float64s the layout names); Float32: (0, (value,))."""
    buf = memoryview(raw.data)
    try:
        if typename == FLOAT32:
            if raw.encoding == "ros1":
                return 0, _F32[True].unpack_from(buf, 0)
            little = _little(buf)
            return 0, _F32[little].unpack_from(buf, 4)
        _, _, skip, count = LAYOUTS[typename]
        if raw.encoding == "ros1":
            _, sec, nsec = _U32x3.unpack_from(buf, 0)
            (n,) = struct.unpack_from("<I", buf, 12)
            pos = 16 + n + 8 * skip
            return sec * 1_000_000_000 + nsec, _DOUBLES[count, True].unpack_from(buf, pos)
        little = _little(buf)
        sec, nsec, n = _STAMP[little].unpack_from(buf, 4)
        pos = 12 + n  # relative to the body (after the 4-byte encapsulation header)
        pos = ((pos + 7) & ~7) + 8 * skip
        return sec * 1_000_000_000 + nsec, _DOUBLES[count, little].unpack_from(buf, 4 + pos)
    except struct.error as exc:
        raise DecodeError(f"{raw.topic}: {raw.msgtype}: message truncated or corrupt: {exc}") from None


def _little(buf: memoryview) -> bool:
    if len(buf) < 4 or buf[0] != 0 or buf[1] > 1:
        raise DecodeError("invalid or unsupported CDR encapsulation header")
    return buf[1] == 1


JOY = "sensor_msgs/msg/Joy"
_JOY_MD5 = "5a9ea5f83505693b71e785041e67a8bb"
_JOY_FIELDS = [
    _HEADER,
    ("axes", (4, ((_BASE, ("float32", 0)), 0))),
    ("buttons", (4, ((_BASE, ("int32", 0)), 0))),
]
_U32 = {True: struct.Struct("<I"), False: struct.Struct(">I")}


def is_standard_joy(topic: TopicInfo, types: Any) -> bool:
    """True when ``topic`` is the standard ``sensor_msgs/Joy`` (the DJI and PSDK setpoints)."""
    if topic.encoding == "ros1":
        return topic.md5sum == _JOY_MD5
    return (
        topic.encoding == "cdr"
        and _key(types.fields(JOY, "cdr")) == _key(_JOY_FIELDS)
        and types.matches_default("std_msgs/msg/Header", "cdr")
    )


def parse_joy(raw: RawMessage) -> tuple[int, tuple[float, ...]]:
    """(header stamp ns or 0, the axes) of a standard ``sensor_msgs/Joy``."""
    buf = memoryview(raw.data)
    try:
        if raw.encoding == "ros1":
            _, sec, nsec = _U32x3.unpack_from(buf, 0)
            (n,) = _U32[True].unpack_from(buf, 12)
            pos = 16 + n
            (count,) = _U32[True].unpack_from(buf, pos)
            little = True
            pos += 4
        else:
            little = _little(buf)
            sec, nsec, n = _STAMP[little].unpack_from(buf, 4)
            pos = (12 + n + 3) & ~3
            (count,) = _U32[little].unpack_from(buf, 4 + pos)
            pos = 4 + pos + 4
        if count > 64:
            raise DecodeError(f"{raw.topic}: {raw.msgtype}: {count} axes (a setpoint has 4 or 5)")
        axes = struct.unpack_from(("<" if little else ">") + f"{count}f", buf, pos)
        return sec * 1_000_000_000 + nsec, axes
    except struct.error as exc:
        raise DecodeError(f"{raw.topic}: {raw.msgtype}: message truncated or corrupt: {exc}") from None
