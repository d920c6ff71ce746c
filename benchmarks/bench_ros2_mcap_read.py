"""Raw message iteration speed: pvreplay's ROS 2 / MCAP readers against their peers.

Writes a 300-frame 640x480 bgr8 ``sensor_msgs/msg/Image`` log as a rosbag2 sqlite3 bag,
a rosbag2 mcap bag and plain MCAP files (chunk compression none and zstd), then times
iterating every message (touching each payload's length) with the peer library
(``rosbags.rosbag2.Reader`` for bags, ``mcap.reader.make_reader(...).iter_messages()``
for MCAP) and with pvreplay, alternating, and prints the medians and the ratio
pvreplay/peer in messages per second (> 1 means pvreplay is faster).

Usage: ``python benchmarks/bench_ros2_mcap_read.py [--frames 300] [--runs 5] [--json]``
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from rosbags.rosbag2 import Reader, StoragePlugin
from rosbags.rosbag2 import Writer as BagWriter
from rosbags.typesys import Stores, get_typestore

from pvreplay.io.formats.mcapfile import McapFileReader
from pvreplay.io.formats.ros2bag import Ros2BagReader

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
IMAGE = "sensor_msgs/msg/Image"


def _frames(n: int) -> list[bytes]:
    rng = np.random.default_rng(0)
    base = np.tile(np.arange(640, dtype=np.uint8), (480, 1))
    types = TYPESTORE.types
    out = []
    for i in range(n):
        img = np.dstack([base, np.roll(base, i, axis=1), rng.integers(0, 255, (480, 640), dtype=np.uint8)])
        stamp = types["builtin_interfaces/msg/Time"](sec=i // 30, nanosec=(i % 30) * 33_333_333)
        header = types["std_msgs/msg/Header"](stamp=stamp, frame_id="camera")
        msg = types[IMAGE](
            header=header,
            height=480,
            width=640,
            encoding="bgr8",
            is_bigendian=0,
            step=1920,
            data=img.reshape(-1),
        )
        out.append(bytes(TYPESTORE.serialize_cdr(msg, IMAGE)))
    return out


def _write_bag(path: Path, frames: list[bytes], storage: StoragePlugin) -> None:
    with BagWriter(path, version=8, storage_plugin=storage) as w:
        conn = w.add_connection("/camera/color/image_raw", IMAGE, typestore=TYPESTORE)
        for i, data in enumerate(frames):
            w.write(conn, 1_000_000_000 + i * 33_333_333, data)


def _write_mcap(path: Path, frames: list[bytes], compression: CompressionType) -> None:
    msgdef, _ = TYPESTORE.generate_msgdef(IMAGE, ros_version=2)
    with path.open("wb") as f:
        w = Writer(f, compression=compression, chunk_size=4 << 20)
        w.start(profile="ros2", library="bench")
        schema = w.register_schema(IMAGE, "ros2msg", msgdef.encode())
        channel = w.register_channel("/camera/color/image_raw", "cdr", schema)
        for i, data in enumerate(frames):
            t = 1_000_000_000 + i * 33_333_333
            w.add_message(channel, log_time=t, data=data, publish_time=t)
        w.finish()


def _peer_bag(path: Path) -> int:
    total = 0
    with Reader(path) as reader:
        for _conn, _t, data in reader.messages():
            total += len(data)
    return total


def _ours(reader_cls: type) -> Callable[[Path], int]:
    def run(path: Path) -> int:
        total = 0
        with reader_cls(path) as reader:
            for msg in reader.messages():
                total += len(msg.data)
        return total

    return run


def _peer_mcap(path: Path) -> int:
    total = 0
    with path.open("rb") as f:
        for _s, _c, msg in make_reader(f).iter_messages():
            total += len(msg.data)
    return total


def _time(fn: Callable[[Path], int], path: Path) -> tuple[float, int]:
    t0 = time.perf_counter()
    n = fn(path)
    return time.perf_counter() - t0, n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    frames = _frames(args.frames)
    results: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        cases: list[tuple[str, Path, Callable[[Path], int], Callable[[Path], int]]] = []
        _write_bag(root / "sqlite", frames, StoragePlugin.SQLITE3)
        cases.append(("ros2 sqlite3", root / "sqlite", _peer_bag, _ours(Ros2BagReader)))
        _write_bag(root / "mcapbag", frames, StoragePlugin.MCAP)
        cases.append(("ros2 mcap", root / "mcapbag", _peer_bag, _ours(Ros2BagReader)))
        for name, comp in (("none", CompressionType.NONE), ("zstd", CompressionType.ZSTD)):
            _write_mcap(root / f"{name}.mcap", frames, comp)
            cases.append((f"mcap {name}", root / f"{name}.mcap", _peer_mcap, _ours(McapFileReader)))
        for label, path, peer, ours in cases:
            peer_t, ours_t = [], []
            for _ in range(args.runs):
                t, n_peer = _time(peer, path)
                peer_t.append(t)
                t, n_ours = _time(ours, path)
                ours_t.append(t)
                assert n_peer == n_ours, (label, n_peer, n_ours)
            peer_fps = args.frames / statistics.median(peer_t)
            ours_fps = args.frames / statistics.median(ours_t)
            results[label] = {
                "peer_fps": round(peer_fps, 1),
                "pvreplay_fps": round(ours_fps, 1),
                "ratio": round(ours_fps / peer_fps, 2),
            }
    if args.json:
        print(json.dumps({"frames": args.frames, "runs": args.runs, "formats": results}))
        return
    print(f"{args.frames} frames 640x480 bgr8, median of {args.runs} runs (messages/s)")
    for label, r in results.items():
        peer, ours = r["peer_fps"], r["pvreplay_fps"]
        print(f"  {label:13s} peer {peer:8.1f}  pvreplay {ours:8.1f}  ratio {r['ratio']:.2f}")


if __name__ == "__main__":
    main()
