"""Ros2BagReader against the conformance corpus, rosbags and bags written by rosbags."""

from __future__ import annotations

import json
import shutil
import sqlite3
import struct
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml
import zstandard
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from pvreplay.errors import LogFormatError, PvreplayError
from pvreplay.io.formats.ros2bag import Ros2BagReader

CONFORMANCE = Path(__file__).resolve().parents[1].parent / "shared" / "conformance"
MANIFEST = CONFORMANCE / "manifest.json"
TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
QOS_TEXT = (
    "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n    sec: 0\n    nsec: 0\n"
    "  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 0\n"
    "    nsec: 0\n  avoid_ros_namespace_conventions: false"
)

needs_corpus = pytest.mark.skipif(
    not MANIFEST.is_file(), reason=f"conformance corpus not found at {CONFORMANCE}"
)


def _entries() -> list[dict]:
    if not MANIFEST.is_file():
        return []
    return [e for e in json.loads(MANIFEST.read_text()) if e["format"].startswith("ros2")]


def _check_against_storage(reader: Ros2BagReader, entry: dict) -> None:
    got = {(t.name, t.msgtype, t.encoding): t.count for t in reader.topics()}
    want = {(t["topic"], t["msgtype"], t["encoding"]): t["count"] for t in entry["storage_topics"]}
    if reader.storage == "mcap":
        # The manifest counts MCAP storage from messages, so channels without any are absent there.
        assert {k: n for k, n in got.items() if n} == want
    else:
        assert got == want
    messages = list(reader.messages())
    assert len(messages) == entry["storage_message_count"] == reader.message_count
    stamps = [m.log_time_ns for m in messages]
    assert stamps == sorted(stamps)
    for m in messages:
        assert (m.topic, m.msgtype, m.encoding) in got
    if entry["start_ns"] is not None:
        assert reader.time_range() == (entry["start_ns"], entry["end_ns"])
        assert (stamps[0], stamps[-1]) == (entry["start_ns"], entry["end_ns"])


# -- conformance corpus ----------------------------------------------------------------------


@needs_corpus
@pytest.mark.parametrize("entry", _entries(), ids=lambda e: e["path"])
def test_conformance_entry(entry: dict) -> None:
    path = CONFORMANCE / entry["path"]
    if entry["expected_outcome"] == "read-or-fail":
        try:
            reader = Ros2BagReader(path)
        except PvreplayError as exc:
            assert "\n" not in str(exc)
            return
    else:
        reader = Ros2BagReader(path)
    with reader:
        assert reader.format == entry["format"].split(" (")[0]
        expected_version = entry["bag_version"]
        assert reader.version == (None if expected_version is None else str(expected_version))
        _check_against_storage(reader, entry)
        assert not reader.truncated


@needs_corpus
@pytest.mark.parametrize(
    "name",
    [
        "ros2/rosbag2/sqlite3/wbag",
        "ros2/rosbag2/mcap/wbag",
        "ros2/evo/tf_example",
        "ros2/rosbag2/mcap/cdr_test",
    ],
)
def test_payloads_equal_rosbags(name: str) -> None:
    path = CONFORMANCE / name
    with Reader(path) as peer:
        theirs = sorted((c.topic, t, bytes(d)) for c, t, d in peer.messages())
    with Ros2BagReader(path) as reader:
        ours = [(m.topic, m.log_time_ns, bytes(m.data)) for m in reader.messages()]
    assert len(theirs) > 0 and sorted(ours) == theirs


@needs_corpus
def test_qos_mismatch_bag_yields_every_stored_message() -> None:
    path = CONFORMANCE / "ros2/rosbag2/sqlite3/talker"
    with Ros2BagReader(path) as reader:
        got = {t.name: t.count for t in reader.topics()}
        assert got == {"/parameter_events": 0, "/rosout": 10, "/topic": 10}
        assert sum(1 for _ in reader.messages(["/topic"])) == 10


