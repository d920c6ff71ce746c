"""Approximate-time synchronisation of color, depth, odometry, commands and camera info.

One merged stream in log-time order goes in; exactly one ``Frame`` per color message comes
out, in record order, none dropped. Partners are matched on integer-nanosecond stamps with
``numpy.searchsorted`` over small sliding windows, so memory does not grow with the log:

* depth: the nearest depth stamp within ``depth_slop_ns`` (like message_filters'
  ApproximateTime, but a depth image may serve two color frames: nearest is enough for a
  replay and never starves a frame when the depth stream runs slower);
* odometry: linear interpolation at the color stamp (yaw unwrapped) when a sample exists
  on both sides within ``odom_max_gap_ns``, else the nearest sample within that gap;
  ``odom_mode="nearest"`` always takes the nearest;
* command: the latest command stamped at or before the frame (zero-order hold, what the
  controller had in hand), None before the first;
* camera: the latest CameraInfo decoded so far, else ``camera_default``.

A color frame is emitted once its partners are settled (a depth stamp past ``t + slop``
and an odometry stamp at or past ``t`` have arrived, and the log time has moved at least
``settle_ns`` past the frame's record time, for partners whose stamps arrive out of
order), or once the log time has moved ``lookahead_ns`` past its record time (partner
streams on another clock, or ended), or when more than ``max_pending`` frames wait, or at
the end of the stream. Matching uses header stamps; waiting uses log time, so a camera
clock that differs from the recorder's clock cannot stall or flood the window.
Defects never raise: they become ``Frame.issues`` tags.
"""

from __future__ import annotations

import logging
import math
import re
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TypeVar

import numpy as np

from pvreplay.errors import DecodeError, UnsupportedEncodingError
from pvreplay.io.formats.base import LostMessage
from pvreplay.io.messages.decoder import MessageDecoder
from pvreplay.numeric import median
from pvreplay.records import (
    CameraIntrinsics,
    ColorImage,
    DepthImage,
    Frame,
    Odometry,
    RawMessage,
    TwistCommand,
)

if TYPE_CHECKING:
    from pvreplay.io.messages.platforms.base import Setpoint
    from pvreplay.io.stream.assemble import OdomAssembler

log = logging.getLogger(__name__)

ODOM_MODES = ("interpolate", "nearest")
_TWO_PI = 2.0 * math.pi
_T = TypeVar("_T")
#: The name ``_problem`` groups a stream's undecodable messages under (``_warn_problems``).
_PROBLEM_STREAMS = {"odom": "odometry", "cmd": "command"}


def _wrap(angle: float) -> float:
    """Angle to [-pi, pi)."""
    return (angle + math.pi) % _TWO_PI - math.pi


def interpolate_odometry(a: Odometry, b: Odometry, t_ns: int) -> Odometry:
    """Odometry at ``t_ns`` between two samples: linear in position and velocities, yaw unwrapped."""
    span = b.t_ns - a.t_ns
    alpha = 0.0 if span == 0 else (t_ns - a.t_ns) / span

    def lerp(x: float, y: float) -> float:
        return x + (y - x) * alpha

    yaw = a.yaw + alpha * _wrap(b.yaw - a.yaw)
    return Odometry(
        t_ns=t_ns,
        record_ns=round(lerp(a.record_ns, b.record_ns)),
        x=lerp(a.x, b.x),
        y=lerp(a.y, b.y),
        z=lerp(a.z, b.z),
        yaw=_wrap(yaw) if math.isfinite(yaw) else yaw,
        u=lerp(a.u, b.u),
        v=lerp(a.v, b.v),
        w=lerp(a.w, b.w),
        p=lerp(a.p, b.p),
        q=lerp(a.q, b.q),
        r=lerp(a.r, b.r),
        twist_frame_in=a.twist_frame_in,
        frame_id=a.frame_id,
        child_frame_id=a.child_frame_id,
    )


