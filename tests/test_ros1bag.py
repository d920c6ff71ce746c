"""Ros1BagReader against rosbags (writer and reader as the independent truth) and the conformance corpus.

Bags are written into tmp dirs with ``rosbags.rosbag1.Writer``; damage is made by editing
their bytes at positions rosbags' own reader reports (chunk infos), so the truth never comes
from the reader under test.
"""

from __future__ import annotations

import struct
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rosbags.rosbag1 import Reader, Writer
from rosbags.typesys import Stores, get_typestore

from pvreplay.errors import LogFormatError, PvreplayError
from pvreplay.io.formats import ros1bag
from pvreplay.io.formats.ros1bag import Ros1BagReader, normalize_msgtype, normalize_topic
from tests.conftest import conformance_manifest, require_conformance

TS = get_typestore(Stores.ROS1_NOETIC)
STRING = "std_msgs/msg/String"
INT32 = "std_msgs/msg/Int32"
COMPRESSIONS: dict[str, Writer.CompressionFormat | None] = {
    "none": None,
    "bz2": Writer.CompressionFormat.BZ2,
    "lz4": Writer.CompressionFormat.LZ4,
}
T0 = 1_600_000_000_123_456_789
ROS1_ENTRIES = [e for e in conformance_manifest() if e["path"].startswith("ros1/")]

Msg = tuple[str, int, bytes]  # (topic, log time ns, payload)


def _ser(msgtype: str, **fields: Any) -> bytes:
    return bytes(TS.serialize_ros1(TS.types[msgtype](**fields), msgtype))


def write_bag(path: Path, compression: str = "none", n: int = 30, chunk_threshold: int = 400) -> list[Msg]:
    """A small bag: two topics, a second connection on /chatter, an empty topic, several chunks."""
    writer = Writer(path)
    if COMPRESSIONS[compression] is not None:
        writer.set_compression(COMPRESSIONS[compression])  # type: ignore[arg-type]
    writer.chunk_threshold = chunk_threshold
    written: list[Msg] = []
    with writer:
        chat_a = writer.add_connection("/chatter", STRING, typestore=TS, callerid="/a")
        chat_b = writer.add_connection("/chatter", STRING, typestore=TS, callerid="/b")
        ints = writer.add_connection("/ints", INT32, typestore=TS)
        writer.add_connection("/silent", INT32, typestore=TS)
        for i in range(n):
            t = T0 + i * 10_000_000
            if i % 3 == 2:
                conn, topic, data = ints, "/ints", _ser(INT32, data=i * 7 - 50)
            else:
                conn = chat_a if i % 3 == 0 else chat_b
                topic, data = "/chatter", _ser(STRING, data=f"message {i} " + "x" * (i % 11))
            writer.write(conn, t, data)
            written.append((topic, t, data))
    return written


def read_all(reader: Ros1BagReader, topics: list[str] | None = None) -> list[Msg]:
    return [(m.topic, m.log_time_ns, bytes(m.data)) for m in reader.messages(topics)]


def peer_messages(path: Path) -> list[Msg]:
    with Reader(path) as reader:
        return [(c.topic, t, bytes(d)) for c, t, d in reader.messages()]


def peer_chunks(path: Path) -> list[Any]:
    with Reader(path) as reader:
        return list(reader.chunk_infos)


def index_pos_offset(blob: bytes) -> int:
    """Byte offset of the bag header's index_pos value, found independently of the reader."""
    return blob.index(b"index_pos=") + len(b"index_pos=")


def chunk_header_span(blob: bytes, pos: int) -> tuple[int, int]:
    """(start, end) of the header fields of the record at ``pos``."""
    (hlen,) = struct.unpack_from("<I", blob, pos)
    return pos + 4, pos + 4 + hlen


@pytest.fixture(params=sorted(COMPRESSIONS))
def bag(request: pytest.FixtureRequest, tmp_path: Path) -> tuple[Path, list[Msg]]:
    path = tmp_path / f"small_{request.param}.bag"
    return path, write_bag(path, request.param)


# -- round trips against rosbags ---------------------------------------------------------