@needs_corpus
def test_v8_definitions_from_the_message_definitions_table() -> None:
    with Ros2BagReader(CONFORMANCE / "ros2/rosbag2/sqlite3/bag_with_topics_and_service_events") as reader:
        topics = {t.name: t for t in reader.topics()}
    strings = topics["/test_topic1"]
    assert (
        strings.definition_format == "msg"
        and strings.definition
        and "string string_value" in strings.definition
    )
    assert reader.ros_distro is None  # the schema table of this bag stores an empty name
    event = topics["/test_service1/_service_event"]
    assert event.definition is not None and "---" in event.definition  # the service's definition


@needs_corpus
def test_bags_without_definitions_give_none() -> None:
    with Ros2BagReader(CONFORMANCE / "ros2/rosbag2/sqlite3/wbag") as reader:
        assert all(t.definition is None and t.definition_format is None for t in reader.topics())


# -- bags written by rosbags -------------------------------------------------------------------


def _string(text: str) -> bytes:
    msg = TYPESTORE.types["std_msgs/msg/String"](data=text)
    return bytes(TYPESTORE.serialize_cdr(msg, "std_msgs/msg/String"))


def _write_bag(
    path: Path,
    messages: list[tuple[str, int, bytes]],
    *,
    storage: StoragePlugin = StoragePlugin.SQLITE3,
    compression: CompressionMode | None = None,
    version: int = 8,
) -> None:
    writer = Writer(path, version=version, storage_plugin=storage)  # type: ignore[arg-type]
    if compression is not None:
        writer.set_compression(compression, CompressionFormat.ZSTD)
    with writer:
        conns = {}
        for topic in sorted({m[0] for m in messages} | {"/empty"}):
            conns[topic] = writer.add_connection(topic, "std_msgs/msg/String", typestore=TYPESTORE)
        for topic, stamp, data in messages:
            writer.write(conns[topic], stamp, data)


def _messages(
    rng: np.random.Generator, n: int, topics: tuple[str, ...] = ("/a", "/b")
) -> list[tuple[str, int, bytes]]:
    stamps = rng.integers(1_000, 1_000_000, n)
    return [
        (topics[int(rng.integers(0, len(topics)))], int(t), _string(f"m{i}")) for i, t in enumerate(stamps)
    ]


def _read_all(reader: Ros2BagReader, topics: list[str] | None = None) -> list[tuple[str, int, bytes]]:
    return [(m.topic, m.log_time_ns, bytes(m.data)) for m in reader.messages(topics)]


def _by_time(messages: list[tuple[str, int, bytes]]) -> list[tuple[str, int, bytes]]:
    return sorted(messages, key=lambda m: m[1])  # stable: equal stamps keep write order


STORAGES = [StoragePlugin.SQLITE3, StoragePlugin.MCAP]


@pytest.mark.parametrize("storage", STORAGES, ids=["sqlite3", "mcap"])
@pytest.mark.parametrize("compression", [None, CompressionMode.FILE, CompressionMode.MESSAGE])
@pytest.mark.parametrize("version", [8, 9])
def test_round_trip(
    tmp_path: Path, storage: StoragePlugin, compression: CompressionMode | None, version: int
) -> None:
    written = _messages(np.random.default_rng(1), 80)
    _write_bag(tmp_path / "bag", written, storage=storage, compression=compression, version=version)
    with Ros2BagReader(tmp_path / "bag") as reader:
        name = "sqlite3" if storage == StoragePlugin.SQLITE3 else "mcap"
        assert (reader.format, reader.storage, reader.version) == (f"ros2 {name}", name, str(version))
        assert _read_all(reader) == _by_time(written)
        assert _read_all(reader, ["/b"]) == [m for m in _by_time(written) if m[0] == "/b"]
        topics = {t.name: t for t in reader.topics()}
        assert {n: t.count for n, t in topics.items()} == {
            "/a": sum(m[0] == "/a" for m in written),
            "/b": sum(m[0] == "/b" for m in written),
            "/empty": 0,
        }
        assert topics["/a"].msgtype == "std_msgs/msg/String" and topics["/a"].encoding == "cdr"
        assert topics["/a"].definition is not None and "string data" in topics["/a"].definition
        assert reader.time_range() == (min(m[1] for m in written), max(m[1] for m in written))
        assert not reader.warnings and reader.ros_distro == "rosbags"
        tmp = reader._tmp
    assert not tmp.exists()  # the temporary directory goes with close()