@dataclass
class SyncStats:
    """What the synchroniser matched, filled while iterating; read it after the loop.

    ``ranges`` maps a stream (``color``, ``depth``, ``odom``, ``cmd``) to the (first, last)
    stamps seen; ``*_closest_ns`` is the smallest distance between a color stamp and its
    nearest buffered partner, matched or not, and ``*_offset_ns`` the median of (partner
    stamp - latest color stamp) as partners arrive, so that ``explain`` can say why
    nothing matched.
    """

    color_frames: int = 0
    color_decode_errors: int = 0
    time_backwards: int = 0
    depth_messages: int = 0
    depth_matched: int = 0
    depth_unmatched: int = 0
    depth_decode_errors: int = 0
    odom_messages: int = 0
    odom_matched: int = 0
    odom_interpolated: int = 0
    odom_nearest: int = 0
    odom_decode_errors: int = 0
    nan_odom: int = 0
    cmd_messages: int = 0
    cmd_decode_errors: int = 0
    camera_info_messages: int = 0
    camera_info_errors: int = 0
    peak_buffered_images: int = 0
    peak_buffered_odometry: int = 0
    depth_closest_ns: int | None = None
    odom_closest_ns: int | None = None
    depth_offset_ns: int | None = None
    odom_offset_ns: int | None = None
    depth_slop_ns: int = 0
    odom_max_gap_ns: int = 0
    ranges: dict[str, tuple[int, int]] = field(default_factory=dict)
    #: platform setpoints that are not (only) velocity setpoints, by what they command, with counts
    setpoint_kinds: dict[str, int] = field(default_factory=dict)
    #: a platform's own clock (PX4) mapped to log time: log time minus platform time (ns)
    platform_clock_offset_ns: int | None = None

    def _seen(self, stream: str, t_ns: int) -> None:
        have = self.ranges.get(stream)
        self.ranges[stream] = (t_ns, t_ns) if have is None else (min(have[0], t_ns), max(have[1], t_ns))

    def explain(self) -> list[str]:
        """One sentence per partner stream that exists but matched no color frame, else empty.

        E.g. ``"no color frame got a depth image: depth stamps are 12.3 s after color stamps"``.
        The typical offset (median over arrivals of partner stamp minus the latest color
        stamp) is preferred to the gap between the time ranges, which shrinks to nothing
        on a long log even when every stamp is off by the same amount.
        """
        out: list[str] = []
        color = self.ranges.get("color")
        if color is None or self.color_frames == 0:
            return out
        checks = (
            (
                "depth",
                "a depth image",
                self.depth_matched,
                self.depth_slop_ns,
                self.depth_closest_ns,
                self.depth_offset_ns,
            ),
            (
                "odom",
                "odometry",
                self.odom_matched,
                self.odom_max_gap_ns,
                self.odom_closest_ns,
                self.odom_offset_ns,
            ),
        )
        for stream, what, matched, tol, closest, offset in checks:
            other = self.ranges.get(stream)
            if other is None or matched:
                continue
            if offset is None or abs(offset) <= tol:
                if other[0] > color[1]:
                    offset = other[0] - color[1]
                elif other[1] < color[0]:
                    offset = other[1] - color[0]
            if offset is not None and abs(offset) > tol:
                side = "after" if offset > 0 else "before"
                why = f"{stream} stamps are {_duration(abs(offset))} {side} color stamps"
            else:
                near = "" if closest is None else f"; the closest is {_duration(closest)} away"
                why = f"{stream} and color stamps overlap but none is within {_duration(tol)}{near}"
            out.append(f"no color frame got {what}: {why}")
        return out


def _duration(ns: int) -> str:
    """``12.3 s`` or ``35 ms``: how the CLI prints a time offset."""
    return f"{ns / 1e9:.1f} s" if ns >= 1_000_000_000 else f"{ns / 1e6:.0f} ms"


@dataclass
class _Pending:
    t_ns: int
    record_ns: int
    color: ColorImage | None
    issues: list[str]


@dataclass
class _DepthEntry:
    """A depth message waiting for a color frame; decoded only when a frame picks it."""

    t_ns: int
    raw: RawMessage | None
    depth: DepthImage | None = None
    error: str | None = None


