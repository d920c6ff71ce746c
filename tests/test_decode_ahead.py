"""io.stream.decode_ahead: the same frames, issues and errors as decoding on demand, bounded, and joined."""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pvreplay.errors import DecodeError, UnsupportedEncodingError
from pvreplay.io.formats.open import open_log
from pvreplay.io.messages.decoder import MessageDecoder
from pvreplay.io.stream.decode_ahead import DecodeAhead
from pvreplay.io.stream.frames import FrameSource
from pvreplay.io.stream.sync import synchronise
from pvreplay.machine import usable_cpus
from pvreplay.records import Frame, RawMessage
from tests.test_bad_input import COLOR, DEPTH, ODOM, write_small_log

CMP = "sensor_msgs/msg/CompressedImage"


def _threads() -> int:
    return sum(t.name.startswith("pvreplay-decode") for t in threading.enumerate())


class FakeDecoder:
    """Records which images it decoded; ``bad`` names the payloads whose decoding raises."""

    def __init__(self, bad: frozenset[bytes] = frozenset()) -> None:
        self.decoded: list[bytes] = []
        self.bad = bad
        self.other_calls = 0

    def _decode(self, raw: RawMessage, kind: str) -> tuple[str, bytes]:
        time.sleep(0.001)
        self.decoded.append(bytes(raw.data))
        if bytes(raw.data) in self.bad:
            raise DecodeError(f"{raw.topic}: corrupt")
        return kind, bytes(raw.data)

    def color(self, raw: RawMessage) -> tuple[str, bytes]:
        return self._decode(raw, "color")

    def depth(self, raw: RawMessage) -> tuple[str, bytes]:
        return self._decode(raw, "depth")

    def stamp_ns(self, raw: RawMessage) -> int:
        self.other_calls += 1
        return raw.log_time_ns


def _stream(n: int, depth_every: int = 1) -> list[RawMessage]:
    out = []
    for i in range(n):
        t = 1000 + i * 10
        out.append(RawMessage("c", CMP, "cdr", t, f"c{i}".encode()))
        if i % depth_every == 0:
            out.append(RawMessage("d", CMP, "cdr", t + 1, f"d{i}".encode()))
        out.append(RawMessage("o", "nav_msgs/msg/Odometry", "cdr", t + 2, f"o{i}".encode()))
    return out


def test_messages_pass_unchanged_and_images_come_from_the_thread() -> None:
    fake = FakeDecoder()
    ahead = DecodeAhead(fake, "c", "d", images=2)
    stream = _stream(10)
    passed = []
    for raw in ahead.messages(iter(stream)):
        passed.append(raw)
        if raw.topic == "c":
            assert ahead.color(raw) == ("color", raw.data)
        elif raw.topic == "d":
            assert ahead.depth(raw) == ("depth", raw.data)
        else:
            assert ahead.stamp_ns(raw) == raw.log_time_ns  # everything else is the decoder's
    assert passed == stream
    assert sorted(fake.decoded) == sorted(r.data for r in stream if r.topic in "cd")  # each once
    assert _threads() == 0


def test_an_error_is_raised_by_the_call_for_its_message() -> None:
    fake = FakeDecoder(bad=frozenset({b"c3"}))
    ahead = DecodeAhead(fake, "c", None)
    got = []
    for raw in ahead.messages(iter(_stream(6))):
        if raw.topic != "c":
            continue
        try:
            got.append(ahead.color(raw)[1])
        except DecodeError as exc:
            got.append(exc.message)
    assert got == [b"c0", b"c1", b"c2", "c: corrupt", b"c4", b"c5"]


def test_raw_images_and_other_topics_are_decoded_on_demand() -> None:
    fake = FakeDecoder()
    ahead = DecodeAhead(fake, "c", "d")
    raw_image = RawMessage("c", "sensor_msgs/Image", "ros1", 5, b"raw")
    assert list(ahead.messages(iter([raw_image]))) == [raw_image]
    assert fake.decoded == []  # a raw image is a view: nothing to do ahead
    assert ahead.color(raw_image) == ("color", b"raw")


def test_unmatched_depth_images_are_bounded_and_decoded_when_asked() -> None:
    """Depth at three times the colour rate, never asked for: the futures kept stay bounded."""
    fake = FakeDecoder()
    ahead = DecodeAhead(fake, "c", "d", images=2, max_kept=4)
    stream = []
    for i in range(30):
        stream += [RawMessage("d", CMP, "cdr", 10 * i + k, f"d{i}.{k}".encode()) for k in range(3)]
        stream.append(RawMessage("c", CMP, "cdr", 10 * i + 5, f"c{i}".encode()))
    first_depth = stream[0]
    for raw in ahead.messages(iter(stream)):
        assert len(ahead._ahead) <= 4
        if raw.topic == "c":
            ahead.color(raw)
    assert ahead.depth(first_depth) == ("depth", b"d0.0")  # long evicted: decoded now


