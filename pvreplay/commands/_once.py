"""Each warning printed once per command, however often the same log is opened.

Why: one command opens a log more than once (``run`` reads the frames and then the truth
topic; ``identify`` checks the topics, then reads the frames; ``sweep`` replays it per
combination), and each reader reports the log's damage anew. The readers keep their own
lists (``LogReader.warnings``, recorded in ``summary.json``); only the printing is
deduplicated, by the exact message text, which names the log.
"""

from __future__ import annotations

import logging


class OncePerMessage(logging.Filter):
    """Drop a warning whose message text was already let through by this filter."""

    def __init__(self) -> None:
        super().__init__()
        self._seen: set[str] = set()

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno < logging.WARNING:
            return True
        text = record.getMessage()
        if text in self._seen:
            return False
        self._seen.add(text)
        return True
