"""Issue 19, round 3 of "nothing lost": hostile files and paths that lost data or wrote where they must not.

Each test builds its hostile fixture in ``tmp_path`` (pvreplay's own writers, then byte
surgery or planted links) and checks that nothing outside ``--out`` changes, that a refusal is
one clear ``error:`` line, and that every colour frame is accounted for.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import pytest

from pvreplay.commands._outputs import OutputClaim
from pvreplay.errors import InputError
from tests.conftest import run_cli
from tests.test_runner import write_log


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# -- 1. the lock file is never opened through a link ----------------------------------------------


@pytest.mark.parametrize("dangling", [False, True], ids=["to-a-file", "dangling"])
def test_planted_lock_link_is_refused(tmp_path: Path, dangling: bool) -> None:
    log = write_log(tmp_path / "flight.mcap", 3, broken=False)
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / ("created-by-link" if dangling else "victim.txt")
    if not dangling:
        victim.write_text("precious\n")
    (out / ".flight.lock").symlink_to(victim)
    r = run_cli("run", str(log), "--out", str(out))
    assert r.code == 2, r.err
    assert "symbolic link" in r.err and r.err.count("error:") == 1
    if dangling:
        assert not victim.exists()
    else:
        assert victim.read_text() == "precious\n"
    assert not (out / "flight").exists()


def test_lock_that_is_a_hard_link_is_refused(tmp_path: Path) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    out = tmp_path / "out"
    out.mkdir()
    os.link(victim, out / ".flight.lock")
    with pytest.raises(InputError, match="hard link"):
        OutputClaim(out / "flight", force=False).acquire()
    assert victim.read_text() == "precious\n"


def test_sweep_refuses_a_planted_lock_link(tmp_path: Path) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / ".sweep.lock").symlink_to(victim)
    with pytest.raises(InputError, match="symbolic link"):
        OutputClaim(out / "sweep", force=False, command="sweep").acquire()
    assert victim.read_text() == "precious\n"


# -- 3. an interrupted run removes only its own temporary folders ---------------------------------


def test_discard_temps_leaves_another_outputs_temporaries(tmp_path: Path) -> None:
    x, xy = tmp_path / "x", tmp_path / "x.y"
    with OutputClaim(x, force=False) as mine, OutputClaim(xy, force=False) as other:
        theirs = other.temp_dir()
        (theirs / "frames.csv").write_text("t_ns\n1\n")
        own = mine.temp_dir()
        worker = OutputClaim(x, force=False, lock=False, token=mine.token).temp_dir()
        stranger = OutputClaim(x, force=False, lock=False).temp_dir()  # another holder's
        mine.discard_temps()
        assert not own.exists() and not worker.exists()
        assert (theirs / "frames.csv").read_text() == "t_ns\n1\n"
        assert stranger.exists()


# -- 5. --mcap-out never names the input, nor lies inside a run folder ----------------------------


def test_mcap_out_naming_the_input_is_refused_even_with_force(tmp_path: Path) -> None:
    log = write_log(tmp_path / "flight.mcap", 3, broken=False)
    before = _digest(log)
    link = tmp_path / "link.mcap"
    link.symlink_to(log)
    for target in (log, link):
        r = run_cli("run", str(log), "--out", str(tmp_path / "out"), "--mcap-out", str(target), "--force")
        assert r.code == 2 and "input log" in r.err, r.err
    assert _digest(log) == before
    assert not (tmp_path / "out" / "flight").exists()


def test_mcap_out_inside_the_run_folder_is_refused_up_front(tmp_path: Path) -> None:
    log = write_log(tmp_path / "flight.mcap", 3, broken=False)
    out = tmp_path / "out"
    r = run_cli("run", str(log), "--out", str(out), "--mcap-out", str(out / "flight" / "a.mcap"), "--force")
    assert r.code == 2 and "inside the run's output folder" in r.err, r.err
    assert not (out / "flight").exists()


# -- 2. simulate --force replaces only a bag folder pvreplay wrote ---------------------------------


def _tiny_bag(path: Path, fmt: str, text: str, *, overwrite: bool = False) -> None:
    from pvreplay.io.write.logs import open_writer

    with open_writer(path, fmt, overwrite=overwrite) as w:
        w.add_message("/a", "std_msgs/msg/String", 1_000, {"data": text})


@pytest.mark.parametrize("fmt", ["ros2", "ros2-mcap"])
def test_force_never_deletes_a_folder_of_recordings_or_configs(tmp_path: Path, fmt: str) -> None:
    from pvreplay.io.write.logs import open_writer

    recordings = tmp_path / "recordings"
    recordings.mkdir()
    write_log(recordings / "a.mcap", 2, broken=False)
    write_log(recordings / "b.mcap", 2, broken=False)
    configs = tmp_path / "configs"
    configs.mkdir()
    (configs / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (configs / "grid.yaml").write_text("a: 1\n")
    for folder in (recordings, configs):
        before = {p.name: _digest(p) for p in folder.iterdir()}
        with pytest.raises(InputError, match="not a ROS 2 bag pvreplay wrote"):
            open_writer(folder, fmt, overwrite=True)
        assert {p.name: _digest(p) for p in folder.iterdir()} == before


@pytest.mark.parametrize("fmt", ["ros2", "ros2-mcap"])
def test_force_replaces_its_own_bag_but_not_one_with_a_stranger_inside(tmp_path: Path, fmt: str) -> None:
    from pvreplay.io.formats.open import open_log
    from pvreplay.io.write.logs import open_writer

    bag = tmp_path / "bag"
    _tiny_bag(bag, fmt, "old")
    _tiny_bag(bag, fmt, "new", overwrite=True)  # its own bag: replaced
    with open_log(bag) as reader:
        assert [bytes(m.data)[-4:-1] for m in reader.messages()] == [b"new"]
    (bag / "notes.txt").write_text("mine\n")
    with pytest.raises(InputError, match="not a ROS 2 bag pvreplay wrote"):
        open_writer(bag, fmt, overwrite=True)
    assert (bag / "notes.txt").read_text() == "mine\n" and (bag / "metadata.yaml").is_file()


def test_simulate_force_refuses_a_folder_of_mcap_files(tmp_path: Path) -> None:
    folder = tmp_path / "flights"
    folder.mkdir()
    write_log(folder / "a.mcap", 2, broken=False)
    before = _digest(folder / "a.mcap")
    r = run_cli("simulate", "--out", str(folder), "--format", "ros2", "--force", "--duration", "0.2")
    assert r.code == 2 and "not a ROS 2 bag pvreplay wrote" in r.err, (r.code, r.err)
    assert _digest(folder / "a.mcap") == before


# -- 4. a LOG folder without metadata.yaml is one bag only when it holds one ----------------------


def test_folder_of_two_flights_is_refused_not_interleaved(tmp_path: Path) -> None:
    from pvreplay.errors import LogFormatError
    from pvreplay.io.formats.open import open_log

    other = tmp_path / "other"
    other.mkdir()
    write_log(other / "a.mcap", 3, broken=False)
    write_log(other / "b.mcap", 3, broken=False)
    with pytest.raises(LogFormatError, match=r"holds 2 recordings \(a.mcap, b.mcap\)"):
        open_log(other)
    r = run_cli("run", str(other), "--out", str(tmp_path / "out"))
    assert r.code == 2 and "pass each file as its own LOG" in r.err, r.err
    assert not (tmp_path / "out" / "other").exists()


def test_a_bag_beside_a_storage_file_is_not_skipped(tmp_path: Path) -> None:
    from pvreplay.errors import LogFormatError
    from pvreplay.io.formats.open import open_log
    from pvreplay.io.write.logs import open_writer

    folder = tmp_path / "mixed"
    folder.mkdir()
    write_log(folder / "a.mcap", 3, broken=False)
    with open_writer(folder / "b.bag", "ros1") as w:
        w.add_message("/a", "std_msgs/msg/String", 1_000, {"data": "x"})
    with pytest.raises(LogFormatError, match=r"a.mcap, b.bag"):
        open_log(folder)
    (folder / "a.mcap").unlink()
    with open_log(folder) as reader:  # a folder holding one ROS 1 bag and nothing else is that bag
        assert reader.format == "ros1 bag" and reader.message_count == 1


def test_one_storage_file_or_a_numbered_split_bag_is_one_bag(tmp_path: Path) -> None:
    from pvreplay.io.formats.open import open_log

    one = tmp_path / "one"
    one.mkdir()
    write_log(one / "flight.mcap", 3, broken=False)
    with open_log(one) as reader:
        single = reader.message_count
        assert single > 0 and any("no metadata.yaml" in w for w in reader.warnings)
    split = tmp_path / "split"
    split.mkdir()
    write_log(split / "split_0.mcap", 3, broken=False)
    write_log(split / "split_1.mcap", 3, broken=False)
    with open_log(split) as reader:
        assert reader.message_count == 2 * single


# -- 6. a storage file listed twice is read once ---------------------------------------------------


def test_metadata_listing_one_db3_twice_replays_it_once(tmp_path: Path) -> None:
    import yaml

    from pvreplay.io.formats.open import open_log
    from pvreplay.io.write.logs import open_writer

    bag = tmp_path / "bag"
    with open_writer(bag, "ros2") as w:
        for i in range(5):
            w.add_message("/a", "std_msgs/msg/String", 1_000 + i, {"data": str(i)})
    meta_path = bag / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    info = meta["rosbag2_bagfile_information"]
    info["relative_file_paths"] = info["relative_file_paths"] * 2
    meta_path.write_text(yaml.safe_dump(meta))
    with open_log(bag) as reader:
        assert [m.log_time_ns for m in reader.messages()] == [1_000, 1_001, 1_002, 1_003, 1_004]
        assert any("more than once" in w for w in reader.warnings)


def test_metadata_names_a_recording_it_does_not_list(tmp_path: Path) -> None:
    from pvreplay.io.formats.open import open_log
    from pvreplay.io.write.logs import open_writer

    bag = tmp_path / "bag"
    with open_writer(bag, "ros2") as w:
        w.add_message("/a", "std_msgs/msg/String", 1_000, {"data": "x"})
    write_log(bag / "stray.mcap", 2, broken=False)
    with open_log(bag) as reader:
        assert any("stray.mcap" in w and "does not list" in w for w in reader.warnings)


# -- 6. ROS 1 chunk infos that repeat a position or lie about their time span ---------------------


def _ros1_bag(path: Path, n: int = 24) -> Path:
    from pvreplay.io.write.logs import open_writer

    with open_writer(path, "ros1", chunk_size=200, compress_chunks=False) as w:
        for i in range(n):
            w.add_message("/a", "std_msgs/msg/String", 1_000_000_000 * (i + 1), {"data": f"m{i:03d}" * 8})
    return path


def _chunk_infos(blob: bytes) -> list[int]:
    """Offsets of the ``chunk_pos=`` fields (only chunk info records carry one)."""
    out, at = [], blob.find(b"chunk_pos=")
    while at >= 0:
        out.append(at + len(b"chunk_pos="))
        at = blob.find(b"chunk_pos=", at + 1)
    return out


def _field(blob: bytes, start: int, name: bytes) -> int:
    """Offset of the value of ``name=`` in the record header that holds ``start``."""
    head = blob.rfind(b"op=\x06", 0, start)
    at = blob.find(name + b"=", head - 64 if head > 64 else 0)
    while at < head - 64 or at > start + 64:
        at = blob.find(name + b"=", at + 1)
    return at + len(name) + 1


def _times(reader: object, start: int | None = None, end: int | None = None) -> list[int]:
    return [m.log_time_ns for m in reader.messages_between(None, start, end)]  # type: ignore[attr-defined]


def test_chunk_info_repeating_a_position_reads_every_chunk_once(tmp_path: Path) -> None:
    from pvreplay.io.formats.ros1bag import Ros1BagReader

    bag = _ros1_bag(tmp_path / "dup.bag")
    with Ros1BagReader(bag) as reader:
        expected = _times(reader)
    blob = bytearray(bag.read_bytes())
    infos = _chunk_infos(bytes(blob))
    assert len(infos) >= 4
    blob[infos[2] : infos[2] + 8] = blob[infos[1] : infos[1] + 8]  # chunk 2's info names chunk 1
    bag.write_bytes(bytes(blob))
    with Ros1BagReader(bag) as reader:
        assert _times(reader) == expected  # none lost, none twice
        assert any("repeat another's position" in w for w in reader.warnings)


def test_a_lying_chunk_time_span_does_not_empty_the_range(tmp_path: Path) -> None:
    import struct

    from pvreplay.io.formats.ros1bag import Ros1BagReader

    bag = _ros1_bag(tmp_path / "lie.bag")
    with Ros1BagReader(bag) as reader:
        expected = _times(reader)
        lo, hi = reader.time_range()
    blob = bytearray(bag.read_bytes())
    infos = _chunk_infos(bytes(blob))
    for at in infos[1:]:  # every chunk but the first claims the first second of the log
        for name in (b"start_time", b"end_time"):
            f = _field(bytes(blob), at, name)
            blob[f : f + 8] = struct.pack("<II", 1, 0)
    bag.write_bytes(bytes(blob))
    with Ros1BagReader(bag) as reader:
        assert reader.time_range() == (lo, hi)
        start, end = expected[10], expected[15]
        assert _times(reader, start, end) == [t for t in expected if start <= t <= end]
        assert any("time span its messages do not have" in w for w in reader.warnings)


def test_a_chunk_the_index_lost_is_read_by_scanning(tmp_path: Path) -> None:
    """A chunk info removed from the index (and chunk_count lowered): the chunk is still read."""
    import struct

    from pvreplay.io.formats.ros1bag import MAGIC, Ros1BagReader, parse_header

    bag = _ros1_bag(tmp_path / "lost.bag")
    with Ros1BagReader(bag) as reader:
        expected = _times(reader)
    blob = bytearray(bag.read_bytes())
    (hlen,) = struct.unpack_from("<I", blob, len(MAGIC))
    head = parse_header(bytes(blob), len(MAGIC) + 4, len(MAGIC) + 4 + hlen)
    (index_pos,) = struct.unpack("<Q", head["index_pos"])
    records, pos = [], index_pos
    while pos < len(blob):  # (start, end, op) of each index record
        (h,) = struct.unpack_from("<I", blob, pos)
        fields = parse_header(bytes(blob), pos + 4, pos + 4 + h)
        (d,) = struct.unpack_from("<I", blob, pos + 4 + h)
        records.append((pos, pos + 8 + h + d, fields["op"]))
        pos += 8 + h + d
    chunk_infos = [(a, b) for a, b, op in records if op == b"\x06"]
    a, b = chunk_infos[2]
    del blob[a:b]
    count_at = blob.find(b"chunk_count=") + len(b"chunk_count=")
    (count,) = struct.unpack_from("<I", blob, count_at)
    struct.pack_into("<I", blob, count_at, count - 1)
    bag.write_bytes(bytes(blob))
    with Ros1BagReader(bag) as reader:
        assert _times(reader) == expected
        assert any("belong to no chunk the index names" in w for w in reader.warnings)


# -- 7. the colour frames of a damaged MCAP chunk still get their rows -----------------------------


def _mcap_chunks(blob: bytes) -> list[tuple[int, int, int, int]]:
    """(offset, body length, start time, end time) of every Chunk record of an MCAP file."""
    import struct

    out, pos = [], 8
    while pos + 9 <= len(blob):
        op, length = struct.unpack_from("<BQ", blob, pos)
        if op == 0x06:
            start, end = struct.unpack_from("<QQ", blob, pos + 9)
            out.append((pos, length, start, end))
        if op == 0x02 and length == 0:  # Footer
            break
        pos += 9 + length
    return out


def _damage_chunk_holding(log: Path, t_ns: int) -> int:
    """Flip bytes inside the shortest chunk that holds time ``t_ns``; returns the colour frames it took."""
    from pvreplay.io.formats.mcapfile import McapFileReader

    color = ["/camera/color/image_raw"]
    with McapFileReader(log) as reader:
        before = sum(1 for _ in reader.messages(color))
    blob = bytearray(log.read_bytes())
    chunks = [c for c in _mcap_chunks(bytes(blob)) if c[2] <= t_ns <= c[3]]
    pos, length, _start, _end = min(chunks, key=lambda c: c[3] - c[2])
    middle = pos + 9 + length // 2
    blob[middle : middle + 16] = bytes(b ^ 0x5A for b in blob[middle : middle + 16])
    log.write_bytes(bytes(blob))
    with McapFileReader(log) as reader:  # without report_lost: the frames the chunk took are gone
        return before - sum(1 for _ in reader.messages(color))


def _drop_summary(log: Path) -> None:
    """Point the Footer at no summary: the reader must stream the file (MessageIndex after each chunk)."""
    import struct

    blob = bytearray(log.read_bytes())
    footer = len(blob) - 8 - 29
    assert blob[footer] == 0x02
    struct.pack_into("<QQI", blob, footer + 9, 0, 0, 0)
    log.write_bytes(bytes(blob))


@pytest.mark.parametrize("summary", [True, False], ids=["indexed", "streamed"])
def test_frames_of_a_damaged_mcap_chunk_get_rows(tmp_path: Path, summary: bool) -> None:
    from pvreplay.io.stream.frames import FrameSource
    from pvreplay.settings.pipeline import load_config
    from tests.test_runner import FRAME_NS, T0

    n = 10
    log = write_log(tmp_path / "flight.mcap", n, broken=False)
    if not summary:
        _drop_summary(log)
    held = _damage_chunk_holding(log, T0 + 5 * FRAME_NS)
    assert held >= 1
    config = load_config()
    with FrameSource(log, config.read_options(None), config.camera.intrinsics()) as source:
        frames = list(source)
        damaged = source.reader.damaged_chunks
    assert damaged == 1
    assert len(frames) == n  # every colour frame: a row
    lost = [f for f in frames if any("message lost with the damaged chunk" in i for i in f.issues)]
    assert len(lost) == held and all(f.color is None for f in lost)
    assert T0 + 5 * FRAME_NS in {f.t_ns for f in lost}
    assert [f.t_ns for f in frames] == [T0 + i * FRAME_NS for i in range(n)]


def test_run_writes_a_row_for_each_frame_of_a_damaged_chunk(tmp_path: Path) -> None:
    import csv

    from tests.test_runner import FRAME_NS, T0

    n = 8
    log = write_log(tmp_path / "flight.mcap", n, broken=False)
    held = _damage_chunk_holding(log, T0 + 4 * FRAME_NS)
    r = run_cli("run", str(log), "--out", str(tmp_path / "out"))
    assert r.code == 0, r.err
    with (tmp_path / "out" / "flight" / "frames.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == n
    lost = [row for row in rows if "message lost with the damaged chunk" in row["flags"]]
    assert len(lost) == held and {row["status"] for row in lost} == {"decode_error"}
    assert "damaged chunk" in r.err


def test_frames_of_a_damaged_ros1_chunk_get_rows(tmp_path: Path) -> None:
    """ROS 1 keeps each message's time in index data records after its chunk: the rows survive too."""
    import numpy as np

    from pvreplay.io.formats.ros1bag import Ros1BagReader
    from pvreplay.io.stream.frames import FrameSource
    from pvreplay.io.write.logs import open_writer
    from pvreplay.settings.pipeline import load_config

    n, frame_ns = 8, 66_666_667
    bag = tmp_path / "flight.bag"
    rng = np.random.default_rng(3)
    with open_writer(bag, "ros1", chunk_size=1024, chunk_compression="bz2") as w:
        for i in range(n):
            w.add_color(
                "/camera/color/image_raw", 10**18 + i * frame_ns, rng.integers(0, 255, (48, 64, 3), np.uint8)
            )
    blob = bytearray(bag.read_bytes())
    with Ros1BagReader(bag) as reader:
        chunk = sorted(reader._layout.chunks, key=lambda c: c.pos)[3]
    middle = chunk.data_pos + chunk.data_size // 2
    blob[middle : middle + 8] = bytes(b ^ 0x5A for b in blob[middle : middle + 8])
    bag.write_bytes(bytes(blob))
    config = load_config()
    with FrameSource(bag, config.read_options(None), config.camera.intrinsics()) as source:
        frames = list(source)
        assert source.reader.damaged_chunks == 1
    assert [f.t_ns for f in frames] == [10**18 + i * frame_ns for i in range(n)]
    lost = [f for f in frames if f.color is None]
    assert lost and all("message lost with the damaged chunk" in f.issues[0] for f in lost)


