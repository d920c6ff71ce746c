"""``inspect_log``: what ``pvreplay info`` reports about one log, as a plain typed result.

Kept apart from the CLI so that tests, ``run`` and reports get the same facts as the
table a user sees.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from itertools import islice
from pathlib import Path
from typing import Any

from pvreplay.errors import PvreplayError
from pvreplay.io.base import LogReader
from pvreplay.io.open import open_log
from pvreplay.io.select import Selection, base_type, select_topics
from pvreplay.records import TopicInfo


@dataclass(frozen=True, slots=True)
class TopicSummary:
    name: str
    type: str
    encoding: str
    count: int
    rate_hz: float | None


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
                }
                for t in self.topics
            ],
            "selected": self.selection.as_dict(),
            "reasons": dict(self.selection.reasons),
            "warnings": list(self.warnings),
        }


def make_probe(reader: LogReader, decoder: Any = None) -> Any:
    """An ``ImageProbe`` that decodes the first message of a topic to read its encoding."""
    from pvreplay.io.messages import MessageDecoder

    decoder = decoder or MessageDecoder(reader.topics(), path=reader.path)

    def probe(topic: TopicInfo) -> str | None:
        try:
            first = next(islice(reader.messages([topic.name]), 1), None)
            if first is None:
                return None
            return decoder.image_encoding(first)
        except PvreplayError:
            return None

    return probe


def scan_topics(reader: LogReader) -> dict[str, tuple[int, int, int]]:
    """One pass over every message: per topic (count, first, last log time).

    Reading through the whole log is what finds damage that an intact index hides (a
    corrupt chunk in the middle), so ``truncated`` is reliable after it.
    """
    seen: dict[str, list[int]] = {}
    for msg in reader.messages():
        t = msg.log_time_ns
        row = seen.get(msg.topic)
        if row is None:
            seen[msg.topic] = [1, t, t]
        else:
            row[0] += 1
            row[1] = min(row[1], t)
            row[2] = max(row[2], t)
    return {name: (c, a, b) for name, (c, a, b) in seen.items()}


def summarise_topics(
    topics: list[TopicInfo], scanned: dict[str, tuple[int, int, int]], truncated: bool
) -> tuple[TopicSummary, ...]:
    """Merge connections sharing (topic, type, encoding); rate = (count - 1) / own time span.

    Counts are the storage's; after damage they are what could be read.
    """
    merged: dict[tuple[str, str, str], int] = {}
    for t in topics:
        key = (t.name, t.msgtype, t.encoding)
        merged[key] = merged.get(key, 0) + t.count
    per_name: dict[str, int] = {}
    for name, _, _ in merged:
        per_name[name] = per_name.get(name, 0) + 1
    rows = []
    for (name, msgtype, enc), count in sorted(merged.items()):
        n, first, last = scanned.get(name, (0, 0, 0))
        if truncated and per_name[name] == 1:
            count = n
        span = (last - first) / 1e9
        rate = round((n - 1) / span, 3) if n > 1 and span > 0 else None
        rows.append(TopicSummary(name, msgtype, enc, count, rate))
    return tuple(rows)


def inspect_log(path: str | Path, overrides: Mapping[str, str | None] | None = None) -> LogInfo:
    """Open ``path``, read it through once, and choose the pipeline's topics."""
    with open_log(path) as reader:
        topics = reader.topics()
        scanned = scan_topics(reader)
        start_ns: int | None
        end_ns: int | None
        if scanned:
            start_ns = min(first for _, first, _ in scanned.values())
            end_ns = max(last for _, _, last in scanned.values())
        else:
            start_ns = end_ns = None
        probe = (
            make_probe(reader)
            if any(base_type(t.msgtype).startswith("sensor_msgs/") for t in topics)
            else None
        )
        selection = select_topics(topics, overrides=dict(overrides or {}), probe=probe, path=str(path))
        summaries = summarise_topics(topics, scanned, reader.truncated)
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
            warnings=tuple(reader.warnings),
        )
