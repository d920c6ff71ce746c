"""What a platform profile is: which topics make a platform's odometry and command, and how they convert.

A profile lists *parts*: topics that each supply some groups of the odometry state (``GROUPS``:
horizontal position, height, yaw, world or body linear velocity, body rates), at their own
rates, each with a converter into pvreplay's frames (``platforms.frames``). The odometry of a
colour frame is assembled from the parts interpolated at its stamp (``io.stream.assemble``).
A profile also lists the setpoint topics its platform is commanded on, in order of
preference, each with a converter into a ``Setpoint`` (body or world frame; NaN where the
setpoint does not command a velocity). A telemetry topic is never a command.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from pvreplay.io.messages.platforms.frames import yaw_of
from pvreplay.records import RawMessage, TopicInfo

#: The groups of the odometry state a part may supply, and the slots they fill.
GROUPS: dict[str, tuple[int, ...]] = {
    "xy": (0, 1),
    "z": (2,),
    "yaw": (3,),
    "lin_world": (4, 5, 6),
    "lin_body": (7, 8, 9),
    "ang_body": (10, 11, 12),
}
SLOTS = 13
#: What a profile's parts must cover together (linear velocity in either frame).
REQUIRED_GROUPS = ("xy", "z", "yaw", "ang_body")
LINEAR_GROUPS = ("lin_body", "lin_world")

#: Values of a part's message: group -> its numbers (ENU world / FLU body, SI units).
Values = dict[str, tuple[float, ...]]
NAN = math.nan


def base_type(msgtype: str) -> str:
    """``pkg/msg/Type`` and ``pkg/Type`` both become ``pkg/Type``."""
    return msgtype.replace("/msg/", "/")


class Clock:
    """Maps a platform's own time (PX4: microseconds since boot) to log time by a measured offset.

    The offset (log time minus platform time) is measured before the stream starts, as the
    minimum over the first second of the platform's messages (``io.stream.assemble.measure_clock_offset``);
    without that, the first message converted sets it. It is kept for the whole log, so
    stamps stay on one clock and intervals are the platform's own.
    """

    def __init__(self, offset_ns: int | None = None) -> None:
        self.offset_ns: int | None = offset_ns

    def to_log(self, platform_ns: int, record_ns: int) -> int:
        if self.offset_ns is None:
            self.offset_ns = record_ns - platform_ns
        return platform_ns + self.offset_ns


class OffsetProbe(Clock):
    """A clock that only watches: the smallest log-minus-platform difference of the messages converted."""

    def to_log(self, platform_ns: int, record_ns: int) -> int:
        diff = record_ns - platform_ns
        if self.offset_ns is None or diff < self.offset_ns:
            self.offset_ns = diff
        return record_ns


#: A part converter: (decoded message, raw message, clock) -> (stamp ns, values).
PartConvert = Callable[[Any, RawMessage, Clock], tuple[int, Values]]


@dataclass(frozen=True, slots=True)
class Setpoint:
    """A logged setpoint as velocities: ``world`` True when (vx, vy) are ENU, else body FLU.

    ``vz`` is up, ``wz`` the yaw rate about z up (rad/s). An axis the setpoint does not
    command as a velocity is NaN (left out of the divergence); ``kind`` names what it was.
    """

    t_ns: int
    record_ns: int
    vx: float
    vy: float
    vz: float
    wz: float
    world: bool
    kind: str = "velocity"


CommandConvert = Callable[[Any, RawMessage, Clock], Setpoint]


@dataclass(frozen=True, slots=True)
class PartSpec:
    """One topic of a profile's odometry: which names and types, what it supplies, in which frames."""

    what: str
    names: tuple[str, ...]
    types: frozenset[str]
    provides: tuple[str, ...]
    convert: PartConvert
    note: str
    #: The values from the numbers ``platforms.fast`` reads for a standard definition, else None.
    from_numbers: Callable[[tuple[float, ...]], Values] | None = None


@dataclass(frozen=True, slots=True)
class CommandSpec:
    """One setpoint topic of a profile."""

    what: str
    names: tuple[str, ...]
    types: frozenset[str]
    convert: CommandConvert
    note: str
    #: (stamp, record time, axes) -> Setpoint for a standard ``sensor_msgs/Joy`` read by ``platforms.fast``
    from_axes: Callable[[int, int, tuple[float, ...]], Setpoint] | None = None


@dataclass(frozen=True, slots=True)
class Profile:
    """A platform: its odometry parts, its setpoint topics, and the source its conventions come from."""

    key: str
    title: str
    parts: tuple[PartSpec, ...]
    commands: tuple[CommandSpec, ...]
    source: str
    #: The platform's own clock stamps the messages (PX4): info shows the measured offset.
    own_clock: bool = False


@dataclass(frozen=True, slots=True)
class Recognition:
    """A profile matched to a log: the topic of each part used, the provider of each group, the command."""

    profile: Profile
    parts: tuple[tuple[PartSpec, str], ...]
    providers: dict[str, str]
    command: tuple[CommandSpec, str] | None = None
    reasons: dict[str, str] = field(default_factory=dict)

    @property
    def topics(self) -> tuple[str, ...]:
        return tuple(topic for _, topic in self.parts)

    def describe_odom(self) -> str:
        used = ", ".join(f"{topic} ({spec.note})" for spec, topic in self.parts)
        return f"{self.profile.title}: {used}"

    def describe_cmd(self) -> str:
        if self.command is None:
            return f"{self.profile.title}: no setpoint topic ({self._setpoint_names()}) in the log"
        spec, topic = self.command
        return f"{self.profile.title} setpoint {topic} ({spec.note})"

    def _setpoint_names(self) -> str:
        return ", ".join(spec.what for spec in self.profile.commands) or "none known"


