"""Odometry assembled from several topics at their own rates (a platform profile's parts).

DJI's node publishes the attitude at 100 Hz, the velocity and local position at 50 Hz and
the height without a header; MAVROS splits pose and twist. Each part keeps a small window
of its converted samples (ENU / FLU, ``platforms.base.GROUPS``); the odometry of a colour
frame takes every part at the frame's stamp, interpolated between its neighbours as the
single-topic path does (yaw unwrapped), each part within ``odom_max_gap_ns`` of the frame:
a frame some part of which is further away has no odometry (``no_odom``), it is not filled
with a stale value. The windows are pruned as the frames advance, so memory stays flat in
the log's length. The linear velocity of a part in the world frame is turned into the body
frame by the yaw assembled at the same stamp.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from pvreplay.errors import DecodeError
from pvreplay.io.messages.platforms import fast
from pvreplay.io.messages.platforms.base import (
    GROUPS,
    SLOTS,
    Clock,
    CommandSpec,
    OffsetProbe,
    PartSpec,
    Recognition,
    Setpoint,
)
from pvreplay.io.messages.platforms.frames import world_to_body, wrap
from pvreplay.io.messages.typestore import normalize_msgtype
from pvreplay.records import Odometry, RawMessage

_YAW = GROUPS["yaw"][0]
#: Each group's slots as a slice (they are contiguous).
_SPAN = {g: (slots[0], slots[-1] + 1) for g, slots in GROUPS.items()}
_TWO_PI = 2.0 * math.pi


class _Part:
    """One part's samples in arrival order (stamps, record times, 13-slot value rows)."""

    __slots__ = ("convert", "fast", "in_order", "latest", "numbers", "records", "stamps", "topic", "values")

    def __init__(self, topic: str, spec: PartSpec) -> None:
        self.topic = topic
        self.convert = spec.convert
        self.numbers = spec.from_numbers
        #: the standard type ``platforms.fast`` parses here, "" (generic path) or None (not known yet)
        self.fast: str | None = None if spec.from_numbers is not None else ""
        self.stamps: deque[int] = deque()
        self.records: deque[int] = deque()
        self.values: deque[np.ndarray] = deque()
        self.in_order = True
        self.latest: int | None = None

    def append(self, t_ns: int, record_ns: int, row: np.ndarray) -> None:
        if self.stamps and t_ns < self.stamps[-1]:
            self.in_order = False
        self.stamps.append(t_ns)
        self.records.append(record_ns)
        self.values.append(row)
        self.latest = t_ns if self.latest is None else max(self.latest, t_ns)

    def popleft(self) -> None:
        self.stamps.popleft()
        self.records.popleft()
        self.values.popleft()
        if not self.stamps:
            self.in_order = True

    def prune(self, before_ns: int, cap: int) -> None:
        """Drop samples older than ``before_ns``, keeping the last one before it, and any over ``cap``."""
        stamps = self.stamps
        while len(stamps) >= 2 and stamps[1] <= before_ns:
            self.popleft()
        while len(stamps) > cap:
            self.popleft()

    def at(self, t_ns: int, gap_ns: int, interpolate: bool) -> tuple[np.ndarray, int, int, bool] | None:
        """The part at ``t_ns``: (values, record time, signed offset of the nearest sample, interpolated)."""
        n = len(self.stamps)
        if n == 0:
            return None
        stamps: Any
        values: Any
        records: Any
        if self.in_order:  # the usual case: bisect the deques themselves (a few dozen samples)
            stamps, values, records = self.stamps, self.values, self.records
            i = bisect.bisect_left(stamps, t_ns)
        else:
            order = np.argsort(np.fromiter(self.stamps, dtype=np.int64, count=n), kind="stable")
            stamps = [self.stamps[k] for k in order]
            values = [self.values[k] for k in order]
            records = [self.records[k] for k in order]
            i = bisect.bisect_left(stamps, t_ns)
        if i < n and stamps[i] == t_ns:
            return values[i], records[i], 0, False
        before = t_ns - int(stamps[i - 1]) if i > 0 else None
        after = int(stamps[i]) - t_ns if i < n else None
        if interpolate and before is not None and after is not None and before <= gap_ns and after <= gap_ns:
            a, b = values[i - 1], values[i]
            alpha = before / (before + after)
            row = a + (b - a) * alpha
            row[_YAW] = wrap(a[_YAW] + alpha * wrap(b[_YAW] - a[_YAW])) if math.isfinite(a[_YAW]) else a[_YAW]
            near = -before if before <= after else after
            return row, records[i - 1] if before <= after else records[i], near, True
        j = i - 1 if before is not None and (after is None or before <= after) else i
        dt = int(stamps[j]) - t_ns
        if abs(dt) > gap_ns:
            return None
        return values[j], records[j], dt, False


