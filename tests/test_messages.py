"""Message decoding: every image encoding, both serializations, odometry, commands, intrinsics.

Messages are serialized with rosbags' own type stores (the peer library) and the decoded
values are checked against numpy / OpenCV / scipy computations written in the test.
"""

from __future__ import annotations

import math
import struct
import zlib

import cv2
import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from scipy.spatial.transform import Rotation

from pvreplay.errors import DecodeError, MessageDefinitionError, UnsupportedEncodingError
from pvreplay.io.messages.decoder import MessageDecoder, metres_to_mm
from pvreplay.io.messages.typestore import build_typestore
from pvreplay.records import RawMessage, TopicInfo

ROS1 = get_typestore(Stores.ROS1_NOETIC)
ROS2 = get_typestore(Stores.ROS2_HUMBLE)
SERIALIZATIONS = ["ros1", "cdr", "cdr_be"]
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"


def _store(ser: str):
    return ROS1 if ser == "ros1" else ROS2


def _encoding(ser: str) -> str:
    return "ros1" if ser == "ros1" else "cdr"


def _header(store, stamp: tuple[int, int], frame_id: str):
    time = store.types["builtin_interfaces/msg/Time"](sec=stamp[0], nanosec=stamp[1])
    header = store.types["std_msgs/msg/Header"]
    if store is ROS1:
        return header(seq=7, stamp=time, frame_id=frame_id)
    return header(stamp=time, frame_id=frame_id)


def _serialize(store, msg, typename: str, ser: str) -> bytes:
    if ser == "ros1":
        return bytes(store.serialize_ros1(msg, typename))
    return bytes(store.serialize_cdr(msg, typename, little_endian=ser != "cdr_be"))


def _topic(name: str, typename: str, ser: str, store=None) -> TopicInfo:
    """A topic as a reader lists it, with the definition text the log would store."""
    store = store or _store(ser)
    text, md5 = store.generate_msgdef(typename, ros_version=1 if ser == "ros1" else 2)
    return TopicInfo(name, typename, _encoding(ser), 1, text, "msg", md5 if ser == "ros1" else None)


def image_raw(
    ser: str,
    encoding: str,
    pixels: bytes,
    height: int,
    width: int,
    step: int,
    *,
    big: int = 0,
    stamp: tuple[int, int] = (1700000000, 123456789),
    frame_id: str = "camera_color_optical_frame",
    topic: str = "/cam/image",
    log_time: int = 42,
) -> RawMessage:
    store = _store(ser)
    msg = store.types[IMAGE](
        header=_header(store, stamp, frame_id),
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=big,
        step=step,
        data=np.frombuffer(pixels, dtype=np.uint8),
    )
    return RawMessage(topic, IMAGE, _encoding(ser), log_time, _serialize(store, msg, IMAGE, ser))


def compressed_raw(ser: str, fmt: str, payload: bytes, *, topic: str = "/cam/compressed") -> RawMessage:
    store = _store(ser)
    msg = store.types[COMPRESSED](
        header=_header(store, (10, 20), "cam"), format=fmt, data=np.frombuffer(payload, dtype=np.uint8)
    )
    return RawMessage(topic, COMPRESSED, _encoding(ser), 99, _serialize(store, msg, COMPRESSED, ser))


def decoder_for(ser: str, *topics: tuple[str, str], **kwargs) -> MessageDecoder:
    return MessageDecoder([_topic(name, typ, ser) for name, typ in topics], **kwargs)


@pytest.fixture(scope="module")
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


def _padded(rows: np.ndarray, step: int) -> bytes:
    """Row bytes padded to ``step`` with junk, as drivers with aligned rows write them."""
    h = rows.shape[0]
    flat = rows.reshape(h, -1).view(np.uint8)
    out = np.full((h, step), 0xAB, dtype=np.uint8)
    out[:, : flat.shape[1]] = flat
    return out.tobytes()


# -- color ---------------------------------------------------------------------------------


@pytest.mark.parametrize("ser", SERIALIZATIONS)
@pytest.mark.parametrize(
    ("encoding", "channels"),
    [("bgr8", 3), ("8UC3", 3), ("rgb8", 3), ("bgra8", 4), ("rgba8", 4), ("mono8", 1), ("8UC1", 1)],
)
def test_color_encodings(ser: str, encoding: str, channels: int, rng: np.random.Generator) -> None:
    h, w = 6, 5
    src = rng.integers(0, 256, size=(h, w, channels), dtype=np.uint8)
    raw = image_raw(ser, encoding, src.tobytes(), h, w, w * channels)
    got = decoder_for(ser, ("/cam/image", IMAGE)).color(raw)
    if encoding in ("bgr8", "8UC3"):
        want = src
    elif encoding == "rgb8":
        want = src[:, :, ::-1]
    elif encoding == "bgra8":
        want = src[:, :, :3]
    elif encoding == "rgba8":
        want = src[:, :, 2::-1]
    else:
        want = np.repeat(src, 3, axis=2)
    assert got.image.dtype == np.uint8
    assert got.image.shape == (h, w, 3)
    np.testing.assert_array_equal(got.image, want)
    assert got.t_ns == 1700000000_123456789
    assert got.record_ns == 42
    assert got.frame_id == "camera_color_optical_frame"
    assert got.source_encoding == encoding


@pytest.mark.parametrize("ser", SERIALIZATIONS)
def test_color_step_padding_is_a_view(ser: str, rng: np.random.Generator) -> None:
    h, w = 4, 7
    src = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
    step = w * 3 + 5
    raw = image_raw(ser, "bgr8", _padded(src, step), h, w, step, frame_id="odd")
    img = decoder_for(ser, ("/cam/image", IMAGE)).color(raw).image
    np.testing.assert_array_equal(img, src)
    assert img.strides[0] == step
    assert not img.flags.writeable  # a view of the message bytes, documented as read-only


