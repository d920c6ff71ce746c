"""Decode speed of a 640x480 bgr8 ``sensor_msgs/Image``: pvreplay's fast path vs the peers.

Not a test. Prints microseconds per message (median of ``--runs`` runs of ``--n``
messages each) for, in the same process and on the same bytes:

* ``pvreplay`` — ``MessageDecoder.color`` (parse + BGR ndarray view + ColorImage record);
* ``pvreplay generic`` — the same through the rosbags type store (non-standard definitions);
* ``rosbags`` — ``Typestore.deserialize_cdr`` / ``deserialize_ros1`` (message object only);
* ``mcap_ros2`` / ``mcap_ros1`` — the MCAP support libraries' decoders;

and frames/s of a 300-frame 30 Hz color + depth + 50 Hz odometry stream (in memory, no
file I/O): rosbags deserialising every message vs pvreplay decoding and synchronising
it into ``Frame`` records (``ratio`` > 1: pvreplay is faster).

Usage: ``.venv/bin/python benchmarks/bench_messages.py [--n 2000] [--runs 5] [--json]``
"""

from __future__ import annotations

import argparse
import json
import statistics
import struct
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from mcap.records import Schema
from rosbags.typesys import Stores, get_typestore

from pvreplay.io.messages.decoder import MessageDecoder
from pvreplay.io.stream.sync import synchronise
from pvreplay.records import RawMessage, TopicInfo

IMAGE = "sensor_msgs/msg/Image"
ODOM = "nav_msgs/msg/Odometry"


def _message(store, ros1: bool) -> bytes:
    t = store.types
    stamp = t["builtin_interfaces/msg/Time"](sec=1700000000, nanosec=5)
    header = (
        t["std_msgs/msg/Header"](seq=1, stamp=stamp, frame_id="camera_color_optical_frame")
        if ros1
        else t["std_msgs/msg/Header"](stamp=stamp, frame_id="camera_color_optical_frame")
    )
    pixels = np.random.default_rng(0).integers(0, 256, size=480 * 640 * 3, dtype=np.uint8)
    msg = t[IMAGE](
        header=header, height=480, width=640, encoding="bgr8", is_bigendian=0, step=1920, data=pixels
    )
    return bytes(store.serialize_ros1(msg, IMAGE) if ros1 else store.serialize_cdr(msg, IMAGE))