class OdomAssembler:
    """The odometry of a recognised profile's parts; the synchroniser feeds and queries it.

    ``add`` converts one message of a part (``DecodeError`` on damage); ``match`` returns
    the odometry at a stamp (None when a part is missing or too far), ``yaw_at`` the yaw
    alone (to rotate a world-frame setpoint into the body).
    """

    def __init__(self, recognition: Recognition, decoder: Any, clock: Clock) -> None:
        self.recognition = recognition
        self._decoder = decoder  # a MessageDecoder: its topics and types decide the fast path
        self._deserialize: Callable[[RawMessage], Any] = decoder.deserialize
        self.clock = clock
        self._parts = {topic: _Part(topic, spec) for spec, topic in recognition.parts}
        self.topics = tuple(self._parts)
        providers = recognition.providers
        self._xy = providers["xy"]
        self._z = providers["z"]
        self._yaw_topic = providers["yaw"]
        self._lin = providers.get("lin_body") or providers["lin_world"]
        self._ang = providers["ang_body"]
        self._uses = {topic: tuple(g for g, t in providers.items() if t == topic) for topic in self._parts}
        self.last_closest_ns: int | None = None

    def _fast_type(self, part: _Part, raw: RawMessage) -> str:
        """The standard type the hand-written parser reads for this topic, or "" (generic)."""
        typename = normalize_msgtype(raw.msgtype)
        topic = self._decoder.topics.get(raw.topic)
        ok = topic is not None and fast.is_standard(topic, typename, self._decoder.types)
        part.fast = typename if ok else ""
        return part.fast

    def add(self, raw: RawMessage) -> int:
        part = self._parts[raw.topic]
        kind = part.fast if part.fast is not None else self._fast_type(part, raw)
        try:
            if kind:
                assert part.numbers is not None
                stamp, numbers = fast.parse(raw, kind)
                t_ns, values = (stamp or raw.log_time_ns), part.numbers(numbers)
            else:
                msg = self._deserialize(raw)
                t_ns, values = part.convert(msg, raw, self.clock)
        except DecodeError:
            raise
        except (AttributeError, TypeError, ValueError, IndexError, KeyError) as exc:
            raise DecodeError(f"{raw.topic}: {raw.msgtype}: {' '.join(str(exc).split())}") from None
        row = np.full(SLOTS, np.nan)
        for group, numbers in values.items():
            lo, hi = _SPAN[group]
            row[lo:hi] = numbers
        part.append(int(t_ns), raw.log_time_ns, row)
        return int(t_ns)

    def latest_ns(self) -> int | None:
        """The stamp every part has reached (the earliest of their latest stamps)."""
        latest = [p.latest for p in self._parts.values()]
        return None if any(t is None for t in latest) else min(t for t in latest if t is not None)

    def has_samples(self) -> bool:
        return all(p.stamps for p in self._parts.values())

    def prune(self, before_ns: int, cap: int) -> None:
        for part in self._parts.values():
            part.prune(before_ns, cap)

    def yaw_at(self, t_ns: int, gap_ns: int) -> float | None:
        got = self._parts[self._yaw_topic].at(t_ns, gap_ns, True)
        return None if got is None else float(got[0][_YAW])

    def match(self, t_ns: int, gap_ns: int, interpolate: bool) -> tuple[Odometry | None, int | None, bool]:
        """(odometry, offset of the furthest part's nearest sample, whether any part was interpolated)."""
        rows: dict[str, np.ndarray] = {}
        worst = 0
        interpolated = False
        record = t_ns
        for topic, part in self._parts.items():
            got = part.at(t_ns, gap_ns, interpolate)
            if got is None:
                return None, None, False
            rows[topic], rec, dt, interp = got
            interpolated |= interp
            if abs(dt) > abs(worst):
                worst = dt
            if topic == self._yaw_topic:
                record = rec
        xy, z, yaw_row = rows[self._xy], rows[self._z], rows[self._yaw_topic]
        lin, ang = rows[self._lin], rows[self._ang]
        yaw = float(yaw_row[_YAW])
        if "lin_body" in self._uses[self._lin] and math.isfinite(lin[7]):
            u, v, w, frame = float(lin[7]), float(lin[8]), float(lin[9]), "body"
        else:
            u, v = world_to_body(float(lin[4]), float(lin[5]), yaw)
            w, frame = float(lin[6]), "world"
        odom = Odometry(
            t_ns=t_ns,
            record_ns=int(record),
            x=float(xy[0]),
            y=float(xy[1]),
            z=float(z[2]),
            yaw=yaw,
            u=u,
            v=v,
            w=w,
            p=float(ang[10]),
            q=float(ang[11]),
            r=float(ang[12]),
            twist_frame_in=frame,
            frame_id=self.recognition.profile.key,
        )
        return odom, worst, interpolated