@pytest.mark.parametrize("ser", SERIALIZATIONS)
def test_rgb8_with_padding(ser: str, rng: np.random.Generator) -> None:
    h, w = 3, 5
    src = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
    raw = image_raw(ser, "rgb8", _padded(src, 20), h, w, 20)
    np.testing.assert_array_equal(decoder_for(ser, ("/cam/image", IMAGE)).color(raw).image, src[:, :, ::-1])


@pytest.mark.parametrize("ser", SERIALIZATIONS)
def test_short_data_is_decode_error(ser: str) -> None:
    raw = image_raw(ser, "bgr8", bytes(4 * 6 * 3 - 1), 4, 6, 18)
    dec = decoder_for(ser, ("/cam/image", IMAGE))
    with pytest.raises(DecodeError, match=r"/cam/image: sensor_msgs/msg/Image: .*shorter than height\*step"):
        dec.color(raw)
    generic = decoder_for(ser, ("/cam/image", IMAGE))
    generic._fast[("/cam/image", IMAGE, raw.encoding)] = False
    with pytest.raises(DecodeError, match="shorter than height"):
        generic.color(raw)


@pytest.mark.parametrize("ser", SERIALIZATIONS)
def test_truncated_message_is_decode_error(ser: str) -> None:
    raw = image_raw(ser, "bgr8", bytes(2 * 2 * 3), 2, 2, 6)
    cut = RawMessage(raw.topic, raw.msgtype, raw.encoding, raw.log_time_ns, raw.data[:-5])
    for cut_at in (len(cut.data), 30, 10, 3):
        part = RawMessage(raw.topic, raw.msgtype, raw.encoding, raw.log_time_ns, raw.data[:cut_at])
        with pytest.raises(DecodeError) as err:
            decoder_for(ser, ("/cam/image", IMAGE)).color(part)
        assert "\n" not in str(err.value)
        assert str(err.value).startswith("/cam/image: sensor_msgs/msg/Image: ")


@pytest.mark.parametrize("ser", SERIALIZATIONS)
@pytest.mark.parametrize("encoding", ["bayer_rggb8", "yuv422", "16UC1"])
def test_unsupported_color_encoding(ser: str, encoding: str) -> None:
    raw = image_raw(ser, encoding, bytes(2 * 2 * 2), 2, 2, 4)
    with pytest.raises(UnsupportedEncodingError) as err:
        decoder_for(ser, ("/cam/image", IMAGE), path="flight.bag").color(raw)
    text = str(err.value)
    assert text.startswith("flight.bag: topic /cam/image")
    assert repr(encoding) in text
    assert "bgr8" in text
    assert "rgb8" in text


# -- fast path vs generic path vs the peer -----------------------------------------------------


@pytest.mark.parametrize("ser", SERIALIZATIONS)
@pytest.mark.parametrize("frame_id", ["", "a", "ab", "abc", "abcd", "camera_color_optical_frame"])
@pytest.mark.parametrize("encoding", ["bgr8", "mono16"])
def test_fast_path_equals_generic_and_peer(ser: str, frame_id: str, encoding: str) -> None:
    rng = np.random.default_rng(len(frame_id))
    h, w, bpp = 5, 3, 3 if encoding == "bgr8" else 2
    step = w * bpp + len(frame_id) % 3
    pixels = rng.integers(0, 256, size=h * step, dtype=np.uint8).tobytes()
    raw = image_raw(ser, encoding, pixels, h, w, step, frame_id=frame_id, stamp=(3, 999))
    fast = decoder_for(ser, ("/cam/image", IMAGE))
    generic = decoder_for(ser, ("/cam/image", IMAGE))
    generic._fast[("/cam/image", IMAGE, raw.encoding)] = False
    a, b = fast.image_fields(raw), generic.image_fields(raw)
    assert fast._fast[("/cam/image", IMAGE, raw.encoding)] is True
    assert a[:8] == b[:8]
    assert bytes(a.data) == bytes(memoryview(b.data))
    peer = _store(ser)
    msg = peer.deserialize_ros1(raw.data, IMAGE) if ser == "ros1" else peer.deserialize_cdr(raw.data, IMAGE)
    assert (a.height, a.width, a.step, a.encoding, a.frame_id) == (
        msg.height,
        msg.width,
        msg.step,
        msg.encoding,
        msg.header.frame_id,
    )
    assert bytes(a.data) == msg.data.tobytes()
    if encoding == "bgr8":
        np.testing.assert_array_equal(fast.color(raw).image, generic.color(raw).image)
    else:
        np.testing.assert_array_equal(fast.depth(raw).depth_mm, generic.depth(raw).depth_mm)


@pytest.mark.parametrize("ser", SERIALIZATIONS)
def test_compressed_fast_equals_generic(ser: str) -> None:
    payload = bytes(range(37))
    raw = compressed_raw(ser, "jpeg", payload)
    fast = decoder_for(ser, ("/cam/compressed", COMPRESSED))
    generic = decoder_for(ser, ("/cam/compressed", COMPRESSED))
    generic._fast[("/cam/compressed", COMPRESSED, raw.encoding)] = False
    a, b = fast.compressed_fields(raw), generic.compressed_fields(raw)
    assert a[:4] == b[:4] == (10, 20, "cam", "jpeg")
    assert bytes(a.data) == bytes(memoryview(b.data)) == payload


CUSTOM_IMAGE = """std_msgs/Header header
uint32 height
uint32 width
uint32 exposure_us
string encoding
uint8 is_bigendian
uint32 step
uint8[] data
================================================================================
MSG: std_msgs/Header
uint32 seq
time stamp
string frame_id
"""