def test_an_early_stop_ends_the_thread() -> None:
    fake = FakeDecoder()
    ahead = DecodeAhead(fake, "c", "d")

    def endless() -> Iterator[RawMessage]:
        i = 0
        while True:
            yield RawMessage("c", CMP, "cdr", i, b"x%d" % i)
            i += 1

    gen = ahead.messages(endless())
    for _ in range(5):
        ahead.color(next(gen))
    assert _threads() == 1
    gen.close()
    assert _threads() == 0
    assert len(fake.decoded) <= 5 + 3  # the window ahead, not the endless stream


def _frames(messages: list[RawMessage], decoder: Any) -> list[Frame]:
    return list(synchronise(iter(messages), decoder, color=COLOR, depth=DEPTH, odom=ODOM))


def _same(a: list[Frame], b: list[Frame]) -> None:
    assert len(a) == len(b) > 0
    for x, y in zip(a, b, strict=True):
        assert (x.index, x.t_ns, x.issues) == (y.index, y.t_ns, y.issues)
        for part in ("color", "depth"):
            px, py = getattr(x, part), getattr(y, part)
            assert (px is None) == (py is None)
            if px is not None and py is not None:
                pa = px.image if part == "color" else px.depth_mm
                pb = py.image if part == "color" else py.depth_mm
                np.testing.assert_array_equal(pa, pb)


@pytest.mark.parametrize("fmt", ["mcap", "ros1", "ros2"])
def test_the_synchronised_frames_are_those_of_decoding_on_demand(tmp_path: Path, fmt: str) -> None:
    """A real compressed log with a corrupt JPEG and a corrupt PNG: the same frames and issues either way."""
    log = write_small_log(tmp_path / f"log.{fmt}", fmt, frames=12, compressed=True)
    with open_log(log) as reader:
        topics = reader.topics()
        messages = list(reader.messages([COLOR, DEPTH, ODOM]))
    colors = [i for i, m in enumerate(messages) if m.topic == COLOR]
    depths = [i for i, m in enumerate(messages) if m.topic == DEPTH]
    for i, magic in ((colors[4], b"\xff\xd8\xff"), (depths[7], b"\x89PNG")):  # the image's signature
        data = bytearray(messages[i].data)
        at = data.find(magic)
        assert at > 0
        data[at : at + len(magic)] = bytes(len(magic))
        messages[i] = dataclasses.replace(messages[i], data=bytes(data))
    plain = _frames(messages, MessageDecoder(topics, path=log))
    ahead = DecodeAhead(MessageDecoder(topics, path=log), COLOR, DEPTH)
    threaded = _frames(list(ahead.messages(iter(messages))), ahead)
    _same(plain, threaded)
    for tag in ("decode_error", "depth_decode_error"):
        assert any(any(i.startswith(tag + ":") for i in f.issues) for f in plain), tag
    assert _threads() == 0


def test_an_unsupported_first_image_is_fatal_as_before(tmp_path: Path) -> None:
    log = write_small_log(tmp_path / "log.mcap", "mcap", frames=3, compressed=True)
    with open_log(log) as reader:
        topics = reader.topics()
        messages = list(reader.messages([COLOR, DEPTH, ODOM]))
    decoder = MessageDecoder(topics, path=log)
    ahead = DecodeAhead(decoder, COLOR, DEPTH)

    def unsupported(raw: RawMessage) -> Any:
        raise UnsupportedEncodingError("color: format 'webp' is not supported")

    ahead._roles[COLOR] = unsupported  # what the thread runs
    with pytest.raises(UnsupportedEncodingError, match="webp"):
        _frames(list(ahead.messages(iter(messages))), ahead)


def test_frame_source_decodes_ahead_as_it_decodes_in_line(tmp_path: Path) -> None:
    log = write_small_log(tmp_path / "log.mcap", "mcap", frames=12, compressed=True)
    with FrameSource(log) as a, FrameSource(log) as b:
        inline = [f for f, _ in a.prefetched(decode_ahead=False)]
        ahead = [f for f, _ in b.prefetched(decode_ahead=True)]
    _same(inline, ahead)
    assert _threads() == 0


def test_a_frame_source_stopped_early_leaves_no_decoding_thread(tmp_path: Path) -> None:
    log = write_small_log(tmp_path / "log.mcap", "mcap", frames=30, compressed=True)
    with FrameSource(log) as source:
        frames = source.prefetched(decode_ahead=True)
        next(frames)
        assert _threads() == (1 if usable_cpus() > 1 else 0)
    assert _threads() == 0  # closed with the source, not left to the garbage collector