def find_topic(
    topics: Sequence[TopicInfo],
    names: tuple[str, ...],
    types: frozenset[str],
    taken: set[str] = frozenset(),  # type: ignore[assignment]
) -> str | None:
    """The topic whose name matches one of ``names`` (regular expressions, in order) and whose type fits."""
    for pattern in names:
        rx = re.compile(pattern)
        hits = sorted(
            (
                t
                for t in topics
                if rx.search(t.name) and base_type(t.msgtype) in types and t.name not in taken
            ),
            key=lambda t: (-t.count, t.name),
        )
        if hits:
            return hits[0].name
    return None


def recognise_profile(profile: Profile, topics: Sequence[TopicInfo]) -> Recognition | None:
    """The profile matched to ``topics``, or None when its parts do not cover the state."""
    parts: list[tuple[PartSpec, str]] = []
    providers: dict[str, str] = {}
    for spec in profile.parts:
        topic = find_topic(topics, spec.names, spec.types)
        if topic is None:
            continue
        new = [g for g in spec.provides if g not in providers]
        if not new:
            continue
        for g in new:
            providers[g] = topic
        parts.append((spec, topic))
    if any(g not in providers for g in REQUIRED_GROUPS) or not any(g in providers for g in LINEAR_GROUPS):
        return None
    body, world = providers.get("lin_body"), providers.get("lin_world")
    if body is not None and world is not None and body != world:  # one linear velocity topic is enough
        drop = providers.pop("lin_world")
        if drop not in providers.values():
            parts = [(s, t) for s, t in parts if t != drop]
    command = None
    for cspec in profile.commands:
        topic = find_topic(topics, cspec.names, cspec.types, set(providers.values()))
        if topic is not None:
            command = (cspec, topic)
            break
    return Recognition(profile, tuple(parts), providers, command)


# -- helpers for converters ----------------------------------------------------------------


def header_stamp(msg: Any, raw: RawMessage) -> int:
    """The header stamp when non-zero, else the record time (DESIGN: a message's log time)."""
    stamp = msg.header.stamp
    t = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    return t if t != 0 else raw.log_time_ns


def vec3(v: Any) -> tuple[float, float, float]:
    return float(v.x), float(v.y), float(v.z)


def quat_xyzw(q: Any) -> tuple[float, float, float, float]:
    return float(q.x), float(q.y), float(q.z), float(q.w)


# -- converters of standard stamped messages, shared by the profiles that publish them ----


def quaternion_yaw(msg: Any, raw: RawMessage, clock: Clock) -> tuple[int, Values]:
    """``geometry_msgs/QuaternionStamped`` (body FLU -> world ENU): its yaw."""
    return header_stamp(msg, raw), {"yaw": (yaw_of(*quat_xyzw(msg.quaternion)),)}


def vector_as(group: str) -> PartConvert:
    """A ``geometry_msgs/Vector3Stamped`` converter: its vector as ``group`` (already ENU / FLU)."""

    def convert(msg: Any, raw: RawMessage, clock: Clock) -> tuple[int, Values]:
        return header_stamp(msg, raw), {group: vec3(msg.vector)}

    return convert


def imu_rates(msg: Any, raw: RawMessage, clock: Clock) -> tuple[int, Values]:
    """``sensor_msgs/Imu`` in body FLU: its angular velocity."""
    return header_stamp(msg, raw), {"ang_body": vec3(msg.angular_velocity)}


def pose_enu(msg: Any, raw: RawMessage, clock: Clock) -> tuple[int, Values]:
    """``PoseStamped`` or ``PoseWithCovarianceStamped`` in world ENU: position and yaw."""
    pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
    x, y, z = vec3(pose.position)
    return header_stamp(msg, raw), {"xy": (x, y), "z": (z,), "yaw": (yaw_of(*quat_xyzw(pose.orientation)),)}


def twist_body(msg: Any, raw: RawMessage, clock: Clock) -> tuple[int, Values]:
    """``TwistStamped`` in body FLU: linear and angular velocity."""
    return header_stamp(msg, raw), {"lin_body": vec3(msg.twist.linear), "ang_body": vec3(msg.twist.angular)}


def numbers_as(*groups: str) -> Callable[[tuple[float, ...]], Values]:
    """A fast part converter: the parsed float64s split into ``groups`` (``yaw`` from a quaternion)."""
    sizes = {"xy": 2, "z": 1, "lin_world": 3, "lin_body": 3, "ang_body": 3, "yaw": 4, "skip3": 3}

    def convert(numbers: tuple[float, ...]) -> Values:
        out: Values = {}
        pos = 0
        for g in groups:
            n = sizes[g]
            chunk = numbers[pos : pos + n]
            pos += n
            if g == "yaw":
                out["yaw"] = (yaw_of(*chunk),)
            elif g != "skip3":
                out[g] = chunk
        return out

    return convert


def partial_match(profile: Profile, topics: Sequence[TopicInfo]) -> tuple[list[str], list[str]]:
    """The topics of ``profile`` the log has and the state groups none of them covers (for warnings)."""
    found: list[str] = []
    covered: set[str] = set()
    for spec in profile.parts:
        topic = find_topic(topics, spec.names, spec.types)
        if topic is not None:
            found.append(topic)
            covered.update(spec.provides)
    missing = [g for g in REQUIRED_GROUPS if g not in covered]
    if not any(g in covered for g in LINEAR_GROUPS):
        missing.append("linear velocity")
    return found, missing