def test_custom_image_definition_uses_generic_path(rng: np.random.Generator) -> None:
    """A log that redefines sensor_msgs/Image must not be read by the standard fast parser."""
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(CUSTOM_IMAGE, "sensor_msgs/msg/Image"))
    for name in ("builtin_interfaces/msg/Time",):
        store.fielddefs[name] = ROS1.fielddefs[name]
        store.types[name] = ROS1.types[name]
    h, w = 2, 3
    src = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
    msg = store.types[IMAGE](
        header=store.types["std_msgs/msg/Header"](
            seq=1, stamp=ROS1.types["builtin_interfaces/msg/Time"](sec=4, nanosec=5), frame_id="c"
        ),
        height=h,
        width=w,
        exposure_us=1234,
        encoding="bgr8",
        is_bigendian=0,
        step=w * 3,
        data=src.reshape(-1),
    )
    raw = RawMessage("/cam", "sensor_msgs/Image", "ros1", 1, bytes(store.serialize_ros1(msg, IMAGE)))
    dec = MessageDecoder([TopicInfo("/cam", "sensor_msgs/Image", "ros1", 1, CUSTOM_IMAGE, "msg", "f" * 32)])
    img = dec.color(raw)
    np.testing.assert_array_equal(img.image, src)
    assert img.t_ns == 4_000_000_005
    assert dec._fast[("/cam", IMAGE, "ros1")] is False


# -- depth ----------------------------------------------------------------------------------


@pytest.mark.parametrize("ser", SERIALIZATIONS)
@pytest.mark.parametrize("encoding", ["16UC1", "mono16"])
@pytest.mark.parametrize("big", [0, 1])
def test_depth_uint16(ser: str, encoding: str, big: int, rng: np.random.Generator) -> None:
    h, w = 4, 5
    src = rng.integers(0, 65536, size=(h, w), dtype=np.uint16)
    rows = src.astype(">u2" if big else "<u2")
    raw = image_raw(ser, encoding, _padded(rows, w * 2 + 3), h, w, w * 2 + 3, big=big)
    got = decoder_for(ser, ("/depth", IMAGE)).depth(raw)
    assert got.depth_mm.dtype == np.uint16
    assert got.depth_mm.dtype.isnative
    np.testing.assert_array_equal(got.depth_mm, src)
    assert got.source_encoding == encoding


@pytest.mark.parametrize("ser", SERIALIZATIONS)
@pytest.mark.parametrize("big", [0, 1])
def test_depth_32fc1_metres(ser: str, big: int) -> None:
    metres = np.array(
        [[1.0, 2.0004, 2.0006, np.nan], [np.inf, -np.inf, -1.5, 0.0], [70.0, 65.535, 0.0004, 3.2101]],
        dtype=np.float32,
    )
    h, w = metres.shape
    raw = image_raw(ser, "32FC1", metres.astype(">f4" if big else "<f4").tobytes(), h, w, w * 4, big=big)
    got = decoder_for(ser, ("/depth", IMAGE)).depth(raw).depth_mm
    want = np.zeros((h, w), dtype=np.uint16)
    for i in range(h):
        for j in range(w):
            m = float(metres[i, j])
            if math.isfinite(m) and m > 0:
                want[i, j] = min(round(m * 1000.0), 65535)
    np.testing.assert_array_equal(got, want)
    assert got[0, 1] == 2000 and got[0, 2] == 2001 and got[2, 0] == 65535 and got[2, 2] == 0


def test_metres_to_mm_rejects_nonfinite() -> None:
    out = metres_to_mm(np.array([np.nan, np.inf, -0.2, 0.0015, 1e9]))
    np.testing.assert_array_equal(out, [0, 0, 0, 2, 65535])


@pytest.mark.parametrize("ser", SERIALIZATIONS)
def test_unsupported_depth_encoding(ser: str) -> None:
    raw = image_raw(ser, "bgr8", bytes(12), 2, 2, 6)
    with pytest.raises(
        UnsupportedEncodingError, match=r"'bgr8' is not supported for depth; supported: 16UC1"
    ):
        decoder_for(ser, ("/depth", IMAGE)).depth(raw)


# -- compressed -----------------------------------------------------------------------------