def test_topics_match_writer_and_peer(bag: tuple[Path, list[Msg]]) -> None:
    path, written = bag
    reader = Ros1BagReader(path)
    assert reader.format == "ros1 bag" and reader.version == "2.0"
    assert not reader.truncated and reader.warnings == []
    topics = {t.name: t for t in reader.topics()}
    assert sorted(topics) == ["/chatter", "/ints", "/silent"]
    expected = Counter(topic for topic, _, _ in written)
    assert {name: t.count for name, t in topics.items()} == {**expected, "/silent": 0}
    msgdef, md5 = TS.generate_msgdef(STRING)
    chatter = topics["/chatter"]
    assert (chatter.msgtype, chatter.encoding, chatter.definition_format) == (STRING, "ros1", "msg")
    assert (chatter.definition, chatter.md5sum) == (msgdef, md5)
    assert reader.message_count == len(written)
    assert reader.time_range() == (written[0][1], written[-1][1])


def test_messages_identical_to_writer_and_peer(bag: tuple[Path, list[Msg]]) -> None:
    path, written = bag
    assert len(peer_chunks(path)) > 3, "fixture must span several chunks"
    got = read_all(Ros1BagReader(path))
    assert got == written
    assert got == peer_messages(path)


def test_topic_filter_is_a_subsequence(bag: tuple[Path, list[Msg]]) -> None:
    path, written = bag
    reader = Ros1BagReader(path)
    assert read_all(reader, ["/ints"]) == [m for m in written if m[0] == "/ints"]
    assert read_all(reader, ["/silent", "/nope"]) == []
    assert read_all(reader, []) == []


def test_payload_is_a_view_not_a_copy(tmp_path: Path) -> None:
    path = tmp_path / "v.bag"
    write_bag(path, "none")
    first = next(iter(Ros1BagReader(path).messages()))
    assert isinstance(first.data, memoryview)