class _Window:
    """Stamps and items in arrival order, searchable by stamp (sorted on demand)."""

    def __init__(self) -> None:
        self.stamps: deque[int] = deque()
        self.items: deque[object] = deque()
        self.in_order = True

    def __len__(self) -> int:
        return len(self.stamps)

    def append(self, t_ns: int, item: object) -> None:
        if self.stamps and t_ns < self.stamps[-1]:
            self.in_order = False
        self.stamps.append(t_ns)
        self.items.append(item)

    def popleft(self) -> None:
        self.stamps.popleft()
        self.items.popleft()
        if not self.stamps:
            self.in_order = True

    def sorted(self) -> tuple[np.ndarray, list[object]]:
        stamps = np.fromiter(self.stamps, dtype=np.int64, count=len(self.stamps))
        if self.in_order:
            return stamps, list(self.items)
        order = np.argsort(stamps, kind="stable")
        items = list(self.items)
        return stamps[order], [items[i] for i in order]

    def prune(self, before_ns: int, *, keep_one: bool, cap: int) -> None:
        """Drop entries older than ``before_ns`` (keeping the last one before it) and over ``cap``."""
        if keep_one:
            while len(self.stamps) >= 2 and self.stamps[1] <= before_ns:
                self.popleft()
        else:
            while self.stamps and self.stamps[0] < before_ns:
                self.popleft()
        while len(self.stamps) > cap:
            self.popleft()