def _scene(rng: np.random.Generator, h: int = 24, w: int = 32) -> np.ndarray:
    img = np.zeros((h, w, 3), dtype=np.uint8)
    img[:, : w // 2] = (20, 200, 90)
    img[h // 3 :, w // 2 :] = (250, 250, 250)
    return img + rng.integers(0, 3, size=img.shape, dtype=np.uint8)


@pytest.mark.parametrize("ser", SERIALIZATIONS)
@pytest.mark.parametrize(
    ("ext", "fmt"),
    [(".png", "png"), (".png", "bgr8; png compressed bgr8"), (".jpg", "jpeg"), (".png", "jpeg")],
)
def test_compressed_color(ser: str, ext: str, fmt: str, rng: np.random.Generator) -> None:
    """The payload's magic bytes decide, so a format string that lies still decodes."""
    src = _scene(rng)
    ok, enc = cv2.imencode(ext, src)
    assert ok
    raw = compressed_raw(ser, fmt, enc.tobytes())
    got = decoder_for(ser, ("/cam/compressed", COMPRESSED)).color(raw)
    assert got.image.shape == src.shape
    assert got.t_ns == 10_000_000_020
    if ext == ".png":
        np.testing.assert_array_equal(got.image, src)
        assert got.source_encoding == "png"
    else:
        assert np.abs(got.image.astype(int) - src).mean() < 4
        assert got.source_encoding == "jpeg"


@pytest.mark.parametrize("ser", ["ros1", "cdr"])
def test_compressed_color_bad_payloads(ser: str) -> None:
    dec = decoder_for(ser, ("/cam/compressed", COMPRESSED))
    with pytest.raises(DecodeError, match="no JPEG or PNG signature"):
        dec.color(compressed_raw(ser, "jpeg", b"not an image at all"))
    with pytest.raises(DecodeError, match="could not be decoded"):
        dec.color(compressed_raw(ser, "jpeg", b"\xff\xd8\xff\xe0garbage"))
    with pytest.raises(UnsupportedEncodingError, match="not supported for color"):
        dec.color(compressed_raw(ser, "theora", b"\x00\x01\x02\x03\x04\x05\x06\x07\x08"))


def _depth_header(qa: float = 0.0, qb: float = 0.0, enum: int = 0) -> bytes:
    return struct.pack("<iff", enum, qa, qb)


@pytest.mark.parametrize("ser", SERIALIZATIONS)
@pytest.mark.parametrize("enum", [0, 1, 7])
def test_compressed_depth_16uc1(ser: str, enum: int, rng: np.random.Generator) -> None:
    """The header's enum differs between distributions; it must not matter."""
    src = rng.integers(0, 9000, size=(12, 10), dtype=np.uint16)
    ok, png = cv2.imencode(".png", src)
    assert ok
    raw = compressed_raw(ser, "16UC1; compressedDepth png", _depth_header(enum=enum) + png.tobytes())
    got = decoder_for(ser, ("/depth/compressedDepth", COMPRESSED)).depth(raw)
    np.testing.assert_array_equal(got.depth_mm, src)
    assert got.t_ns == 10_000_000_020


@pytest.mark.parametrize("ser", SERIALIZATIONS)
def test_compressed_depth_32fc1_inverse_depth(ser: str) -> None:
    """Encode as image_transport_plugins does (quantised inverse depth), decode, compare."""
    depth_max, quant = 10.0, 100.0
    qa = quant * (quant + 1.0)
    qb = 1.0 - qa / depth_max
    metres = np.array([[0.5, 1.0, 2.345, np.nan], [3.0, 9.5, 12.0, 0.0]], dtype=np.float32)
    inv = np.zeros(metres.shape, dtype=np.uint16)
    for idx, d in np.ndenumerate(metres):
        if math.isfinite(d) and 0 < d < depth_max:
            inv[idx] = int(qa / d + qb)
    ok, png = cv2.imencode(".png", inv)
    assert ok
    raw = compressed_raw(ser, "32FC1; compressedDepth", _depth_header(qa, qb, enum=1) + png.tobytes())
    got = decoder_for(ser, ("/depth/compressedDepth", COMPRESSED)).depth(raw).depth_mm
    for idx, v in np.ndenumerate(inv):
        if v == 0:
            assert got[idx] == 0
        else:
            d = np.float32(qa) / (np.float32(v) - np.float32(qb))
            assert got[idx] == round(float(d) * 1000.0)
            assert abs(int(got[idx]) - float(metres[idx]) * 1000) < 0.02 * float(metres[idx]) * 1000 + 1
    assert got[0, 3] == 0 and got[1, 2] == 0 and got[1, 3] == 0


@pytest.mark.parametrize("ser", ["ros1", "cdr"])
def test_compressed_depth_errors(ser: str) -> None:
    dec = decoder_for(ser, ("/depth/compressedDepth", COMPRESSED))
    with pytest.raises(DecodeError, match="no PNG signature"):
        dec.depth(compressed_raw(ser, "16UC1; compressedDepth", _depth_header() + b"\x00" * 20))
    with pytest.raises(UnsupportedEncodingError, match="not supported for depth"):
        dec.depth(compressed_raw(ser, "16UC1; compressedDepth rvl", _depth_header() + b"\x01" * 20))
    _, png8 = cv2.imencode(".png", np.zeros((4, 4), dtype=np.uint8))
    with pytest.raises(DecodeError, match="expected one 16-bit channel"):
        dec.depth(compressed_raw(ser, "16UC1; compressedDepth", _depth_header() + png8.tobytes()))


# -- odometry, commands, camera info --------------------------------------------------------------


def odom_raw(
    ser: str, topic: str, pos, quat, lin, ang, *, stamp=(2, 500), frame_id="world", child="body"
) -> RawMessage:
    store = _store(ser)
    t = store.types
    pose = t["geometry_msgs/msg/PoseWithCovariance"](
        pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=pos[0], y=pos[1], z=pos[2]),
            orientation=t["geometry_msgs/msg/Quaternion"](x=quat[0], y=quat[1], z=quat[2], w=quat[3]),
        ),
        covariance=np.zeros(36),
    )
    twist = t["geometry_msgs/msg/TwistWithCovariance"](
        twist=t["geometry_msgs/msg/Twist"](
            linear=t["geometry_msgs/msg/Vector3"](x=lin[0], y=lin[1], z=lin[2]),
            angular=t["geometry_msgs/msg/Vector3"](x=ang[0], y=ang[1], z=ang[2]),
        ),
        covariance=np.zeros(36),
    )
    msg = t["nav_msgs/msg/Odometry"](
        header=_header(store, stamp, frame_id), child_frame_id=child, pose=pose, twist=twist
    )
    typename = "nav_msgs/msg/Odometry"
    return RawMessage(topic, typename, _encoding(ser), 77, _serialize(store, msg, typename, ser))


@pytest.mark.parametrize("ser", SERIALIZATIONS)
def test_odometry_yaw_and_body_twist(ser: str) -> None:
    rot = Rotation.from_euler("ZYX", [2.5, 0.1, -0.2])
    quat = rot.as_quat()  # x, y, z, w
    raw = odom_raw(ser, "/odom", (1.0, 2.0, 3.0), quat, (0.4, -0.3, 0.2), (0.01, 0.02, 0.3))
    odom = decoder_for(ser, ("/odom", "nav_msgs/msg/Odometry")).odometry(raw)
    assert odom.yaw == pytest.approx(rot.as_euler("ZYX")[0], abs=1e-12)
    assert (odom.x, odom.y, odom.z) == (1.0, 2.0, 3.0)
    assert (odom.u, odom.v, odom.w) == (0.4, -0.3, 0.2)
    assert (odom.p, odom.q, odom.r) == (0.01, 0.02, 0.3)
    assert odom.twist_frame_in == "body"
    assert odom.t_ns == 2_000_000_500 and odom.record_ns == 77
    assert odom.frame_id == "world" and odom.child_frame_id == "body"
    assert odom.finite


