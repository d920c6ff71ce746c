"""The reader thread of io.stream.prefetch: same items in order, errors in place, bounded, joined on close."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from pvreplay.io.stream.prefetch import prefetched


def _threads() -> int:
    return sum(t.name == "pvreplay-reader" for t in threading.enumerate())


def test_same_items_in_order_with_their_times() -> None:
    def slow() -> Iterator[int]:
        for i in range(20):
            time.sleep(0.002)
            yield i

    got = list(prefetched(slow(), depth=3))
    assert [item for item, _ in got] == list(range(20))
    assert all(ns >= 2_000_000 for _, ns in got)  # the producer's time, sleep included
    assert _threads() == 0


def test_error_is_raised_at_its_place() -> None:
    def failing() -> Iterator[int]:
        yield 1
        yield 2
        raise KeyError("boom")

    seen = []
    with pytest.raises(KeyError, match="boom"):
        for item, _ in prefetched(failing()):
            seen.append(item)
    assert seen == [1, 2]
    assert _threads() == 0


def test_bounded_and_joined_on_early_close() -> None:
    produced = []

    def endless() -> Iterator[int]:
        i = 0
        while True:
            produced.append(i)
            yield i
            i += 1

    gen = prefetched(endless(), depth=2)
    assert next(gen)[0] == 0
    time.sleep(0.2)  # let the thread fill the queue
    assert len(produced) <= 1 + 2 + 1  # the one taken, a full queue, one waiting to be put
    gen.close()
    assert _threads() == 0


def test_depth_must_be_positive() -> None:
    with pytest.raises(ValueError, match="depth"):
        next(prefetched(iter([1]), depth=0))


def test_frame_source_prefetch_matches_plain_iteration(tmp_path: Path) -> None:
    """The frames of the bundled sample, decoded in the thread, equal the plain iteration's."""
    import numpy as np

    from pvreplay.io.stream.frames import FrameSource

    sample = Path(__file__).resolve().parents[1] / "data" / "samples" / "inspection.mcap"
    with FrameSource(sample) as a, FrameSource(sample) as b:
        plain = list(a)
        threaded = [frame for frame, _ in b.prefetched()]
    assert len(plain) == len(threaded) > 0
    for x, y in zip(plain, threaded, strict=True):
        assert x.t_ns == y.t_ns and x.issues == y.issues
        assert np.array_equal(x.color.image, y.color.image)


def test_frame_source_close_stops_an_unfinished_prefetch() -> None:
    from pvreplay.io.stream.frames import FrameSource

    sample = Path(__file__).resolve().parents[1] / "data" / "samples" / "inspection.mcap"
    with FrameSource(sample) as src:
        frames = src.prefetched()
        next(frames)
    assert _threads() == 0