def _rewrite_metadata(bag: Path, edit: Callable[[dict], None]) -> None:
    meta = bag / "metadata.yaml"
    doc = yaml.safe_load(meta.read_text())
    edit(doc["rosbag2_bagfile_information"])
    meta.write_text(yaml.safe_dump(doc))


@pytest.mark.parametrize("storage", STORAGES, ids=["sqlite3", "mcap"])
def test_older_metadata_versions_and_qos_mismatch(tmp_path: Path, storage: StoragePlugin) -> None:
    written = _messages(np.random.default_rng(2), 40)
    _write_bag(tmp_path / "bag", written, storage=storage)

    def to_v4(info: dict) -> None:
        info["version"] = 4
        for key in ("files", "custom_data", "ros_distro"):
            info.pop(key)
        for entry in info["topics_with_message_count"]:
            entry["topic_metadata"].pop("type_description_hash")
            entry["topic_metadata"]["offered_qos_profiles"] = QOS_TEXT  # differs from the storage's

    _rewrite_metadata(tmp_path / "bag", to_v4)
    with Ros2BagReader(tmp_path / "bag") as reader:
        assert reader.version == "4"
        assert _read_all(reader) == _by_time(written)


def test_declared_counts_that_differ_give_a_warning(tmp_path: Path) -> None:
    _write_bag(tmp_path / "bag", _messages(np.random.default_rng(3), 10, ("/a",)))

    def inflate(info: dict) -> None:
        for entry in info["topics_with_message_count"]:
            entry["message_count"] += 5

    _rewrite_metadata(tmp_path / "bag", inflate)
    with Ros2BagReader(tmp_path / "bag") as reader:
        assert reader.topic("/a").count == 10  # type: ignore[union-attr]
        assert any("declares 15 messages on /a, the storage holds 10" in w for w in reader.warnings)


def test_split_bag_is_merged_in_time_order(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    first, second = _messages(rng, 50), _messages(rng, 50)
    _write_bag(tmp_path / "one", first)
    _write_bag(tmp_path / "two", second)
    bag = tmp_path / "split"
    bag.mkdir()
    shutil.move(tmp_path / "one" / "one.db3", bag / "split_0.db3")
    shutil.move(tmp_path / "two" / "two.db3", bag / "split_1.db3")
    meta = yaml.safe_load((tmp_path / "one" / "metadata.yaml").read_text())
    meta["rosbag2_bagfile_information"]["relative_file_paths"] = ["split_0.db3", "split_1.db3"]
    meta["rosbag2_bagfile_information"]["topics_with_message_count"] = []
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))
    with Ros2BagReader(bag) as reader:
        got = _read_all(reader)
        assert [m[1] for m in got] == sorted(m[1] for m in first + second)
        assert sorted(got) == sorted(first + second)
        assert reader.message_count == 100
    (bag / "metadata.yaml").unlink()  # no metadata: every storage file of the directory
    with Ros2BagReader(bag) as reader:
        assert sorted(_read_all(reader)) == sorted(first + second)
        assert reader.version is None and any("no metadata.yaml" in w for w in reader.warnings)


@pytest.mark.parametrize("storage", STORAGES, ids=["sqlite3", "mcap"])
def test_bare_storage_file(tmp_path: Path, storage: StoragePlugin) -> None:
    written = _messages(np.random.default_rng(5), 20)
    _write_bag(tmp_path / "bag", written, storage=storage)
    suffix = ".db3" if storage == StoragePlugin.SQLITE3 else ".mcap"
    bare = tmp_path / f"bare{suffix}"
    shutil.move(tmp_path / "bag" / f"bag{suffix}", bare)
    with Ros2BagReader(bare) as reader:
        assert _read_all(reader) == _by_time(written)