class Synchronised:
    """The frames of one stream; iterate once, then read ``stats``."""

    def __init__(
        self,
        messages: Iterator[RawMessage],
        decoder: MessageDecoder,
        *,
        color: str,
        depth: str | None,
        odom: str | None,
        cmd: str | None,
        camera_info: str | None,
        camera_default: CameraIntrinsics | None,
        depth_slop_ns: int,
        odom_mode: str,
        odom_max_gap_ns: int,
        lookahead_ns: int,
        settle_ns: int,
        max_pending: int,
        max_depth_buffer: int,
        max_odom_buffer: int,
        odom_source: OdomAssembler | None = None,
        cmd_convert: Callable[[RawMessage], Setpoint] | None = None,
    ) -> None:
        if odom_mode not in ODOM_MODES:
            raise ValueError(f"odom_mode must be one of {', '.join(ODOM_MODES)}, not {odom_mode!r}")
        if min(depth_slop_ns, odom_max_gap_ns, lookahead_ns, settle_ns) < 0:
            raise ValueError("depth_slop_ns, odom_max_gap_ns, lookahead_ns and settle_ns must be >= 0")
        if max_pending < 1 or max_depth_buffer < 1 or max_odom_buffer < 2:
            raise ValueError("buffer limits must be positive (max_odom_buffer >= 2)")
        self._messages = messages
        self._decoder = decoder
        self._topics = {"color": color, "depth": depth, "odom": odom, "cmd": cmd, "camera_info": camera_info}
        self._camera = camera_default
        self._slop = int(depth_slop_ns)
        self._gap = int(odom_max_gap_ns)
        self._mode = odom_mode
        self._lookahead = int(lookahead_ns)
        self._settle = min(int(settle_ns), self._lookahead)
        self._max_pending = max_pending
        self._max_depth = max_depth_buffer
        self._max_odom = max_odom_buffer
        self.stats = SyncStats(depth_slop_ns=self._slop, odom_max_gap_ns=self._gap)
        self._pending: deque[_Pending] = deque()
        self._depth = _Window()
        self._odom = _Window()
        self._cmd = _Window()
        #: latest header stamp seen per partner stream (what a pending frame waits for)
        self._latest: dict[str, int | None] = {"depth": None, "odom": None}
        self._last_color: int | None = None
        self._index = 0
        self._started = False
        # DESIGN "Bad input": an unsupported encoding is fatal when the topic's FIRST
        # message has it (the topic cannot be decoded); on any later message it is damage
        # to that message, a per-frame decode_error with a warning, like any decode error.
        self._color_seen = False
        self._depth_seen = False
        #: (stream, kind of problem) -> [count, first message]: one warning per kind at the end.
        self._problems: dict[tuple[str, str], list[int | str]] = {}
        self._repeats = 0  # color frames whose header stamp did not advance (counted in time_backwards)
        self._offsets: dict[str, deque[int]] = {"depth": deque(maxlen=255), "odom": deque(maxlen=255)}
        #: odometry assembled from a platform profile's parts (``io.stream.assemble``), else None
        self._source = odom_source
        #: a platform setpoint's converter (``platforms.base.Setpoint``), else the Twist decoder
        self._cmd_convert = cmd_convert
        if odom_source is not None:
            self._topics["odom"] = odom_source.topics[0]

    def __iter__(self) -> Iterator[Frame]:
        if self._started:
            raise RuntimeError("a Synchronised stream can be iterated only once")
        self._started = True
        return self._run()

    # -- the loop -------------------------------------------------------------------------

    def _run(self) -> Iterator[Frame]:
        topics = self._topics
        handlers: dict[str | None, Callable[[RawMessage], None]] = {
            topics["color"]: self._on_color,
            **({topics["depth"]: self._on_depth} if topics["depth"] else {}),
            **({topics["odom"]: self._on_odom} if topics["odom"] and self._source is None else {}),
            **({t: self._on_odom_part for t in self._source.topics} if self._source is not None else {}),
            **({topics["cmd"]: self._on_cmd} if topics["cmd"] else {}),
            **({topics["camera_info"]: self._on_camera_info} if topics["camera_info"] else {}),
        }
        now: int | None = None
        try:
            for raw in self._messages:
                handler = handlers.get(raw.topic)
                if handler is None:
                    continue
                if isinstance(raw, LostMessage):  # in a damaged chunk: only a colour frame needs it
                    if raw.topic != topics["color"]:
                        continue
                    handler = self._on_lost_color
                now = raw.log_time_ns if now is None else max(now, raw.log_time_ns)
                handler(raw)
                while self._pending and self._ready(self._pending[0], now):
                    yield self._emit(self._pending.popleft())
            while self._pending:
                yield self._emit(self._pending.popleft())
        finally:
            self._warn_problems()
            self._warn_setpoints()
        for stream, offsets in self._offsets.items():
            if offsets:
                setattr(self.stats, f"{stream}_offset_ns", int(median(np.fromiter(offsets, dtype=np.int64))))

    def _problem(self, stream: str, exc: DecodeError | UnsupportedEncodingError) -> None:
        """Count a message that did not decode, grouped by kind (its text without numbers)."""
        key = (stream, re.sub(r"\d+", "#", exc.message))
        entry = self._problems.setdefault(key, [0, exc.message])
        entry[0] = int(entry[0]) + 1

    def _warn_problems(self) -> None:
        """One warning per kind of undecodable message, with its count (not one per frame)."""
        effect = {
            "color": "their frames have status decode_error",
            "depth": "their frames have status depth_decode_error",
            "odometry": "skipped",
            "command": "skipped",
            "camera info": "the preset intrinsics are used until a usable one arrives",
        }
        for (stream, _kind), (count, first) in self._problems.items():
            log.warning("%d %s messages could not be decoded (%s); %s", count, stream, first, effect[stream])
        self._problems.clear()
        if self._repeats:
            log.warning(
                "%d color frames repeat the previous frame's header stamp, so their odometry is"
                " unknown; they have status time_backwards (the camera driver's stamps do not advance)",
                self._repeats,
            )
            self._repeats = 0

    def _warn_setpoints(self) -> None:
        """Setpoints that command something other than a velocity: named once, left out of the divergence."""
        kinds = self.stats.setpoint_kinds
        if kinds:
            listing = "; ".join(f"{n} {kind}" for kind, n in sorted(kinds.items()))
            log.warning(
                "%d setpoints on %s are not velocity setpoints in every axis (%s): those axes are "
                "left out of the divergence from the flown commands",
                sum(kinds.values()),
                self._topics["cmd"],
                listing,
            )
        clock = getattr(self._source, "clock", None) or getattr(self._cmd_convert, "clock", None)
        if clock is not None:
            self.stats.platform_clock_offset_ns = clock.offset_ns

    def _ready(self, head: _Pending, now: int) -> bool:
        waited = now - head.record_ns
        if len(self._pending) > self._max_pending or waited > self._lookahead:
            return True
        if waited < self._settle:
            return False
        depth_max, odom_max = self._latest["depth"], self._latest["odom"]
        if self._topics["depth"] and (depth_max is None or depth_max < head.t_ns + self._slop):
            return False
        return not (self._topics["odom"] and (odom_max is None or odom_max < head.t_ns))

    def _track_peak(self) -> None:
        images = len(self._pending) + len(self._depth)
        self.stats.peak_buffered_images = max(self.stats.peak_buffered_images, images)
        self.stats.peak_buffered_odometry = max(self.stats.peak_buffered_odometry, len(self._odom))

    def _on_odom_part(self, raw: RawMessage) -> None:
        """A message of one part of an assembled odometry: converted and kept in its part's window."""
        assert self._source is not None
        t_ns = self._decoded("odom", self._source.add, raw)
        if t_ns is None:
            return
        self.stats._seen("odom", t_ns)
        if raw.topic != self._source.topics[0]:
            return  # the first part (the fastest, as profiles list them) drives the bookkeeping
        latest = self._source.latest_ns()
        if latest is not None:
            self._latest["odom"] = latest
            if self._last_color is not None:
                self._offsets["odom"].append(t_ns - self._last_color)
        self._prune(depth=False, cmd=False)

    def _lower_bound(self) -> int | None:
        """The lowest stamp a frame still to come is expected to have."""
        pending = self._pending
        if not pending:
            return self._last_color
        if len(pending) == 1:
            return pending[0].t_ns
        return min(p.t_ns for p in pending)

    def _prune(self, depth: bool = True, odom: bool = True, cmd: bool = True) -> None:
        """Drop partners no frame still to come can match (and anything over the caps)."""
        low = self._lower_bound()
        far = -(2**62)
        if depth:
            self._depth.prune(far if low is None else low - self._slop, keep_one=False, cap=self._max_depth)
        if odom:
            if self._source is not None:
                self._source.prune(far if low is None else low - self._gap, self._max_odom)
            else:
                self._odom.prune(far if low is None else low - self._gap, keep_one=True, cap=self._max_odom)
        if cmd:
            self._cmd.prune(far if low is None else low, keep_one=True, cap=self._max_odom)

    # -- arrivals -------------------------------------------------------------------------

    def _on_lost_color(self, raw: RawMessage) -> None:
        """A colour frame lost in a damaged chunk (``LostMessage``): its row, ``decode_error``.

        Its time is the record time the chunk's index gives (the header stamp went with
        the chunk); it does not count for ``time_backwards``, which compares header stamps.
        """
        why = raw.why if isinstance(raw, LostMessage) else "in a damaged chunk"
        t_ns = raw.log_time_ns
        self.stats.color_decode_errors += 1
        self._problem("color", DecodeError(f"message lost {why}"))
        self.stats._seen("color", t_ns)
        self._pending.append(_Pending(t_ns, t_ns, None, [f"decode_error:message lost {why}"]))
        self._track_peak()

    def _on_color(self, raw: RawMessage) -> None:
        issues: list[str] = []
        image: ColorImage | None
        first, self._color_seen = not self._color_seen, True
        try:
            image = self._decoder.color(raw)
            t_ns = image.t_ns
        except (DecodeError, UnsupportedEncodingError) as exc:
            if isinstance(exc, UnsupportedEncodingError) and first:
                raise  # the topic itself cannot be decoded: fatal (DESIGN "Bad input")
            image = None
            t_ns = self._decoder.stamp_ns(raw)
            issues.append(f"decode_error:{exc.message}")
            self.stats.color_decode_errors += 1
            self._problem("color", exc)
        if self._last_color is not None and t_ns < self._last_color:
            issues.append("time_backwards")
            self.stats.time_backwards += 1
        elif self._last_color is not None and t_ns == self._last_color and image is not None:
            # A stamp that does not advance (a driver that stamps every image alike) would pair
            # the frame with the previous frame's odometry: the time is unknown, not "ok".
            issues.append("time_backwards:header stamp repeats the previous frame's")
            self.stats.time_backwards += 1
            self._repeats += 1
        self._last_color = t_ns
        self.stats._seen("color", t_ns)
        self._pending.append(_Pending(t_ns, raw.log_time_ns, image, issues))
        self._track_peak()

    def _arrived(self, stream: str, t_ns: int) -> None:
        """Bookkeeping shared by the partner streams: ranges, latest stamp, offset to color."""
        self.stats._seen(stream, t_ns)
        latest = self._latest[stream]
        self._latest[stream] = t_ns if latest is None else max(latest, t_ns)
        if self._last_color is not None:
            self._offsets[stream].append(t_ns - self._last_color)

    def _on_depth(self, raw: RawMessage) -> None:
        t_ns = self._decoder.stamp_ns(raw)
        self.stats.depth_messages += 1
        self._arrived("depth", t_ns)
        self._depth.append(t_ns, _DepthEntry(t_ns, raw))
        self._prune(odom=False, cmd=False)
        self._track_peak()

    def _decoded(self, stream: str, convert: Callable[[RawMessage], _T], raw: RawMessage) -> _T | None:
        """``convert(raw)``, counted in ``stream``'s messages; None, counted and reported, if it fails."""
        try:
            value = convert(raw)
        except DecodeError as exc:
            setattr(self.stats, f"{stream}_decode_errors", getattr(self.stats, f"{stream}_decode_errors") + 1)
            self._problem(_PROBLEM_STREAMS[stream], exc)
            return None
        setattr(self.stats, f"{stream}_messages", getattr(self.stats, f"{stream}_messages") + 1)
        return value

    def _on_odom(self, raw: RawMessage) -> None:
        odom = self._decoded("odom", self._decoder.odometry, raw)
        if odom is None:
            return
        self._arrived("odom", odom.t_ns)
        self._odom.append(odom.t_ns, odom)
        self._prune(depth=False, cmd=False)
        self._track_peak()

    def _on_cmd(self, raw: RawMessage) -> None:
        if self._cmd_convert is not None:
            self._on_setpoint(raw)
            return
        cmd = self._decoded("cmd", self._decoder.twist, raw)
        if cmd is None:
            return
        self.stats._seen("cmd", cmd.t_ns)
        self._cmd.append(cmd.t_ns, cmd)
        self._prune(depth=False, odom=False)

    def _on_setpoint(self, raw: RawMessage) -> None:
        """A platform setpoint, kept as converted; it becomes a body-frame command when a frame takes it."""
        assert self._cmd_convert is not None
        point = self._decoded("cmd", self._cmd_convert, raw)
        if point is None:
            return
        self.stats._seen("cmd", point.t_ns)
        if point.kind != "velocity":
            kinds = self.stats.setpoint_kinds
            kinds[point.kind] = kinds.get(point.kind, 0) + 1
        self._cmd.append(point.t_ns, point)
        self._prune(depth=False, odom=False)

    def _yaw_at(self, t_ns: int) -> float | None:
        """The odometry's yaw at ``t_ns`` (within the gap), to turn a world-frame setpoint into the body."""
        if self._source is not None:
            return self._source.yaw_at(t_ns, self._gap)
        if not len(self._odom):
            return None
        stamps, items = self._odom.sorted()
        i = int(np.searchsorted(stamps, t_ns, side="left"))
        if 0 < i < len(stamps) and t_ns - stamps[i - 1] <= self._gap and stamps[i] - t_ns <= self._gap:
            a, b = items[i - 1], items[i]
            assert isinstance(a, Odometry) and isinstance(b, Odometry)
            return interpolate_odometry(a, b, t_ns).yaw
        j = min(max(i, 0), len(stamps) - 1)
        if i > 0 and (i == len(stamps) or t_ns - stamps[i - 1] <= stamps[i] - t_ns):
            j = i - 1
        item = items[j]
        assert isinstance(item, Odometry)
        return item.yaw if abs(int(stamps[j]) - t_ns) <= self._gap else None

    def _body_command(self, point: Setpoint, odom: Odometry | None) -> TwistCommand:
        """A setpoint as a body-frame command; a world-frame one rotated by the yaw of its time."""
        vx, vy = point.vx, point.vy
        if point.world:
            yaw = self._yaw_at(point.t_ns)
            if yaw is None:
                yaw = odom.yaw if odom is not None else math.nan
            c, s = math.cos(yaw), math.sin(yaw)
            vx, vy = c * point.vx + s * point.vy, -s * point.vx + c * point.vy
        return TwistCommand(point.t_ns, point.record_ns, vx, vy, point.vz, 0.0, 0.0, point.wz)

    def _on_camera_info(self, raw: RawMessage) -> None:
        try:
            self._camera = self._decoder.camera_info(raw)
            self.stats.camera_info_messages += 1
        except DecodeError as exc:
            self.stats.camera_info_errors += 1
            self._problem("camera info", exc)

    # -- matching -------------------------------------------------------------------------

    def _match_depth(self, t_ns: int, issues: list[str]) -> tuple[DepthImage | None, int | None]:
        if not self._topics["depth"]:
            return None, None
        if not len(self._depth):
            self.stats.depth_unmatched += 1
            return None, None
        stamps, items = self._depth.sorted()
        i = int(np.searchsorted(stamps, t_ns))
        best = None
        for j in (i - 1, i):
            if 0 <= j < len(stamps) and (
                best is None or abs(int(stamps[j]) - t_ns) < abs(int(stamps[best]) - t_ns)
            ):
                best = j
        assert best is not None
        dt = int(stamps[best]) - t_ns
        closest = self.stats.depth_closest_ns
        self.stats.depth_closest_ns = abs(dt) if closest is None else min(closest, abs(dt))
        if abs(dt) > self._slop:
            self.stats.depth_unmatched += 1
            return None, None
        self.stats.depth_matched += 1
        entry = items[best]
        assert isinstance(entry, _DepthEntry)
        if entry.raw is not None:
            first, self._depth_seen = not self._depth_seen, True
            try:
                entry.depth = self._decoder.depth(entry.raw)
            except (DecodeError, UnsupportedEncodingError) as exc:
                if isinstance(exc, UnsupportedEncodingError) and first:
                    raise
                entry.error = exc.message
                self.stats.depth_decode_errors += 1
                self._problem("depth", exc)
            entry.raw = None
        if entry.error is not None:
            issues.append(f"depth_decode_error:{entry.error}")
            return None, dt
        return entry.depth, dt

    def _match_assembled(self, t_ns: int) -> tuple[Odometry | None, int | None]:
        assert self._source is not None
        odom, dt, interpolated = self._source.match(t_ns, self._gap, self._mode == "interpolate")
        if odom is None or dt is None:
            return None, None
        closest = self.stats.odom_closest_ns
        self.stats.odom_closest_ns = abs(dt) if closest is None else min(closest, abs(dt))
        self.stats.odom_matched += 1
        if interpolated:
            self.stats.odom_interpolated += 1
        else:
            self.stats.odom_nearest += 1
        return odom, dt

    def _match_odom(self, t_ns: int) -> tuple[Odometry | None, int | None]:
        if self._source is not None:
            return self._match_assembled(t_ns)
        if not self._topics["odom"] or not len(self._odom):
            return None, None
        stamps, items = self._odom.sorted()
        n = len(stamps)
        i = int(np.searchsorted(stamps, t_ns, side="left"))
        if i < n and stamps[i] == t_ns:
            self.stats.odom_closest_ns = 0
            self.stats.odom_matched += 1
            self.stats.odom_nearest += 1
            odom = items[i]
            assert isinstance(odom, Odometry)
            return odom, 0
        before = t_ns - int(stamps[i - 1]) if i > 0 else None
        after = int(stamps[i]) - t_ns if i < n else None
        near = min(x for x in (before, after) if x is not None)
        closest = self.stats.odom_closest_ns
        self.stats.odom_closest_ns = near if closest is None else min(closest, near)
        if (
            self._mode == "interpolate"
            and before is not None
            and after is not None
            and before <= self._gap
            and after <= self._gap
        ):
            a, b = items[i - 1], items[i]
            assert isinstance(a, Odometry) and isinstance(b, Odometry)
            self.stats.odom_matched += 1
            self.stats.odom_interpolated += 1
            return interpolate_odometry(a, b, t_ns), (-before if before <= after else after)
        if near > self._gap:
            return None, None
        j = i - 1 if before is not None and (after is None or before <= after) else i
        odom = items[j]
        assert isinstance(odom, Odometry)
        self.stats.odom_matched += 1
        self.stats.odom_nearest += 1
        return odom, odom.t_ns - t_ns

    def _match_cmd(self, t_ns: int, odom: Odometry | None = None) -> TwistCommand | None:
        if not self._topics["cmd"] or not len(self._cmd):
            return None
        stamps, items = self._cmd.sorted()
        i = int(np.searchsorted(stamps, t_ns, side="right")) - 1
        if i < 0:
            return None
        cmd = items[i]
        if self._cmd_convert is not None:
            return self._body_command(cmd, odom)  # type: ignore[arg-type]
        assert isinstance(cmd, TwistCommand)
        return cmd

    def _emit(self, p: _Pending) -> Frame:
        issues = list(p.issues)
        depth, depth_dt = self._match_depth(p.t_ns, issues)
        odom, odom_dt = self._match_odom(p.t_ns)
        if odom is not None and not odom.finite:
            issues.append("nan_odom")
            self.stats.nan_odom += 1
        frame = Frame(
            t_ns=p.t_ns,
            index=self._index,
            color=p.color,
            depth=depth,
            odom=odom,
            cmd=self._match_cmd(p.t_ns, odom),
            camera=self._camera,
            record_ns=p.record_ns,
            depth_dt_ns=depth_dt,
            odom_dt_ns=odom_dt,
            issues=tuple(issues),
        )
        self._index += 1
        self.stats.color_frames += 1
        self._prune()
        return frame


