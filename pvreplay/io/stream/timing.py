"""The frame interval of a log's color topic, from its first messages (no full pass)."""

from __future__ import annotations

import itertools

import numpy as np

from pvreplay.io.formats.base import LogReader
from pvreplay.numeric import median

#: Intervals the median is taken over: enough to ignore one dropped frame.
INTERVALS = 16


def frame_interval_s(reader: LogReader, topic: str | None, intervals: int = INTERVALS) -> float | None:
    """Median interval (s) between the first ``intervals + 1`` messages of ``topic``; None if unknown.

    Log times are used: what the Kalman model's ``dt`` is checked against needs no decoding.
    """
    if topic is None:
        return None
    messages = reader.messages([topic])
    try:
        times = [m.log_time_ns for m in itertools.islice(messages, intervals + 1)]
    finally:
        close = getattr(messages, "close", None)
        if close is not None:
            close()  # release the reader's position before the replay reads the log again
    d = np.diff(np.sort(np.asarray(times, dtype=np.int64)))
    d = d[d > 0]
    return median(d) / 1e9 if d.size else None
