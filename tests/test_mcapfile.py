"""McapFileReader against the conformance corpus, the mcap library and generated files."""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, IndexType, Writer

from pvreplay.errors import LogFormatError, PvreplayError
from pvreplay.io.formats.mcap_adapter import VIEW_MIN_BYTES
from pvreplay.io.formats.mcapfile import McapFileReader
from tests.conftest import run_cli

CONFORMANCE = Path(__file__).resolve().parents[1].parent / "shared" / "conformance"
MANIFEST = CONFORMANCE / "manifest.json"


def _entries() -> list[dict]:
    if not MANIFEST.is_file():
        return []
    return [e for e in json.loads(MANIFEST.read_text()) if e["format"] == "mcap"]


needs_corpus = pytest.mark.skipif(
    not MANIFEST.is_file(), reason=f"conformance corpus not found at {CONFORMANCE}"
)


def _peer_messages(path: Path) -> list[tuple[str, int, bytes]]:
    """What the mcap library yields in log-time order (streaming when its index read fails)."""
    with path.open("rb") as f:
        try:
            return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages()]
        except Exception:
            f.seek(0)
            return [(c.topic, m.log_time, m.data) for _, c, m in NonSeekingReader(f).iter_messages()]


# -- conformance corpus ------------------------------------------------------------------------


@needs_corpus
@pytest.mark.parametrize("entry", _entries(), ids=lambda e: e["path"])
def test_conformance_entry(entry: dict) -> None:
    path = CONFORMANCE / entry["path"]
    if entry["expected_outcome"] == "fail":
        with pytest.raises(LogFormatError) as info:
            McapFileReader(path)
        assert "\n" not in str(info.value)
        return
    reader = McapFileReader(path)
    assert reader.version == entry["bag_version"]
    got = {(t.name, t.msgtype, t.encoding): t.count for t in reader.topics()}
    want = {(t["topic"], t["msgtype"], t["encoding"]): t["count"] for t in entry["topics"]}
    # The peer lists zero-count channels only when its summary read worked; ours always does.
    assert {k: n for k, n in got.items() if n} == {k: n for k, n in want.items() if n}
    assert set(want) <= set(got)
    messages = list(reader.messages())
    expected_count = entry.get("expected", {}).get("message_count", entry["message_count"])
    assert len(messages) == expected_count == reader.message_count
    assert [m.log_time_ns for m in messages] == sorted(m.log_time_ns for m in messages)
    assert reader.time_range() == (entry["start_ns"], entry["end_ns"])
    assert not reader.truncated


@needs_corpus
@pytest.mark.parametrize(
    "name",
    [
        "mcap/evo/nav2_turtlebot.mcap",
        "mcap/keelson/test.mcap",
        "mcap/rosbag2/topics_and_services.mcap",
        "mcap/conformance/TenMessages/TenMessages.mcap",
        "mcap/conformance/TenMessages/TenMessages-ch-chx-mx-pad.mcap",
    ],
)
def test_payloads_equal_the_peer(name: str) -> None:
    path = CONFORMANCE / name
    ours = [(m.topic, m.log_time_ns, bytes(m.data)) for m in McapFileReader(path).messages()]
    assert ours == _peer_messages(path)


@needs_corpus
def test_conformance_data_section_crcs_are_checked_and_match() -> None:
    """The corpus files read sequentially (no summary, or one without a chunk index) have their
    DataEnd CRC checked; written by the reference writers, every one matches."""
    checked = []
    for entry in _entries():
        if entry["expected_outcome"] != "read":
            continue
        reader = McapFileReader(CONFORMANCE / entry["path"])
        reader.topics()
        list(reader.messages())
        assert not any("data section CRC" in w for w in reader.warnings), entry["path"]
        checked += [entry["path"]] if reader._file.data_crc_checked else []
    assert any("-ch-chx-mx.mcap" in p for p in checked)  # a file without summary: read in order


@needs_corpus
def test_definitions_from_ros2_schemas() -> None:
    reader = McapFileReader(CONFORMANCE / "mcap/evo/nav2_turtlebot.mcap")
    odom = next(t for t in reader.topics() if t.msgtype == "nav_msgs/msg/Odometry")
    assert odom.definition_format == "msg"
    assert odom.definition is not None and "geometry_msgs/PoseWithCovariance pose" in odom.definition


# -- generated files --------------------------------------------------------------------------