def setpoint_reader(spec: CommandSpec, decoder: Any, clock: Clock) -> Callable[[RawMessage], Setpoint]:
    """A platform setpoint topic's converter for the synchroniser: raw message -> ``Setpoint``.

    A standard ``sensor_msgs/Joy`` (DJI's and PSDK's setpoints) is read by ``platforms.fast``.
    """
    deserialize = decoder.deserialize
    from_axes = spec.from_axes
    use_fast: list[bool] = []

    def read(raw: RawMessage) -> Setpoint:
        if not use_fast:
            topic = decoder.topics.get(raw.topic)
            use_fast.append(
                from_axes is not None and topic is not None and fast.is_standard_joy(topic, decoder.types)
            )
        try:
            if use_fast[0]:
                assert from_axes is not None
                stamp, axes = fast.parse_joy(raw)
                return from_axes(stamp, raw.log_time_ns, axes)
            return spec.convert(deserialize(raw), raw, clock)
        except DecodeError:
            raise
        except (AttributeError, TypeError, ValueError, IndexError, KeyError) as exc:
            raise DecodeError(f"{raw.topic}: {raw.msgtype}: {' '.join(str(exc).split())}") from None

    read.clock = clock  # type: ignore[attr-defined]  # the synchroniser reports its offset
    return read


#: The platform clock's offset is measured over this much of the log from the first message
#: (ns), and over at most ``CLOCK_MESSAGES`` messages (a bound on the work, 1 s of a 1 kHz topic).
CLOCK_WINDOW_NS = 1_000_000_000
CLOCK_MESSAGES = 1000


def measure_clock_offset(reader: Any, decoder: Any, recognition: Recognition) -> int | None:
    """A platform clock's offset: log time minus platform time (ns), the minimum over the first second.

    Why the minimum: a message is logged after it was stamped, by a transport delay that is
    never negative (DDS, the bridge, the recorder's queue), so each message's log-minus-platform
    difference is the true offset plus its own delay. The first message alone carries its
    delay into every stamp of the log (a 40 ms late first message shifts every odometry
    sample by 40 ms); the smallest difference over many messages is the least delayed one,
    the standard estimate of a one-way offset (NTP's and Cristian's minimum filter). One
    second at 50-250 Hz gives it enough messages; the clocks' drift over a second is
    negligible (PX4's oscillator is within 100 ppm: 0.1 ms).

    The odometry parts' messages are used (they stamp every sample); None when the profile
    stamps with the log's clock or no message of them converts.
    """
    if not recognition.profile.own_clock:
        return None
    probe = OffsetProbe()
    specs = dict((topic, spec) for spec, topic in recognition.parts)
    stream = reader.messages(list(specs))
    first: int | None = None
    try:
        for k, raw in enumerate(stream):
            if first is None:
                first = raw.log_time_ns
            if k >= CLOCK_MESSAGES or raw.log_time_ns - first > CLOCK_WINDOW_NS:
                break
            try:
                specs[raw.topic].convert(decoder.deserialize(raw), raw, probe)
            except (DecodeError, AttributeError, TypeError, ValueError, IndexError, KeyError):
                continue  # a damaged message says nothing of the clock
    finally:
        close = getattr(stream, "close", None)
        if close is not None:
            close()
    return probe.offset_ns