@pytest.mark.parametrize("ser", ["ros1", "cdr"])
@pytest.mark.parametrize("mode", ["auto", "world"])
def test_dji_world_twist_converted_to_body(ser: str, mode: str) -> None:
    yaw = math.radians(30.0)
    quat = Rotation.from_euler("z", yaw).as_quat()
    world_v = np.array([1.0, 0.5, -0.2])
    topic = "/dji_sdk/odometry" if mode == "auto" else "/odom"
    raw = odom_raw(ser, topic, (0, 0, 0), quat, world_v, (0, 0, 0.1))
    odom = decoder_for(ser, (topic, "nav_msgs/msg/Odometry"), odom_twist_frame=mode).odometry(raw)
    # independent truth: rotate the world velocity into the body frame with R(yaw)^T
    body = Rotation.from_euler("z", yaw).inv().apply(world_v)
    assert (odom.u, odom.v, odom.w) == pytest.approx(tuple(body), abs=1e-12)
    assert odom.twist_frame_in == "world"
    # the DJI topic read with an explicit body convention is passed through
    forced = decoder_for(ser, (topic, "nav_msgs/msg/Odometry"), odom_twist_frame="body").odometry(raw)
    assert (forced.u, forced.v, forced.w) == tuple(world_v)


ODOM = "nav_msgs/msg/Odometry"


@pytest.mark.parametrize("ser", SERIALIZATIONS)
@pytest.mark.parametrize(("frame_id", "child"), [("", ""), ("a", "bc"), ("abc", "abcdefg"), ("world", "b")])
def test_odometry_fast_path_equals_generic(ser: str, frame_id: str, child: str) -> None:
    """The hand-written parser gives the record the generated deserializer gives (every string length
    mod 8, so every CDR alignment of the float64 fields), NaN and inf included."""
    rng = np.random.default_rng(len(frame_id) * 10 + len(child))
    for k in range(5):
        pos, lin, ang = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        if k == 4:
            pos[1], ang[2] = np.nan, -np.inf
        quat = Rotation.from_euler("ZYX", rng.uniform(-3, 3, 3)).as_quat()
        raw = odom_raw(
            ser, "/dji_sdk/odometry", pos, quat, lin, ang, stamp=(5, 7 + k), frame_id=frame_id, child=child
        )
        fast = decoder_for(ser, ("/dji_sdk/odometry", ODOM))
        generic = decoder_for(ser, ("/dji_sdk/odometry", ODOM))
        generic._fast[("/dji_sdk/odometry", ODOM, raw.encoding)] = False
        a, b = fast.odometry(raw), generic.odometry(raw)
        assert fast._fast[("/dji_sdk/odometry", ODOM, raw.encoding)] is True
        assert repr(a) == repr(b)  # every field, NaN compared as text
        assert (a.frame_id, a.child_frame_id) == (frame_id, child)


@pytest.mark.parametrize("ser", SERIALIZATIONS)
@pytest.mark.parametrize("change", ["cut", "extra"])
def test_odometry_fast_path_refuses_what_the_generic_path_refuses(ser: str, change: str) -> None:
    raw = odom_raw(ser, "/odom", (1, 2, 3), (0, 0, 0, 1), (0, 0, 0), (0, 0, 0))
    data = raw.data[:-9] if change == "cut" else raw.data + bytes(9)
    bad = RawMessage(raw.topic, raw.msgtype, raw.encoding, raw.log_time_ns, data)
    _refused_by_both_paths(ser, bad, "odometry")


def _refused_by_both_paths(ser: str, bad: RawMessage, method: str) -> None:
    """The hand-written parser and the generated deserializer both raise DecodeError on ``bad``."""
    for fast in (True, False):
        dec = decoder_for(ser, (bad.topic, bad.msgtype))
        dec._fast[(bad.topic, bad.msgtype, bad.encoding)] = fast
        with pytest.raises(DecodeError):
            getattr(dec, method)(bad)


def test_custom_odometry_definition_uses_generic_path() -> None:
    """A log whose Odometry differs from the standard one is not read by the hand-written parser."""
    text = ROS2.generate_msgdef(ODOM, ros_version=2)[0].replace(
        "string child_frame_id", "string child_frame_id\nuint8 quality", 1
    )
    assert "quality" in text
    topic = TopicInfo("/odom", ODOM, "cdr", 1, text, "msg", None)
    standard = TopicInfo("/odom", ODOM, "cdr", 1, ROS2.generate_msgdef(ODOM, ros_version=2)[0], "msg", None)
    probe = RawMessage("/odom", ODOM, "cdr", 0, b"")
    assert MessageDecoder([topic])._is_fast(probe, ODOM) is False
    assert MessageDecoder([standard])._is_fast(probe, ODOM) is True


def test_odometry_nan_is_kept() -> None:
    raw = odom_raw("cdr", "/odom", (np.nan, 0, 1), (0, 0, 0, 1), (0, np.inf, 0), (0, 0, 0))
    odom = decoder_for("cdr", ("/odom", "nav_msgs/msg/Odometry")).odometry(raw)
    assert math.isnan(odom.x) and math.isinf(odom.v)
    assert not odom.finite


def test_bad_twist_frame_option() -> None:
    from pvreplay.errors import ConfigError

    with pytest.raises(ConfigError, match="odom_twist_frame"):
        MessageDecoder([], odom_twist_frame="ned")


@pytest.mark.parametrize("ser", SERIALIZATIONS)
def test_twist_stamped_and_twist(ser: str) -> None:
    store = _store(ser)
    t = store.types
    twist = t["geometry_msgs/msg/Twist"](
        linear=t["geometry_msgs/msg/Vector3"](x=0.5, y=-0.1, z=0.2),
        angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.01, z=-0.3),
    )
    stamped = t["geometry_msgs/msg/TwistStamped"](header=_header(store, (9, 1), "body"), twist=twist)
    ts = "geometry_msgs/msg/TwistStamped"
    tw = "geometry_msgs/msg/Twist"
    dec = decoder_for(ser, ("/cmd_stamped", ts), ("/cmd", tw))
    a = dec.twist(RawMessage("/cmd_stamped", ts, _encoding(ser), 5, _serialize(store, stamped, ts, ser)))
    b = dec.twist(RawMessage("/cmd", tw, _encoding(ser), 5, _serialize(store, twist, tw, ser)))
    np.testing.assert_array_equal(a.as_array(), [0.5, -0.1, 0.2, 0.0, 0.01, -0.3])
    np.testing.assert_array_equal(b.as_array(), a.as_array())
    assert a.t_ns == 9_000_000_001
    assert b.t_ns == 5 == b.record_ns
    assert dec.header_stamp_ns(RawMessage("/cmd", tw, _encoding(ser), 5, b"")) is None


