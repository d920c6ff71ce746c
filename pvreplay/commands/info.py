"""``pvreplay info``: what one log holds and which topics pvreplay would use, as a typed result.

``inspect_log`` is the library function behind the command; the CLI prints its ``LogInfo``
as tables (``pvreplay.console``) or as ``as_json()``, so tests and scripts get the same facts
as the table a user sees.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pvreplay.errors import MessageDefinitionError
from pvreplay.io.formats.inspect import TopicSummary, make_probe, scan_topics, summarise_topics
from pvreplay.io.formats.open import open_log
from pvreplay.io.stream.select import Selection, base_type, profile_title, select_topics, unusable_topics
from pvreplay.io.stream.timerange import TimeRange


@dataclass(frozen=True, slots=True)
class LogInfo:
    """Everything ``pvreplay info`` shows; ``as_json`` is the ``--json`` object."""

    path: str
    format: str
    storage: str | None
    version: str | None
    start_ns: int | None
    end_ns: int | None
    message_count: int
    truncated: bool
    topics: tuple[TopicSummary, ...]
    selection: Selection
    warnings: tuple[str, ...] = field(default_factory=tuple)
    #: a platform's own clock (PX4) mapped to log time: log minus platform time (ns), else None
    clock_offset_ns: int | None = None
    #: ``--start``/``--end`` as resolved (``io.stream.timerange.TimeRange.as_dict``); None: the whole log.
    time_range: dict[str, Any] | None = None

    @property
    def duration_s(self) -> float | None:
        if self.start_ns is None or self.end_ns is None:
            return None
        return (self.end_ns - self.start_ns) / 1e9

    def as_json(self) -> dict[str, Any]:
        return {
            "format": self.format,
            "path": self.path,
            "storage": self.storage,
            "version": self.version,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": self.duration_s,
            "message_count": self.message_count,
            "truncated": self.truncated,
            "topics": [
                {
                    "name": t.name,
                    "type": t.type,
                    "encoding": t.encoding,
                    "count": t.count,
                    "rate_hz": t.rate_hz,
                    "definition": t.definition,
                    "definition_detail": t.definition_detail,
                }
                for t in self.topics
            ],
            "selected": self.selection.as_dict(),
            "reasons": dict(self.selection.reasons),
            "profile": {
                "key": self.selection.profile,
                "title": profile_title(self.selection),
                "clock_offset_ns": self.clock_offset_ns,
                "odom_topics": list(self.selection.odom_topics),
                "providers": {}
                if self.selection.recognition is None
                else self.selection.recognition.providers,
            },
            "warnings": list(self.warnings),
            "time_range": self.time_range,
        }


def _with_definition(row: TopicSummary, decoder: Any, reader: Any) -> TopicSummary:
    """The row with where its type's definition comes from; a layout still open is settled by a message."""
    types = decoder.types
    if types.pending_layout(row.type, row.encoding) and row.count:
        stream = reader.messages([row.name])
        first = next(iter(stream), None)
        close = getattr(stream, "close", None)  # release the reader's handle now, not at GC
        if close is not None:
            close()
        if first is not None:
            try:
                types.choose_layout(first)
            except MessageDefinitionError as exc:
                return dataclasses.replace(row, definition="missing", definition_detail=exc.message)
    source = types.source(row.type, row.encoding)
    return dataclasses.replace(row, definition=source.kind, definition_detail=source.detail)


def _range(value: Any) -> TimeRange | None:
    return value if isinstance(value, TimeRange | None) else TimeRange.of(*value)


def inspect_log(
    path: str | Path,
    overrides: Mapping[str, str | None] | None = None,
    time_range: Any = None,
    *,
    validate_crcs: bool = True,
    check_db: bool = True,
    msg_paths: Sequence[str | Path] = (),
    odom_mapping: Mapping[str, str] | None = None,
) -> LogInfo:
    """Open ``path``, read it through once, and choose the pipeline's topics.

    With ``time_range`` (an ``io.stream.timerange.TimeRange`` or a ``(start, end)`` pair of
    ``--start``/``--end`` bounds) the counts,
    first/last times and rates are those of the messages logged inside it.
    ``validate_crcs=False`` (``--no-crc``) skips the checksums the format stores and
    ``check_db=False`` (``--no-check-db``) sqlite's quick_check of ROS 2 .db3 storage.
    ``msg_paths`` (``--msg-path``): folders of ``<package>/msg/*.msg`` for the types the log
    does not define; each topic's row says where its definition came from, or why none.
    ``odom_mapping`` (the configuration's ``[topics.odom]``, ``TopicsConfig.odom_mapping``):
    the odometry of a robot no profile knows, chosen as ``run`` chooses it (``FrameSource``).
    """
    from pvreplay.io.messages.decoder import MessageDecoder
    from pvreplay.io.messages.msgpath import DefinitionSearch

    with open_log(path, validate_crcs=validate_crcs, check_db=check_db) as reader:
        topics = reader.topics()
        lo = hi = None
        range_info = None
        time_range = _range(time_range)
        if time_range is not None:
            log_start = reader.time_range()[0]
            lo, hi = time_range.resolve(log_start)
            range_info = time_range.as_dict(log_start)
        scanned = scan_topics(reader, lo, hi)
        start_ns: int | None
        end_ns: int | None
        if scanned:
            start_ns = min(first for _, first, _ in scanned.values())
            end_ns = max(last for _, _, last in scanned.values())
        else:
            start_ns = end_ns = None
        search = DefinitionSearch.from_environment(msg_paths)
        decoder = MessageDecoder(topics, path=reader.path, search=search)
        probe = (
            make_probe(reader, decoder)
            if any(base_type(t.msgtype).startswith("sensor_msgs/") for t in topics)
            else None
        )
        selection = select_topics(
            topics, overrides=dict(overrides or {}), probe=probe, path=str(path), odom_mapping=odom_mapping
        )
        offset = None
        if selection.recognition is not None and selection.recognition.profile.own_clock:
            from pvreplay.io.stream.assemble import measure_clock_offset

            offset = measure_clock_offset(reader, decoder, selection.recognition)
        notes = unusable_topics(topics, selection)
        for note in notes:
            logging.getLogger(__name__).warning("%s: %s", path, note)
        summaries = summarise_topics(topics, scanned, reader.truncated or time_range is not None)
        summaries = tuple(_with_definition(t, decoder, reader) for t in summaries)
        return LogInfo(
            path=str(path),
            format=reader.format,
            storage=reader.storage,
            version=reader.version,
            start_ns=start_ns,
            end_ns=end_ns,
            message_count=sum(t.count for t in summaries),
            truncated=reader.truncated,
            topics=summaries,
            selection=selection,
            warnings=(*reader.warnings, *notes),
            time_range=range_info,
            clock_offset_ns=offset,
        )
