"""Log writers: every format is read back with the peer libraries users' tools rely on.

ROS 1 and ROS 2 bags are read with ``rosbags.highlevel.AnyReader`` without a default type
store (so the definitions must be in the log; Humble's sqlite3 layout has no place rosbags
reads them from, so those bags get the Humble store), plain MCAP with ``mcap`` + ``mcap_ros2``.
Pixel decoding, the compressedDepth header and the inverse-depth formula are
re-implemented here from the ROS definitions, not taken from the writer.
"""

from __future__ import annotations

import sqlite3
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from pvreplay.errors import InputError
from pvreplay.io.write.backends import compressed_image_bytes, image_buffer
from pvreplay.io.write.logs import FORMATS, open_writer

T0 = 1_700_000_000_123_456_789
DT = 33_333_333
H, W = 45, 61  # odd sizes: row steps and CDR alignment are not multiples of 4
EXT = {"ros1": "bag", "ros2": "", "ros2-mcap": "", "mcap": "mcap"}
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@dataclass
class Rec:
    topic: str
    msgtype: str
    log_time: int
    msg: Any
    raw: bytes


def out_path(tmp_path: Path, fmt: str, name: str = "log") -> Path:
    return tmp_path / (f"{name}.{EXT[fmt]}" if EXT[fmt] else name)


