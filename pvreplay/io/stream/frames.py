"""From a log path to synchronised ``Frame`` records: open, select topics, check, stream.

This is the one entry point the commands use to read a flight (``run``, ``identify``,
the read benchmark): it decides what is fatal (no color topic, an undecodable chosen
topic) before any frame is produced, and streams everything else.

A time range (``ReadOptions.time_range``) keeps the frames whose color message was logged
inside it. The reader is asked only for the messages from ``PARTNER_MARGIN_NS`` before the
range to as much after it (``LogReader.messages_between``, which seeks where the format
has an index), so depth, odometry and commands at the range's edges still find their
partners; the first camera info is always read (it is often published once, at the start).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Generator, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

from pvreplay.errors import DecodeError, InputError, MessageDefinitionError, TopicError
from pvreplay.io.formats.base import LogReader
from pvreplay.io.formats.inspect import make_probe
from pvreplay.io.formats.open import open_log
from pvreplay.io.messages.platforms.base import Clock
from pvreplay.io.stream.select import Selection, select_topics, unusable_topics
from pvreplay.io.stream.timerange import TimeRange, contains
from pvreplay.io.stream.truth import TRUTH_FEATURES_TOPIC, TruthCollector
from pvreplay.machine import usable_cpus
from pvreplay.records import CameraIntrinsics, Frame, RawMessage, TopicInfo, TwistCommand

if TYPE_CHECKING:
    from pvreplay.io.stream.decode_ahead import DecodeAhead
    from pvreplay.io.stream.sync import Synchronised, SyncStats

log = logging.getLogger(__name__)

#: Messages read on each side of a time range besides the range itself (ns): the partners of
#: the first and last frames (depth within the slop, odometry to interpolate between).
PARTNER_MARGIN_NS = 1_000_000_000


@dataclass(frozen=True, slots=True)
class ReadOptions:
    """How frames are assembled; defaults follow DESIGN (20 ms depth slop, interpolated odometry)."""

    depth_slop_ns: int = 20_000_000
    odom_mode: str = "interpolate"
    odom_max_gap_ns: int = 200_000_000
    odom_twist_frame: str = "auto"
    overrides: Mapping[str, str | None] = field(default_factory=dict)
    #: Check the checksums the format stores (MCAP chunk and data CRCs); False is faster on trusted logs.
    validate_crcs: bool = True
    #: Run ``PRAGMA quick_check`` on ROS 2 sqlite3 storage as it opens (reads every page).
    check_db: bool = True
    time_range: TimeRange | None = None
    #: The largest image decoded (pixels, ``sync.max_image_mpx``); a larger one is a ``decode_error``.
    max_image_px: int = 50_000_000
    #: The configuration's ``[topics.odom]`` message paths (``TopicsConfig.odom_mapping``), else None.
    odom_mapping: Mapping[str, str] | None = None
    #: Decode the simulator's truth topic in the same pass (``FrameSource.truth``), when the log has it.
    collect_truth: bool = True
    #: ``--msg-path`` folders of ``<package>/msg/*.msg`` for types the log does not define
    #: (before ``PVREPLAY_MSG_PATH``'s, a sourced workspace's and pvreplay's own: ``io.messages.msgpath``).
    msg_paths: tuple[str, ...] = ()


class FrameSource:
    """An open log ready to stream frames; use as a context manager and iterate once.

    ``truth``: where the log carries the simulator's true edge lines, they are decoded from
    the same pass as the frames (``TruthCollector.result()`` once iterated), else None.
    """

    def __init__(
        self,
        path: str | Path,
        options: ReadOptions | None = None,
        camera_default: CameraIntrinsics | None = None,
    ) -> None:
        from pvreplay.io.messages.decoder import MessageDecoder
        from pvreplay.io.messages.msgpath import DefinitionSearch

        self.path = Path(path)
        self.options = options or ReadOptions()
        self.camera_default = camera_default
        self.reader: LogReader = open_log(
            self.path, validate_crcs=self.options.validate_crcs, check_db=self.options.check_db
        )
        try:
            topics = self.reader.topics()
            self.decoder = MessageDecoder(
                topics,
                path=self.path,
                odom_twist_frame=self.options.odom_twist_frame,
                search=DefinitionSearch.from_environment(self.options.msg_paths),
                max_image_px=self.options.max_image_px,
            )
            self.selection: Selection = select_topics(
                topics,
                overrides=dict(self.options.overrides),
                probe=make_probe(self.reader, self.decoder),
                path=str(self.path),
                odom_mapping=self.options.odom_mapping,
            )
            if self.selection.color is None:
                listing = ", ".join(f"{t.name} ({t.msgtype})" for t in topics) or "none"
                raise TopicError(
                    f"no color image topic (Image or CompressedImage); topics in the log: {listing}",
                    path=self.path,
                    hint="name one with --color-topic",
                )
            by_name = {t.name: t for t in topics}
            sel = self.selection
            for role in ("color", "depth", "odom", "cmd", "camera_info"):
                name = getattr(sel, role)
                reason = sel.reasons.get(role, "")
                log.info(
                    "%s: %s topic %s%s", self.path, role, name or "none", f" ({reason})" if reason else ""
                )
                if name is None:
                    continue
                if (role == "odom" and sel.recognition is not None) or (
                    role == "cmd" and sel.command is not None
                ):
                    for part in sel.odom_topics if role == "odom" else (name,):
                        self.decoder.types.require(by_name[part], path=str(self.path))
                else:
                    self._check(topics, name, role)
            for note in unusable_topics(topics, sel):
                log.warning("%s: %s", self.path, note)
            self.bounds = self._resolve_range()
            offset = self._clock_offset()
        except BaseException:
            self.reader.close()
            raise
        # From here on, a colour frame lost in a damaged chunk still comes as a LostMessage
        # (where the format's index says when it was), so that it gets its row.
        self.reader.report_lost = True
        #: the platform's clock (PX4: us since boot) mapped to log time, shared by odometry and command
        self.clock = Clock(offset)
        self.truth: TruthCollector | None = None
        if self.options.collect_truth and any(t.name == TRUTH_FEATURES_TOPIC for t in topics):
            self.truth = TruthCollector(self.decoder)
        self._stream: Synchronised | None = None
        self._prefetch: Generator[tuple[Frame, int], None, None] | None = None
        self._ahead: DecodeAhead | None = None

    def _clock_offset(self) -> int | None:
        """A platform clock's offset, measured before the stream as ``info`` measures it (None: none)."""
        recognition = self.selection.recognition
        if recognition is None or not recognition.profile.own_clock:
            return None
        from pvreplay.io.stream.assemble import measure_clock_offset

        return measure_clock_offset(self.reader, self.decoder, recognition)

    def _check(self, topics: list[TopicInfo], name: str, role: str) -> None:
        """The chosen topic is usable if one of its connections is (several may share a name).

        Messages of the other types on it are then per-message defects (a status, a warning),
        not the end of the whole log.
        """
        same = [t for t in topics if t.name == name]
        for i, topic in enumerate(same):
            try:
                self.decoder.check(topic, role)
            except MessageDefinitionError:
                if i == len(same) - 1:
                    raise
                continue
            others = sorted({t.msgtype for t in same if t.msgtype != topic.msgtype})
            if others:
                log.warning(
                    "%s: topic %s also carries %s; only its %s messages are used as %s",
                    self.path, name, ", ".join(others), topic.msgtype, role,
                )  # fmt: skip
            return

    def _resolve_range(self) -> tuple[int | None, int | None]:
        """The range in log time (ns), checked against the log; ``(None, None)`` without one."""
        rng = self.options.time_range
        if rng is None:
            return None, None
        relative = any(b is not None and b.relative for b in (rng.start, rng.end))
        first, last = self.reader.time_range() if relative else (None, None)
        self.log_start_ns = first
        lo, hi = rng.resolve(self.log_start_ns)
        if lo is not None and hi is not None and hi < lo:
            raise InputError(f"the time range ends ({hi} ns) before it starts ({lo} ns)", path=self.path)
        outside = (lo is not None and last is not None and lo > last) or (
            hi is not None and first is not None and hi < first
        )
        if outside and first is not None and last is not None:  # an intact log asked for a time it lacks
            given = rng.as_dict(first)
            raise InputError(
                f"the time range (start {given['start']}, end {given['end']}) lies outside the log,"
                f" which spans {(last - first) / 1e9:.3f} s",
                path=self.path,
                hint="see pvreplay info for its start and duration",
            )
        return lo, hi

    def range_summary(self) -> dict[str, object] | None:
        """The range as ``summary.json`` records it, None without one."""
        rng = self.options.time_range
        if rng is None:
            return None
        start = getattr(self, "log_start_ns", None)
        return {**rng.as_dict(start), "start_ns": self.bounds[0], "end_ns": self.bounds[1]}

    def _messages(self, wanted: list[str]) -> Iterator[RawMessage]:
        lo, hi = self.bounds
        if lo is None and hi is None:
            yield from self.reader.messages(wanted)
            return
        margin = PARTNER_MARGIN_NS + self.options.depth_slop_ns + self.options.odom_max_gap_ns
        info = self.selection.camera_info
        if info is not None and lo is not None:
            stream = self.reader.messages([info])
            first = next(stream, None)
            close = getattr(stream, "close", None)  # release the reader's handle now, not at GC
            if close is not None:
                close()
            if first is not None and first.log_time_ns < lo - margin:
                yield first
        yield from self.reader.messages_between(
            wanted, None if lo is None else lo - margin, None if hi is None else hi + margin
        )

    def commands(self) -> Iterator[TwistCommand]:
        """Every command logged on the chosen command topic inside the range, in log order.

        A second pass over that one topic (``--mcap-out-full`` writes them all, where a frame
        carries only the command in force at its stamp); one that does not decode is skipped
        (the replay's pass already warned about it).
        """
        topic = self.selection.cmd
        if topic is None:
            return
        lo, hi = self.bounds
        for raw in self.reader.messages_between([topic], lo, hi):
            try:
                yield self.decoder.twist(raw)
            except DecodeError:
                continue

    @property
    def stats(self) -> SyncStats | None:
        """The synchroniser's counts (after or during iteration), or None before it starts."""
        return None if self._stream is None else self._stream.stats

    def __iter__(self) -> Iterator[Frame]:
        return self._frames(decode_ahead=False)

    def _frames(self, decode_ahead: bool) -> Iterator[Frame]:
        """The frames; ``decode_ahead``: compressed images decoded on a thread (``stream.decode_ahead``)."""
        from pvreplay.io.stream.sync import synchronise

        sel = self.selection
        wanted = [name for name in (sel.color, sel.depth, *sel.odom_topics, sel.cmd, sel.camera_info) if name]
        if self.truth is not None and self.truth.topic not in wanted:
            messages = self._diverted(self._messages([*wanted, self.truth.topic]), self.truth)
        else:
            messages = self._messages(wanted)
        decoder: Any = self.decoder
        if decode_ahead:
            from pvreplay.io.stream.decode_ahead import DecodeAhead

            decoder = self._ahead = DecodeAhead(self.decoder, sel.color or "", sel.depth)
            messages = decoder.messages(messages)
        self._stream = synchronise(
            messages,
            decoder,
            color=sel.color or "",
            depth=sel.depth,
            odom=sel.odom,
            cmd=sel.cmd,
            camera_info=sel.camera_info,
            camera_default=self.camera_default,
            depth_slop_ns=self.options.depth_slop_ns,
            odom_mode=self.options.odom_mode,
            odom_max_gap_ns=self.options.odom_max_gap_ns,
            **platform_readers(sel, self.decoder, self.clock),
        )
        lo, hi = self.bounds
        if lo is None and hi is None:
            return iter(self._stream)
        return self._inside(iter(self._stream), lo, hi)

    @staticmethod
    def _diverted(messages: Iterator[RawMessage], truth: TruthCollector) -> Iterator[RawMessage]:
        """The messages for the synchroniser; the truth topic's go to ``truth`` instead."""
        topic, add = truth.topic, truth.add
        for raw in messages:
            if raw.topic == topic:
                add(raw)
            else:
                yield raw

    @staticmethod
    def _inside(frames: Iterator[Frame], lo: int | None, hi: int | None) -> Iterator[Frame]:
        """The frames in the range, numbered from 0 (their index in the log before it is unknown)."""
        k = 0
        for f in frames:
            if contains(f.record_ns, lo, hi):
                yield dataclasses.replace(f, index=k)
                k += 1

    def prefetched(
        self, depth: int = 4, *, decode_ahead: bool = True
    ) -> Generator[tuple[Frame, int], None, None]:
        """The frames with their read + decode + sync time (ns), produced by a reader thread.

        See ``io.stream.prefetch``: decoding the next frames overlaps the caller's work on this one;
        ``decode_ahead``: compressed images are decoded on one more thread (``io.stream.decode_ahead``)
        where the machine has more than one core.
        ``close`` stops and joins the thread first, however the caller left the loop.
        """
        from pvreplay.io.stream.prefetch import prefetched

        # with a core to spare, the images are decoded on a third thread too (io.stream.decode_ahead)
        self._prefetch = prefetched(self._frames(decode_ahead and usable_cpus() > 1), depth)
        return self._prefetch

    def close(self) -> None:
        if self._prefetch is not None:  # stop and join the reader thread before the file closes
            self._prefetch.close()
        if self._ahead is not None:  # and the decoding thread it fed
            self._ahead.close()
        self.reader.close()

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def platform_readers(sel: Selection, decoder: Any, clock: Clock) -> dict[str, Any]:
    """The synchroniser's ``odom_source`` and ``cmd_convert`` for a platform profile (empty without one)."""
    from pvreplay.io.stream.assemble import OdomAssembler, setpoint_reader

    out: dict[str, Any] = {}
    if sel.recognition is not None:
        out["odom_source"] = OdomAssembler(sel.recognition, decoder, clock)
    if sel.command is not None and sel.cmd is not None:
        out["cmd_convert"] = setpoint_reader(sel.command, decoder, clock)
    return out


def iter_frames(
    path: str | Path, options: ReadOptions | None = None, camera_default: CameraIntrinsics | None = None
) -> Iterator[Frame]:
    """Stream the synchronised frames of ``path`` (closing the log at the end)."""
    with FrameSource(path, options, camera_default) as source:
        yield from source
