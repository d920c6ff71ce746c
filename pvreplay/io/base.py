"""The reader interface every log format implements.

A ``LogReader`` lists topics cheaply (from an index or summary when the file has one) and
streams ``RawMessage`` records in log-time order, filtered by topic before anything is
copied or decoded. Decoding is a separate step (``io.messages``).

Damage rules (DESIGN "Bad input"): a file that cannot be opened at all raises
``LogFormatError`` from the constructor; damage found later (a truncated or corrupt
chunk, a bad record) stops the stream at the damage, sets ``truncated`` and adds a
warning; it never raises anything but a ``PvreplayError``.
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections.abc import Collection, Iterator
from pathlib import Path
from types import TracebackType

from pvreplay.records import RawMessage, TopicInfo

log = logging.getLogger(__name__)


class LogReader(ABC):
    """Base class of the format readers (``ros1 bag``, ``ros2 sqlite3``, ``ros2 mcap``, ``mcap``)."""

    #: Human name of the format, as ``pvreplay info`` prints it.
    format: str = ""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.warnings: list[str] = []
        self.truncated = False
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

        Damage ends the stream early with ``truncated`` set and a warning; the
        messages read before it are still yielded.
        """

    def messages_between(
        self, topics: Collection[str] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[RawMessage]:
        """``messages(topics)`` with log time in ``[start_ns, end_ns]`` (None: open side).

        This default reads from the beginning and stops after ``end_ns``; formats with an
        index override it to seek to ``start_ns`` without decoding what lies before.
        """
        for msg in self.messages(topics):
            t = msg.log_time_ns
            if end_ns is not None and t > end_ns:
                return
            if start_ns is None or t >= start_ns:
                yield msg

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
            log.warning("%s: %s", self.path, text)

    def mark_truncated(self, why: str) -> None:
        """Record that the stream stopped at damage; the messages before it remain valid."""
        self.truncated = True
        self.warn(f"log is damaged, read up to the damage: {why}")

    def __enter__(self) -> LogReader:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