@pytest.mark.parametrize("ser", SERIALIZATIONS)
@pytest.mark.parametrize("frame_id", ["", "b", "body", "abcdefg"])
def test_twist_fast_path_equals_generic(ser: str, frame_id: str) -> None:
    store = _store(ser)
    t = store.types
    twist = t["geometry_msgs/msg/Twist"](
        linear=t["geometry_msgs/msg/Vector3"](x=0.5, y=np.nan, z=0.2),
        angular=t["geometry_msgs/msg/Vector3"](x=-np.inf, y=0.01, z=-0.3),
    )
    stamped = t["geometry_msgs/msg/TwistStamped"](header=_header(store, (9, 1), frame_id), twist=twist)
    for name, msg in (("geometry_msgs/msg/TwistStamped", stamped), ("geometry_msgs/msg/Twist", twist)):
        raw = RawMessage("/cmd", name, _encoding(ser), 5, _serialize(store, msg, name, ser))
        fast, generic = decoder_for(ser, ("/cmd", name)), decoder_for(ser, ("/cmd", name))
        generic._fast[("/cmd", name, raw.encoding)] = False
        assert repr(fast.twist(raw)) == repr(generic.twist(raw))
        assert fast._fast[("/cmd", name, raw.encoding)] is True
        for data in (raw.data[:-5], raw.data + bytes(9)):  # cut, or longer than its padding
            bad = RawMessage("/cmd", name, raw.encoding, 5, data)
            for dec in (fast, generic):
                with pytest.raises(DecodeError):
                    dec.twist(bad)


@pytest.mark.parametrize("ser", SERIALIZATIONS)
@pytest.mark.parametrize("d", [(), (0.1,), (0.1, -0.2, 0.0, 0.0, 0.01), tuple(0.5 * i for i in range(8))])
@pytest.mark.parametrize("model", ["", "plumb_bob", "equidistant"])
def test_camera_info_fast_path_equals_generic(ser: str, d: tuple[float, ...], model: str) -> None:
    """Every distortion length and model-name length, so every CDR alignment of the matrices."""
    raw = camera_info_raw(ser, [605.2, 0, 316.9, 0, 604.9, 243.2, 0, 0, 1], d, model)
    fast = decoder_for(ser, ("/info", "sensor_msgs/msg/CameraInfo"))
    generic = decoder_for(ser, ("/info", "sensor_msgs/msg/CameraInfo"))
    generic._fast[("/info", "sensor_msgs/msg/CameraInfo", raw.encoding)] = False
    a, b = fast.camera_info(raw), generic.camera_info(raw)
    assert fast._fast[("/info", "sensor_msgs/msg/CameraInfo", raw.encoding)] is True
    assert a == b and a.distortion == tuple(float(x) for x in d) and a.distortion_model == model
    for data in (raw.data[:-5], raw.data + bytes(9)):
        bad = RawMessage("/info", raw.msgtype, raw.encoding, 3, data)
        for dec in (fast, generic):
            with pytest.raises(DecodeError):
                dec.camera_info(bad)