def test_version_1_layout(tmp_path: Path) -> None:
    """A pre-release bag: no serialization_format column, topic_and_type in metadata."""
    bag = tmp_path / "v1"
    bag.mkdir()
    con = sqlite3.connect(bag / "v1.db3")
    con.execute("CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL)")
    con.execute(
        "CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, "
        "timestamp INTEGER NOT NULL, data BLOB NOT NULL)"
    )
    con.execute("INSERT INTO topics VALUES (1, '/x', 'std_msgs/String')")
    rows = [(i + 1, 1, 100 - i, _string(str(i))) for i in range(5)]  # stored newest first
    con.executemany("INSERT INTO messages VALUES (?, ?, ?, ?)", rows)
    con.commit()
    con.close()
    meta = {
        "rosbag2_bagfile_information": {
            "version": 1,
            "storage_identifier": "sqlite3",
            "serialization_format": "cdr",
            "relative_file_paths": ["v1.db3"],
            "message_count": 5,
            "topics_with_message_count": [
                {"topic_and_type": {"name": "/x", "type": "std_msgs/String"}, "message_count": 5}
            ],
        }
    }
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))
    with Ros2BagReader(bag) as reader:
        assert [(t.name, t.msgtype, t.encoding, t.count) for t in reader.topics()] == [
            ("/x", "std_msgs/String", "cdr", 5)
        ]
        assert [m.log_time_ns for m in reader.messages()] == [96, 97, 98, 99, 100]
        assert not reader.warnings


# -- bad input --------------------------------------------------------------------------------------


def _error(path: Path) -> str:
    with pytest.raises(LogFormatError) as info:
        Ros2BagReader(path)
    text = str(info.value)
    assert "\n" not in text
    return text