def test_lock_that_is_a_fifo_is_refused_without_blocking(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    os.mkfifo(out / ".flight.lock")
    with pytest.raises(InputError, match="not a plain file"):
        OutputClaim(out / "flight", force=False).acquire()


# -- found by the round's own hostile variants ----------------------------------------------------


def test_mcap_out_naming_the_lock_file_is_refused(tmp_path: Path) -> None:
    log = write_log(tmp_path / "flight.mcap", 3, broken=False)
    out = tmp_path / "out"
    r = run_cli("run", str(log), "--out", str(out), "--mcap-out", str(out / ".flight.lock"), "--force")
    assert r.code == 2 and "lock file" in r.err, r.err


def test_identify_never_writes_through_a_planted_link(tmp_path: Path) -> None:
    log = write_log(tmp_path / "flight.mcap", 3, broken=False)
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / "identify_report.json").symlink_to(victim)
    r = run_cli("identify", str(log), "--out", str(out), "--force")
    assert r.code == 2 and "symbolic link" in r.err, r.err
    assert victim.read_text() == "precious\n"


def test_a_lying_mcap_chunk_index_span_does_not_empty_the_range(tmp_path: Path) -> None:
    import struct

    from pvreplay.io.formats.mcapfile import McapFileReader

    color = ["/camera/color/image_raw"]
    log = write_log(tmp_path / "flight.mcap", 10, broken=False)
    with McapFileReader(log) as reader:
        want = [m.log_time_ns for m in reader.messages(color)]
    blob = bytearray(log.read_bytes())
    footer = len(blob) - 8 - 29
    (p,) = struct.unpack_from("<Q", blob, footer + 9)  # summary start
    while p < footer:  # every ChunkIndex claims the first two nanoseconds of 1970
        op, length = struct.unpack_from("<BQ", blob, p)
        if op == 0x08:
            struct.pack_into("<QQ", blob, p + 9, 1, 2)
        p += 9 + length
    struct.pack_into("<I", blob, len(blob) - 8 - 4, 0)  # no summary CRC to trip over
    log.write_bytes(bytes(blob))
    lo, hi = want[3], want[6]
    with McapFileReader(log) as reader:
        got = [m.log_time_ns for m in reader.messages_between(color, lo, hi)]
        assert any("time span their messages do not have" in w for w in reader.warnings)
    assert got == want[3:7]