def _write(
    path: Path,
    messages: list[tuple[int, int, bytes]],
    *,
    compression: CompressionType = CompressionType.ZSTD,
    chunked: bool = True,
    indexed: bool = True,
    chunk_size: int = 1024,
    n_channels: int = 3,
    schemaless: bool = False,
    data_crcs: bool = False,
) -> list[tuple[str, int, bytes]]:
    """Write ``(channel index, log_time, data)`` messages; return ``(topic, time, data)`` in file order."""
    with path.open("wb") as f:
        w = Writer(
            f,
            enable_data_crcs=data_crcs,
            chunk_size=chunk_size,
            compression=compression,
            use_chunking=chunked,
            index_types=IndexType.ALL if indexed else IndexType.NONE,
            repeat_channels=indexed,
            repeat_schemas=indexed,
            use_statistics=indexed,
            use_summary_offsets=indexed,
        )
        w.start(profile="ros2", library="test")
        schema = 0 if schemaless else w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        ids = [w.register_channel(f"/t{i}", "cdr", schema) for i in range(n_channels)]
        for i, (ch, t, data) in enumerate(messages):
            w.add_message(ids[ch], log_time=t, data=data, publish_time=t, sequence=i)
        w.finish()
    return [(f"/t{ch}", t, data) for ch, t, data in messages]


def _random_messages(
    rng: np.random.Generator, n: int, *, ordered: bool = True
) -> list[tuple[int, int, bytes]]:
    times = np.sort(rng.integers(0, 50, n)) if ordered else rng.integers(0, 50, n)
    return [(int(rng.integers(0, 3)), int(t), rng.bytes(int(rng.integers(0, 300)))) for t in times]


def _by_time(written: list[tuple[str, int, bytes]]) -> list[tuple[str, int, bytes]]:
    return sorted(written, key=lambda m: m[1])  # stable: ties keep file order


def _read(path: Path, topics: list[str] | None = None) -> list[tuple[str, int, bytes]]:
    return [(m.topic, m.log_time_ns, bytes(m.data)) for m in McapFileReader(path).messages(topics)]


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.LZ4, CompressionType.ZSTD])
@pytest.mark.parametrize(("chunked", "indexed"), [(True, True), (True, False), (False, True), (False, False)])
def test_round_trip(tmp_path: Path, compression: CompressionType, chunked: bool, indexed: bool) -> None:
    rng = np.random.default_rng(7)
    written = _write(
        tmp_path / "a.mcap",
        _random_messages(rng, 120),
        compression=compression,
        chunked=chunked,
        indexed=indexed,
    )
    reader = McapFileReader(tmp_path / "a.mcap")
    assert reader.profile == "ros2" and reader.version == "0"
    assert _read(tmp_path / "a.mcap") == written
    counts = {t.name: t.count for t in reader.topics()}
    assert counts == {f"/t{i}": sum(1 for m in written if m[0] == f"/t{i}") for i in range(3)}
    assert reader.time_range() == (written[0][1], written[-1][1])
    assert _read(tmp_path / "a.mcap", ["/t1"]) == [m for m in written if m[0] == "/t1"]
    assert not reader.truncated and not reader.warnings


@pytest.mark.parametrize(("chunked", "indexed"), [(True, True), (True, False), (False, False)])
def test_out_of_order_files_come_out_in_log_time_order(tmp_path: Path, chunked: bool, indexed: bool) -> None:
    rng = np.random.default_rng(11)
    written = _write(
        tmp_path / "b.mcap",
        _random_messages(rng, 200, ordered=False),
        chunked=chunked,
        indexed=indexed,
        chunk_size=512,
    )
    assert _read(tmp_path / "b.mcap") == _by_time(written)
    assert _read(tmp_path / "b.mcap", ["/t2", "/t0"]) == [m for m in _by_time(written) if m[0] != "/t1"]


def test_schemaless_channels_and_merged_channels(tmp_path: Path) -> None:
    path = tmp_path / "c.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        schema = w.register_schema("pkg/msg/T", "ros2msg", b"int32 x")
        a = w.register_channel("/same", "cdr", schema)
        b = w.register_channel("/same", "cdr", schema)
        c = w.register_channel("/raw", "json", 0)
        for i, ch in enumerate([a, b, c, a]):
            w.add_message(ch, log_time=i, data=b"{}", publish_time=i)
        w.finish()
    topics = {t.name: t for t in McapFileReader(path).topics()}
    assert topics["/same"].count == 3 and topics["/same"].definition == "int32 x"
    assert topics["/same"].definition_format == "msg"
    assert (topics["/raw"].msgtype, topics["/raw"].definition, topics["/raw"].count) == ("", None, 1)


