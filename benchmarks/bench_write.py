"""Write speed of pvreplay's log writers next to the bare peer libraries, per format.

Each run writes the same 300-frame flight (640x480 bgr8 colour + 16UC1 depth at 30 Hz,
50 Hz odometry) once through ``pvreplay.io.write.logs.open_writer`` and once the way a user
would with the peers alone: rosbags type-store objects, the generic serializer
(``serialize_ros1`` / ``serialize_cdr``) and the same container writer with the same chunk
compression. The two alternate, in tmpfs by default (``--dir``) so disk write-back does not
swamp the CPU cost; medians of ``--repeats`` runs, frames/s and the ratio pvreplay/peer
(above 1 = faster). Also the per-message serialization time of a colour image: the
hand-built wire layout vs the generic serializer.

    python benchmarks/bench_write.py --json
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

FORMATS = ("ros1", "ros2", "ros2-mcap", "mcap")
SUFFIX = {"ros1": ".bag", "ros2": "", "ros2-mcap": "", "mcap": ".mcap"}
COLOR = "/camera/color/image_raw"
DEPTH = "/camera/aligned_depth_to_color/image_raw"
ODOM = "/dji_sdk/odometry"
T0 = 1_700_000_000_000_000_000
FRAME_NS, ODOM_NS = 33_333_333, 20_000_000


def make_scene(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A rendered-looking frame: textured ground, two bright panel rows, a depth step."""
    rng = np.random.default_rng(seed)
    color = np.clip(rng.normal(90, 12, (480, 640, 3)), 0, 255).astype(np.uint8)
    depth = np.full((480, 640), 3000, np.uint16)
    for x0 in (150, 400):
        color[:, x0 : x0 + 120] = (235, 240, 245)
        depth[:, x0 : x0 + 120] = 2000
    depth += rng.integers(0, 8, depth.shape, dtype=np.uint16)
    return color, depth


def events(frames: int) -> list[tuple[int, str]]:
    ev = [(T0 + i * FRAME_NS, "frame") for i in range(frames)]
    ev += [(t, "odom") for t in range(T0, T0 + frames * FRAME_NS, ODOM_NS)]
    return sorted(ev)


def write_pvreplay(
    path: Path, fmt: str, frames: int, color: np.ndarray, depth: np.ndarray, compress: bool = True
) -> None:
    from pvreplay.io.write.logs import open_writer

    with open_writer(path, fmt, compress_chunks=compress) as w:
        for t, kind in events(frames):
            if kind == "frame":
                w.add_color(COLOR, t, color)
                w.add_depth(DEPTH, t, depth)
            else:
                s = (t - T0) / 1e9
                w.add_odometry(
                    ODOM, t, position=(s, 0, 3), yaw=0.01 * s, linear=(1, 0, 0), angular=(0, 0, 0.01)
                )


class PeerMessages:
    """The same messages built and serialized with rosbags' generic machinery."""

    def __init__(self, ros_version: int) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.store = get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores.ROS2_HUMBLE)
        self.ros1 = ros_version == 1
        self.ser: Callable[[Any, str], Any] = (
            self.store.serialize_ros1 if self.ros1 else self.store.serialize_cdr
        )
        self.seq: dict[str, int] = {}

    def _header(self, topic: str, t: int, frame_id: str) -> Any:
        types = self.store.types
        stamp = types["builtin_interfaces/msg/Time"](*divmod(t, 1_000_000_000))
        seq = self.seq.get(topic, 0)
        self.seq[topic] = seq + 1
        if self.ros1:
            return types["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id=frame_id)
        return types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def image(self, topic: str, t: int, arr: np.ndarray, encoding: str) -> bytes:
        h, w = arr.shape[:2]
        step = arr.strides[0]
        msg = self.store.types["sensor_msgs/msg/Image"](
            self._header(topic, t, "camera_color_optical_frame"),
            h,
            w,
            encoding,
            0,
            step,
            arr.reshape(-1).view(np.uint8),
        )
        return self.ser(msg, "sensor_msgs/msg/Image")

    def odom(self, topic: str, t: int, s: float) -> bytes:
        ty = self.store.types
        vec, quat = ty["geometry_msgs/msg/Vector3"], ty["geometry_msgs/msg/Quaternion"]
        yaw = 0.01 * s
        pose = ty["geometry_msgs/msg/Pose"](
            ty["geometry_msgs/msg/Point"](s, 0.0, 3.0), quat(0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2))
        )
        twist = ty["geometry_msgs/msg/Twist"](vec(1.0, 0.0, 0.0), vec(0.0, 0.0, 0.01))
        msg = ty["nav_msgs/msg/Odometry"](
            self._header(topic, t, "world"),
            "base_link",
            ty["geometry_msgs/msg/PoseWithCovariance"](pose, np.zeros(36)),
            ty["geometry_msgs/msg/TwistWithCovariance"](twist, np.zeros(36)),
        )
        return self.ser(msg, "nav_msgs/msg/Odometry")


