"""Read benchmark: pvreplay's read + decode + sync against the bare peer libraries.

For each format a 640x480 bgr8 + 16UC1 log at 30 Hz with 50 Hz odometry is written once,
then timed alternately (peer, pvreplay, peer, ...) so both see the same machine state:

* peer: the reference library iterates and deserialises every message of the file
  (rosbags for bags, mcap + mcap_ros2 for plain MCAP);
* pvreplay: ``open_log`` + ``MessageDecoder`` + ``synchronise`` to numpy ``Frame`` objects.

Frames/s are color frames per second of wall time; medians of ``--repeats`` runs. Peak RSS
is measured in fresh subprocesses reading a 300- and a 3000-frame MCAP log, to show that
reading streams (memory does not grow with the log).

``--checks`` times the integrity checks instead, each against pvreplay without it, interleaved:
MCAP chunk CRCs (an indexed file, ``--no-crc`` against the default), the MCAP data-section
CRC (the same file without summary, so it is read sequentially, with DataEnd's CRC stored
against zero) and sqlite's ``PRAGMA quick_check`` on a ROS 2 bag (``--check-db``). The
ratio is the time with the check over the time without it.

    python benchmarks/bench_read.py --json
    python benchmarks/bench_read.py --checks --frames 100
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

FORMATS = ("ros1", "ros2", "ros2-mcap", "mcap")
COLOR = "/camera/color/image_raw"
DEPTH = "/camera/aligned_depth_to_color/image_raw"
ODOM = "/dji_sdk/odometry"


def write_log(path: Path, fmt: str, frames: int) -> Path:
    """A synthetic flight: noise images (incompressible, like real footage) and smooth odometry."""
    from pvreplay.io.write.logs import open_writer

    rng = np.random.default_rng(0)
    color = rng.integers(0, 255, size=(480, 640, 3), dtype=np.uint8)
    depth = rng.integers(500, 4000, size=(480, 640), dtype=np.uint16)
    frame_ns, odom_ns = 33_333_333, 20_000_000
    t0 = 1_700_000_000_000_000_000
    end = t0 + frames * frame_ns
    events: list[tuple[int, str]] = [(t0 + i * frame_ns, "frame") for i in range(frames)]
    events += [(t, "odom") for t in range(t0, end, odom_ns)]
    events.sort()
    with open_writer(path, fmt, overwrite=True) as writer:
        for t, kind in events:
            if kind == "frame":
                color[0, 0, 0] = (t // frame_ns) % 256  # frames differ
                writer.add_color(COLOR, t, color)
                writer.add_depth(DEPTH, t + 1_000_000, depth)
            else:
                s = (t - t0) / 1e9
                writer.add_odometry(
                    ODOM,
                    t,
                    position=(s, 0.1 * s, 3.0),
                    yaw=0.01 * s,
                    linear=(1.0, 0.0, 0.0),
                    angular=(0, 0, 0.01),
                )
    return path


def peer_read(path: Path, fmt: str) -> int:
    """Iterate and deserialise every message with the reference library; returns color frames."""
    frames = 0
    if fmt == "ros1":
        from rosbags.rosbag1 import Reader
        from rosbags.typesys import Stores, get_typestore

        store = get_typestore(Stores.ROS1_NOETIC)
        with Reader(path) as reader:
            for conn, _, raw in reader.messages():
                store.deserialize_ros1(raw, conn.msgtype)
                frames += conn.topic == COLOR
    elif fmt in ("ros2", "ros2-mcap"):
        from rosbags.rosbag2 import Reader
        from rosbags.typesys import Stores, get_typestore

        store = get_typestore(Stores.ROS2_HUMBLE)
        with Reader(path) as reader:
            for conn, _, raw in reader.messages():
                store.deserialize_cdr(raw, conn.msgtype)
                frames += conn.topic == COLOR
    else:
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        with path.open("rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _, channel, _, _ in reader.iter_decoded_messages():
                frames += channel.topic == COLOR
    return frames


def pvreplay_read(path: Path, options: Any = None) -> int:
    """pvreplay's whole read path to synchronised numpy frames (``ReadOptions``); returns frames."""
    from pvreplay.io.stream.frames import iter_frames

    frames = 0
    for frame in iter_frames(path, options):
        assert frame.color is not None
        frames += 1
    return frames


def timed(fn: Callable[[], int]) -> tuple[float, int]:
    start = time.perf_counter()
    count = fn()
    return time.perf_counter() - start, count


def bench_formats(root: Path, frames: int, repeats: int) -> dict[str, dict[str, float]]:
    results: dict[str, dict[str, float]] = {}
    for fmt in FORMATS:
        path = write_log(
            root / f"bench_{fmt.replace('-', '_')}{'.bag' if fmt == 'ros1' else ''}"
            f"{'.mcap' if fmt == 'mcap' else ''}",
            fmt,
            frames,
        )
        peer_t, pv_t = [], []
        for _ in range(repeats):
            t, n = timed(lambda p=path, f=fmt: peer_read(p, f))
            assert n == frames, (fmt, n)
            peer_t.append(t)
            t, n = timed(lambda p=path: pvreplay_read(p))
            assert n == frames, (fmt, n)
            pv_t.append(t)
        peer_fps = frames / statistics.median(peer_t)
        pv_fps = frames / statistics.median(pv_t)
        results[fmt] = {
            "peer_fps": round(peer_fps, 1),
            "pvreplay_fps": round(pv_fps, 1),
            "ratio": round(pv_fps / peer_fps, 3),
        }
    return results


