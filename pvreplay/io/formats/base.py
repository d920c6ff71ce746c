"""The reader interface every log format implements.

A ``LogReader`` lists topics cheaply (from an index or summary when the file has one) and
streams ``RawMessage`` records in log-time order, filtered by topic before anything is
copied or decoded. Decoding is a separate step (``io.messages``).

Damage rules (DESIGN "Bad input"): a file that cannot be opened at all raises
``LogFormatError`` from the constructor. Damage found later costs only the damaged part:
a chunk (or record) that fails to decompress, fails its CRC or does not parse is skipped
with ``mark_damaged_chunk`` (a warning naming its offset and size; ``damaged_chunks``
counts them) and reading goes on at the next chunk, found by the index or by
resynchronising on the next record. Only where nothing after the damage can be found (a
cut-off file) does the stream stop, with ``truncated`` set and a warning. Nothing but a
``PvreplayError`` is ever raised.
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections.abc import Collection, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

from pvreplay.records import RawMessage, TopicInfo

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class LostMessage(RawMessage):
    """A message the log's index places at ``log_time_ns``, in a chunk too damaged to read.

    Why: DESIGN promises a row for every colour frame. When a chunk fails its CRC or does
    not decompress, its messages are gone but the format's own index (MCAP MessageIndex
    records, ROS 1 index data) still says which topic had one when. A reader yields these
    (``data`` empty, ``why`` naming the chunk) only when ``LogReader.report_lost`` is set,
    so that the synchroniser can give each lost colour frame its row (``decode_error``)
    while every other consumer sees the stream as before.
    """

    why: str = ""


class LogReader(ABC):
    """Base class of the format readers (``ros1 bag``, ``ros2 sqlite3``, ``ros2 mcap``, ``mcap``)."""

    #: Human name of the format, as ``pvreplay info`` prints it.
    format: str = ""
    #: False for a reader nested in another (a bag's storage file): the outer reader logs
    #: the warnings it takes over, so each one is printed once.
    log_warnings: bool = True
    #: Yield a ``LostMessage`` for each message of a damaged chunk whose time the format's
    #: index still gives (the frame source sets it: every colour frame gets a row).
    report_lost: bool = False

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.warnings: list[str] = []
        self.truncated = False
        #: Offset -> warning of every chunk/record skipped as damaged (``damaged_chunks``).
        self._damaged_at: dict[tuple[str, int], str] = {}
        #: Storage plugin (``sqlite3``/``mcap`` for ROS 2 bags), else None.
        self.storage: str | None = None
        #: Bag header version (``2.0``), rosbag2 metadata version, or MCAP magic version.
        self.version: str | None = None

    # -- what every format provides ---------------------------------------------------

    @abstractmethod
    def topics(self) -> list[TopicInfo]:
        """Every topic of the log, those without messages too, with the counts the storage holds."""

    @abstractmethod
    def messages(self, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
        """Stream the messages of ``topics`` (all when None) in log-time order.

        A damaged chunk is skipped with a warning (``damaged_chunks``) and the stream
        goes on; only a cut-off file ends it early, with ``truncated`` set.
        """

    def messages_between(
        self, topics: Collection[str] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[RawMessage]:
        """``messages(topics)`` with log time in ``[start_ns, end_ns]`` (None: open side).

        This default reads from the beginning and stops after ``end_ns``; formats with an
        index override it to seek to ``start_ns`` without decoding what lies before.
        """
        return in_range(self.messages(topics), start_ns, end_ns)

    def close(self) -> None:  # noqa: B027 - optional hook, most readers hold no handle
        """Release file handles; safe to call twice."""

    # -- derived, overridable when a format knows better ---------------------------------

    def time_range(self) -> tuple[int | None, int | None]:
        """Earliest and latest log time in ns (inclusive), None when there are no messages."""
        start: int | None = None
        end: int | None = None
        for msg in self.messages():
            t = msg.log_time_ns
            start = t if start is None or t < start else start
            end = t if end is None or t > end else end
        return start, end

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics())

    def topic(self, name: str) -> TopicInfo | None:
        """The topic called ``name`` or None (first match when several connections share it)."""
        return next((t for t in self.topics() if t.name == name), None)

    def warn(self, text: str) -> None:
        """Record a non-fatal problem found in the log (shown by ``info`` and ``run``)."""
        if text not in self.warnings:
            self.warnings.append(text)
            if self.log_warnings:
                log.warning("%s: %s", self.path, text)

    def mark_truncated(self, why: str) -> None:
        """Record that the stream stopped at damage; the messages before it remain valid."""
        self.truncated = True
        self.warn(f"log is damaged, read up to the damage: {why}")

    def mark_damaged_chunk(
        self, offset: int, size: int, why: str, messages: int | None = None, source: str = ""
    ) -> None:
        """Record that the chunk/record at ``offset`` (``size`` bytes) was skipped; reading went on.

        ``messages`` is how many messages the index says it held, when the format says;
        ``source`` names the storage file of a split bag. The same chunk found twice (a
        second ``messages()`` pass) counts and warns once.
        """
        lost = f", {messages} messages" if messages is not None else ""
        where = f"{source}: " if source else ""
        self.mark_damaged(
            (source, offset), f"{where}damaged chunk at byte {offset} ({size} bytes{lost}) skipped: {why}"
        )

    def mark_damaged(self, key: tuple[str, int], text: str) -> None:
        """Count the damaged part ``key`` (storage file, offset or row id) once and warn ``text``."""
        if key not in self._damaged_at:
            self._damaged_at[key] = text
            self.warn(text)

    def adopt_damage(self, other: LogReader, source: str) -> None:
        """Take over the damaged parts another reader found (a storage file of a bag)."""
        for (_src, offset), text in other._damaged_at.items():
            self.mark_damaged((source, offset), f"{source}: {text}")

    @property
    def damaged_chunks(self) -> int:
        """How many chunks/records were skipped as damaged (the run summary records it)."""
        return len(self._damaged_at)

    def __enter__(self) -> LogReader:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


class IndexedReader(LogReader):
    """A reader whose chunk index tells which chunks can hold a time range (ROS 1 bag, MCAP).

    ``messages`` and ``messages_between`` are one scan, ``_messages``: given a range it
    reads only the chunks whose times meet it; ``in_range`` trims their edges.
    """

    def messages(self, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
        return self._messages(topics, None, None)

    def messages_between(
        self, topics: Collection[str] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[RawMessage]:
        return in_range(self._messages(topics, start_ns, end_ns), start_ns, end_ns)

    @abstractmethod
    def _messages(
        self, topics: Collection[str] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[RawMessage]:
        """The messages of ``topics`` (all when None) in log-time order, from the chunks meeting the range."""


def in_range(
    messages: Iterable[RawMessage], start_ns: int | None, end_ns: int | None
) -> Iterator[RawMessage]:
    """The messages of a log-time-ordered stream inside ``[start_ns, end_ns]``; stops after ``end_ns``."""
    for msg in messages:
        if end_ns is not None and msg.log_time_ns > end_ns:
            return
        if start_ns is None or msg.log_time_ns >= start_ns:
            yield msg