def test_large_payloads_are_views_small_ones_copies(tmp_path: Path) -> None:
    big = os.urandom(VIEW_MIN_BYTES + 10)
    written = _write(
        tmp_path / "d.mcap",
        [(0, 1, big), (1, 2, b"small")],
        compression=CompressionType.NONE,
        chunk_size=1 << 20,
    )
    got = list(McapFileReader(tmp_path / "d.mcap").messages())
    assert isinstance(got[0].data, memoryview) and isinstance(got[1].data, bytes)
    assert [bytes(m.data) for m in got] == [m[2] for m in written]


def test_two_streams_side_by_side(tmp_path: Path) -> None:
    written = _write(tmp_path / "e.mcap", _random_messages(np.random.default_rng(3), 60))
    reader = McapFileReader(tmp_path / "e.mcap")
    a, b = reader.messages(["/t0"]), reader.messages(["/t1"])
    got_a, got_b = [], []
    for x, y in zip(a, b, strict=False):
        got_a.append(x.log_time_ns)
        got_b.append(y.log_time_ns)
    got_a += [m.log_time_ns for m in a]
    got_b += [m.log_time_ns for m in b]
    assert got_a == [m[1] for m in written if m[0] == "/t0"]
    assert got_b == [m[1] for m in written if m[0] == "/t1"]


# -- bad input ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("content", "text"),
    [(b"", "empty"), (os.urandom(4000), "magic"), (b"\x89MCAP0\n" + b"\x01" * 100, "line-ending")],
)
def test_unreadable_files_are_one_line_errors(tmp_path: Path, content: bytes, text: str) -> None:
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(LogFormatError) as info:
        McapFileReader(path)
    assert text in str(info.value) and "\n" not in str(info.value) and str(path) in str(info.value)


