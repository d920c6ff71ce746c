"""``--start``/``--end``: exactly the frames logged inside the range, found by seeking, per format.

The truth is the full read: the range's frames must be those of the whole log whose color
message time lies inside it, with the same content. The seek is checked by counting what
the reader opens (chunks for ROS 1 and MCAP, rows sqlite returns for ROS 2 sqlite3).
"""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path

import numpy as np
import pytest

from pvreplay.errors import InputError
from pvreplay.io.stream.frames import FrameSource, ReadOptions
from pvreplay.io.stream.timerange import TimeRange, parse_bound
from tests.conftest import run_cli

T0 = 1_700_000_000_000_000_000
FRAME_NS = 66_666_667  # 15 fps
ODOM_NS = 20_000_000  # 50 Hz
N_FRAMES = 90  # 6 s
FORMATS = ("ros1", "ros2", "ros2-mcap", "mcap")


def _write(path: Path, fmt: str) -> Path:
    """A 6 s log in small chunks: color at 15 fps, odometry at 50 Hz, camera info once at the start."""
    from pvreplay.io.write.logs import open_writer

    rng = np.random.default_rng(0)
    with open_writer(path, fmt, chunk_size=16 * 1024) as w:
        w.add_camera_info("/camera/color/camera_info", T0, width=32, height=24, fx=30, fy=30, cx=16, cy=12)
        frames = [T0 + i * FRAME_NS for i in range(N_FRAMES)]
        odoms = list(range(T0, frames[-1] + ODOM_NS, ODOM_NS))
        events = sorted([(t, 1, k) for k, t in enumerate(frames)] + [(t, 0, k) for k, t in enumerate(odoms)])
        for t, kind, k in events:
            if kind == 1:
                w.add_color("/camera/color/image_raw", t, rng.integers(0, 255, (24, 32, 3), dtype=np.uint8))
            else:
                w.add_odometry(
                    "/dji_sdk/odometry",
                    t,
                    position=(0.01 * k, 0, 4),
                    yaw=0,
                    linear=(0.5, 0, 0),
                    angular=(0, 0, 0),
                )
    return path


