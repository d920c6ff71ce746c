"""Damage tolerance of the four readers (DESIGN "Bad input": damage costs the damaged part only).

Small logs are written with the project's writers, then damaged: random truncations, byte
flips and length/size-field mutations (hypothesis, derandomised under ``CI``), asserting
that nothing but a ``PvreplayError`` escapes and nothing hangs; a sample of the worst
mutations (every length and declared-size field set to huge values) is read in a fresh
process whose peak RSS must stay under 300 MB. For a single damaged chunk (MCAP, ROS 1) or
page (sqlite3), every colour frame outside it must still come out, with no issue, where
the truth of "outside" comes from the peer libraries (``mcap``, ``rosbags``) or, for
sqlite3, from sqlite itself answering each row id alone.
"""

from __future__ import annotations

import json
import shutil
import signal
import sqlite3
import struct
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import FrameType

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.rosbag1 import Reader as Ros1Peer

from pvreplay.errors import LogFormatError, PvreplayError
from pvreplay.io.formats.open import open_log
from pvreplay.io.stream.frames import iter_frames
from pvreplay.io.write.logs import open_writer

FORMATS = ("ros1", "ros2", "ros2-mcap", "mcap")
COLOR = "/camera/color/image_raw"
ODOM = "/dji_sdk/odometry"
FRAMES = 24
T0 = 1_000_000_000
#: DESIGN's memory ceiling for reading any log; the damaged logs here are a few KB.
MAX_RSS_MB = 300
#: Seconds one damaged tiny log may take before it counts as a hang (they read in ms).
HANG_S = 10
_CHUNK_HEAD = 9 + 8 * 3 + 4 + 4  # MCAP chunk: opcode, length, start, end, size, crc, compression length


@dataclass
class Part:
    """One chunk of a log: its record's byte span and the colour frame times inside it."""

    start: int
    end: int
    color_times: frozenset[int]


@dataclass
class Log:
    fmt: str
    dir: Path  # the log as written (a file's folder or the bag directory)
    storage: Path  # the one file holding the messages
    color_times: list[int]
    parts: list[Part]
    #: (offset, width) of every length and declared-size field the peer can locate.
    fields: list[tuple[int, int]]


def _write(root: Path, fmt: str) -> Path:
    """The log in ``fmt``; a ros2-mcap bag gets the small-chunked storage of the plain MCAP writer.

    Why: rosbags' MCAP storage writer has a fixed 1 MiB chunk, so a tiny bag would be one
    chunk; the plain writer makes the same ros2-profile cdr file with many chunks.
    """
    path = root / ("log.bag" if fmt == "ros1" else "log.mcap" if fmt == "mcap" else "bag")
    _fill(path, fmt)
    if fmt == "ros2-mcap":
        storage = next(path.glob("*.mcap"))
        _fill(root / "plain.mcap", "mcap")
        (root / "plain.mcap").replace(storage)
    return path


def _fill(path: Path, fmt: str) -> None:
    rng = np.random.default_rng(7)
    with open_writer(path, fmt, chunk_size=900) as writer:
        for i in range(FRAMES):
            t = T0 + i * 33_000_000
            writer.add_color(COLOR, t, rng.integers(0, 255, size=(8, 8, 3), dtype=np.uint8))
            # Odometry between frames: chunk time ranges never touch, so "inside" is exact.
            writer.add_odometry(
                ODOM, t + 5_000_000, position=(i, 0, 3), yaw=0.0, linear=(1, 0, 0), angular=(0, 0, 0)
            )


def _mcap_parts(blob: bytes) -> tuple[list[Part], list[tuple[int, int]]]:
    """Chunks by the ``mcap`` library; offsets found by searching the chunk's own bytes."""
    parts, fields = [], []
    import io

    color_ids: set[int] = set()
    for record in StreamReader(io.BytesIO(blob), emit_chunks=True).records:
        if isinstance(record, Channel) and record.topic == COLOR:
            color_ids.add(record.id)
        if not isinstance(record, Chunk):
            continue
        records_at = blob.index(record.data)
        clen = len(record.compression)
        rec = records_at - 8 - clen - _CHUNK_HEAD
        inner = list(breakup_chunk(record))
        color_ids |= {r.id for r in inner if isinstance(r, Channel) and r.topic == COLOR}
        times = frozenset(r.log_time for r in inner if isinstance(r, Message) and r.channel_id in color_ids)
        parts.append(Part(rec, records_at + len(record.data), times))
        fields += [(rec + 1, 8), (rec + 9 + 16, 8), (rec + 9 + 28, 4), (records_at - 8, 8)]
    return parts, fields


