"""Frames read and decoded in a background thread while the caller processes the previous ones.

Reading a chunk (zstd/lz4), decoding the images (``cv2.imdecode``, numpy copies of raw
images) and the pipeline's OpenCV calls release the GIL, so a reader thread one bounded
queue ahead of the pipeline overlaps the two on a second core: the frame loop waits only for
what decoding costs beyond the pipeline. The queue holds at most ``depth`` frames, so memory
stays flat in log length.

Each frame comes with the nanoseconds the reader thread spent producing it (read, decode,
sync: the ``decode`` stage), not the time the consumer waited for it.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Generator, Iterator
from typing import TypeVar

T = TypeVar("T")

_END = object()
_POLL_S = 0.05


class _Failure:
    """An exception of the reader thread, re-raised in the consumer."""

    def __init__(self, exc: BaseException) -> None:
        self.exc = exc


def prefetched(items: Iterator[T], depth: int = 4) -> Generator[tuple[T, int], None, None]:
    """``(item, ns to produce it)`` for each item of ``items``, produced by a reader thread.

    ``items`` is advanced only by that thread. An exception it raises is re-raised here, at
    its place in the sequence; when the consumer stops early (``close``, an exception, a
    ``break``) the thread is told to stop and joined before this generator returns.
    """
    if depth < 1:
        raise ValueError(f"depth must be >= 1, got {depth}")
    slots: queue.Queue[object] = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(item: object) -> bool:
        while not stop.is_set():
            try:
                slots.put(item, timeout=_POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            while not stop.is_set():
                t0 = time.perf_counter_ns()
                try:
                    item = next(items)
                except StopIteration:
                    put(_END)
                    return
                if not put((item, time.perf_counter_ns() - t0)):
                    return
        except BaseException as exc:  # handed to the consumer, which re-raises it
            put(_Failure(exc))
        finally:  # a generator's own cleanup (e.g. io.stream.decode_ahead's thread) runs in this thread, now
            close = getattr(items, "close", None)
            if close is not None:
                close()

    thread = threading.Thread(target=produce, name="pvreplay-reader", daemon=True)
    thread.start()
    try:
        while True:
            got = slots.get()
            if got is _END:
                return
            if isinstance(got, _Failure):
                raise got.exc
            yield got  # type: ignore[misc]
    finally:
        stop.set()
        thread.join()