def test_truncated_file_reads_up_to_the_damage(tmp_path: Path) -> None:
    written = _write(tmp_path / "f.mcap", _random_messages(np.random.default_rng(5), 200), chunk_size=2048)
    data = (tmp_path / "f.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    reader = McapFileReader(cut)
    topics = reader.topics()
    assert reader.truncated and "damaged" in reader.warnings[0]
    got = _read(cut)
    assert 0 < len(got) < len(written) and got == written[: len(got)]
    assert sum(t.count for t in topics) == len(got)


def _chunk_sequences(path: Path) -> list[set[int]]:
    """Sequence numbers of the messages of each chunk, in file order, by the ``mcap`` library."""
    out = []
    with path.open("rb") as f:
        for record in StreamReader(f, emit_chunks=True).records:
            if isinstance(record, Chunk):
                out.append({r.sequence for r in breakup_chunk(record) if isinstance(r, Message)})
    return out


@pytest.mark.parametrize("indexed", [True, False])
def test_corrupt_chunk_costs_only_that_chunk(tmp_path: Path, indexed: bool) -> None:
    written = _write(
        tmp_path / "g.mcap", _random_messages(np.random.default_rng(9), 200), chunk_size=2048, indexed=indexed
    )
    victim = _chunk_sequences(tmp_path / "g.mcap")[1]
    data = bytearray((tmp_path / "g.mcap").read_bytes())
    with (tmp_path / "g.mcap").open("rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    second = data.index(chunks[1].data)
    data[second + 80] ^= 0xFF  # inside the compressed records: only the CRC can tell
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    reader = McapFileReader(bad)  # CRCs are checked by default
    got = [(m.topic, m.log_time_ns, bytes(m.data)) for m in reader.messages()]
    assert got == [m for i, m in enumerate(written) if i not in victim]
    assert not reader.truncated and reader.damaged_chunks == 1
    assert any("damaged chunk at byte" in w and "CRC" in w for w in reader.warnings)
    # Without CRC checks a flipped payload byte stored raw by zstd goes unnoticed, as with
    # the peer; the stream is then complete and in order.
    fast = [(m.topic, m.log_time_ns) for m in McapFileReader(bad, validate_crcs=False).messages()]
    assert fast == [(m[0], m[1]) for m in written]


def test_bad_record_length_without_index_resyncs_on_the_next_chunk(tmp_path: Path) -> None:
    """No summary to skip by: a chunk whose length runs past the end is passed over to the
    next record that parses as a Chunk, and only that chunk's messages are lost."""
    written = _write(
        tmp_path / "r.mcap", _random_messages(np.random.default_rng(4), 200), chunk_size=2048, indexed=False
    )
    victim = _chunk_sequences(tmp_path / "r.mcap")[2]
    data = bytearray((tmp_path / "r.mcap").read_bytes())
    with (tmp_path / "r.mcap").open("rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    records_at = data.index(chunks[2].data)
    record = records_at - 8 - len(chunks[2].compression) - 41  # opcode, length, 4 fixed fields, name length
    assert data[record] == 0x06
    data[record + 1 : record + 9] = struct.pack("<Q", 1 << 40)
    (tmp_path / "r.mcap").write_bytes(bytes(data))
    reader = McapFileReader(tmp_path / "r.mcap")
    got = [(m.topic, m.log_time_ns, bytes(m.data)) for m in reader.messages()]
    assert got == [m for i, m in enumerate(written) if i not in victim]
    assert reader.damaged_chunks == 1 and not reader.truncated


def test_crc_is_checked_on_uncompressed_chunks_by_default(tmp_path: Path) -> None:
    _write(tmp_path / "h.mcap", [(0, 1, b"abcdefgh" * 8)], compression=CompressionType.NONE)
    data = bytearray((tmp_path / "h.mcap").read_bytes())
    at = data.index(b"abcdefgh")
    data[at] ^= 1
    (tmp_path / "h.mcap").write_bytes(bytes(data))
    assert len(list(McapFileReader(tmp_path / "h.mcap", validate_crcs=False).messages())) == 1
    strict = McapFileReader(tmp_path / "h.mcap")
    assert list(strict.messages()) == [] and strict.damaged_chunks == 1 and not strict.truncated


def _data_end(data: bytes) -> tuple[int, int]:
    """(offset, stored data_section_crc) of the DataEnd record, by walking the records."""
    pos = 8
    while True:
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == 0x0F:
            return pos, struct.unpack_from("<I", data, pos + 9)[0]
        pos += 9 + length


@pytest.mark.parametrize("chunked", [True, False])
def test_data_section_crc_is_checked_on_a_sequential_read(tmp_path: Path, chunked: bool) -> None:
    """The DataEnd CRC (all bytes from the magic to DataEnd) was never checked: a flipped byte
    outside every chunk (here the Header's library name) went unnoticed. Truth: zlib over the bytes."""
    import zlib

    path = tmp_path / "s.mcap"
    written = _write(
        path, _random_messages(np.random.default_rng(5), 40), chunked=chunked, indexed=False, data_crcs=True
    )
    data = bytearray(path.read_bytes())
    at, stored = _data_end(bytes(data))
    assert stored == zlib.crc32(data[:at]) != 0  # the writer stored the CRC the spec defines
    clean = McapFileReader(path)
    assert _read(path) == written and clean.warnings == []
    list(clean.messages())
    assert clean._file.data_crc_checked and clean.warnings == []

    lib = data.index(b"test", 8)  # Header.library, read at open but checked by nothing else
    data[lib] ^= 0x01
    path.write_bytes(bytes(data))
    reader = McapFileReader(path)
    assert [(m.topic, m.log_time_ns, bytes(m.data)) for m in reader.messages()] == written  # not fatal
    want = f"0x{stored:08x}", f"0x{zlib.crc32(data[:at]):08x}"
    [warning] = reader.warnings
    assert "data section CRC" in warning and all(w in warning for w in want)
    assert not reader.truncated and reader.damaged_chunks == 0
    unchecked = McapFileReader(path, validate_crcs=False)
    assert len(list(unchecked.messages())) == len(written) and unchecked.warnings == []
    assert not unchecked._file.data_crc_checked

    r = run_cli("info", str(path))
    lines = [line for line in r.err.splitlines() if "data section CRC" in line]
    assert r.code == 0 and len(lines) == 1 and lines[0].startswith(f"warning: {path}: ")
    assert all(w in lines[0] for w in want)
    assert run_cli("info", str(path), "--no-crc").err == ""


def test_data_section_crc_of_zero_means_not_computed(tmp_path: Path) -> None:
    path = tmp_path / "z.mcap"
    _write(path, _random_messages(np.random.default_rng(6), 20), indexed=False)
    data = bytearray(path.read_bytes())
    assert _data_end(bytes(data))[1] == 0
    data[data.index(b"test", 8)] ^= 0x01
    path.write_bytes(bytes(data))
    reader = McapFileReader(path)
    assert len(list(reader.messages())) == 20 and reader.warnings == []
    assert not reader._file.data_crc_checked


def test_damaged_chunk_is_reported_once_not_again_as_a_data_crc(tmp_path: Path) -> None:
    """The chunk's own CRC localises the damage; the data CRC adds no second warning for it."""
    path = tmp_path / "c.mcap"
    _write(path, [(0, t, b"abcdefgh" * 8) for t in range(30)], compression=CompressionType.NONE,
           indexed=False, data_crcs=True, chunk_size=256)  # fmt: skip
    data = bytearray(path.read_bytes())
    data[data.rindex(b"abcdefgh")] ^= 1  # the last chunk: the first defines the channel
    path.write_bytes(bytes(data))
    reader = McapFileReader(path)
    got = list(reader.messages())
    assert 0 < len(got) < 30 and reader.damaged_chunks == 1
    assert not any("data section CRC" in w for w in reader.warnings), reader.warnings


def test_duplicate_chunk_index_offsets_read_each_chunk_once(tmp_path: Path) -> None:
    written = _write(tmp_path / "d.mcap", _random_messages(np.random.default_rng(2), 60), chunk_size=512)
    data = bytearray((tmp_path / "d.mcap").read_bytes())
    with (tmp_path / "d.mcap").open("rb") as f:
        indexes = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)  # type: ignore[union-attr]
    first = struct.pack("<Q", indexes[0].chunk_start_offset)
    # Point the second chunk's index entry at the first chunk (summary CRC zeroed: not checked).
    at = data.index(struct.pack("<Q", indexes[1].chunk_start_offset), indexes[-1].chunk_start_offset)
    data[at : at + 8] = first
    data[-12:-8] = bytes(4)
    (tmp_path / "d.mcap").write_bytes(bytes(data))
    reader = McapFileReader(tmp_path / "d.mcap")
    got = [(m.topic, m.log_time_ns, bytes(m.data)) for m in reader.messages()]
    assert got and set(got) <= set(written) and len(got) == len(set(got))
    assert any("twice" in w for w in reader.warnings)


def test_footer_problem_names_the_valid_range(tmp_path: Path) -> None:
    _write(tmp_path / "o.mcap", _random_messages(np.random.default_rng(3), 20))
    data = bytearray((tmp_path / "o.mcap").read_bytes())
    footer = len(data) - 8 - 29
    data[footer + 9 : footer + 17] = struct.pack("<Q", 8)  # summary start = the header's offset
    data[-12:-8] = bytes(4)
    (tmp_path / "o.mcap").write_bytes(bytes(data))
    reader = McapFileReader(tmp_path / "o.mcap")
    reader.topics()
    text = next(w for w in reader.warnings if "summary offset 8" in w)
    assert "outside the file" not in text and str(footer) in text


# -- property: damage never escapes as anything but PvreplayError ------------------------------


def _small_file(
    tmp_path_factory: pytest.TempPathFactory, compression: CompressionType, chunked: bool
) -> bytes:
    path = tmp_path_factory.mktemp("prop") / "p.mcap"
    _write(
        path,
        _random_messages(np.random.default_rng(1), 30),
        compression=compression,
        chunked=chunked,
        chunk_size=400,
    )
    return path.read_bytes()


@pytest.fixture(scope="module")
def small_files(tmp_path_factory: pytest.TempPathFactory) -> list[bytes]:
    return [
        _small_file(tmp_path_factory, CompressionType.ZSTD, True),
        _small_file(tmp_path_factory, CompressionType.LZ4, True),
        _small_file(tmp_path_factory, CompressionType.NONE, False),
    ]


def _exercise(path: Path) -> None:
    try:
        reader = McapFileReader(path)
        reader.topics()
        for _ in reader.messages():
            pass
        reader.time_range()
        for _ in reader.messages(["/t1"]):
            pass
    except PvreplayError as exc:
        assert "\n" not in str(exc)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    which=st.integers(0, 2),
    cut=st.floats(0, 1),
    flips=st.lists(st.tuples(st.floats(0, 1), st.integers(1, 255)), max_size=4),
)
def test_damage_raises_only_pvreplay_errors(
    tmp_path: Path, small_files: list[bytes], which: int, cut: float, flips: list[tuple[float, int]]
) -> None:
    data = bytearray(small_files[which])
    for where, mask in flips:
        data[min(int(where * len(data)), len(data) - 1)] ^= mask
    data = data[: int(cut * len(data)) or len(data)]
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(data))
    _exercise(path)