def _ros1_parts(path: Path, blob: bytes, color_times: list[int]) -> tuple[list[Part], list[tuple[int, int]]]:
    """Chunks by rosbags' chunk infos; each chunk's header_len, data_len and size fields."""
    with Ros1Peer(path) as peer:
        infos = sorted(peer.chunk_infos, key=lambda c: c.pos)
    parts, fields = [], []
    for info in infos:
        (hlen,) = struct.unpack_from("<I", blob, info.pos)
        (dlen,) = struct.unpack_from("<I", blob, info.pos + 4 + hlen)
        end = info.pos + 8 + hlen + dlen
        times = frozenset(t for t in color_times if info.start_time <= t <= info.end_time)
        parts.append(Part(info.pos, end, times))
        size_at = blob.index(b"size=", info.pos, info.pos + 4 + hlen) + 5
        fields += [(info.pos, 4), (info.pos + 4 + hlen, 4), (size_at, 4)]
    return parts, fields


def _sqlite_fields(blob: bytes) -> list[tuple[int, int]]:
    """B-tree page header fields (cell count, content start, right child) of every page."""
    page = struct.unpack_from(">H", blob, 16)[0]
    return [(p * page + off, w) for p in range(1, len(blob) // page) for off, w in ((3, 2), (5, 2), (8, 4))]


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Log]:
    out = {}
    for fmt in FORMATS:
        root = tmp_path_factory.mktemp(f"damage-{fmt}")
        path = _write(root, fmt)
        storage = path
        if path.is_dir():
            storage = next(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
        blob = storage.read_bytes()
        times = [T0 + i * 33_000_000 for i in range(FRAMES)]
        if fmt == "ros1":
            parts, fields = _ros1_parts(storage, blob, times)
        elif fmt == "ros2":
            parts, fields = [], _sqlite_fields(blob)
        else:
            parts, fields = _mcap_parts(blob)
        assert fmt == "ros2" or (len(parts) >= 8 and sum(len(p.color_times) for p in parts) == FRAMES)
        out[fmt] = Log(fmt, path.parent if fmt in ("ros1", "mcap") else path, storage, times, parts, fields)
    return out


# -- helpers ------------------------------------------------------------------------------------


class _HangError(Exception):
    pass


@contextmanager
def _no_hang(seconds: int = HANG_S) -> Iterator[None]:
    def fire(_sig: int, _frame: FrameType | None) -> None:
        raise _HangError(f"reading took more than {seconds} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _victim(log: Log, root: Path, blob: bytes) -> Path:
    """A copy of the log with ``blob`` as its storage file (bag directories keep their metadata)."""
    if log.fmt in ("ros1", "mcap"):
        path = root / log.storage.name
        path.write_bytes(blob)
        return path
    bag = root / "bag"
    if not bag.exists():
        shutil.copytree(log.dir, bag)
    (bag / log.storage.name).write_bytes(blob)
    return bag


def _consume(path: Path) -> tuple[list[int], int]:
    """Colour times the reader yields and its damaged-chunk count; every other call exercised too."""
    with open_log(path) as reader:
        reader.topics()
        reader.time_range()
        times = [m.log_time_ns for m in reader.messages([COLOR])]
        for msg in reader.messages():
            bytes(msg.data[:1])
        return times, reader.damaged_chunks


def _set(blob: bytearray, at: int, width: int, value: int) -> None:
    blob[at : at + width] = (value % (1 << (8 * width))).to_bytes(width, "little" if width != 2 else "big")


# -- property: never a traceback, never a hang ------------------------------------------------------

HUGE = [0, 1, 0x7FFFFFFF, 0xFFFFFFFF, 1 << 40, (1 << 64) - 1]
mutation = st.one_of(
    st.tuples(st.just("flip"), st.floats(0.0, 1.0), st.integers(1, 255)),
    st.tuples(
        st.just("field"), st.floats(0.0, 1.0), st.one_of(st.sampled_from(HUGE), st.integers(0, 1 << 32))
    ),
)


@pytest.mark.parametrize("fmt", FORMATS)
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    mutations=st.lists(mutation, min_size=1, max_size=4),
    cut=st.one_of(st.none(), st.floats(0.0, 1.0)),
)
def test_random_damage_never_escapes_nor_hangs(
    logs: dict[str, Log],
    tmp_path_factory: pytest.TempPathFactory,
    fmt: str,
    mutations: list[tuple[str, float, int]],
    cut: float | None,
) -> None:
    log = logs[fmt]
    blob = bytearray(log.storage.read_bytes())
    for kind, where, value in mutations:
        if kind == "flip":
            blob[int(where * (len(blob) - 1))] ^= value
        else:
            at, width = log.fields[int(where * (len(log.fields) - 1))]
            _set(blob, at, width, value)
    if cut is not None:
        blob = blob[: int(cut * len(blob))]
    root = tmp_path_factory.getbasetemp() / f"victim-{fmt}"
    root.mkdir(exist_ok=True)
    path = _victim(log, root, bytes(blob))
    try:
        with _no_hang():
            _consume(path)
    except PvreplayError as exc:
        assert "\n" not in str(exc)


# -- memory: the worst size fields, in a fresh process ------------------------------------------------

# The peak of this process alone: ru_maxrss would carry over the parent's peak across exec.
_RSS_SCRIPT = """
import json, sys
from pvreplay.errors import PvreplayError
from pvreplay.io.formats.open import open_log
def peak_kb():
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))
worst, grew = "", 0
for path in sys.argv[1:]:
    before = peak_kb()
    try:
        with open_log(path) as reader:
            reader.topics()
            for msg in reader.messages():
                pass
    except PvreplayError:
        pass
    after = peak_kb()
    if after - before > grew:
        worst, grew = path, after - before
print(json.dumps({"rss_kb": peak_kb(), "worst": worst}))
"""


def test_huge_declared_sizes_stay_under_the_memory_ceiling(logs: dict[str, Log], tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    paths: list[str] = []
    for fmt, log in logs.items():
        base = log.storage.read_bytes()
        fields = (
            log.fields if len(log.fields) <= 40 else [log.fields[i] for i in rng.choice(len(log.fields), 40)]
        )
        for n, (at, width) in enumerate(fields):
            for value in (0xFFFFFFFF, 1 << 40):
                blob = bytearray(base)
                _set(blob, at, width, value)
                root = tmp_path / f"{fmt}-{n}-{value}"
                root.mkdir()
                paths.append(str(_victim(log, root, bytes(blob))))
    done = subprocess.run(
        [sys.executable, "-c", _RSS_SCRIPT, *paths], capture_output=True, text=True, timeout=300, check=True
    )
    result = json.loads(done.stdout.splitlines()[-1])
    rss_mb = result["rss_kb"] / 1024
    assert rss_mb < MAX_RSS_MB, (
        f"peak RSS {rss_mb:.0f} MB over {len(paths)} damaged logs, most by {result['worst']}"
    )


# -- a single damaged chunk costs that chunk only ---------------------------------------------------


def _frames(path: Path, lost: list[int] | None = None) -> list[int]:
    """Times of the frames ``iter_frames`` gives, each checked to carry no issue.

    A frame lost in a damaged chunk (its row kept, where the chunk's index says when it
    was: issue 19) goes to ``lost`` instead, checked to carry no image and that issue alone.
    """
    out = []
    for frame in iter_frames(path):
        issue = frame.issues[0] if len(frame.issues) == 1 else ""
        if lost is not None and frame.color is None and issue.startswith("decode_error:message lost with"):
            lost.append(frame.t_ns)
            continue
        assert frame.color is not None and frame.issues == (), (frame.t_ns, frame.issues)
        out.append(frame.t_ns)
    return out


def test_undamaged_logs_give_every_frame_clean(logs: dict[str, Log]) -> None:
    for log in logs.values():
        assert (
            _frames(log.dir / log.storage.name if log.fmt in ("ros1", "mcap") else log.dir) == log.color_times
        )


@pytest.mark.parametrize("fmt", ["ros1", "ros2-mcap", "mcap"])
@pytest.mark.parametrize("field", [0, 1, 2, 3])
def test_one_damaged_chunk_costs_only_its_frames(
    logs: dict[str, Log], tmp_path: Path, fmt: str, field: int
) -> None:
    """The first, second, a middle and the last chunk in turn get one length/size field mutated
    (MCAP: ``field`` 3 is a flip inside the compressed records, which only the CRC catches)."""
    log = logs[fmt]
    per_part = len(log.fields) // len(log.parts)
    if field >= per_part and fmt == "ros1":
        pytest.skip("ROS 1 chunks carry three length/size fields and no checksum")
    base = log.storage.read_bytes()
    n = len(log.parts)
    for k in sorted({0, 1, n // 2, n - 1}):
        part = log.parts[k]
        blob = bytearray(base)
        if fmt != "ros1" and field == 3:
            blob[(part.start + part.end) // 2] ^= 0x5A  # inside the compressed records
        else:
            at, width = log.fields[k * per_part + field]
            _set(blob, at, width, 0x7FFFFFF0)
        root = tmp_path / f"{k}"
        root.mkdir()
        path = _victim(log, root, bytes(blob))
        lost: list[int] = []
        with _no_hang():
            got = _frames(path, lost)
        outside = set(log.color_times) - part.color_times
        assert len(got) == len(set(got)) and set(got) <= set(log.color_times)
        assert outside <= set(got), f"chunk {k}: lost frames {sorted(outside - set(got))}"
        assert set(lost) <= part.color_times and not set(lost) & set(got)
        if fmt != "ros1" and field == 3:  # the CRC catches it: exactly the chunk is lost, each frame a row
            assert set(got) == outside
            assert sorted(got + lost) == sorted(log.color_times)


def test_one_damaged_sqlite_page_costs_only_its_rows(logs: dict[str, Log], tmp_path: Path) -> None:
    """Each page in turn gets its b-tree type byte flipped; truth: sqlite answering each id alone."""
    log = logs["ros2"]
    base = log.storage.read_bytes()
    page = struct.unpack_from(">H", base, 16)[0]
    with sqlite3.connect(f"file:{log.storage}?mode=ro&immutable=1", uri=True) as con:
        tables = dict(con.execute("SELECT rootpage, name FROM sqlite_master WHERE type = 'table'").fetchall())
        color_id = con.execute("SELECT id FROM topics WHERE name = ?", (COLOR,)).fetchone()[0]
        rows = con.execute("SELECT id, timestamp FROM messages WHERE topic_id = ?", (color_id,)).fetchall()
    lost_somewhere = 0
    for p in range(1, len(base) // page):
        blob = bytearray(base)
        blob[p * page] ^= 0x55
        victim = tmp_path / f"p{p}.db3"
        victim.write_bytes(bytes(blob))
        readable = set()
        with sqlite3.connect(f"file:{victim}?mode=ro&immutable=1", uri=True) as con:
            for rid, t in rows:
                try:
                    if con.execute("SELECT data FROM messages WHERE id = ?", (rid,)).fetchone():
                        readable.add(t)
                except sqlite3.DatabaseError:
                    pass
        try:
            with _no_hang():
                got, damaged = _consume(victim)
        except LogFormatError:
            # Only the schema and the small tables (topics, definitions) may make the file unreadable.
            assert tables.get(p + 1) != "messages", f"page {p + 1} (messages root) made the file unreadable"
            continue
        assert readable <= set(got), f"page {p + 1}: lost rows sqlite can read: {sorted(readable - set(got))}"
        if len(got) < FRAMES:
            lost_somewhere += 1
            assert damaged, f"page {p + 1}: rows lost without a damaged count"
    assert lost_somewhere  # the probe did damage message pages