def test_directory_without_bag_files(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("x")
    assert "directory holds no metadata.yaml, .db3 or .mcap files" in _error(tmp_path)


def test_metadata_that_is_not_yaml_or_names_missing_files(tmp_path: Path) -> None:
    _write_bag(tmp_path / "bag", _messages(np.random.default_rng(6), 5))
    meta = tmp_path / "bag" / "metadata.yaml"
    original = meta.read_text()
    meta.write_text("rosbag2_bagfile_information: [unclosed\n  : :")
    assert "not valid YAML" in _error(tmp_path / "bag")
    meta.write_text("just a string")
    assert "rosbag2_bagfile_information" in _error(tmp_path / "bag")
    meta.write_text(original.replace("bag.db3", "gone.db3"))
    assert "'gone.db3', which does not exist" in _error(tmp_path / "bag")


def test_corrupt_sqlite_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.db3"
    bad.write_bytes(b"SQLite format 3\x00" + bytes(range(256)) * 20)
    assert "sqlite3" in _error(bad)
    other = tmp_path / "other.db3"
    con = sqlite3.connect(other)
    con.execute("CREATE TABLE t(x)")
    con.close()
    assert "rosbag2" in _error(other)


def test_undecompressable_file_compression(tmp_path: Path) -> None:
    _write_bag(tmp_path / "bag", _messages(np.random.default_rng(7), 5), compression=CompressionMode.FILE)
    zst = tmp_path / "bag" / "bag.db3.zstd"
    zst.write_bytes(zst.read_bytes()[:40])
    assert "decompress" in _error(tmp_path / "bag")


def _zstd_of_zeros(path: Path, mib: int, head: bytes = b"") -> None:
    """A zstd file of ``head`` then ``mib`` MiB of zeros, written in pieces (a decompression bomb)."""
    with path.open("wb") as f, zstandard.ZstdCompressor().stream_writer(f) as out:
        out.write(head)
        zeros = bytes(1 << 20)
        for _ in range(mib):
            out.write(zeros)


@pytest.mark.parametrize("head", [b"", b"SQLite format 3\x00"])
def test_file_zstd_decompression_is_streamed_and_bounded(tmp_path: Path, head: bytes) -> None:
    """A small file-level zstd bag decompressing to 256 MiB: memory stays small and the format
    is checked on the first bytes (no magic: refused at once; sqlite magic: refused later as
    not a readable sqlite3 file, the zeros streamed to disk, never held in memory)."""
    _write_bag(tmp_path / "bag", _messages(np.random.default_rng(7), 5), compression=CompressionMode.FILE)
    zst = tmp_path / "bag" / "bag.db3.zstd"
    _zstd_of_zeros(zst, 256, head)
    assert zst.stat().st_size < 200_000
    tracemalloc.start()
    try:
        with pytest.raises(LogFormatError):
            Ros2BagReader(tmp_path / "bag")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # One call gives at most 32 MiB (1 KiB in, zstd's 32768:1 limit); two alive at once plus
    # margin, against the 256 MiB a whole-frame decompression holds.
    assert peak < 100 << 20, f"peak {peak >> 20} MiB while decompressing"


def test_sqlite_file_shorter_than_its_header_says_is_truncated(tmp_path: Path) -> None:
    """The header's page count (valid: its version-valid-for equals the change counter) says
    how long the file must be; here it claims 5 pages more than the file holds."""
    msgs = _messages(np.random.default_rng(5), 40)
    _write_bag(tmp_path / "bag", msgs)
    db = tmp_path / "bag" / "bag.db3"
    blob = bytearray(db.read_bytes())
    (pages,) = struct.unpack_from(">I", blob, 28)
    assert blob[24:28] == blob[92:96] and pages * struct.unpack_from(">H", blob, 16)[0] == len(blob)
    blob[28:32] = struct.pack(">I", pages + 5)
    db.write_bytes(bytes(blob))
    reader = Ros2BagReader(tmp_path / "bag")
    assert reader.truncated and any(f"declares {pages + 5} pages" in w for w in reader.warnings)
    assert sorted(_read_all(reader)) == sorted(msgs)


def test_storage_file_warnings_are_logged_once(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """Damage found by the reader of an MCAP storage file gives one warning line, from the bag reader."""
    msgs = _messages(np.random.default_rng(4), 60)
    _write_bag(tmp_path / "bag", msgs, storage=StoragePlugin.MCAP)
    storage = tmp_path / "bag" / "bag.mcap"
    storage.write_bytes(storage.read_bytes()[: storage.stat().st_size * 2 // 3])
    with caplog.at_level("WARNING", logger="pvreplay"):
        reader = Ros2BagReader(tmp_path / "bag")
        _read_all(reader)
    logged = [r.getMessage() for r in caplog.records if "damaged" in r.getMessage()]
    assert reader.truncated and len(logged) == 1, logged


# -- property: damage never escapes as anything but PvreplayError ----------------------------------


@pytest.fixture(scope="module")
def small_db3(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    bag = tmp_path_factory.mktemp("prop") / "bag"
    _write_bag(bag, _messages(np.random.default_rng(8), 30))
    return (bag / "bag.db3").read_bytes()


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    cut=st.floats(0, 1),
    flips=st.lists(st.tuples(st.floats(0, 1), st.integers(1, 255)), max_size=6),
)
def test_damaged_db3_raises_only_pvreplay_errors(
    tmp_path: Path, small_db3: bytes, cut: float, flips: list[tuple[float, int]]
) -> None:
    data = bytearray(small_db3)
    for where, mask in flips:
        data[min(int(where * len(data)), len(data) - 1)] ^= mask
    data = data[: int(cut * len(data)) or len(data)]
    path = tmp_path / "damaged.db3"
    path.write_bytes(bytes(data))
    try:
        with Ros2BagReader(path) as reader:
            reader.topics()
            for _ in reader.messages():
                pass
            for _ in reader.messages(["/a"]):
                pass
            reader.time_range()
    except PvreplayError as exc:
        assert "\n" not in str(exc)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=st.text(max_size=200))
def test_any_metadata_text_raises_only_pvreplay_errors(tmp_path: Path, text: str) -> None:
    bag = tmp_path / "bag"
    bag.mkdir(exist_ok=True)
    (bag / "metadata.yaml").write_text(text)
    try:
        with Ros2BagReader(bag) as reader:
            list(reader.messages())
    except PvreplayError as exc:
        assert "\n" not in str(exc)