def write_peer(
    path: Path, fmt: str, frames: int, color: np.ndarray, depth: np.ndarray, compress: bool = True
) -> None:
    msgs = PeerMessages(1 if fmt == "ros1" else 2)
    types = {COLOR: "sensor_msgs/msg/Image", DEPTH: "sensor_msgs/msg/Image", ODOM: "nav_msgs/msg/Odometry"}
    if fmt == "ros1":
        from rosbags.rosbag1 import Writer as Ros1Writer

        w1 = Ros1Writer(path)
        if compress:
            w1.set_compression(Ros1Writer.CompressionFormat.LZ4)
        w1.open()
        conns = {tp: w1.add_connection(tp, ty, typestore=msgs.store) for tp, ty in types.items()}
        put: Callable[[str, int, Any], None] = lambda tp, t, d: w1.write(conns[tp], t, d)  # noqa: E731
        finish: Callable[[], None] = w1.close
    elif fmt in ("ros2", "ros2-mcap"):
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Ros2Writer
        from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

        plugin = StoragePlugin.MCAP if fmt == "ros2-mcap" else StoragePlugin.SQLITE3
        w2 = Ros2Writer(path, version=Ros2Writer.VERSION_LATEST, storage_plugin=plugin)
        if fmt == "ros2-mcap" and compress:
            w2.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        w2.open()
        conns = {tp: w2.add_connection(tp, ty, typestore=msgs.store) for tp, ty in types.items()}
        put = lambda tp, t, d: w2.write(conns[tp], t, d)  # noqa: E731
        finish = w2.close
    else:
        from mcap.writer import CompressionType
        from mcap.writer import Writer as McapWriter

        stream = path.open("wb")
        w3 = McapWriter(stream, compression=CompressionType.ZSTD if compress else CompressionType.NONE)
        w3.start(profile="ros2", library="bench")
        ids = {}
        for tp, ty in types.items():
            schema = w3.register_schema(
                ty, "ros2msg", msgs.store.generate_msgdef(ty, ros_version=2)[0].encode()
            )
            ids[tp] = w3.register_channel(tp, "cdr", schema)
        put = lambda tp, t, d: w3.add_message(ids[tp], log_time=t, data=d, publish_time=t)  # noqa: E731

        def finish() -> None:
            w3.finish()
            stream.close()

    for t, kind in events(frames):
        if kind == "frame":
            put(COLOR, t, msgs.image(COLOR, t, color, "bgr8"))
            put(DEPTH, t, msgs.image(DEPTH, t, depth, "16UC1"))
        else:
            put(ODOM, t, msgs.odom(ODOM, t, (t - T0) / 1e9))
    finish()


def remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()


def time_once(fn: Callable[..., None], path: Path, *args: Any) -> float:
    remove(path)
    t0 = time.perf_counter()
    fn(path, *args)
    dt = time.perf_counter() - t0
    remove(path)
    return dt


def serializer_times(color: np.ndarray, reps: int = 50) -> dict[str, float]:
    """Median ms per colour Image: hand-built layout vs rosbags' generic CDR serializer."""
    from pvreplay.io.write.backends import image_buffer

    peer = PeerMessages(2)
    fast, generic = [], []
    h, w = color.shape[:2]
    for i in range(reps):
        t0 = time.perf_counter()
        buf, off = image_buffer(2, i, T0, "camera_color_optical_frame", h, w, "bgr8", 3 * w)
        np.frombuffer(buf, np.uint8, h * w * 3, off).reshape(h, w, 3)[...] = color
        fast.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        peer.image(COLOR, T0, color, "bgr8")
        generic.append(time.perf_counter() - t0)
    return {"fast_ms": statistics.median(fast) * 1e3, "generic_ms": statistics.median(generic) * 1e3}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--uncompressed", action="store_true", help="no chunk compression on either side")
    default_dir = "/dev/shm" if Path("/dev/shm").is_dir() else None
    parser.add_argument(
        "--dir",
        default=default_dir,
        help="where to write (default: tmpfs, so disk write-back noise stays out)",
    )
    parser.add_argument("--formats", nargs="*", default=list(FORMATS), choices=FORMATS)
    args = parser.parse_args()

    color, depth = make_scene()
    result: dict[str, Any] = {"frames": args.frames, "compressed": not args.uncompressed, "formats": {}}
    compress = not args.uncompressed
    with tempfile.TemporaryDirectory(prefix="pvreplay-bench-write-", dir=args.dir) as tmp:
        for fmt in args.formats:
            path = Path(tmp) / f"log{SUFFIX[fmt]}"
            ours, peer = [], []
            for _ in range(args.repeats):
                ours.append(time_once(write_pvreplay, path, fmt, args.frames, color, depth, compress))
                peer.append(time_once(write_peer, path, fmt, args.frames, color, depth, compress))
            ours_fps = args.frames / statistics.median(ours)
            peer_fps = args.frames / statistics.median(peer)
            result["formats"][fmt] = {
                "pvreplay_fps": round(ours_fps, 1),
                "peer_fps": round(peer_fps, 1),
                "ratio": round(ours_fps / peer_fps, 3),
            }
            if not args.json:
                row = result["formats"][fmt]
                ours_txt, peer_txt = f"{ours_fps:7.1f}", f"{peer_fps:7.1f}"
                print(f"{fmt:10s} pvreplay {ours_txt} frames/s  peer {peer_txt}  ratio {row['ratio']:.2f}")
    result["image_serialize"] = {k: round(v, 3) for k, v in serializer_times(color).items()}
    if args.json:
        json.dump(result, sys.stdout)
        print()
    else:
        s = result["image_serialize"]
        fast, generic = f"{s['fast_ms']:.3f}", f"{s['generic_ms']:.3f}"
        print(f"640x480 bgr8 Image serialize: hand-built {fast} ms, generic {generic} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