def camera_info_raw(ser: str, k, d=(0.1, -0.2, 0.0, 0.0, 0.01), model: str = "plumb_bob") -> RawMessage:
    store = _store(ser)
    t = store.types
    kw = {"D": np.array(d), "K": np.array(k, float), "R": np.eye(3).ravel(), "P": np.zeros(12)}
    if store is ROS2:
        kw = {key.lower(): val for key, val in kw.items()}
    msg = t["sensor_msgs/msg/CameraInfo"](
        header=_header(store, (1, 0), "cam"),
        height=480,
        width=640,
        distortion_model=model,
        binning_x=0,
        binning_y=0,
        roi=t["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        ),
        **kw,
    )
    typename = "sensor_msgs/msg/CameraInfo"
    return RawMessage("/info", typename, _encoding(ser), 3, _serialize(store, msg, typename, ser))


@pytest.mark.parametrize("ser", SERIALIZATIONS)
def test_camera_info(ser: str) -> None:
    dec = decoder_for(ser, ("/info", "sensor_msgs/msg/CameraInfo"))
    cam = dec.camera_info(camera_info_raw(ser, [605.2, 0, 316.9, 0, 604.9, 243.2, 0, 0, 1]))
    assert (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy) == (640, 480, 605.2, 604.9, 316.9, 243.2)
    assert cam.source == "camera_info"
    assert cam.distortion_model == "plumb_bob"
    assert cam.distortion == (0.1, -0.2, 0.0, 0.0, 0.01)
    assert cam.frame_id == "cam"
    with pytest.raises(DecodeError, match="not calibrated"):
        dec.camera_info(camera_info_raw(ser, [0.0] * 9))


# -- stamps ------------------------------------------------------------------------------------


@pytest.mark.parametrize("ser", SERIALIZATIONS)
def test_header_stamp_and_zero_stamp_fallback(ser: str) -> None:
    dec = decoder_for(ser, ("/cam/image", IMAGE))
    raw = image_raw(ser, "mono8", bytes(4), 2, 2, 2, stamp=(12, 34))
    assert dec.header_stamp_ns(raw) == 12_000_000_034
    zero = image_raw(ser, "mono8", bytes(4), 2, 2, 2, stamp=(0, 0), log_time=555)
    assert dec.header_stamp_ns(zero) == 0
    assert dec.stamp_ns(zero) == 555
    assert dec.color(zero).t_ns == 555
    assert dec.header_stamp_ns(RawMessage("/cam/image", IMAGE, raw.encoding, 1, b"\x00\x01")) is None


def test_ros1_mcap_type_names() -> None:
    """ROS 1 MCAP names types ``pkg/Type``; they decode like ``pkg/msg/Type``."""
    text, md5 = ROS1.generate_msgdef(IMAGE)
    dec = MessageDecoder([TopicInfo("/cam", "sensor_msgs/Image", "ros1", 1, text, "msg", md5)])
    raw = image_raw("ros1", "mono8", bytes([1, 2, 3, 4]), 2, 2, 2, topic="/cam")
    raw = RawMessage("/cam", "sensor_msgs/Image", "ros1", 1, raw.data)
    np.testing.assert_array_equal(dec.color(raw).image[:, :, 0], [[1, 2], [3, 4]])
    assert dec.header_stamp_ns(raw) == 1700000000_123456789


# -- type store and check --------------------------------------------------------------------------

SERVICE_EVENT = """service_msgs/ServiceEventInfo info
BasicTypes_Request[<=1] request
BasicTypes_Response[<=1] response
---
bool ok
"""

CUSTOM_IDL = """module pv_msgs {
  module msg {
    struct Panel {
      double width;
      string name;
    };
  };
};
"""


def test_typestore_bad_definition_does_not_stop_others() -> None:
    image_text, _ = ROS2.generate_msgdef(IMAGE, ros_version=2)
    idl = "=" * 80 + "\nIDL: pv_msgs/msg/Panel\n" + CUSTOM_IDL
    topics = [
        TopicInfo("/svc/_service_event", "test_msgs/srv/BasicTypes_Event", "cdr", 1, SERVICE_EVENT, "msg"),
        TopicInfo("/cam", IMAGE, "cdr", 1, image_text, "msg"),
        TopicInfo("/panel", "pv_msgs/msg/Panel", "cdr", 1, idl, "idl"),
    ]
    store = build_typestore(topics)
    assert "test_msgs/srv/msg/BasicTypes_Event" in store.problems or any(
        "BasicTypes_Event" in k for k in store.problems
    )
    assert store.defaults == {"cdr": "ros2_humble"}
    assert ("cdr", IMAGE) in store.from_log
    assert ("cdr", "pv_msgs/msg/Panel") in store.from_log
    panel = ROS2.types.get("pv_msgs/msg/Panel")
    assert panel is None  # the peer default store does not know it; ours does from the IDL
    # serialize the custom type by hand: CDR LE, float64 aligned to 8, then a string
    body = struct.pack("<d", 2.25) + struct.pack("<I", 4) + b"row\x00"
    msg = store.deserialize(RawMessage("/panel", "pv_msgs/msg/Panel", "cdr", 0, b"\x00\x01\x00\x00" + body))
    assert (msg.width, msg.name) == (2.25, "row")
    dec = MessageDecoder(topics)
    dec.check(topics[1], "color")
    with pytest.raises(
        MessageDefinitionError, match=r"stores no definition for it \(its definition could not"
    ):
        dec.check(topics[0], "color")


def test_check_errors() -> None:
    topics = [
        TopicInfo("/cam", IMAGE, "cdr", 3),
        TopicInfo("/odom", "nav_msgs/msg/Odometry", "cdr", 3),
        TopicInfo("/custom", "acme_msgs/msg/Frame", "cdr", 3),
        TopicInfo("/json", IMAGE, "json", 3),
        TopicInfo("/odd", IMAGE, "ros1", 3, "uint32 height\nuint32 width\n", "msg"),
    ]
    dec = MessageDecoder(topics, path="log.mcap")
    dec.check(topics[0], "color")  # no definition stored, but the default store has one
    dec.check(topics[0], "depth")
    dec.check(topics[1], "odom")
    with pytest.raises(
        MessageDefinitionError, match=r"^log\.mcap: topic /odom has type .* cannot be used as color"
    ):
        dec.check(topics[1], "color")
    with pytest.raises(MessageDefinitionError) as err:
        dec.check(topics[2], "color")
    assert "acme_msgs/msg/Frame" in str(err.value) and "/custom" in str(err.value)
    assert "the log stores no definition for it" in str(err.value)
    with pytest.raises(UnsupportedEncodingError, match="serialization 'json'"):
        dec.check(topics[3], "color")
    with pytest.raises(MessageDefinitionError, match="lacks the fields header, encoding"):
        dec.check(topics[4], "color")
    with pytest.raises(ValueError, match="unknown kind"):
        dec.check(topics[0], "lidar")


def test_unknown_type_at_decode_is_definition_error() -> None:
    dec = MessageDecoder([TopicInfo("/x", "acme_msgs/msg/Blob", "cdr", 1)], path="a.bag")
    with pytest.raises(MessageDefinitionError, match="stores no definition"):
        dec.types.deserialize(RawMessage("/x", "acme_msgs/msg/Blob", "cdr", 0, b"\x00\x01\x00\x00"))
    with pytest.raises(DecodeError, match=r"^/x: std_msgs/msg/String: "):
        dec.types.deserialize(RawMessage("/x", "std_msgs/msg/String", "cdr", 0, b"\x00\x01\x00\x00\xff"))


@pytest.mark.parametrize("ser", SERIALIZATIONS)
@pytest.mark.parametrize("kind", ["color", "depth", "compressed", "compressed_depth"])
def test_damaged_messages_raise_only_pvreplay_errors(ser: str, kind: str) -> None:
    """Random cuts and byte flips: a clean error or a decoded record, never anything else."""
    from pvreplay.errors import PvreplayError

    rng = np.random.default_rng(zlib.crc32(f"{ser}/{kind}".encode()))
    if kind in ("color", "depth"):
        enc = "bgr8" if kind == "color" else "16UC1"
        raw = image_raw(ser, enc, bytes(range(72)), 4, 6, 18 if kind == "color" else 12)
        topics = [("/cam/image", IMAGE)]
    else:
        img = np.zeros((8, 8), np.uint16) if kind == "compressed_depth" else np.zeros((8, 8, 3), np.uint8)
        _, png = cv2.imencode(".png", img)
        header = _depth_header() if kind == "compressed_depth" else b""
        fmt = "16UC1; compressedDepth" if kind == "compressed_depth" else "png"
        raw = compressed_raw(ser, fmt, header + png.tobytes())
        topics = [("/cam/compressed", COMPRESSED)]
    dec = decoder_for(ser, *topics)
    decode = dec.depth if "depth" in kind else dec.color
    for _ in range(150):
        data = bytearray(raw.data)
        if rng.random() < 0.5:
            data = data[: int(rng.integers(0, len(data)))]
        for _ in range(int(rng.integers(1, 4))):
            if data:
                data[int(rng.integers(0, len(data)))] = int(rng.integers(0, 256))
        try:
            decode(RawMessage(raw.topic, raw.msgtype, raw.encoding, 1, bytes(data)))
        except PvreplayError as exc:
            assert "\n" not in str(exc)


def test_empty_definition_text_falls_back_to_default() -> None:
    """Some writers store "" for "no definition": a known type must keep its default layout."""
    raw = image_raw("cdr", "mono8", bytes([9, 8, 7, 6]), 2, 2, 2)
    dec = MessageDecoder([TopicInfo("/cam/image", IMAGE, "cdr", 1, "", "msg")])
    np.testing.assert_array_equal(dec.color(raw).image[:, :, 0], [[9, 8], [7, 6]])
    empty = MessageDecoder([TopicInfo("/e", "acme_msgs/msg/Empty", "cdr", 1, "", "msg")])
    assert empty.types.has_type("acme_msgs/msg/Empty", "cdr")


# -- labelled float64 arrays (the simulator's truth and loop state) --------------------------

FLOAT_ARRAY = "std_msgs/msg/Float64MultiArray"


def float_array_raw(ser: str, labels: list[str], data: list[float], topic: str = "/truth") -> RawMessage:
    store = _store(ser)
    t = store.types
    dims = [t["std_msgs/msg/MultiArrayDimension"](label=s, size=1, stride=1) for s in labels]
    msg = t[FLOAT_ARRAY](
        layout=t["std_msgs/msg/MultiArrayLayout"](dim=dims, data_offset=3),
        data=np.asarray(data, dtype=np.float64),
    )
    return RawMessage(topic, FLOAT_ARRAY, _encoding(ser), 5, _serialize(store, msg, FLOAT_ARRAY, ser))


@pytest.mark.parametrize("ser", SERIALIZATIONS)
@pytest.mark.parametrize("n_dims", [0, 1, 2, 5])
def test_float64_array_fast_path_equals_generic(ser: str, n_dims: int) -> None:
    """The hand-written parser gives the labels and values of the generated deserializer, for every
    label length mod 8 (so every CDR alignment of the float64 data) and 0 to 3 values, NaN included."""
    for first in range(9):
        labels = ["x" * first, *(f"left_{k}" * (k % 3) for k in range(n_dims - 1))][:n_dims]
        for n in range(4):
            data = [float(k) - 0.25 for k in range(n)]
            if n == 3:
                data[1] = math.nan
            raw = float_array_raw(ser, labels, data)
            fast = decoder_for(ser, ("/truth", FLOAT_ARRAY))
            generic = decoder_for(ser, ("/truth", FLOAT_ARRAY))
            generic._fast[("/truth", FLOAT_ARRAY, raw.encoding)] = False
            a, b = fast.float64_array(raw), generic.float64_array(raw)
            assert fast._fast[("/truth", FLOAT_ARRAY, raw.encoding)] is True
            assert repr(a) == repr(b) == repr((tuple(labels), tuple(data)))  # NaN compared as text


@pytest.mark.parametrize("ser", SERIALIZATIONS)
@pytest.mark.parametrize("change", ["cut", "extra", "dims", "in_layout"])
def test_float64_array_fast_path_refuses_what_the_generic_path_refuses(ser: str, change: str) -> None:
    raw = float_array_raw(ser, ["left_vx", "left_vy"], [1.0, 2.0])
    data = bytearray(raw.data)
    if change == "cut":
        data = data[:-5]
    elif change == "in_layout":  # after the same layout was read whole (the decoder remembers it)
        decoder_for(ser, ("/truth", FLOAT_ARRAY)).float64_array(raw)
        data = data[:14]
    elif change == "extra":
        data += bytes(9)
    else:  # a dimension count no message of this size can hold
        start = 0 if ser == "ros1" else 4
        data[start : start + 4] = struct.pack("<I" if ser != "cdr_be" else ">I", 2**31)
    bad = RawMessage(raw.topic, raw.msgtype, raw.encoding, raw.log_time_ns, bytes(data))
    _refused_by_both_paths(ser, bad, "float64_array")


def test_custom_float64_array_definition_uses_generic_path() -> None:
    text = ROS2.generate_msgdef(FLOAT_ARRAY, ros_version=2)[0].replace(
        "uint32 stride", "uint32 stride\nint8 x", 1
    )
    assert "int8 x" in text
    probe = RawMessage("/truth", FLOAT_ARRAY, "cdr", 0, b"")
    assert (
        MessageDecoder([TopicInfo("/truth", FLOAT_ARRAY, "cdr", 1, text, "msg", None)])._is_fast(
            probe, FLOAT_ARRAY
        )
        is False
    )
    assert decoder_for("cdr", ("/truth", FLOAT_ARRAY))._is_fast(probe, FLOAT_ARRAY) is True
    with pytest.raises(MessageDefinitionError):  # another type on the topic
        decoder_for("cdr", ("/truth", ODOM)).float64_array(RawMessage("/truth", ODOM, "cdr", 0, b""))