def read_back(path: Path, fmt: str) -> list[Rec]:
    """Every message of the log, decoded by the peer library from the log's own definitions."""
    if fmt == "mcap":
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        with path.open("rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            header = reader.get_header()
            assert header.profile == "ros2"
            out = []
            for schema, channel, message, decoded in reader.iter_decoded_messages():
                assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
                out.append(Rec(channel.topic, schema.name, message.log_time, decoded, bytes(message.data)))
            return out
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    # rosbags reads definitions from sqlite3 bags of schema 4 (Jazzy) only: a Humble (v5)
    # sqlite3 bag is read as Humble users read theirs, with the Humble type store
    # (plus the definitions the bag carries in its extra table, as a user registers them)
    humble_db3 = fmt == "ros2" and "version: 5" in (path / "metadata.yaml").read_text()
    store = get_typestore(Stores.ROS2_HUMBLE) if humble_db3 else None
    if store is not None:
        from rosbags.typesys import get_types_from_msg

        con = sqlite3.connect(next(path.glob("*.db3")))
        for name, text in con.execute(
            "SELECT topic_type, encoded_message_definition FROM message_definitions"
        ):
            store.register(get_types_from_msg(text, name))
        con.close()
    with AnyReader([path], default_typestore=store) as reader:
        return [
            Rec(c.topic, c.msgtype, t, reader.deserialize(raw, c.msgtype), bytes(raw))
            for c, t, raw in reader.messages()
        ]


def stamp_ns(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def raw_pixels(msg: Any) -> np.ndarray:
    """sensor_msgs/Image -> ndarray, from its height/width/step/encoding fields."""
    dtype, channels = {
        "bgr8": ("u1", 3),
        "rgb8": ("u1", 3),
        "bgra8": ("u1", 4),
        "rgba8": ("u1", 4),
        "mono8": ("u1", 1),
        "16UC1": ("<u2", 1),
        "mono16": ("<u2", 1),
        "32FC1": ("<f4", 1),
    }[msg.encoding]
    assert msg.is_bigendian == 0
    data = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.step)
    row = msg.width * channels * np.dtype(dtype).itemsize
    pix = np.ascontiguousarray(data[:, :row]).view(dtype).reshape(msg.height, msg.width, channels)
    return pix[:, :, 0] if channels == 1 else pix


def scene(rng: np.random.Generator) -> np.ndarray:
    """A smooth BGR image (so JPEG error is small) with some texture."""
    yy, xx = np.mgrid[0:H, 0:W]
    img = np.stack([xx * 4, yy * 5, (xx + yy) * 2], axis=2).astype(np.float64)
    img += rng.normal(0, 2, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def by_topic(recs: list[Rec], topic: str) -> list[Rec]:
    return [r for r in recs if r.topic == topic]


# -- raw and compressed images, every format ------------------------------------------------


@pytest.mark.parametrize("fmt", FORMATS)
def test_color_and_depth_round_trip(tmp_path: Path, fmt: str) -> None:
    rng = np.random.default_rng(7)
    frames = [scene(rng) for _ in range(3)]
    depth_mm = [rng.integers(0, 9000, (H, W), dtype=np.uint16) for _ in range(3)]
    depth_mm[0][0, :5] = 0  # no measurement
    path = out_path(tmp_path, fmt)
    encodings = ("bgr8", "rgb8", "bgra8", "rgba8", "mono8")
    with open_writer(path, fmt) as w:
        for i, (img, dmm) in enumerate(zip(frames, depth_mm, strict=True)):
            t = T0 + i * DT
            for enc in encodings:
                w.add_color(f"/color/{enc}", t, img, encoding=enc, frame_id=f"cam{i}")
            w.add_color("/color/jpeg", t, img, compressed="jpeg")
            w.add_color("/color/png", t, img, compressed="png")
            w.add_color("/color/mono_png", t, img, encoding="mono8", compressed="png")
            w.add_depth("/depth/16", t, dmm)
            w.add_depth("/depth/mono16", t, dmm, encoding="mono16")
            w.add_depth("/depth/32", t, dmm.astype(np.float32) / 1000.0, encoding="32FC1")
            w.add_depth("/depth/png", t, dmm, compressed=True)
        assert w.counts["/color/bgr8"] == 3
    recs = read_back(path, fmt)
    assert len(recs) == 3 * 12

    expected = {
        "bgr8": lambda im: im,
        "rgb8": lambda im: cv2.cvtColor(im, cv2.COLOR_BGR2RGB),
        "bgra8": lambda im: cv2.cvtColor(im, cv2.COLOR_BGR2BGRA),
        "rgba8": lambda im: cv2.cvtColor(im, cv2.COLOR_BGR2RGBA),
        "mono8": lambda im: cv2.cvtColor(im, cv2.COLOR_BGR2GRAY),
    }
    for enc, convert in expected.items():
        got = by_topic(recs, f"/color/{enc}")
        assert [r.msgtype for r in got] == ["sensor_msgs/msg/Image"] * 3
        for i, r in enumerate(got):
            assert r.msg.encoding == enc and r.msg.header.frame_id == f"cam{i}"
            assert r.log_time == stamp_ns(r.msg) == T0 + i * DT
            assert (r.msg.height, r.msg.width) == (H, W)
            np.testing.assert_array_equal(raw_pixels(r.msg), convert(frames[i]))

    for topic, tol in (("/color/jpeg", 4.0), ("/color/png", 0.0)):
        got = by_topic(recs, topic)
        assert [r.msgtype for r in got] == ["sensor_msgs/msg/CompressedImage"] * 3
        codec = topic.rsplit("/", 1)[1]
        for i, r in enumerate(got):
            assert r.msg.format == f"bgr8; {codec} compressed bgr8"
            assert r.log_time == stamp_ns(r.msg) == T0 + i * DT
            dec = cv2.imdecode(np.frombuffer(bytes(r.msg.data), np.uint8), cv2.IMREAD_COLOR)
            err = np.abs(dec.astype(float) - frames[i]).mean()
            assert err <= tol, (topic, err)
    for i, r in enumerate(by_topic(recs, "/color/mono_png")):
        assert r.msg.format == "mono8; png compressed mono8"
        dec = cv2.imdecode(np.frombuffer(bytes(r.msg.data), np.uint8), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(dec, cv2.cvtColor(frames[i], cv2.COLOR_BGR2GRAY))

    for topic in ("/depth/16", "/depth/mono16"):
        for i, r in enumerate(by_topic(recs, topic)):
            assert r.msg.step == 2 * W
            np.testing.assert_array_equal(raw_pixels(r.msg), depth_mm[i])
    for i, r in enumerate(by_topic(recs, "/depth/32")):
        assert r.msg.encoding == "32FC1" and r.msg.step == 4 * W
        np.testing.assert_array_equal(raw_pixels(r.msg), depth_mm[i].astype(np.float32) / np.float32(1000))
    for i, r in enumerate(by_topic(recs, "/depth/png")):
        assert r.msg.format == "16UC1; compressedDepth png"
        data = bytes(r.msg.data)
        assert struct.unpack("<iff", data[:12]) == (0, 0.0, 0.0)  # format 0, no quantisation
        assert data[12:20] == PNG_SIGNATURE
        dec = cv2.imdecode(np.frombuffer(data[12:], np.uint8), cv2.IMREAD_UNCHANGED)
        assert dec.dtype == np.uint16
        np.testing.assert_array_equal(dec, depth_mm[i])


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_compressed_32fc1_depth_is_quantised_inverse_depth(tmp_path: Path, fmt: str) -> None:
    rng = np.random.default_rng(3)
    metres = rng.uniform(0.3, 9.5, (H, W)).astype(np.float32)
    metres[0, 0], metres[0, 1], metres[0, 2], metres[0, 3] = np.nan, 0.0, 12.0, np.inf
    path = out_path(tmp_path, fmt)
    with open_writer(path, fmt) as w:
        w.add_depth("/depth", T0, metres, encoding="32FC1", compressed=True)
    (rec,) = read_back(path, fmt)
    assert rec.msg.format == "32FC1; compressedDepth png"
    data = bytes(rec.msg.data)
    _, quant_a, quant_b = struct.unpack("<iff", data[:12])
    # compressed_depth_image_transport defaults: depth_quantization 100, depth_max 10 m
    assert quant_a == pytest.approx(100.0 * 101.0)
    assert quant_b == pytest.approx(1.0 - 100.0 * 101.0 / 10.0)
    q = cv2.imdecode(np.frombuffer(data[12:], np.uint8), cv2.IMREAD_UNCHANGED).astype(np.float64)
    invalid = np.zeros((H, W), bool)
    invalid[0, :4] = True
    assert (q[invalid] == 0).all() and (q[~invalid] > 0).all()
    z = quant_a / (q[~invalid] - quant_b)  # the plugin's decoder
    zt = metres[~invalid].astype(np.float64)
    # truncation to an integer step: relative error below one quantisation step z^2 / A
    assert np.all(z >= zt - 1e-4) and np.all(z - zt <= zt**2 / quant_a * 1.01 + 1e-4)


# -- the other message kinds ---------------------------------------------------------------


@pytest.mark.parametrize("fmt", FORMATS)
def test_state_messages_round_trip(tmp_path: Path, fmt: str) -> None:
    path = out_path(tmp_path, fmt)
    n_odom = 5
    with open_writer(path, fmt) as w:
        for i in range(n_odom):
            w.add_odometry(
                "/dji_sdk/odometry",
                T0 + i * 20_000_000,
                position=(1.0 + i, 2.0, 3.0),
                yaw=0.1 * i - 0.2,
                linear=(0.5, -0.25, 0.125),
                angular=(0.0, 0.0, 0.3),
            )
        w.add_twist("/cmd", T0, (0.4, 0.1, -0.2), (0.0, 0.0, 0.05))
        w.add_twist("/cmd_plain", T0 + 1, (0.4, 0.1, -0.2), (0.0, 0.0, 0.05), stamped=False)
        w.add_camera_info("/info", T0, width=640, height=480, fx=605.2, fy=604.9, cx=316.9, cy=243.2)
        w.add_pose("/truth/pose", T0, (1.0, 2.0, 3.0), (0.0, 0.0, 0.6, 0.8))
        w.add_float_array("/truth/state", T0, [1.5, -2.0, 3.25], ["x", "y", "psi"])
    recs = read_back(path, fmt)
    types = {r.topic: r.msgtype for r in recs}
    assert types == {
        "/dji_sdk/odometry": "nav_msgs/msg/Odometry",
        "/cmd": "geometry_msgs/msg/TwistStamped",
        "/cmd_plain": "geometry_msgs/msg/Twist",
        "/info": "sensor_msgs/msg/CameraInfo",
        "/truth/pose": "geometry_msgs/msg/PoseStamped",
        "/truth/state": "std_msgs/msg/Float64MultiArray",
    }
    odom = by_topic(recs, "/dji_sdk/odometry")
    assert len(odom) == n_odom
    for i, r in enumerate(odom):
        m = r.msg
        assert r.log_time == stamp_ns(m) == T0 + i * 20_000_000
        assert (m.header.frame_id, m.child_frame_id) == ("world", "base_link")
        p, q = m.pose.pose.position, m.pose.pose.orientation
        assert (p.x, p.y, p.z) == (1.0 + i, 2.0, 3.0)
        yaw = np.arctan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2))
        assert yaw == pytest.approx(0.1 * i - 0.2, abs=1e-12)
        assert np.hypot(np.hypot(q.x, q.y), np.hypot(q.z, q.w)) == pytest.approx(1.0)
        lin, ang = m.twist.twist.linear, m.twist.twist.angular
        assert (lin.x, lin.y, lin.z, ang.x, ang.y, ang.z) == (0.5, -0.25, 0.125, 0.0, 0.0, 0.3)
    (cmd,) = by_topic(recs, "/cmd")
    assert stamp_ns(cmd.msg) == T0 and cmd.msg.header.frame_id == "base_link"
    assert (cmd.msg.twist.linear.x, cmd.msg.twist.linear.z, cmd.msg.twist.angular.z) == (0.4, -0.2, 0.05)
    (plain,) = by_topic(recs, "/cmd_plain")
    assert plain.log_time == T0 + 1 and plain.msg.linear.y == 0.1
    (info,) = by_topic(recs, "/info")
    k = list(getattr(info.msg, "k", None) if fmt != "ros1" else info.msg.K)
    assert k == [605.2, 0.0, 316.9, 0.0, 604.9, 243.2, 0.0, 0.0, 1.0]
    assert (info.msg.width, info.msg.height, info.msg.distortion_model) == (640, 480, "plumb_bob")
    (pose,) = by_topic(recs, "/truth/pose")
    assert (pose.msg.pose.orientation.z, pose.msg.pose.orientation.w) == (0.6, 0.8)
    (state,) = by_topic(recs, "/truth/state")
    assert [d.label for d in state.msg.layout.dim] == ["x", "y", "psi"]
    assert list(state.msg.data) == [1.5, -2.0, 3.25]


CUSTOM = """std_msgs/Header header
float64[] values
string[] names
int32 count
my_pkg/Part part
"""
PART = "uint8 kind\nfloat32[3] xyz\n"


@pytest.mark.parametrize("fmt", FORMATS)
def test_add_message_with_a_custom_type(tmp_path: Path, fmt: str) -> None:
    path = out_path(tmp_path, fmt)
    with open_writer(path, fmt) as w:
        w.register_msg("my_pkg/msg/Part", PART)
        w.register_msg("my_pkg/msg/Truth", CUSTOM)
        header = {"stamp": T0, "frame_id": "sim"}
        w.add_message(
            "/truth/custom",
            "my_pkg/msg/Truth",
            T0,
            {"header": header, "values": [1.0, 2.5], "names": ["a", "bc"], "count": 7, "part": {"kind": 3}},
        )
        part_cls = w.msgclass("my_pkg/Part")
        w.add_message(
            "/truth/part", "my_pkg/Part", T0 + 5, part_cls(kind=1, xyz=np.array([1, 2, 3], np.float32))
        )
        w.add_message("/note", "std_msgs/msg/String", T0 + 9, {"data": "hello"})
    recs = read_back(path, fmt)
    assert [(r.topic, r.msgtype, r.log_time) for r in recs] == [
        ("/truth/custom", "my_pkg/msg/Truth", T0),
        ("/truth/part", "my_pkg/msg/Part", T0 + 5),
        ("/note", "std_msgs/msg/String", T0 + 9),
    ]
    m = recs[0].msg
    assert stamp_ns(m) == T0 and m.header.frame_id == "sim"
    assert list(m.values) == [1.0, 2.5] and list(m.names) == ["a", "bc"] and m.count == 7
    assert m.part.kind == 3 and list(m.part.xyz) == [0.0, 0.0, 0.0]
    assert recs[1].msg.kind == 1 and list(recs[1].msg.xyz) == [1.0, 2.0, 3.0]
    assert recs[2].msg.data == "hello"


def test_add_message_rejects_unknown_types_fields_and_topic_type_clashes(tmp_path: Path) -> None:
    with open_writer(tmp_path / "x.mcap", "mcap") as w:
        with pytest.raises(InputError, match="unknown message type"):
            w.add_message("/a", "nope_msgs/msg/Thing", T0, {})
        with pytest.raises(InputError, match="no field"):
            w.add_message("/a", "std_msgs/msg/String", T0, {"data": "x", "colour": 1})
        w.add_message("/a", "std_msgs/msg/String", T0, {"data": "x"})
        with pytest.raises(InputError, match="already carries"):
            w.add_twist("/a", T0, (0, 0, 0), (0, 0, 0))
        with pytest.raises(InputError, match="colour encoding"):
            w.add_color("/c", T0, np.zeros((2, 2, 3), np.uint8), encoding="yuv422")
        with pytest.raises(InputError, match="cannot register"):
            w.register_msg("my_pkg/msg/Bad", "float64[ x\n")
        with pytest.raises(ValueError, match="integer nanoseconds"):
            w.add_color("/c", 1.5, np.zeros((2, 2, 3), np.uint8))  # type: ignore[arg-type]
    assert [r.topic for r in read_back(tmp_path / "x.mcap", "mcap")] == ["/a"]


# -- wire bytes: the hand-built image layouts equal the generic serializer ---------------------


@pytest.mark.parametrize("ros_version", [1, 2])
@pytest.mark.parametrize("frame_id", ["", "a", "ab", "abc", "abcd", "camera_color_optical_frame"])
def test_image_bytes_match_the_generic_serializer(ros_version: int, frame_id: str) -> None:
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores.ROS2_HUMBLE)
    serialize = store.serialize_ros1 if ros_version == 1 else store.serialize_cdr
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    Image = store.types["sensor_msgs/msg/Image"]
    Compressed = store.types["sensor_msgs/msg/CompressedImage"]
    rng = np.random.default_rng(len(frame_id))
    t = T0 + 17
    sec, nsec = divmod(t, 1_000_000_000)
    header = Header(seq=5, stamp=Time(sec, nsec), frame_id=frame_id) if ros_version == 1 else None
    if header is None:
        header = Header(stamp=Time(sec, nsec), frame_id=frame_id)
    for encoding, step in (("bgr8", 3 * W), ("mono8", W), ("16UC1", 2 * W), ("rgba8", 4 * W)):
        pixels = rng.integers(0, 256, H * step, dtype=np.uint8)
        buf, offset = image_buffer(ros_version, 5, t, frame_id, H, W, encoding, step)
        buf[offset:] = pixels.tobytes()
        generic = serialize(Image(header, H, W, encoding, 0, step, pixels), "sensor_msgs/msg/Image")
        assert bytes(buf) == bytes(generic), encoding
    for payload in (b"", b"x", b"\x89PNG" + bytes(range(37))):
        for fmt in ("jpeg", "bgr8; png compressed bgr8"):
            fast = compressed_image_bytes(ros_version, 5, t, frame_id, fmt, payload)
            msg = Compressed(header, fmt, np.frombuffer(payload, np.uint8))
            assert fast == bytes(serialize(msg, "sensor_msgs/msg/CompressedImage"))


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_stored_message_is_canonical(tmp_path: Path, fmt: str) -> None:
    """Deserialize + generic re-serialize gives back the stored bytes, for all kinds written."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if fmt == "ros1" else Stores.ROS2_HUMBLE)
    path = out_path(tmp_path, fmt)
    rng = np.random.default_rng(1)
    with open_writer(path, fmt) as w:
        for i in range(2):
            t = T0 + i * DT
            w.add_color("/c", t, scene(rng), frame_id="abc"[: i + 1])
            w.add_color("/cz", t, scene(rng), compressed="jpeg")
            w.add_depth("/d", t, rng.integers(0, 5000, (H, W), dtype=np.uint16))
            w.add_depth("/dz", t, rng.uniform(0.5, 4, (H, W)), encoding="32FC1", compressed=True)
            w.add_odometry("/o", t, position=(0, 0, 1), yaw=0.5, linear=(1, 0, 0), angular=(0, 0, 0))
    for r in read_back(path, fmt):
        if fmt == "ros1":
            again = store.serialize_ros1(store.deserialize_ros1(r.raw, r.msgtype), r.msgtype)
        else:
            again = store.serialize_cdr(store.deserialize_cdr(r.raw, r.msgtype), r.msgtype)
        assert bytes(again) == r.raw, r.topic


# -- containers: definitions, compression, overwrite ----------------------------------------------


def test_ros1_connections_carry_definition_and_md5(tmp_path: Path) -> None:
    from rosbags.rosbag1 import Reader

    path = tmp_path / "x.bag"
    with open_writer(path, "ros1") as w:
        w.add_color("/c", T0, np.zeros((2, 2, 3), np.uint8))
        w.add_odometry("/o", T0, position=(0, 0, 0), yaw=0, linear=(0, 0, 0), angular=(0, 0, 0))
    with Reader(path) as reader:
        conns = {c.topic: c for c in reader.connections}
    # the md5sums ROS 1 (genmsg) computes for these types
    assert conns["/c"].digest == "060021388200f6f0f447d0fcd9c64743"
    assert conns["/o"].digest == "cd5e73d190d741a2f92e81eda573aca7"
    assert "MSG: std_msgs/Header" in conns["/c"].msgdef.data
    assert "MSG: geometry_msgs/TwistWithCovariance" in conns["/o"].msgdef.data


@pytest.mark.parametrize("distro", ["humble", "jazzy"])
def test_ros2_bags_store_message_definitions(tmp_path: Path, distro: str) -> None:
    path = tmp_path / "bag"
    with open_writer(path, "ros2", ros2_distro=distro) as w:
        w.add_color("/c", T0, np.zeros((2, 2, 3), np.uint8))
    (db3,) = path.glob("*.db3")
    con = sqlite3.connect(db3)
    rows = con.execute(
        "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"
    ).fetchall()
    con.close()
    assert rows and rows[0][0] == "sensor_msgs/msg/Image" and rows[0][1] == "ros2msg"
    assert "MSG: builtin_interfaces/Time" in rows[0][2]
    assert "version:" in (path / "metadata.yaml").read_text()


@pytest.mark.parametrize(
    ("fmt", "compression"),
    [
        ("ros1", "lz4"),
        ("ros1", "bz2"),
        ("ros1", None),
        ("mcap", "zstd"),
        ("mcap", "lz4"),
        ("mcap", None),
        ("ros2-mcap", "zstd"),
        ("ros2-mcap", None),
        ("ros2", None),
    ],
)
def test_chunk_compression_modes(tmp_path: Path, fmt: str, compression: str | None) -> None:
    path = out_path(tmp_path, fmt)
    img = np.zeros((120, 160, 3), np.uint8)  # very compressible
    with open_writer(path, fmt, compress_chunks=compression is not None, chunk_compression=compression) as w:
        for i in range(4):
            w.add_color("/c", T0 + i, img)
    recs = read_back(path, fmt)
    assert [r.log_time for r in recs] == [T0 + i for i in range(4)]
    files = [path] if path.is_file() else [p for p in path.iterdir() if p.suffix in (".db3", ".mcap")]
    size = sum(p.stat().st_size for p in files)
    raw_bytes = 4 * img.nbytes
    if compression is None:
        assert size > raw_bytes
    else:
        assert size < raw_bytes / 10
    if fmt in ("mcap", "ros2-mcap"):
        from mcap.reader import make_reader

        with files[0].open("rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None
        assert {c.compression for c in summary.chunk_indexes} == {compression or ""}


def test_unavailable_compression_is_refused(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not available"):
        open_writer(tmp_path / "x.bag", "ros1", chunk_compression="zstd")
    with pytest.raises(InputError, match="unknown log format"):
        open_writer(tmp_path / "x.bag", "rosbag3")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("fmt", FORMATS)
def test_existing_output_is_refused_unless_overwrite(tmp_path: Path, fmt: str) -> None:
    path = out_path(tmp_path, fmt)
    with open_writer(path, fmt) as w:
        w.add_message("/a", "std_msgs/msg/String", T0, {"data": "old"})
    with pytest.raises(InputError, match="--force") as err:
        open_writer(path, fmt)
    assert "\n" not in str(err.value) and str(path) in str(err.value)
    with open_writer(path, fmt, overwrite=True) as w:
        w.add_message("/b", "std_msgs/msg/String", T0, {"data": "new"})
    assert [(r.topic, r.msg.data) for r in read_back(path, fmt)] == [("/b", "new")]


def test_overwrite_never_deletes_a_directory_that_is_not_a_bag(tmp_path: Path) -> None:
    precious = tmp_path / "thesis"
    precious.mkdir()
    (precious / "chapter1.tex").write_text("...")
    with pytest.raises(InputError, match="not a ROS 2 bag"):
        open_writer(precious, "ros2", overwrite=True)
    with pytest.raises(InputError, match="directory"):
        open_writer(precious, "mcap", overwrite=True)
    assert (precious / "chapter1.tex").read_text() == "..."


@pytest.mark.parametrize("fmt", FORMATS)
def test_failure_inside_the_writer_leaves_no_partial_log(tmp_path: Path, fmt: str) -> None:
    path = out_path(tmp_path, fmt)
    with pytest.raises(RuntimeError), open_writer(path, fmt) as w:
        w.add_color("/c", T0, np.zeros((4, 4, 3), np.uint8))
        raise RuntimeError("simulator crashed")
    assert list(tmp_path.iterdir()) == []
    if fmt in ("ros1", "mcap"):  # single files: the previous output survives a failed overwrite
        with open_writer(path, fmt) as w:
            w.add_message("/a", "std_msgs/msg/String", T0, {"data": "keep"})
        with pytest.raises(RuntimeError), open_writer(path, fmt, overwrite=True) as w:
            w.add_message("/b", "std_msgs/msg/String", T0, {"data": "lost"})
            raise RuntimeError("crash")
        assert [r.msg.data for r in read_back(path, fmt)] == ["keep"]
        assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]


def test_closed_writer_refuses_more_messages(tmp_path: Path) -> None:
    w = open_writer(tmp_path / "x.mcap", "mcap")
    w.close()
    w.close()
    with pytest.raises(ValueError, match="closed"):
        w.add_twist("/cmd", T0, (0, 0, 0), (0, 0, 0))


# -- pvreplay's own readers and decoders ------------------------------------------------------


def _pvreplay_io() -> tuple[Any, Any]:
    try:
        from pvreplay.io.formats.open import open_log
        from pvreplay.io.messages.decoder import MessageDecoder
    except ImportError as exc:  # pragma: no cover - the readers land in parallel
        pytest.skip(f"pvreplay readers not importable yet: {exc}")
    return open_log, MessageDecoder


@pytest.mark.parametrize("fmt", FORMATS)
def test_pvreplay_reader_and_decoder_round_trip(tmp_path: Path, fmt: str) -> None:
    open_log, MessageDecoder = _pvreplay_io()
    rng = np.random.default_rng(11)
    img = scene(rng)
    mm = rng.integers(300, 9000, (H, W), dtype=np.uint16)
    color = {enc: f"/color/{enc}" for enc in ("bgr8", "rgb8", "bgra8", "rgba8")}
    path = out_path(tmp_path, fmt)
    with open_writer(path, fmt) as w:
        for i in range(2):
            t = T0 + i * DT
            for enc, topic in color.items():
                w.add_color(topic, t, img, encoding=enc)
            w.add_color("/color/mono8", t, img, encoding="mono8")
            w.add_color("/color/jpeg", t, img, compressed="jpeg")
            w.add_color("/color/png", t, img, compressed="png")
            w.add_depth("/depth/16", t, mm)
            w.add_depth("/depth/mono16", t, mm, encoding="mono16")
            w.add_depth("/depth/32", t, mm.astype(np.float32) / 1000.0, encoding="32FC1")
            w.add_depth("/depth/png", t, mm, compressed=True)
            w.add_odometry(
                "/dji_sdk/odometry",
                t,
                position=(1, 2, 3),
                yaw=0.7,
                linear=(1.0, 0.5, -0.1),
                angular=(0, 0, 0.2),
            )
            w.add_twist("/cmd", t, (0.3, 0.0, 0.1), (0.0, 0.0, -0.05))
            w.add_camera_info("/info", t, width=W, height=H, fx=50.0, fy=51.0, cx=30.5, cy=22.0)
    with open_log(path) as reader:
        topics = {t.name: t for t in reader.topics()}
        assert all(t.count == 2 for t in topics.values()) and len(topics) == 14
        dec = MessageDecoder(reader.topics(), path=path)
        msgs: dict[str, list[Any]] = {}
        for raw in reader.messages():
            msgs.setdefault(raw.topic, []).append(raw)
        assert not reader.truncated
    for topic in [*color.values(), "/color/png"]:
        for i, raw in enumerate(msgs[topic]):
            out = dec.color(raw)
            assert out.t_ns == out.record_ns == T0 + i * DT
            np.testing.assert_array_equal(out.image, img, err_msg=topic)
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    np.testing.assert_array_equal(dec.color(msgs["/color/mono8"][0]).image[:, :, 0], gray)
    assert np.abs(dec.color(msgs["/color/jpeg"][1]).image.astype(float) - img).mean() < 4.0
    for topic in ("/depth/16", "/depth/mono16", "/depth/32", "/depth/png"):
        out = dec.depth(msgs[topic][1])
        assert out.t_ns == T0 + DT and out.frame_id == "camera_color_optical_frame"
        np.testing.assert_array_equal(out.depth_mm, mm, err_msg=topic)
    odom = dec.odometry(msgs["/dji_sdk/odometry"][0])
    # DJI convention: the written twist is world-frame; body u, v = R(yaw)^T (vx, vy)
    c, s = np.cos(0.7), np.sin(0.7)
    assert (odom.x, odom.y, odom.z) == (1, 2, 3) and odom.yaw == pytest.approx(0.7)
    assert (odom.u, odom.v) == pytest.approx((c * 1.0 + s * 0.5, -s * 1.0 + c * 0.5))
    assert (odom.w, odom.r) == pytest.approx((-0.1, 0.2))
    cmd = dec.twist(msgs["/cmd"][1])
    np.testing.assert_allclose(cmd.as_array(), [0.3, 0.0, 0.1, 0.0, 0.0, -0.05])
    assert cmd.t_ns == T0 + DT
    cam = dec.camera_info(msgs["/info"][0])
    assert (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy) == (W, H, 50.0, 51.0, 30.5, 22.0)


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_chunk_size_splits_small_logs_into_several_chunks(tmp_path: Path, fmt: str) -> None:
    counts = {}
    for size in (None, 4096):
        path = out_path(tmp_path, fmt, f"log{size}")
        with open_writer(path, fmt, chunk_size=size) as w:
            for i in range(20):
                w.add_color("/c", T0 + i, np.full((24, 32, 3), i, np.uint8))
        assert [r.log_time for r in read_back(path, fmt)] == [T0 + i for i in range(20)]
        if fmt == "mcap":
            from mcap.reader import make_reader

            with path.open("rb") as f:
                summary = make_reader(f).get_summary()
            assert summary is not None
            counts[size] = len(summary.chunk_indexes)
        else:
            from rosbags.rosbag1 import Reader

            with Reader(path) as reader:
                counts[size] = len(reader.chunk_infos)
    assert counts[None] == 1 and counts[4096] >= 5


def test_float_metres_become_rounded_millimetres_in_16uc1(tmp_path: Path) -> None:
    metres = np.array([[1.2344, 1.2346, np.nan, -1.0], [np.inf, 0.0, 70.0, 0.0005]], np.float64)
    with open_writer(tmp_path / "d.mcap", "mcap") as w:
        w.add_depth("/d", T0, metres)
        w.add_depth("/m", T0, np.array([[1234, 0]], np.uint16), encoding="32FC1")
    recs = read_back(tmp_path / "d.mcap", "mcap")
    np.testing.assert_array_equal(raw_pixels(recs[0].msg), [[1234, 1235, 0, 0], [0, 0, 65535, 0]])
    np.testing.assert_array_equal(raw_pixels(recs[1].msg), np.array([[1.234, 0.0]], np.float32))


# -- ROS 2 distributions: rosbag2 metadata version and QoS serialization (issue 12, item 6) -----

# Metadata version each distribution's rosbag2 writes (Humble 0.15: 5; Jazzy 0.26: 9).
DISTRO_VERSIONS = {"humble": 5, "jazzy": 9}
QOS_KEYS = {
    "history",
    "depth",
    "reliability",
    "durability",
    "deadline",
    "lifespan",
    "liveliness",
    "liveliness_lease_duration",
    "avoid_ros_namespace_conventions",
}


def _write_small_bag(path: Path, fmt: str, distro: str) -> None:
    with open_writer(path, fmt, ros2_distro=distro) as w:
        for i in range(3):
            w.add_color("/c", T0 + i * DT, np.full((H, W, 3), 40 * i, np.uint8))
            w.add_odometry(
                "/o", T0 + i * DT, position=(i, 0, 4), yaw=0.1, linear=(0.3, 0, 0), angular=(0, 0, 0)
            )


def _profiles(value: Any) -> list[dict[str, Any]]:
    """offered_qos_profiles as stored: a YAML string (v5 and MCAP metadata) or a list (v9)."""
    import yaml

    loaded = yaml.safe_load(value) if isinstance(value, str) else value
    assert isinstance(loaded, list) and loaded
    return loaded


@pytest.mark.parametrize("fmt", ["ros2", "ros2-mcap"])
@pytest.mark.parametrize("distro", ["humble", "jazzy"])
def test_ros2_distro_sets_the_metadata_version(tmp_path: Path, fmt: str, distro: str) -> None:
    import yaml

    path = tmp_path / "bag"
    _write_small_bag(path, fmt, distro)
    info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == DISTRO_VERSIONS[distro]
    assert info["storage_identifier"] == ("mcap" if fmt == "ros2-mcap" else "sqlite3")
    assert info["message_count"] == 6 and info["starting_time"]["nanoseconds_since_epoch"] == T0
    assert info["duration"]["nanoseconds"] == 2 * DT
    assert [f["path"] for f in info["files"]] == info["relative_file_paths"]
    for entry in info["topics_with_message_count"]:
        meta = entry["topic_metadata"]
        assert entry["message_count"] == 3
        # Humble's yaml-cpp reads offered_qos_profiles as a string holding YAML (policies as
        # numbers); v9 stores the list itself with named policies
        assert isinstance(meta["offered_qos_profiles"], str) == (distro == "humble")
        (qos,) = _profiles(meta["offered_qos_profiles"])
        assert set(qos) == QOS_KEYS
        assert qos["reliability"] == (1 if distro == "humble" else "reliable")
        assert qos["durability"] == (2 if distro == "humble" else "volatile")
        if distro == "humble":  # fields Humble does not know are not written
            assert "type_description_hash" not in meta
    assert ("ros_distro" in info) == (distro == "jazzy")
    recs = read_back(path, fmt)  # rosbags
    assert [(r.topic, r.log_time) for r in recs] == [(t, T0 + i * DT) for i in range(3) for t in ("/c", "/o")]
    assert np.array_equal(raw_pixels(recs[4].msg), np.full((H, W, 3), 80, np.uint8))


@pytest.mark.parametrize("fmt", ["ros2", "ros2-mcap"])
def test_own_reader_reads_the_humble_bag(tmp_path: Path, fmt: str) -> None:
    from pvreplay.io.formats.open import open_log
    from pvreplay.io.messages.decoder import MessageDecoder

    path = tmp_path / "bag"
    _write_small_bag(path, fmt, "humble")
    with open_log(path) as reader:
        topics = {t.name: t for t in reader.topics()}
        assert {n: (t.msgtype, t.count) for n, t in topics.items()} == {
            "/c": ("sensor_msgs/msg/Image", 3),
            "/o": ("nav_msgs/msg/Odometry", 3),
        }
        assert all(t.definition for t in topics.values())  # the bag carries its definitions
        decoder = MessageDecoder(list(topics.values()), path=path)
        raws = list(reader.messages(["/c", "/o"]))
    colors = [decoder.color(r) for r in raws if r.topic == "/c"]
    assert [c.t_ns for c in colors] == [T0, T0 + DT, T0 + 2 * DT]
    assert int(colors[2].image[0, 0, 0]) == 80
    odom = [decoder.odometry(r) for r in raws if r.topic == "/o"]
    assert [o.x for o in odom] == [0.0, 1.0, 2.0]


def test_humble_sqlite_layout(tmp_path: Path) -> None:
    path = tmp_path / "bag"
    _write_small_bag(path, "ros2", "humble")
    (db3,) = path.glob("*.db3")
    con = sqlite3.connect(db3)
    columns = [row[1] for row in con.execute("PRAGMA table_info(topics)")]
    schema = con.execute("SELECT schema_version, ros_distro FROM schema").fetchall()
    qos = con.execute("SELECT offered_qos_profiles FROM topics").fetchall()
    con.close()
    # Humble's topics table (schema 3) has no type_description_hash column
    assert columns == ["id", "name", "type", "serialization_format", "offered_qos_profiles"]
    assert schema == [(3, "humble")]
    assert all(_profiles(q)[0]["history"] == 1 for (q,) in qos)


@pytest.mark.parametrize("distro", ["humble", "jazzy"])
@pytest.mark.parametrize("fmt", ["mcap", "ros2-mcap"])
def test_mcap_channels_offer_qos_profiles(tmp_path: Path, fmt: str, distro: str) -> None:
    from mcap.reader import make_reader

    path = out_path(tmp_path, fmt)
    _write_small_bag(path, fmt, distro)
    (file,) = [path] if path.is_file() else list(path.glob("*.mcap"))
    with file.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.channels) == 2
    for channel in summary.channels.values():
        (qos,) = _profiles(channel.metadata["offered_qos_profiles"])
        assert qos["reliability"] == (1 if distro == "humble" else "reliable")


def test_plain_mcap_stores_the_data_section_crc(tmp_path: Path) -> None:
    """Our MCAP files carry DataEnd's CRC (zlib over the magic up to DataEnd), so a sequential
    read can check every byte, not only the chunks (issue 8)."""
    import zlib

    path = out_path(tmp_path, "mcap")
    _write_small_bag(path, "mcap", "humble")
    data = path.read_bytes()
    pos = 8
    while True:  # walk the records to DataEnd (opcode 0x0F)
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == 0x0F:
            break
        pos += 9 + length
    (stored,) = struct.unpack_from("<I", data, pos + 9)
    assert stored == zlib.crc32(data[:pos]) != 0


def test_unknown_ros2_distro_is_refused(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="unknown ROS 2 distribution 'iron'"):
        open_writer(tmp_path / "bag", "ros2", ros2_distro="iron")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("big", [0, 1])
def test_pass_through_images_keep_their_fields_and_bytes(tmp_path: Path, big: int) -> None:
    rng = np.random.default_rng(7)
    data = rng.integers(0, 256, H * (2 * W + 3), dtype=np.uint8).tobytes()  # padded rows
    payload = b"\xff\xd8 not decoded, only carried \xff\xd9"
    path = tmp_path / "p.mcap"
    with open_writer(path, "mcap") as w:
        w.add_image_bytes(
            "/i",
            T0,
            height=H,
            width=W,
            encoding="16UC1",
            step=2 * W + 3,
            data=data,
            is_bigendian=big,
            frame_id="f",
        )
        w.add_compressed_bytes("/c", T0 + 1, "rgb8; jpeg compressed bgr8", payload, frame_id="g")
    image, comp = (r.msg for r in read_back(path, "mcap"))
    assert (image.height, image.width, image.encoding, image.step, image.is_bigendian) == (
        H,
        W,
        "16UC1",
        2 * W + 3,
        big,
    )
    assert bytes(image.data) == data and image.header.frame_id == "f" and stamp_ns(image) == T0
    assert comp.format == "rgb8; jpeg compressed bgr8" and bytes(comp.data) == payload
    with pytest.raises(ValueError, match="height\\*step"), open_writer(tmp_path / "q.mcap", "mcap") as w:
        w.add_image_bytes("/i", T0, height=H, width=W, encoding="mono8", step=W, data=data)