def _patched(template: bytes, t_ns: int) -> bytes:
    """The template message with its header stamp replaced (CDR little-endian)."""
    buf = bytearray(template)
    struct.pack_into("<iI", buf, 4, t_ns // 1_000_000_000, t_ns % 1_000_000_000)
    return bytes(buf)


def _stream(n_frames: int) -> list[RawMessage]:
    """30 Hz 640x480 bgr8 + 16UC1 and 50 Hz odometry, CDR, in log-time order."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    t = store.types
    color = _message(store, ros1=False)
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="d")
    depth = t[IMAGE](
        header=header,
        height=480,
        width=640,
        encoding="16UC1",
        is_bigendian=0,
        step=1280,
        data=np.zeros(480 * 1280, dtype=np.uint8),
    )
    odom = t[ODOM](
        header=header,
        child_frame_id="base",
        pose=t["geometry_msgs/msg/PoseWithCovariance"](
            pose=t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=3.0),
                orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            covariance=np.zeros(36),
        ),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](
            twist=t["geometry_msgs/msg/Twist"](
                linear=t["geometry_msgs/msg/Vector3"](x=0.5, y=0.0, z=0.0),
                angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.1),
            ),
            covariance=np.zeros(36),
        ),
    )
    d_bytes = bytes(store.serialize_cdr(depth, IMAGE))
    o_bytes = bytes(store.serialize_cdr(odom, ODOM))
    base = 1_700_000_000 * 1_000_000_000
    msgs = []
    for k in range(n_frames):
        stamp = base + k * 33_333_333
        msgs.append(RawMessage("/color", IMAGE, "cdr", stamp + 1000, _patched(color, stamp)))
        msgs.append(RawMessage("/depth", IMAGE, "cdr", stamp + 2000, _patched(d_bytes, stamp + 1_000_000)))
    for k in range(n_frames * 50 // 30):
        stamp = base + k * 20_000_000
        msgs.append(RawMessage("/odom", ODOM, "cdr", stamp, _patched(o_bytes, stamp)))
    return sorted(msgs, key=lambda m: m.log_time_ns)


def _peer_decode_all(store: Any, msgs: list[RawMessage]) -> None:
    for m in msgs:
        store.deserialize_cdr(m.data, m.msgtype)


def _pvreplay_sync_all(msgs: list[RawMessage]) -> None:
    topics = [TopicInfo(n, IMAGE, "cdr", 0) for n in ("/color", "/depth")] + [
        TopicInfo("/odom", ODOM, "cdr", 0)
    ]
    for _ in synchronise(iter(msgs), MessageDecoder(topics), color="/color", depth="/depth", odom="/odom"):
        pass


def _time_us(n: int, runs: int, fn: Callable[..., object], *fargs: object) -> float:
    results = []
    for _ in range(runs):
        start = time.perf_counter()
        for _ in range(n):
            fn(*fargs)
        results.append((time.perf_counter() - start) / n * 1e6)
    return statistics.median(results)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=2000)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    from mcap_ros1.decoder import DecoderFactory as Ros1Factory
    from mcap_ros2.decoder import DecoderFactory as Ros2Factory

    out: dict[str, dict[str, float]] = {}
    for ser in ("cdr", "ros1"):
        ros1 = ser == "ros1"
        store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        data = _message(store, ros1)
        text, md5 = store.generate_msgdef(IMAGE, ros_version=1 if ros1 else 2)
        topic = TopicInfo("/cam", IMAGE, ser, 1, text, "msg", md5 if ros1 else None)
        raw = RawMessage("/cam", IMAGE, ser, 1, data)
        fast = MessageDecoder([topic])
        generic = MessageDecoder([topic])
        generic._fast[("/cam", IMAGE, ser)] = False
        assert np.array_equal(fast.color(raw).image, generic.color(raw).image)
        schema = Schema(1, text.encode(), "ros1msg" if ros1 else "ros2msg", "sensor_msgs/Image")
        factory = Ros1Factory() if ros1 else Ros2Factory()
        peer_mcap = factory.decoder_for(ser, schema)
        assert peer_mcap is not None
        deser = store.deserialize_ros1 if ros1 else store.deserialize_cdr
        row = {
            "pvreplay_us": _time_us(args.n, args.runs, fast.color, raw),
            "pvreplay_generic_us": _time_us(args.n, args.runs, generic.color, raw),
            "rosbags_us": _time_us(args.n, args.runs, deser, data, IMAGE),
            f"mcap_{'ros1' if ros1 else 'ros2'}_us": _time_us(args.n, args.runs, peer_mcap, data),
        }
        peers = [v for k, v in row.items() if not k.startswith("pvreplay")]
        row["speedup_vs_fastest_peer"] = min(peers) / row["pvreplay_us"]
        out[ser] = row
    msgs = _stream(300)
    store = get_typestore(Stores.ROS2_HUMBLE)
    peer_s = _time_us(1, args.runs, _peer_decode_all, store, msgs) / 1e6
    ours_s = _time_us(1, args.runs, _pvreplay_sync_all, msgs) / 1e6
    out["sync_300_frames_cdr"] = {
        "rosbags_deserialize_fps": 300 / peer_s,
        "pvreplay_decode_sync_fps": 300 / ours_s,
        "ratio": peer_s / ours_s,
    }
    if args.json:
        print(json.dumps(out))
        return
    for ser, row in out.items():
        cells = ", ".join(f"{k} {v:.2f}" for k, v in row.items())
        print(f"{ser}: {cells}")


if __name__ == "__main__":
    main()
