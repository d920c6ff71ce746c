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


def make_probe(reader: LogReader) -> Any:
    """An ``ImageProbe`` that decodes the first message of a topic to read its encoding."""
    from pvreplay.io.messages import MessageDecoder

    decoder = MessageDecoder(reader.topics(), path=reader.path)

    def probe(topic: TopicInfo) -> str | None:
        try:
            first = next(islice(reader.messages([topic.name]), 1), None)
            if first is None:
                return None
            return decoder.image_encoding(first)
        except PvreplayError:
            return None

    return probe


def summarise_topics(
    topics: list[TopicInfo], start_ns: int | None, end_ns: int | None
) -> tuple[TopicSummary, ...]:
    """Merge connections sharing (topic, type, encoding) and give each an average rate."""
    merged: dict[tuple[str, str, str], int] = {}
    for t in topics:
        key = (t.name, t.msgtype, t.encoding)
        merged[key] = merged.get(key, 0) + t.count
    span = None if start_ns is None or end_ns is None or end_ns <= start_ns else (end_ns - start_ns) / 1e9
    return tuple(
        TopicSummary(name, msgtype, enc, count, round((count - 1) / span, 3) if span and count > 1 else None)
        for (name, msgtype, enc), count in sorted(merged.items())
    )


def inspect_log(path: str | Path, overrides: Mapping[str, str | None] | None = None) -> LogInfo:
    """Open ``path``, list its topics and choose the pipeline's topics, without decoding images."""
    with open_log(path) as reader:
        topics = reader.topics()
        start_ns, end_ns = reader.time_range()
        probe = (
            make_probe(reader)
            if any(base_type(t.msgtype).startswith("sensor_msgs/") for t in topics)
            else None
        )
        selection = select_topics(topics, overrides=dict(overrides or {}), probe=probe, path=str(path))
        return LogInfo(
            path=str(path),
            format=reader.format,
            storage=reader.storage,
            version=reader.version,
            start_ns=start_ns,
            end_ns=end_ns,
            message_count=sum(t.count for t in topics),
            truncated=reader.truncated,
            topics=summarise_topics(topics, start_ns, end_ns),
            selection=selection,
            warnings=tuple(reader.warnings),
        )