def synchronise(
    messages: Iterator[RawMessage],
    decoder: MessageDecoder,
    *,
    color: str,
    depth: str | None = None,
    odom: str | None = None,
    cmd: str | None = None,
    camera_info: str | None = None,
    camera_default: CameraIntrinsics | None = None,
    depth_slop_ns: int = 20_000_000,
    odom_mode: str = "interpolate",
    odom_max_gap_ns: int = 200_000_000,
    lookahead_ns: int = 1_000_000_000,
    settle_ns: int = 50_000_000,
    max_pending: int = 32,
    max_depth_buffer: int = 64,
    max_odom_buffer: int = 1024,
    odom_source: OdomAssembler | None = None,
    cmd_convert: Callable[[RawMessage], Setpoint] | None = None,
) -> Synchronised:
    """Pair every color message of a merged log-time-ordered stream with its partners.

    Returns an object to iterate once for the ``Frame``s (one per color message, index
    0, 1, 2, ... in record order) and whose ``stats`` describe the matching afterwards.
    Memory is bounded by ``max_pending`` color frames, ``max_depth_buffer`` depth images
    and ``max_odom_buffer`` odometry samples / commands, whatever the log's length.

    Raises:
        ValueError: a bad ``odom_mode`` or negative tolerance.
        UnsupportedEncodingError / MessageDefinitionError: while iterating, when the
            color or depth topic turns out not to be decodable at all (fatal per DESIGN):
            an unsupported encoding on the topic's first message (the first one decoded,
            for depth: the first matched). On a later message it is damage to that
            message: a ``decode_error``/``depth_decode_error`` issue, and a warning.
    """
    return Synchronised(
        messages,
        decoder,
        color=color,
        depth=depth,
        odom=odom,
        cmd=cmd,
        camera_info=camera_info,
        camera_default=camera_default,
        depth_slop_ns=depth_slop_ns,
        odom_mode=odom_mode,
        odom_max_gap_ns=odom_max_gap_ns,
        lookahead_ns=lookahead_ns,
        settle_ns=settle_ns,
        max_pending=max_pending,
        max_depth_buffer=max_depth_buffer,
        max_odom_buffer=max_odom_buffer,
        odom_source=odom_source,
        cmd_convert=cmd_convert,
    )
