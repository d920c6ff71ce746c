"""Facts about a log read in one pass: per-topic counts and rates, and the image-encoding probe.

``pvreplay info`` (``pvreplay.commands.info``) shows them; the frame reader uses the probe
to choose the color and depth topics the same way.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import islice
from typing import Any

from pvreplay.errors import PvreplayError
from pvreplay.io.formats.base import LogReader
from pvreplay.records import TopicInfo


@dataclass(frozen=True, slots=True)
class TopicSummary:
    """One row of ``pvreplay info``'s topic table.

    ``definition``: where the type's definition comes from (``log``, ``--msg-path``,
    ``workspace``, ``shipped``, ``missing``; empty when not asked), ``definition_detail``
    the file or store, or why it is missing.
    """

    name: str
    type: str
    encoding: str
    count: int
    rate_hz: float | None
    definition: str = ""
    definition_detail: str = ""


def make_probe(reader: LogReader, decoder: Any = None) -> Any:
    """An ``ImageProbe`` that decodes the first message of a topic to read its encoding."""
    from pvreplay.io.messages.decoder import MessageDecoder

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


def scan_topics(
    reader: LogReader, start_ns: int | None = None, end_ns: int | None = None
) -> dict[str, tuple[int, int, int]]:
    """One pass over every message (in ``[start_ns, end_ns]`` when given): per topic (count, first, last).

    Reading through the whole log is what finds damage that an intact index hides (a
    corrupt chunk in the middle), so ``truncated`` is reliable after it.
    """
    seen: dict[str, list[int]] = {}
    ranged = start_ns is not None or end_ns is not None
    for msg in reader.messages_between(None, start_ns, end_ns) if ranged else reader.messages():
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