def sequential_copy(src: Path, dst: Path, *, data_crc: bool) -> Path:
    """``src`` without its summary (so readers stream it), with DataEnd's CRC computed or zero.

    Why: pvreplay's writer (the ``mcap`` library's default) stores no data-section CRC and a
    summary, so neither the sequential path nor the data CRC would be exercised.
    """
    import struct
    import zlib

    size = src.stat().st_size
    with src.open("rb") as f:
        f.seek(size - 8 - 29)
        _op, _len, summary_start, _offsets, _crc = struct.unpack("<BQQQI", f.read(29))
        data_end = summary_start - 13  # the writer puts DataEnd right before the summary
        f.seek(data_end)
        assert f.read(1) == b"\x0f", "no DataEnd record before the summary"
        f.seek(0)
        crc = 0
        with dst.open("wb") as out:
            left = data_end
            while left:
                piece = f.read(min(left, 1 << 20))
                crc = zlib.crc32(piece, crc)
                out.write(piece)
                left -= len(piece)
            out.write(struct.pack("<BQI", 0x0F, 4, crc if data_crc else 0))
            footer = struct.pack("<BQQQ", 0x02, 20, 0, 0)
            out.write(footer + struct.pack("<I", zlib.crc32(footer)) + b"\x89MCAP0\r\n")
    return dst


def bench_checks(root: Path, frames: int, repeats: int) -> dict[str, dict[str, float]]:
    """Median read time with and without each integrity check, interleaved; ratio = with / without."""
    from pvreplay.io.stream.frames import ReadOptions

    indexed = write_log(root / "checks.mcap", "mcap", frames)
    cases: dict[str, tuple[Path, Any, Path, Any]] = {
        "mcap_chunk_crc": (indexed, ReadOptions(validate_crcs=False), indexed, ReadOptions()),
        "mcap_data_crc": (
            sequential_copy(indexed, root / "seq0.mcap", data_crc=False),
            ReadOptions(),
            sequential_copy(indexed, root / "seq1.mcap", data_crc=True),
            ReadOptions(),
        ),
    }
    bag = write_log(root / "checks_ros2", "ros2", frames)
    cases["ros2_quick_check"] = (bag, ReadOptions(), bag, ReadOptions(check_db=True))
    results: dict[str, dict[str, float]] = {}
    for name, (plain_path, plain, checked_path, checked) in cases.items():
        without: list[float] = []
        with_: list[float] = []
        for k in range(repeats):
            pair = [(plain_path, plain, without), (checked_path, checked, with_)]
            for path, options, times in pair if k % 2 == 0 else pair[::-1]:  # ABBA: no order bias
                t, n = timed(lambda p=path, o=options: pvreplay_read(p, o))
                assert n == frames, (name, n)
                times.append(t)
        results[name] = {
            "without_s": round(statistics.median(without), 4),
            "with_s": round(statistics.median(with_), 4),
            "ratio": round(statistics.median(with_) / statistics.median(without), 3),
        }
    return results


def peak_rss_mb(path: Path) -> float:
    """Peak RSS of a fresh interpreter that reads ``path`` through pvreplay.

    Read from ``VmHWM`` (per address space, reset by exec) rather than ``ru_maxrss``,
    which Linux carries over from the forking parent and so would report the
    benchmark's own peak.
    """
    here = str(Path(__file__).resolve().parent)
    code = (
        f"import sys; sys.path.insert(0, {here!r}); from bench_read import pvreplay_read; "
        f"from pathlib import Path; pvreplay_read(Path({str(path)!r})); "
        "print([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return int(out.strip().splitlines()[-1]) / 1024.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--rss-frames", type=int, nargs=2, default=(300, 3000))
    parser.add_argument("--checks", action="store_true", help="time the integrity checks instead")
    args = parser.parse_args()
    if args.checks:
        with tempfile.TemporaryDirectory(prefix="pvreplay-bench-") as tmp:
            checks = bench_checks(Path(tmp), args.frames, args.repeats)
        if args.json:
            print(json.dumps({"checks": checks}))
        else:
            for name, row in checks.items():
                times = f"without {row['without_s']:.3f} s  with {row['with_s']:.3f} s"
                print(f"{name:18s} {times}  ratio {row['ratio']:.3f}")
        return 0
    with tempfile.TemporaryDirectory(prefix="pvreplay-bench-") as tmp:
        root = Path(tmp)
        formats = bench_formats(root, args.frames, args.repeats)
        rss = {}
        for n in args.rss_frames:
            path = write_log(root / f"rss_{n}.mcap", "mcap", n)
            rss[str(n)] = round(peak_rss_mb(path), 1)
            path.unlink()
    result = {
        "formats": formats,
        "rss_mb": rss,
        "bench_self_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
    }
    if args.json:
        print(json.dumps(result))
    else:
        for fmt, row in formats.items():
            print(
                f"{fmt:10s} peer {row['peer_fps']:8.1f} fps  pvreplay {row['pvreplay_fps']:8.1f} fps  "
                f"ratio {row['ratio']:.2f}"
            )
        print(f"peak RSS: {rss}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