@pytest.fixture(scope="module", params=FORMATS)
def log(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    fmt = request.param
    root = tmp_path_factory.mktemp(fmt)
    return _write(
        root / ("flight.bag" if fmt == "ros1" else "flight" if fmt.startswith("ros2") else "f.mcap"), fmt
    )


def _frames(log: Path, rng: TimeRange | None) -> list:
    with FrameSource(log, ReadOptions(time_range=rng)) as source:
        return list(source)


def test_a_range_yields_exactly_the_frames_inside(log: Path) -> None:
    full = _frames(log, None)
    assert len(full) == N_FRAMES
    lo, hi = T0 + 2_000_000_000, T0 + 3_500_000_000
    cut = _frames(log, TimeRange.of(2.0, "3.5"))
    inside = [f for f in full if lo <= f.record_ns <= hi]
    assert [f.record_ns for f in cut] == [f.record_ns for f in inside]
    assert len(cut) == 23  # frames 30..52: 2.0 s = frame 30 (rounded up), 3.5 s = frame 52.5
    assert [f.index for f in cut] == list(range(23))  # numbered from the range's first frame
    for a, b in zip(cut, inside, strict=True):
        assert np.array_equal(a.color.image, b.color.image)
        assert a.odom is not None and a.odom == b.odom  # the partners at the edges are found too
        assert a.camera is not None and a.camera.fx == 30  # camera info, sent once at t0, still applies
    absolute = _frames(
        log, TimeRange.of(f"@{lo // 10**9}.{lo % 10**9:09d}", dt.datetime.fromtimestamp(hi / 1e9, dt.UTC))
    )
    assert [f.record_ns for f in absolute] == [f.record_ns for f in inside]
    assert _frames(log, TimeRange.of(None, 0.5))[-1].record_ns <= T0 + 500_000_000
    assert len(_frames(log, TimeRange.of(5.0, None))) == N_FRAMES - 75


def _count_reads(monkeypatch: pytest.MonkeyPatch, fmt: str) -> list[int]:
    """Patch the unit a format reads (a chunk, or a sqlite row) to be counted."""
    calls: list[int] = []
    if fmt in ("mcap", "ros2-mcap"):
        from pvreplay.io.formats.mcap_adapter import McapFile

        original = McapFile._load_or_skip

        def counted(self, *args, **kwargs):  # type: ignore[no-untyped-def]
            calls.append(1)
            return original(self, *args, **kwargs)

        monkeypatch.setattr(McapFile, "_load_or_skip", counted)
    elif fmt == "ros1":
        from pvreplay.io.formats.ros1bag import Ros1BagReader

        original_load = Ros1BagReader._load

        def counted_load(self, *args, **kwargs):  # type: ignore[no-untyped-def]
            calls.append(1)
            return original_load(self, *args, **kwargs)

        monkeypatch.setattr(Ros1BagReader, "_load", counted_load)
    return calls


def test_the_reader_seeks_instead_of_reading_from_the_start(
    log: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from pvreplay.io.formats.open import open_log

    fmt = {".bag": "ros1", ".mcap": "mcap"}.get(log.suffix) or (
        "ros2-mcap" if any(log.glob("*.mcap")) else "ros2"
    )
    calls = _count_reads(monkeypatch, fmt)
    with open_log(log) as reader:
        list(reader.messages())
        whole = len(calls)
        calls.clear()
        lo, hi = T0 + 4_000_000_000, T0 + 4_500_000_000
        if fmt == "ros2":  # sqlite: the storage itself returns only the rows in the range
            storage = reader._storages[0]  # type: ignore[attr-defined]
            rows = list(storage.messages(None, (lo, hi)))
            assert rows and all(lo <= m.log_time_ns <= hi for m in rows)
            return
        got = list(reader.messages_between(None, lo, hi))
    assert got and all(lo <= m.log_time_ns <= hi for m in got)
    assert whole >= 10, whole  # the log spans many chunks, so a seek has something to skip
    assert len(calls) <= whole // 4, (len(calls), whole)


def test_bounds_parse_exactly_and_refuse_nonsense() -> None:
    assert parse_bound(12.5) is not None and parse_bound(12.5).ns == 12_500_000_000  # type: ignore[union-attr]
    b = parse_bound("@1700000012.5")
    assert b is not None and not b.relative and b.ns == 1_700_000_012_500_000_000
    iso = parse_bound("2023-11-14T22:13:32.5Z")
    assert iso is not None and iso.ns == 1_700_000_012_500_000_000
    naive = parse_bound("2023-11-14T22:13:32.5")
    assert naive is not None and naive.ns == iso.ns  # no zone: UTC
    for bad in ("soon", "-1", "@nan", True):
        with pytest.raises(InputError):
            parse_bound(bad)
    with pytest.raises(InputError):
        TimeRange.of(5, 2)


def test_cli_run_and_info_record_the_range(tmp_path: Path) -> None:
    log = _write(tmp_path / "f.mcap", "mcap")
    info = run_cli("info", str(log), "--json", "--start", "1", "--end", "2")
    assert info.code == 0, info.err
    data = info.json()
    color = next(t for t in data["topics"] if t["name"] == "/camera/color/image_raw")
    assert color["count"] == 15  # 1.0 s .. 2.0 s at 15 fps: frames 15..29 (2.0 s = frame 30.0 is after 29.99)
    assert data["start_ns"] >= T0 + 1_000_000_000 and data["end_ns"] <= T0 + 2_000_000_000
    out = tmp_path / "out"
    r = run_cli("run", str(log), "--out", str(out), "--start", "1", "--end", "2", "--json")
    assert r.code in (0, 1), r.err
    summary = json.loads((out / "f" / "summary.json").read_text())
    assert summary["time_range"]["start"] == "1" and summary["time_range"]["end_ns"] == T0 + 2_000_000_000
    assert summary["frames"] == 15  # the same frames 15..29
    bad = run_cli("run", str(log), "--out", str(out), "--start", "later", "--json")
    assert bad.code == 2 and json.loads(bad.out.strip().splitlines()[-1])["exit_code"] == 2