def test_stream_decompresses_one_chunk_at_a_time(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "lazy.bag"
    written = write_bag(path, "lz4", n=60, chunk_threshold=200)
    n_chunks = len(peer_chunks(path))
    calls: list[int] = []
    real = ros1bag.decompress

    def counting(compression: str, data: bytes, size: int) -> bytes:
        calls.append(len(data))
        return real(compression, data, size)

    monkeypatch.setattr(ros1bag, "decompress", counting)
    stream = Ros1BagReader(path).messages()
    next(stream)
    assert len(calls) == 1
    assert 1 + sum(1 for _ in stream) == len(written)
    assert len(calls) == n_chunks > 10


def test_unsorted_chunks_merge_by_time(tmp_path: Path) -> None:
    """Two chunks whose time spans interleave: the stream must still be in time order."""
    path = tmp_path / "interleaved.bag"
    writer = Writer(path)
    writer.chunk_threshold = 10_000
    times = [T0 + k * 1000 for k in (5, 1, 7, 3, 9)] + [T0 + k * 1000 for k in (2, 8, 4, 6, 0)]
    with writer:
        conn = writer.add_connection("/c", INT32, typestore=TS)
        for i, t in enumerate(times):
            writer.write(conn, t, _ser(INT32, data=i))
            if i == 4:
                writer.chunk_threshold = 0  # close the first chunk after this message
            else:
                writer.chunk_threshold = 10_000
    assert len(peer_chunks(path)) >= 2
    got = read_all(Ros1BagReader(path))
    assert [t for _, t, _ in got] == sorted(times)
    assert sorted(got) == sorted(peer_messages(path))


def test_normalizers() -> None:
    assert normalize_msgtype("sensor_msgs/Image") == "sensor_msgs/msg/Image"
    assert normalize_msgtype("sensor_msgs/msg/Image") == "sensor_msgs/msg/Image"
    assert normalize_topic("//a//b/") == "/a/b" and normalize_topic("chatter") == "chatter"


# -- index missing or damaged ------------------------------------------------------------


def test_unindexed_bag_is_scanned(bag: tuple[Path, list[Msg]], tmp_path: Path) -> None:
    path, written = bag
    blob = bytearray(path.read_bytes())
    at = index_pos_offset(blob)
    blob[at : at + 8] = bytes(8)
    patched = tmp_path / "unindexed.bag"
    patched.write_bytes(blob)
    reader = Ros1BagReader(patched)
    assert any("no index" in w for w in reader.warnings)
    assert not reader.truncated
    assert read_all(reader) == written
    counts = {t.name: t.count for t in reader.topics()}
    assert counts == {"/chatter": 20, "/ints": 10, "/silent": 0}


def test_cut_off_index_keeps_all_messages(bag: tuple[Path, list[Msg]], tmp_path: Path) -> None:
    path, written = bag
    blob = path.read_bytes()
    (index_pos,) = struct.unpack_from("<Q", blob, index_pos_offset(blob))
    cut = tmp_path / "cut.bag"
    cut.write_bytes(blob[: index_pos + 10])
    reader = Ros1BagReader(cut)
    assert reader.truncated
    assert read_all(reader) == written
    assert reader.time_range() == (written[0][1], written[-1][1])


def test_killed_uncompressed_recording(tmp_path: Path) -> None:
    """rosbag writes a chunk header with size 0 first; a killed recording leaves the records loose."""
    path = tmp_path / "full.bag"
    written = write_bag(path, "none")
    blob = bytearray(path.read_bytes())
    at = index_pos_offset(blob)
    blob[at : at + 8] = bytes(8)
    for info in peer_chunks(path):
        _, end = chunk_header_span(blob, info.pos)
        blob[end : end + 4] = bytes(4)  # data_len = 0: the chunk's records now sit at top level
        size_at = blob.index(b"size=", info.pos, end) + 5
        blob[size_at : size_at + 4] = bytes(4)
    killed = tmp_path / "killed.bag"
    killed.write_bytes(blob)
    reader = Ros1BagReader(killed)
    assert read_all(reader) == written


@pytest.mark.parametrize("compression", ["none", "lz4"])
def test_cut_off_chunk_salvages_its_first_messages(tmp_path: Path, compression: str) -> None:
    """A recording cut inside its only (big) chunk still yields the complete messages before the cut."""
    path = tmp_path / "one_chunk.bag"
    writer = Writer(path)
    if COMPRESSIONS[compression] is not None:
        writer.set_compression(COMPRESSIONS[compression])  # type: ignore[arg-type]
    writer.chunk_threshold = 1 << 24
    image = "sensor_msgs/msg/Image"
    rng = np.random.default_rng(3)
    written = []
    with writer:
        conn = writer.add_connection("/img", image, typestore=TS)
        for i in range(40):
            pixels = rng.integers(0, 256, 100 * 100 * 3, dtype="uint8")
            header = TS.types["std_msgs/msg/Header"](i, TS.types["builtin_interfaces/msg/Time"](i, 0), "c")
            data = _ser(
                image,
                header=header,
                height=100,
                width=100,
                encoding="rgb8",
                is_bigendian=0,
                step=300,
                data=pixels,
            )
            writer.write(conn, T0 + i, data)
            written.append(("/img", T0 + i, data))
    (info,) = peer_chunks(path)
    blob = path.read_bytes()
    _, end = chunk_header_span(blob, info.pos)
    (dlen,) = struct.unpack_from("<I", blob, end)
    cut = tmp_path / "cut.bag"
    cut.write_bytes(blob[: end + 4 + dlen // 2])
    reader = Ros1BagReader(cut)
    got = read_all(reader)
    assert reader.truncated
    assert 5 < len(got) < len(written) and got == written[: len(got)]


def test_unknown_compression_skips_only_that_chunk(tmp_path: Path) -> None:
    path = tmp_path / "lz4.bag"
    written = write_bag(path, "lz4")
    first = peer_chunks(path)[0]
    blob = bytearray(path.read_bytes())
    start, end = chunk_header_span(blob, first.pos)
    at = blob.index(b"compression=lz4", start, end) + len(b"compression=")
    blob[at : at + 3] = b"zst"
    patched = tmp_path / "zst.bag"
    patched.write_bytes(blob)
    reader = Ros1BagReader(patched)
    assert reader.truncated
    assert any("'zst'" in w for w in reader.warnings)
    skipped = sum(first.connection_counts.values())
    assert read_all(reader) == written[skipped:]
    assert reader.message_count == len(written) - skipped


def test_corrupt_chunk_costs_only_that_chunk(tmp_path: Path) -> None:
    path = tmp_path / "bz2.bag"
    written = write_bag(path, "bz2")
    chunks = peer_chunks(path)
    victim = chunks[len(chunks) // 2]
    blob = bytearray(path.read_bytes())
    _, end = chunk_header_span(blob, victim.pos)
    data_at = end + 4
    blob[data_at + 4 : data_at + 24] = bytes(20)  # destroy the bz2 block header
    patched = tmp_path / "corrupt.bag"
    patched.write_bytes(blob)
    reader = Ros1BagReader(patched)
    got = read_all(reader)
    before = sum(sum(c.connection_counts.values()) for c in chunks[: len(chunks) // 2])
    lost = sum(victim.connection_counts.values())
    assert got == written[:before] + written[before + lost :]
    assert not reader.truncated and reader.damaged_chunks == 1
    assert any(
        f"damaged chunk at byte {victim.pos}" in w and f"{lost} messages" in w for w in reader.warnings
    )


# -- bad input ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("content", "words"),
    [
        (b"", "empty"),
        (b"#ROSBAG V1.2\nfile-header-of-an-old-bag", "version 1.2"),
        (b"\x89MCAP0\r\n" + bytes(40), "bad magic"),
        (b"#ROSBAG V2.0\n\x05\x00", "bag header"),
        (b"#ROSBAG V2.0\n" + b"\xff" * 64, "bag header"),
    ],
)
def test_unreadable_files_raise_one_line(tmp_path: Path, content: bytes, words: str) -> None:
    path = tmp_path / "bad.bag"
    path.write_bytes(content)
    with pytest.raises(LogFormatError) as info:
        Ros1BagReader(path)
    text = str(info.value)
    assert words in text and "\n" not in text and str(path) in text
    if words == "version 1.2":
        assert "2.0" in text


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(LogFormatError, match="cannot be read"):
        Ros1BagReader(tmp_path / "absent.bag")


def test_bag_with_zero_connections(tmp_path: Path) -> None:
    path = tmp_path / "empty.bag"
    with Writer(path):
        pass
    reader = Ros1BagReader(path)
    assert reader.topics() == [] and read_all(reader) == [] and reader.time_range() == (None, None)


# -- damage: exhaustive truncation and random flips -------------------------------------


def _consume(path: Path) -> tuple[Ros1BagReader, list[Msg]] | None:
    """Open, list and stream; None when the open itself refused (a PvreplayError)."""
    try:
        reader = Ros1BagReader(path)
    except PvreplayError as exc:
        assert "\n" not in str(exc)
        return None
    reader.topics()
    reader.time_range()
    return reader, read_all(reader)


@pytest.mark.parametrize("compression", sorted(COMPRESSIONS))
def test_every_truncation_yields_a_subset_and_says_so(tmp_path: Path, compression: str) -> None:
    path = tmp_path / "t.bag"
    written = write_bag(path, compression, n=12, chunk_threshold=200)
    blob = path.read_bytes()
    header_end = 13 + 4096
    cuts = [*range(0, 120), *range(header_end - 8, len(blob))]
    victim = tmp_path / "cut.bag"
    truth = set(written)
    for cut in cuts:
        victim.write_bytes(blob[:cut])
        result = _consume(victim)
        if result is None:
            continue
        reader, got = result
        assert set(got) <= truth, f"cut at {cut} yielded a message that was never written"
        assert [t for _, t, _ in got] == sorted(t for _, t, _ in got)
        if len(got) < len(written):
            assert reader.truncated, f"cut at {cut} lost messages silently"


@pytest.fixture(scope="module")
def fuzz_bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    root = tmp_path_factory.mktemp("fuzz")
    out = {}
    for name in COMPRESSIONS:
        path = root / f"{name}.bag"
        write_bag(path, name, n=9, chunk_threshold=150)
        out[name] = path.read_bytes()
    return out


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    name=st.sampled_from(sorted(COMPRESSIONS)),
    cut=st.floats(0.0, 1.0),
    flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(1, 255)), max_size=6),
    near_data=st.booleans(),
)
def test_random_damage_raises_only_pvreplay_errors(
    fuzz_bags: dict[str, bytes],
    tmp_path_factory: pytest.TempPathFactory,
    name: str,
    cut: float,
    flips: list[tuple[float, int]],
    near_data: bool,
) -> None:
    blob = bytearray(fuzz_bags[name])
    lo = 13 + 4096 if near_data else 0  # the header padding is big; aim flips at records too
    for where, xor in flips:
        at = lo + int(where * (len(blob) - lo - 1))
        blob[at] ^= xor
    blob = blob[: int(cut * len(blob))] if cut < 0.98 else blob
    path = tmp_path_factory.getbasetemp() / "fuzz_victim.bag"
    path.write_bytes(blob)
    _consume(path)


# -- conformance corpus ------------------------------------------------------------------


def _entry_ids(entries: list[dict[str, Any]]) -> Iterator[str]:
    return (e["path"] for e in entries)


@pytest.mark.parametrize("entry", ROS1_ENTRIES, ids=list(_entry_ids(ROS1_ENTRIES)))
def test_conformance(entry: dict[str, Any]) -> None:
    root = require_conformance()
    path = root / entry["path"]
    if entry["expected_outcome"] == "fail":
        with pytest.raises(LogFormatError) as info:
            Ros1BagReader(path)
        assert "\n" not in str(info.value)
        return
    reader = Ros1BagReader(path)
    listed: Counter[tuple[str, str, str]] = Counter()
    for topic in reader.topics():
        listed[(topic.name, topic.msgtype, topic.encoding)] += topic.count
    expected = Counter({(t["topic"], t["msgtype"], t["encoding"]): t["count"] for t in entry["topics"]})
    assert listed == expected
    assert reader.time_range() == (entry["start_ns"], entry["end_ns"])
    times = [m.log_time_ns for m in reader.messages()]
    assert len(times) == entry["message_count"] and times == sorted(times)
    assert not reader.truncated


PEER_BAGS = [
    "ros1/rosbag.js/example-lz4.bag",
    "ros1/rosbag.js/example-bz2.bag",
    "ros1/rosbag.js/example-unsorted-chunks.bag",
    "ros1/librealsense/single_depth_color_640x480.bag",
    "ros1/embag/test_2.bag",
    "ros1/embag/test.bag",
]


@pytest.mark.parametrize("rel", PEER_BAGS)
def test_payloads_match_rosbags(rel: str) -> None:
    path = require_conformance() / rel
    if not path.is_file():
        pytest.skip(f"{rel} not in the corpus")
    ours = read_all(Ros1BagReader(path))
    theirs = peer_messages(path)
    assert sorted(ours) == sorted(theirs)
    # Same order wherever times are distinct: compare the per-time groups in sequence.
    assert [t for _, t, _ in ours] == [t for _, t, _ in theirs]


def test_realsense_layout() -> None:
    path = require_conformance() / "ros1/librealsense/single_depth_color_640x480.bag"
    if not path.is_file():
        pytest.skip("RealSense bag not in the corpus")
    reader = Ros1BagReader(path)
    info = reader.topic("/device_0/sensor_1/Color_0/info")
    assert info is not None and info.msgtype == "realsense_msgs/msg/StreamInfo"
    assert info.definition and "fps" in info.definition
    color = list(reader.messages(["/device_0/sensor_1/Color_0/image/data"]))
    assert len(color) == 1 and len(color[0].data) > 640 * 480 * 3
    assert reader.time_range()[0] == 1


def test_damaged_chunk_index_data_falls_back_to_records(tmp_path: Path) -> None:
    path = tmp_path / "idx.bag"
    written = write_bag(path, "lz4")
    victim = peer_chunks(path)[1]
    blob = bytearray(path.read_bytes())
    _, end = chunk_header_span(blob, victim.pos)
    (dlen,) = struct.unpack_from("<I", blob, end)
    index_data = end + 4 + dlen
    hstart, hend = chunk_header_span(blob, index_data)
    at = blob.index(b"ver=", hstart, hend) + 4
    blob[at : at + 4] = struct.pack("<I", 7)
    patched = tmp_path / "idx_damaged.bag"
    patched.write_bytes(blob)
    reader = Ros1BagReader(patched)
    assert read_all(reader) == written
    assert not reader.truncated and any("index data" in w for w in reader.warnings)


def test_two_streams_at_once(tmp_path: Path) -> None:
    """Each messages() call has its own file handle, so sync code may interleave streams."""
    path = tmp_path / "two.bag"
    written = write_bag(path, "bz2")
    reader = Ros1BagReader(path)
    chatter, ints = reader.messages(["/chatter"]), reader.messages(["/ints"])
    pairs = [
        ((a.log_time_ns, bytes(a.data)), (b.log_time_ns, bytes(b.data)))
        for a, b in zip(chatter, ints, strict=False)
    ]
    assert [p[0] for p in pairs] == [(t, d) for topic, t, d in written if topic == "/chatter"][:10]
    assert [p[1] for p in pairs] == [(t, d) for topic, t, d in written if topic == "/ints"]