def test_an_mcap_chunk_index_leaving_out_the_colour_channel_loses_no_frame(tmp_path: Path) -> None:
    import struct

    from pvreplay.io.formats.mcap_adapter import McapFile
    from pvreplay.io.formats.mcapfile import McapFileReader

    color = "/camera/color/image_raw"
    log = write_log(tmp_path / "flight.mcap", 10, broken=False)
    with McapFileReader(log) as reader:
        want = [m.log_time_ns for m in reader.messages([color])]
    summary = McapFile(log).summary()
    assert summary is not None
    ids = {c.topic: c.id for c in summary.channels.values()}
    blob = bytearray(log.read_bytes())
    footer = len(blob) - 8 - 29
    (p,) = struct.unpack_from("<Q", blob, footer + 9)
    while p < footer:  # each ChunkIndex names the odometry channel where it named the colour one
        op, length = struct.unpack_from("<BQ", blob, p)
        if op == 0x08:
            q = p + 9 + 32
            (size,) = struct.unpack_from("<I", blob, q)
            for k in range(size // 10):
                if struct.unpack_from("<H", blob, q + 4 + 10 * k)[0] == ids[color]:
                    struct.pack_into("<H", blob, q + 4 + 10 * k, ids["/dji_sdk/odometry"])
        p += 9 + length
    struct.pack_into("<I", blob, len(blob) - 8 - 4, 0)
    log.write_bytes(bytes(blob))
    with McapFileReader(log) as reader:
        assert [m.log_time_ns for m in reader.messages([color])] == want
        assert any("leaves channels out" in w for w in reader.warnings)


def test_metadata_naming_a_file_outside_the_bag_is_refused(tmp_path: Path) -> None:
    import yaml

    from pvreplay.errors import LogFormatError
    from pvreplay.io.formats.open import open_log
    from pvreplay.io.write.logs import open_writer

    for name in ("elsewhere", "bag"):
        with open_writer(tmp_path / name, "ros2") as w:
            w.add_message("/a", "std_msgs/msg/String", 1_000, {"data": name})
    meta_path = tmp_path / "bag" / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    meta["rosbag2_bagfile_information"]["relative_file_paths"].append("../elsewhere/elsewhere_0.db3")
    meta_path.write_text(yaml.safe_dump(meta))
    with pytest.raises(LogFormatError, match="outside the bag folder"):
        open_log(tmp_path / "bag")


@pytest.mark.parametrize("fmt", ["ros1", "mcap", "ros2"])
def test_force_never_replaces_a_file_that_is_not_such_a_log(tmp_path: Path, fmt: str) -> None:
    from pvreplay.io.write.logs import open_writer

    thesis = tmp_path / "thesis.tex"
    thesis.write_text("\\\\chapter{one}\n")
    with pytest.raises(InputError, match="--force does not replace it"):
        open_writer(thesis, fmt, overwrite=True)
    assert thesis.read_text() == "\\\\chapter{one}\n"


def test_a_lying_mcap_statistics_range_does_not_move_a_relative_range(tmp_path: Path) -> None:
    import struct

    from pvreplay.io.formats.mcapfile import McapFileReader
    from tests.test_runner import T0

    log = write_log(tmp_path / "flight.mcap", 10, broken=False)
    blob = bytearray(log.read_bytes())
    footer = len(blob) - 8 - 29
    (p,) = struct.unpack_from("<Q", blob, footer + 9)
    while p < footer:  # Statistics: count u64, 5 counts (u16 + 4 x u32), then start and end times
        op, length = struct.unpack_from("<BQ", blob, p)
        if op == 0x0B:
            struct.pack_into("<QQ", blob, p + 9 + 8 + 2 + 16, 1, 2)
        p += 9 + length
    struct.pack_into("<I", blob, len(blob) - 8 - 4, 0)
    log.write_bytes(bytes(blob))
    with McapFileReader(log) as reader:
        assert reader.time_range()[0] == T0
        assert any("time range its chunks' messages do not have" in w for w in reader.warnings)
    r = run_cli("info", str(log), "--json", "--start", "0.2", "--end", "0.5")
    assert r.code == 0 and r.json()["time_range"]["log_start_ns"] == T0
