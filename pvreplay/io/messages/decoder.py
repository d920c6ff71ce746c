"""Decoding ROS messages into pvreplay's frozen records (images, odometry, commands, intrinsics).

Images dominate the cost of a replay, so ``sensor_msgs/Image`` and ``CompressedImage`` with
the standard definition are parsed here straight from the serialized bytes (ROS 1 or CDR)
and the pixels are returned as ``numpy`` views of the message buffer, without copying.
Such views are read-only whenever the reader handed out ``bytes``; callers that want to
draw into an image must copy it first. Everything else, and images whose definition in
the log is not the standard one, goes through the generic rosbags type store
(``io.messages.typestore``), which decodes custom types from the log's own definitions, or
from ``--msg-path``, a workspace or pvreplay's shipped ones where the log has none.

Every per-message defect raises ``DecodeError`` (one line: topic, type, why): the
synchroniser turns it into a frame status. ``MessageDefinitionError`` and
``UnsupportedEncodingError`` mean the topic cannot be used at all and are fatal.
"""

from __future__ import annotations

import functools
import logging
import math
import struct
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple, TypeVar

import numpy as np

from pvreplay.errors import ConfigError, DecodeError, MessageDefinitionError, UnsupportedEncodingError
from pvreplay.io.messages.image_guard import (
    DEFAULT_MAX_IMAGE_PX,
    LIBJPEG_DAMAGE,
    check_size,
    codec_messages,
    header_size,
)
from pvreplay.io.messages.msgpath import DefinitionSearch
from pvreplay.io.messages.typestore import DefinitionSource, TypeStore, build_typestore, normalize_msgtype
from pvreplay.records import (
    CameraIntrinsics,
    ColorImage,
    DepthImage,
    Odometry,
    RawMessage,
    TopicInfo,
    TwistCommand,
)

_T = TypeVar("_T")
log = logging.getLogger(__name__)

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
ODOMETRY = "nav_msgs/msg/Odometry"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
TWIST = "geometry_msgs/msg/Twist"
HEADER = "std_msgs/msg/Header"
FLOAT64_ARRAY = "std_msgs/msg/Float64MultiArray"

#: ROS 1 md5sums of the standard definitions, trusted by the fast parsers.
STANDARD_MD5 = {
    IMAGE: "060021388200f6f0f447d0fcd9c64743",
    COMPRESSED: "8f7a12909da2c9d3332d540a0977563f",
    ODOMETRY: "cd5e73d190d741a2f92e81eda573aca7",
    CAMERA_INFO: "c9a58c1b0b154e0e6da7578cb991d214",
    TWIST_STAMPED: "98d34b0043a2093cf9d9345ab6eef12e",
    TWIST: "9f195f881246fdfa2798d1d3eebca84a",
    FLOAT64_ARRAY: "4b7d974086d4060e7db4613a7e6c3ba4",
}

#: Image encodings decoded as color (lower case) -> channels in the message.
COLOR_ENCODINGS: dict[str, int] = {
    "bgr8": 3,
    "8uc3": 3,
    "rgb8": 3,
    "bgra8": 4,
    "rgba8": 4,
    "mono8": 1,
    "8uc1": 1,
}
#: Image encodings decoded as depth: encoding -> numpy dtype (little-endian spelling).
DEPTH_ENCODINGS: dict[str, str] = {"16uc1": "<u2", "mono16": "<u2", "32fc1": "<f4"}

#: Message types accepted for each role of ``check``.
KIND_TYPES: dict[str, tuple[str, ...]] = {
    "color": (IMAGE, COMPRESSED),
    "depth": (IMAGE, COMPRESSED),
    "odom": (ODOMETRY,),
    "cmd": (TWIST_STAMPED, TWIST),
    "camera_info": (CAMERA_INFO,),
}
#: Fields the decoders read, checked against the log's definition by ``check``.
_REQUIRED_FIELDS: dict[str, tuple[str, ...]] = {
    IMAGE: ("header", "height", "width", "encoding", "is_bigendian", "step", "data"),
    COMPRESSED: ("header", "format", "data"),
    CAMERA_INFO: ("header", "height", "width", "distortion_model", "d", "k"),
    ODOMETRY: ("header", "child_frame_id", "pose", "twist"),
    TWIST_STAMPED: ("header", "twist"),
    TWIST: ("linear", "angular"),
}

DJI_ODOMETRY_TOPIC = "/dji_sdk/odometry"
TWIST_FRAMES = ("auto", "world", "body")

_JPEG_MAGIC = b"\xff\xd8\xff"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_COMPRESSED_DEPTH_HEADER = 12  # int32 format enum + float32 depthQuantA + float32 depthQuantB
_LITTLE = sys.byteorder == "little"

_U32x2 = struct.Struct("<II")
_U32x3 = struct.Struct("<III")
_ROS1_TAIL = struct.Struct("<BII")  # is_bigendian, step, data length (no alignment in ROS 1)
_CDR = {
    True: (struct.Struct("<iII"), struct.Struct("<III"), struct.Struct("<II"), struct.Struct("<I")),
    False: (struct.Struct(">iII"), struct.Struct(">III"), struct.Struct(">II"), struct.Struct(">I")),
}
_CDR_STAMP = {True: struct.Struct("<iI"), False: struct.Struct(">iI")}
_DEPTH_PARAMS = struct.Struct("<iff")
#: Pose (position, orientation) and twist (linear, angular) of an Odometry, by byte order.
_POSE7 = {True: struct.Struct("<7d"), False: struct.Struct(">7d")}
_TWIST6 = {True: struct.Struct("<6d"), False: struct.Struct(">6d")}
_COVARIANCE = 36 * 8  # float64[36], skipped
#: CameraInfo: K (float64[9]) and, after R and P (float64[21] skipped), its tail
#: (binning_x, binning_y, roi x_offset, y_offset, height, width: uint32; do_rectify: bool).
_K9 = {True: struct.Struct("<9d"), False: struct.Struct(">9d")}
_RP = 21 * 8
_INFO_TAIL = 6 * 4 + 1


class _ImageFields(NamedTuple):
    """The parts of a ``sensor_msgs/Image`` the decoders need; ``data`` may be a view."""

    sec: int
    nsec: int
    frame_id: str
    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: Any


class _CompressedFields(NamedTuple):
    """The parts of a ``sensor_msgs/CompressedImage`` the decoders need."""

    sec: int
    nsec: int
    frame_id: str
    format: str
    data: Any


class _OdometryFields(NamedTuple):
    """The parts of a ``nav_msgs/Odometry`` the decoder needs (the covariances are skipped)."""

    sec: int
    nsec: int
    frame_id: str
    child_frame_id: str
    pose: tuple[float, ...]  # position x, y, z, orientation x, y, z, w
    twist: tuple[float, ...]  # linear x, y, z, angular x, y, z


class _CameraInfoFields(NamedTuple):
    """The parts of a ``sensor_msgs/CameraInfo`` the decoder needs."""

    sec: int
    nsec: int
    frame_id: str
    height: int
    width: int
    distortion_model: str
    d: tuple[float, ...]
    k: tuple[float, ...]


# -- fast parsers of the standard image, odometry, camera info, twist and float64 array types


def _text(buf: memoryview, start: int, length: int) -> str:
    return str(buf[start : start + length], "utf-8", "replace")


def _payload(buf: memoryview, pos: int, length: int) -> memoryview:
    data = buf[pos : pos + length]
    if len(data) != length:
        raise DecodeError(f"message truncated: its data declares {length} bytes, {len(data)} present")
    return data


def _header_ros1(buf: memoryview) -> tuple[int, int, str, int]:
    """``std_msgs/Header`` (seq, stamp, frame_id) of ROS 1: sec, nsec, frame_id, next offset."""
    sec, nsec, n = _U32x3.unpack_from(buf, 4)
    return sec, nsec, _text(buf, 16, n), 16 + n


def _header_cdr(body: memoryview, s_stamp: struct.Struct) -> tuple[int, int, str, int]:
    """``std_msgs/Header`` (stamp, frame_id) in CDR: sec, nsec, frame_id, next 4-aligned offset."""
    sec, nsec, n = s_stamp.unpack_from(body, 0)
    return sec, nsec, _text(body, 12, max(n - 1, 0)), (12 + n + 3) & ~3


def _parse_image_ros1(buf: memoryview) -> _ImageFields:
    """ROS 1 layout: seq, stamp, frame_id, height, width, encoding, is_bigendian, step, data."""
    sec, nsec, frame_id, pos = _header_ros1(buf)
    height, width, n = _U32x3.unpack_from(buf, pos)
    encoding = _text(buf, pos + 12, n)
    pos += 12 + n
    big, step, n = _ROS1_TAIL.unpack_from(buf, pos)
    data = _payload(buf, pos + 9, n)
    return _ImageFields(sec, nsec, frame_id, height, width, encoding, big, step, data)


def _cdr_body(buf: memoryview) -> tuple[memoryview, bool]:
    """The CDR body after the 4-byte encapsulation header, and whether it is little-endian."""
    if len(buf) < 4 or buf[0] != 0 or buf[1] > 1:
        raise DecodeError("invalid or unsupported CDR encapsulation header")
    return buf[4:], buf[1] == 1


def _parse_image_cdr(buf: memoryview) -> _ImageFields:
    """CDR layout: fields aligned to their size, relative to the byte after the encapsulation."""
    body, little = _cdr_body(buf)
    s_stamp, s_three, s_two, _ = _CDR[little]
    sec, nsec, frame_id, pos = _header_cdr(body, s_stamp)
    height, width, n = s_three.unpack_from(body, pos)
    encoding = _text(body, pos + 12, max(n - 1, 0))
    pos += 12 + n
    big = body[pos]
    pos = (pos + 1 + 3) & ~3
    step, n = s_two.unpack_from(body, pos)
    data = _payload(body, pos + 8, n)
    return _ImageFields(sec, nsec, frame_id, height, width, encoding, big, step, data)


def _string_ros1(buf: memoryview, pos: int) -> tuple[str, int]:
    """A ROS 1 string at ``pos`` (uint32 length, bytes): the text and the offset after it."""
    (n,) = struct.unpack_from("<I", buf, pos)
    return _text(buf, pos + 4, n), pos + 4 + n


def _string_cdr(body: memoryview, pos: int, s_one: struct.Struct) -> tuple[str, int]:
    """A CDR string at 4-aligned ``pos`` (uint32 length with the NUL, bytes): text, offset after it."""
    (n,) = s_one.unpack_from(body, pos)
    return _text(body, pos + 4, max(n - 1, 0)), pos + 4 + n


def _parse_compressed_ros1(buf: memoryview) -> _CompressedFields:
    sec, nsec, frame_id, pos = _header_ros1(buf)
    fmt, pos = _string_ros1(buf, pos)
    (n,) = struct.unpack_from("<I", buf, pos)
    return _CompressedFields(sec, nsec, frame_id, fmt, _payload(buf, pos + 4, n))


def _parse_compressed_cdr(buf: memoryview) -> _CompressedFields:
    body, little = _cdr_body(buf)
    s_stamp, _, _, s_one = _CDR[little]
    sec, nsec, frame_id, pos = _header_cdr(body, s_stamp)
    fmt, pos = _string_cdr(body, pos, s_one)
    pos = (pos + 3) & ~3
    (n,) = s_one.unpack_from(body, pos)
    return _CompressedFields(sec, nsec, frame_id, fmt, _payload(body, pos + 4, n))


def _parse_odometry_ros1(buf: memoryview) -> _OdometryFields:
    """ROS 1 layout: header, child_frame_id, pose, covariance, twist, covariance; no padding."""
    sec, nsec, frame_id, pos = _header_ros1(buf)
    child, pos = _string_ros1(buf, pos)
    pose = _POSE7[True].unpack_from(buf, pos)
    pos += 56 + _COVARIANCE
    twist = _TWIST6[True].unpack_from(buf, pos)
    _exact_end(pos + 48 + _COVARIANCE, len(buf), 0)
    return _OdometryFields(sec, nsec, frame_id, child, pose, twist)


def _parse_odometry_cdr(buf: memoryview) -> _OdometryFields:
    """CDR layout: the float64 fields start 8-aligned after the two strings."""
    body, little = _cdr_body(buf)
    s_stamp, _, _, s_one = _CDR[little]
    sec, nsec, frame_id, pos = _header_cdr(body, s_stamp)
    child, pos = _string_cdr(body, pos, s_one)
    pos = (pos + 7) & ~7
    pose = _POSE7[little].unpack_from(body, pos)
    pos += 56 + _COVARIANCE
    twist = _TWIST6[little].unpack_from(body, pos)
    _exact_end(pos + 48 + _COVARIANCE, len(body), 3)
    return _OdometryFields(sec, nsec, frame_id, child, pose, twist)


def _exact_end(end: int, size: int, padding: int) -> None:
    """As rosbags checks: a message is its fields, followed by at most ``padding`` bytes."""
    if not end <= size <= end + padding:
        raise DecodeError(f"message size mismatch: its fields take {end} bytes, {size} present")


def _parse_camera_info_ros1(buf: memoryview) -> _CameraInfoFields:
    """ROS 1 layout: header, height, width, distortion_model, D, K, R, P, binning, roi."""
    sec, nsec, frame_id, pos = _header_ros1(buf)
    height, width, n = _U32x3.unpack_from(buf, pos)
    model = _text(buf, pos + 12, n)
    pos += 12 + n
    (count,) = struct.unpack_from("<I", buf, pos)
    d = struct.unpack_from(f"<{count}d", buf, pos + 4)
    pos += 4 + 8 * count
    k = _K9[True].unpack_from(buf, pos)
    _exact_end(pos + 72 + _RP + _INFO_TAIL, len(buf), 0)
    return _CameraInfoFields(sec, nsec, frame_id, height, width, model, d, k)


def _parse_camera_info_cdr(buf: memoryview) -> _CameraInfoFields:
    """CDR layout: as ROS 1 without seq, each field aligned to its size after the encapsulation."""
    body, little = _cdr_body(buf)
    s_stamp, s_three, _, s_one = _CDR[little]
    sec, nsec, frame_id, pos = _header_cdr(body, s_stamp)
    height, width, n = s_three.unpack_from(body, pos)
    model = _text(body, pos + 12, max(n - 1, 0))
    pos = (pos + 12 + n + 3) & ~3
    (count,) = s_one.unpack_from(body, pos)
    pos = (pos + 4 + 7) & ~7
    d = struct.unpack_from(f"{'<' if little else '>'}{count}d", body, pos)
    pos += 8 * count
    k = _K9[little].unpack_from(body, pos)
    _exact_end(pos + 72 + _RP + _INFO_TAIL, len(body), 3)
    return _CameraInfoFields(sec, nsec, frame_id, height, width, model, d, k)


def _parse_twist_stamped_ros1(buf: memoryview) -> tuple[int, int, tuple[float, ...]]:
    sec, nsec, _, pos = _header_ros1(buf)
    twist = _TWIST6[True].unpack_from(buf, pos)
    _exact_end(pos + 48, len(buf), 0)
    return sec, nsec, twist


def _parse_twist_stamped_cdr(buf: memoryview) -> tuple[int, int, tuple[float, ...]]:
    body, little = _cdr_body(buf)
    sec, nsec, _, pos = _header_cdr(body, _CDR[little][0])
    pos = (pos + 7) & ~7
    twist = _TWIST6[little].unpack_from(body, pos)
    _exact_end(pos + 48, len(body), 3)
    return sec, nsec, twist


def _parse_twist_ros1(buf: memoryview) -> tuple[int, int, tuple[float, ...]]:
    _exact_end(48, len(buf), 0)
    return 0, 0, _TWIST6[True].unpack_from(buf, 0)


def _parse_twist_cdr(buf: memoryview) -> tuple[int, int, tuple[float, ...]]:
    body, little = _cdr_body(buf)
    _exact_end(48, len(body), 3)
    return 0, 0, _TWIST6[little].unpack_from(body, 0)


_FloatArray = tuple[tuple[str, ...], tuple[float, ...]]
"""The dimension labels and the values of a ``std_msgs/Float64MultiArray``."""
#: Bytes a dimension takes at least: an empty label's length field, size and stride.
_DIM_MIN = 12


def _dim_count(count: int, size: int) -> int:
    """A dimension count the message can hold (a corrupt one would loop over garbage)."""
    if count * _DIM_MIN > size:
        raise DecodeError(f"message truncated: {count} array dimensions declared in {size} bytes")
    return count


#: The last layout read per serialization (``ros1``, CDR little / big endian): its bytes and
#: labels. A topic repeats one layout in every message (the simulator's truth has 18 labels,
#: whose parse was most of the message's), so one comparison of bytes replaces it.
_LAST_LAYOUT: dict[str, tuple[bytes, tuple[str, ...]]] = {}


def _remembered(key: str, buf: memoryview) -> tuple[tuple[str, ...], int] | None:
    last = _LAST_LAYOUT.get(key)
    if last is None or buf[: len(last[0])] != last[0]:
        return None
    return last[1], len(last[0])  # the same bytes parse to the same labels and end


def _array_layout(buf: memoryview, key: str, s_one: struct.Struct) -> tuple[tuple[str, ...], int]:
    """``MultiArrayLayout`` (dim[]: label, size, stride; data_offset) at the start of ``buf``.

    ``key`` is the serialization (``ros1``, ``cdr``, ``cdr_be``); CDR aligns each field to its
    size, ROS 1 packs them. Returns the labels and the offset after the layout.
    """
    known = _remembered(key, buf)
    if known is not None:
        return known
    cdr = key != "ros1"
    (count,) = s_one.unpack_from(buf, 0)
    pos = 4
    labels = []
    for _ in range(_dim_count(count, len(buf))):
        label, pos = _string_cdr(buf, pos, s_one) if cdr else _string_ros1(buf, pos)
        labels.append(label)
        pos = (((pos + 3) & ~3) if cdr else pos) + 8  # size, stride
    pos += 4  # data_offset
    if pos > len(buf):
        raise DecodeError("message truncated in its array layout")
    _LAST_LAYOUT[key] = (bytes(buf[:pos]), tuple(labels))
    return tuple(labels), pos


def _parse_float64_array_ros1(buf: memoryview) -> _FloatArray:
    """ROS 1 layout: the array layout, then data[] (uint32 count, float64 values); no padding."""
    labels, pos = _array_layout(buf, "ros1", _CDR[True][3])
    (n,) = struct.unpack_from("<I", buf, pos)
    data = struct.unpack_from(f"<{n}d", buf, pos + 4)
    _exact_end(pos + 4 + 8 * n, len(buf), 0)
    return labels, data


def _parse_float64_array_cdr(buf: memoryview) -> _FloatArray:
    """CDR layout: as ROS 1, each field aligned to its size after the encapsulation."""
    body, little = _cdr_body(buf)
    s_one = _CDR[little][3]
    labels, pos = _array_layout(body, "cdr" if little else "cdr_be", s_one)
    (n,) = s_one.unpack_from(body, pos)
    pos += 4
    if n:  # the values are 8-aligned; an empty sequence ends at its count
        pos = (pos + 7) & ~7
    data = struct.unpack_from(f"{'<' if little else '>'}{n}d", body, pos)
    _exact_end(pos + 8 * n, len(body), 3)
    return labels, data


# -- pixel layouts -------------------------------------------------------------------------


_DTYPES: dict[tuple[str, bool], np.dtype] = {}


def _dtype(code: str, big: bool) -> np.dtype:
    """The numpy dtype of a pixel channel in the message's byte order (cached: this is hot)."""
    dt = _DTYPES.get((code, big))
    if dt is None:
        dt = np.dtype(code)
        if dt.itemsize > 1:
            dt = dt.newbyteorder(">" if big else "<")
        _DTYPES[(code, big)] = dt
    return dt


def _pixels(img: _ImageFields, code: str, channels: int) -> np.ndarray:
    """A (H, W[, C]) view of the pixel bytes honouring ``step`` padding and ``is_bigendian``.

    The view shares memory with the message (read-only when the message is ``bytes``);
    a copy is made only to swap byte order or to align multi-byte pixels.
    """
    dt = _dtype(code, bool(img.is_bigendian))
    bpp = dt.itemsize * channels
    h, w, step = img.height, img.width, img.step
    if h == 0 or w == 0:
        raise DecodeError(f"empty image ({w}x{h})")
    if step < w * bpp:
        raise DecodeError(f"step {step} is smaller than width {w} x {bpp} bytes per pixel")
    size = len(img.data) if not isinstance(img.data, np.ndarray) else img.data.nbytes
    if size < h * step:
        raise DecodeError(f"image data is {size} bytes, shorter than height*step = {h}*{step} = {h * step}")
    shape = (h, w, channels) if channels > 1 else (h, w)
    if step == w * bpp:
        arr = np.ndarray(shape, dtype=dt, buffer=img.data)
    else:
        strides = (step, bpp, dt.itemsize) if channels > 1 else (step, bpp)
        arr = np.ndarray(shape, dtype=dt, buffer=img.data, strides=strides)
    if dt.itemsize == 1:
        return arr
    if not dt.isnative:
        return arr.astype(dt.newbyteorder("="))
    if not arr.flags.aligned:
        return arr.copy()
    return arr


@functools.cache
def _cv2() -> Any:
    """OpenCV, imported on first use so that importing this module stays light."""
    import cv2

    return cv2


@functools.cache
def _to_bgr() -> dict[str, int]:
    cv2 = _cv2()
    return {
        "rgb8": cv2.COLOR_RGB2BGR,
        "bgra8": cv2.COLOR_BGRA2BGR,
        "rgba8": cv2.COLOR_RGBA2BGR,
        "mono8": cv2.COLOR_GRAY2BGR,
        "8uc1": cv2.COLOR_GRAY2BGR,
    }


def _color_from_image(img: _ImageFields, topic: str) -> np.ndarray:
    enc = img.encoding
    channels = COLOR_ENCODINGS.get(enc)
    if channels is None:
        enc = enc.lower()
        channels = COLOR_ENCODINGS.get(enc)
    if channels is None:
        raise UnsupportedEncodingError(
            f"topic {topic}: image encoding {img.encoding!r} is not supported for color; "
            f"supported: {', '.join(COLOR_ENCODINGS)} and CompressedImage jpeg/png"
        )
    arr = _pixels(img, "u1", channels)
    if enc in ("bgr8", "8uc3"):
        return arr
    return _cv2().cvtColor(arr, _to_bgr()[enc])


def metres_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """Float metres -> uint16 millimetres; NaN, inf, negative and zero give 0 (no measurement)."""
    m = np.asarray(depth_m, dtype=np.float64)
    with np.errstate(invalid="ignore", over="ignore"):
        mm = np.rint(m * 1000.0)
        mm[~np.isfinite(mm) | (mm < 0)] = 0
    return np.minimum(mm, 65535).astype(np.uint16)


def _depth_from_image(img: _ImageFields, topic: str) -> np.ndarray:
    enc = img.encoding.lower()
    dtype = DEPTH_ENCODINGS.get(enc)
    if dtype is None:
        raise UnsupportedEncodingError(
            f"topic {topic}: image encoding {img.encoding!r} is not supported for depth; "
            f"supported: 16UC1, mono16, 32FC1 and CompressedImage compressedDepth png"
        )
    arr = _pixels(img, dtype, 1)
    if enc == "32fc1":
        return metres_to_mm(arr)
    return arr


def _sniff(data: Any) -> str | None:
    head = bytes(data[:8])
    if head.startswith(_JPEG_MAGIC):
        return "jpeg"
    if head == _PNG_MAGIC:
        return "png"
    return None


def _imdecode(data: Any, flags: int, max_px: int = DEFAULT_MAX_IMAGE_PX) -> np.ndarray:
    """``cv2.imdecode`` after the size check of the header; libjpeg's complaints become errors.

    libjpeg decodes a damaged JPEG as far as it can and only prints "Corrupt JPEG data: ..."
    on the process's stderr (OpenCV keeps libjpeg's default message handler), so those
    lines are caught (``codec_messages``) and turned into a ``DecodeError``: a partly
    decoded frame must not pass as ``ok``. Any other codec text becomes a logged warning.
    """
    cv2 = _cv2()
    check_size(header_size(data), max_px)
    try:
        with codec_messages() as said:
            img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), flags)
    except cv2.error as exc:
        raise DecodeError(f"compressed image payload could not be decoded: {exc}") from None
    damage = [line for line in said if line.startswith(LIBJPEG_DAMAGE)]
    for line in said:
        if line not in damage:
            log.warning("image codec: %s", line)
    if damage:
        raise DecodeError(f"damaged JPEG data, decoded only in part (libjpeg: {damage[0]})")
    if img is None:
        raise DecodeError("compressed image payload could not be decoded")
    return img


def _color_from_compressed(
    msg: _CompressedFields, topic: str, max_px: int = DEFAULT_MAX_IMAGE_PX
) -> tuple[np.ndarray, str]:
    kind = _sniff(msg.data)
    if kind is None:
        fmt = msg.format.lower()
        if "compresseddepth" in fmt or not any(k in fmt for k in ("jpeg", "jpg", "png")):
            raise UnsupportedEncodingError(
                f"topic {topic}: compressed format {msg.format!r} is not supported for color; "
                "supported: jpeg, png"
            )
        raise DecodeError(f"compressed payload ({msg.format!r}) has no JPEG or PNG signature")
    return _imdecode(msg.data, _cv2().IMREAD_COLOR, max_px), kind


def _depth_from_compressed(
    msg: _CompressedFields, topic: str, max_px: int = DEFAULT_MAX_IMAGE_PX
) -> tuple[np.ndarray, str]:
    """Decode ``compressedDepth`` (image_transport_plugins' convention) or a plain 16-bit PNG.

    The 12-byte ConfigHeader's format enum differs between ROS distributions, so the PNG
    payload is found by its signature and 32FC1 is recognised by the format string.
    """
    fmt = msg.format.lower()
    data = msg.data
    quant: tuple[float, float] | None = None
    if bytes(data[_COMPRESSED_DEPTH_HEADER : _COMPRESSED_DEPTH_HEADER + 8]) == _PNG_MAGIC:
        _, qa, qb = _DEPTH_PARAMS.unpack_from(bytes(data[:_COMPRESSED_DEPTH_HEADER]))
        quant = (qa, qb)
        payload = data[_COMPRESSED_DEPTH_HEADER:]
    elif bytes(data[:8]) == _PNG_MAGIC:
        payload = data
    elif "rvl" in fmt or ("compresseddepth" not in fmt and "png" not in fmt):
        raise UnsupportedEncodingError(
            f"topic {topic}: compressed format {msg.format!r} is not supported for depth; "
            "supported: compressedDepth png (16UC1, 32FC1) and 16-bit png"
        )
    else:
        raise DecodeError(f"compressedDepth payload ({msg.format!r}) has no PNG signature")
    img = _imdecode(payload, _cv2().IMREAD_UNCHANGED, max_px)
    if img.ndim != 2 or img.dtype != np.uint16:
        raise DecodeError(f"depth PNG is {img.dtype} with shape {img.shape}, expected one 16-bit channel")
    if fmt.split(";")[0].strip() == "32fc1":
        if quant is None:
            raise DecodeError("32FC1 compressedDepth without its 12-byte quantisation header")
        qa, qb = np.float32(quant[0]), np.float32(quant[1])
        with np.errstate(divide="ignore", invalid="ignore"):
            depth_m = qa / (img.astype(np.float32) - qb)
        depth_m[img == 0] = np.nan
        return metres_to_mm(depth_m), "compressedDepth 32FC1"
    return img, "compressedDepth 16UC1"


def _yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw of a quaternion in the ZYX (yaw-pitch-roll) convention."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _stamp(sec: int, nsec: int, record_ns: int) -> int:
    t = sec * 1_000_000_000 + nsec
    return t if t != 0 else record_ns


class _Route:
    """How one topic's messages are decoded, resolved on its first message and kept.

    ``fast``: the hand-written parser may read it (the standard layout); ``header``: where
    its stamp is (``fast``: a standard Header first, ``generic``: another Header first,
    ``none``); ``generic``: the type store's decoding function, made on first use.
    """

    __slots__ = ("encoding", "fast", "generic", "header", "msgtype", "typename")

    def __init__(self, msgtype: str, encoding: str, typename: str, fast: bool, header: str) -> None:
        self.msgtype = msgtype
        self.encoding = encoding
        self.typename = typename
        self.fast = fast
        self.header = header
        self.generic: Callable[[RawMessage], Any] | None = None


class MessageDecoder:
    """Decodes a log's messages into pvreplay records, using the log's own type definitions.

    One entry per message family: ``color`` and ``depth`` (images), ``odometry``, ``twist``
    (commands), ``camera_info``, ``float64_array`` (the simulator's truth), and
    ``deserialize`` for any other type. Each topic is resolved once, on its first message
    (``_route``: its type, whether the fast parser may read it, where its stamp is, the type
    store's decoding function); later messages go straight to the parser.

    Args:
        topics: the reader's topic list (definitions and md5sums decide the decode path).
        path: the log, named in fatal errors.
        odom_twist_frame: ``auto`` (world-frame linear twist on ``/dji_sdk/odometry``, body
            elsewhere, per REP 105), ``world`` or ``body``.
        search: where definitions the log lacks are looked for; by default ``PVREPLAY_MSG_PATH``
            (``--msg-path``), the sourced ROS workspace and pvreplay's shipped definitions.
        max_image_px: the largest image (width x height) decoded; a larger one, read from the
            PNG/JPEG header or the Image fields before decoding, is a ``DecodeError``.
    """

    def __init__(
        self,
        topics: Sequence[TopicInfo],
        *,
        path: str | Path | None = None,
        odom_twist_frame: str = "auto",
        search: DefinitionSearch | None = None,
        max_image_px: int = DEFAULT_MAX_IMAGE_PX,
    ) -> None:
        if odom_twist_frame not in TWIST_FRAMES:
            raise ConfigError(
                f"odom_twist_frame must be one of {', '.join(TWIST_FRAMES)}, not {odom_twist_frame!r}"
            )
        self.topics = {t.name: t for t in topics}
        self.path = None if path is None else str(path)
        self.odom_twist_frame = odom_twist_frame
        #: Images above this many pixels are a ``DecodeError`` (``sync.max_image_mpx``).
        self.max_image_px = max_image_px
        self.types: TypeStore = build_typestore(
            list(topics), DefinitionSearch.from_environment() if search is None else search
        )
        #: The route of each topic's (first) type, and of any other (topic, type, encoding) seen.
        self._routes: dict[str, _Route] = {}
        self._more_routes: dict[tuple[str, str, str], _Route] = {}
        #: (topic, type, encoding) -> whether the hand-written parser reads it; filled as routes are
        #: made (an entry set before a topic's first message decides it: the tests force the generic path).
        self._fast: dict[tuple[str, str, str], bool] = {}
        self._names: dict[str, str] = {}
        #: Topics ``check`` accepted: a message of another type on one is a per-message defect.
        self._checked: set[str] = set()

    # -- helpers --------------------------------------------------------------------------

    def _type(self, msgtype: str) -> str:
        name = self._names.get(msgtype)
        if name is None:
            name = self._names[msgtype] = normalize_msgtype(msgtype)
        return name

    def _route(self, raw: RawMessage) -> _Route:
        """The topic's route (made on its first message; a topic with two types gets two)."""
        route = self._routes.get(raw.topic)
        if route is not None and route.msgtype == raw.msgtype and route.encoding == raw.encoding:
            return route
        key = (raw.topic, raw.msgtype, raw.encoding)
        route = self._more_routes.get(key)
        if route is None:
            route = self._more_routes[key] = self._new_route(raw)
            self._routes.setdefault(raw.topic, route)
        return route

    def _new_route(self, raw: RawMessage) -> _Route:
        """Ask the type store, once per topic, everything decoding its messages needs."""
        typename = self._type(raw.msgtype)
        if self.types.pending_layout(typename, raw.encoding):
            try:
                self.types.choose_layout(raw)
            except MessageDefinitionError as exc:
                raise MessageDefinitionError(exc.message, path=self.path) from None
        key = (raw.topic, typename, raw.encoding)
        fast = self._fast.get(key)
        if fast is None:
            topic = self.topics.get(raw.topic)
            md5 = topic.md5sum if topic is not None and topic.encoding == "ros1" else None
            if raw.encoding not in ("ros1", "cdr"):
                fast = False
            elif md5:
                fast = md5 == STANDARD_MD5.get(typename)
            else:
                fast = typename in STANDARD_MD5 and self.types.matches_default(typename, raw.encoding)
            self._fast[key] = fast
        return _Route(raw.msgtype, raw.encoding, typename, fast, self._header_mode(typename, raw.encoding))

    def _is_fast(self, raw: RawMessage, typename: str) -> bool:
        """True when the hand-written parser reads ``raw``'s topic (its type has the standard layout)."""
        route = self._route(raw)
        return route.fast and route.typename == typename

    def _header_mode(self, typename: str, encoding: str) -> str:
        """``fast`` (standard Header first), ``generic`` (other Header first) or ``none``."""
        fields = self.types.fields(typename, encoding) or []
        first = fields[0] if fields else None
        if first is None or first[0] != "header" or int(first[1][0]) != 2 or first[1][1] != HEADER:
            return "none"
        return "fast" if self.types.matches_default(HEADER, encoding) else "generic"

    def definition_source(self, topic: TopicInfo) -> DefinitionSource:
        """Where ``topic``'s definition comes from: log, --msg-path, workspace, shipped or missing (why)."""
        return self.types.source(topic.msgtype, topic.encoding)

    def require(self, topic: TopicInfo) -> None:
        """Raise unless ``topic`` has a definition to decode it by (any type; ``check`` adds the role).

        Raises:
            MessageDefinitionError: none found (the error names where it was looked for).
            UnsupportedEncodingError: a serialization other than ros1/cdr.
        """
        self.types.require(topic, path=self.path)

    def fields(self, topic: TopicInfo) -> list[tuple[str, Any]] | None:
        """The field list ``topic`` is decoded by (rosbags' form), None while unknown.

        A shipped type with several layouts is unknown until its first message chose one.
        """
        return self.types.fields(topic.msgtype, topic.encoding)

    def _fail(self, raw: RawMessage, why: object) -> DecodeError:
        text = " ".join(str(why).split()) or type(why).__name__
        prefix = f"{raw.topic}: {raw.msgtype}: "
        return DecodeError(text if text.startswith(prefix) else prefix + text)

    def _expect(self, raw: RawMessage, typenames: tuple[str, ...], kind: str) -> str:
        """``raw``'s normalised type, which must be one of ``typenames`` (else a definition error)."""
        return self._expect_route(raw, typenames, kind).typename

    def _expect_route(self, raw: RawMessage, typenames: tuple[str, ...], kind: str) -> _Route:
        """``raw``'s route, whose type must be one of ``typenames`` (else a definition error).

        On a topic ``check`` accepted, a message of another type is a per-message defect.
        """
        try:
            route = self._route(raw)
        except MessageDefinitionError as exc:
            if raw.topic in self._checked:
                raise self._fail(raw, exc.message) from None
            raise
        if route.typename not in typenames:
            if raw.topic in self._checked:  # a usable topic that also carries another type
                raise self._fail(
                    raw, f"a {raw.msgtype} message on the {kind} topic, not {' or '.join(typenames)}"
                )
            raise MessageDefinitionError(
                f"topic {raw.topic} has type {raw.msgtype}, which cannot be decoded as {kind} "
                f"(expected {' or '.join(typenames)})",
                path=self.path,
            )
        return route

    def deserialize(self, raw: RawMessage) -> Any:
        """Any message as the type store's object (for topics without a typed decoder)."""
        return self._generic(raw, self._route(raw))

    def _generic(self, raw: RawMessage, route: _Route | None = None) -> Any:
        """``raw`` through the type store's decoding function of its topic (made on first use)."""
        if route is None:
            route = self._route(raw)
        decode = route.generic
        if decode is None:
            try:
                decode = route.generic = self.types.deserializer(raw)
            except MessageDefinitionError as exc:
                raise MessageDefinitionError(exc.message, path=self.path) from None
        return decode(raw)

    def image_fields(self, raw: RawMessage) -> _ImageFields:
        """Header and pixel fields of a ``sensor_msgs/Image`` (fast path when standard)."""
        route = self._route(raw)
        if route.fast:
            return self._parse_fast(raw, _parse_image_ros1, _parse_image_cdr)
        msg = self._generic(raw, route)
        stamp = msg.header.stamp
        return _ImageFields(
            stamp.sec,
            stamp.nanosec,
            msg.header.frame_id,
            msg.height,
            msg.width,
            msg.encoding,
            msg.is_bigendian,
            msg.step,
            msg.data,
        )

    def compressed_fields(self, raw: RawMessage) -> _CompressedFields:
        """Header, format and payload of a ``sensor_msgs/CompressedImage``."""
        route = self._route(raw)
        if route.fast:
            return self._parse_fast(raw, _parse_compressed_ros1, _parse_compressed_cdr)
        msg = self._generic(raw, route)
        stamp = msg.header.stamp
        return _CompressedFields(stamp.sec, stamp.nanosec, msg.header.frame_id, msg.format, msg.data)

    def _parse_fast(
        self, raw: RawMessage, ros1: Callable[[memoryview], _T], cdr: Callable[[memoryview], _T]
    ) -> _T:
        """Run the hand-written parser of the message's serialization; damage is a DecodeError."""
        buf = memoryview(raw.data)
        try:
            return ros1(buf) if raw.encoding == "ros1" else cdr(buf)
        except DecodeError as exc:
            raise self._fail(raw, exc) from None
        except (struct.error, IndexError, ValueError) as exc:
            raise self._fail(raw, f"message truncated or corrupt: {exc}") from None

    # -- public decoders ------------------------------------------------------------------

    def image_encoding(self, raw: RawMessage) -> str | None:
        """The ``encoding`` of an Image or ``format`` of a CompressedImage; None for other types."""
        typename = self._route(raw).typename
        if typename == IMAGE:
            return self.image_fields(raw).encoding
        if typename == COMPRESSED:
            return self.compressed_fields(raw).format
        return None

    def color(self, raw: RawMessage) -> ColorImage:
        """BGR uint8 HxWx3; a view of the message for ``bgr8`` (read-only when ``data`` is bytes).

        Raises:
            DecodeError: corrupt or short data.
            UnsupportedEncodingError: an encoding outside ``COLOR_ENCODINGS`` / jpeg / png.
        """
        pixels, enc, t_ns, frame_id = self._image(raw, "color", _color_from_image, _color_from_compressed)
        return ColorImage(t_ns, raw.log_time_ns, frame_id, pixels, enc, raw)

    def depth(self, raw: RawMessage) -> DepthImage:
        """uint16 millimetres HxW (0 = no measurement); a view for native-order 16UC1/mono16.

        Raises:
            DecodeError: corrupt or short data.
            UnsupportedEncodingError: an encoding outside ``DEPTH_ENCODINGS`` / compressedDepth.
        """
        mm, enc, t_ns, frame_id = self._image(raw, "depth", _depth_from_image, _depth_from_compressed)
        return DepthImage(t_ns, raw.log_time_ns, frame_id, mm, enc)

    def _image(
        self,
        raw: RawMessage,
        kind: str,
        from_image: Callable[[_ImageFields, str], np.ndarray],
        from_compressed: Callable[[_CompressedFields, str, int], tuple[np.ndarray, str]],
    ) -> tuple[np.ndarray, str, int, str]:
        """Pixels, source encoding, stamp and frame id of an Image or CompressedImage message.

        The image's size is checked against ``max_image_px`` before any pixel is decoded or
        converted (the header's width x height): a decompression bomb is a ``DecodeError``.
        """
        typename = self._expect(raw, KIND_TYPES[kind], kind)
        try:
            if typename == IMAGE:
                img = self.image_fields(raw)
                check_size((int(img.width), int(img.height)), self.max_image_px)
                pixels, enc = from_image(img, raw.topic), img.encoding
                sec, nsec, frame_id = img.sec, img.nsec, img.frame_id
            else:
                cmp = self.compressed_fields(raw)
                pixels, enc = from_compressed(cmp, raw.topic, self.max_image_px)
                sec, nsec, frame_id = cmp.sec, cmp.nsec, cmp.frame_id
        except UnsupportedEncodingError as exc:
            raise UnsupportedEncodingError(exc.message, path=self.path) from None
        except DecodeError as exc:
            raise self._fail(raw, exc) from None
        return pixels, enc, _stamp(sec, nsec, raw.log_time_ns), frame_id

    def float64_array(self, raw: RawMessage) -> _FloatArray:
        """The dimension labels and the values of a ``std_msgs/Float64MultiArray``.

        The standard definition is read by a hand-written parser (the simulator's truth and
        loop state come once per frame); another one by the log's own definition.
        """
        route = self._expect_route(raw, (FLOAT64_ARRAY,), "a labelled float64 array")
        if route.fast:
            return self._parse_fast(raw, _parse_float64_array_ros1, _parse_float64_array_cdr)
        msg = self._generic(raw, route)
        try:
            labels = tuple(str(d.label) for d in msg.layout.dim)
            return labels, tuple(np.asarray(msg.data, dtype=np.float64).tolist())
        except (AttributeError, TypeError, ValueError) as exc:
            raise self._fail(raw, exc) from None

    def twist_frame(self, topic: str) -> str:
        """``world`` or ``body``: the frame the topic's linear twist is published in."""
        if self.odom_twist_frame != "auto":
            return self.odom_twist_frame
        return "world" if topic == DJI_ODOMETRY_TOPIC else "body"

    def odometry(self, raw: RawMessage) -> Odometry:
        """World position, ZYX yaw and body-frame velocities; NaN/inf are kept (``finite`` tells).

        Only the linear twist is rotated for a world-frame topic (the DJI SDK's convention);
        the angular rates are taken as published, about the body axes.
        """
        route = self._expect_route(raw, KIND_TYPES["odom"], "odometry")
        if route.fast:  # the standard definition: no generated deserializer
            f = self._parse_fast(raw, _parse_odometry_ros1, _parse_odometry_cdr)
            return self._odometry(raw, f.sec, f.nsec, f.frame_id, f.child_frame_id, f.pose, f.twist)
        msg = self._generic(raw, route)
        try:
            pose, twist = msg.pose.pose, msg.twist.twist
            p, q, lin, ang = pose.position, pose.orientation, twist.linear, twist.angular
            stamp = msg.header.stamp
            return self._odometry(
                raw,
                stamp.sec,
                stamp.nanosec,
                msg.header.frame_id,
                msg.child_frame_id,
                tuple(float(v) for v in (p.x, p.y, p.z, q.x, q.y, q.z, q.w)),
                tuple(float(v) for v in (lin.x, lin.y, lin.z, ang.x, ang.y, ang.z)),
            )
        except (AttributeError, TypeError, ValueError) as exc:
            raise self._fail(raw, exc) from None

    def _odometry(
        self,
        raw: RawMessage,
        sec: int,
        nsec: int,
        frame_id: str,
        child_frame_id: str,
        pose: tuple[float, ...],
        twist: tuple[float, ...],
    ) -> Odometry:
        """The record from the fields, whichever parser read them."""
        x, y, z, qx, qy, qz, qw = pose
        vx, vy, vz, wx, wy, wz = twist
        yaw = _yaw(qx, qy, qz, qw)
        frame = self.twist_frame(raw.topic)
        if frame == "world":
            c, s = math.cos(yaw), math.sin(yaw)
            u, v = c * vx + s * vy, -s * vx + c * vy
        else:
            u, v = vx, vy
        return Odometry(
            t_ns=_stamp(sec, nsec, raw.log_time_ns),
            record_ns=raw.log_time_ns,
            x=x,
            y=y,
            z=z,
            yaw=yaw,
            u=u,
            v=v,
            w=vz,
            p=wx,
            q=wy,
            r=wz,
            twist_frame_in=frame,
            frame_id=frame_id,
            child_frame_id=child_frame_id,
        )

    def twist(self, raw: RawMessage) -> TwistCommand:
        """A logged command; an unstamped ``Twist`` takes the record time."""
        route = self._expect_route(raw, KIND_TYPES["cmd"], "a command")
        typename = route.typename
        if route.fast:  # the standard definition: no generated deserializer
            stamped = typename == TWIST_STAMPED
            sec, nsec, (vx, vy, vz, wx, wy, wz) = self._parse_fast(
                raw,
                _parse_twist_stamped_ros1 if stamped else _parse_twist_ros1,
                _parse_twist_stamped_cdr if stamped else _parse_twist_cdr,
            )
            t_ns = _stamp(sec, nsec, raw.log_time_ns) if stamped else raw.log_time_ns
            return TwistCommand(t_ns, raw.log_time_ns, vx, vy, vz, wx, wy, wz)
        msg = self._generic(raw, route)
        try:
            if typename == TWIST_STAMPED:
                stamp = msg.header.stamp
                t_ns = _stamp(stamp.sec, stamp.nanosec, raw.log_time_ns)
                msg = msg.twist
            else:
                t_ns = raw.log_time_ns
            lin, ang = msg.linear, msg.angular
            return TwistCommand(
                t_ns,
                raw.log_time_ns,
                float(lin.x),
                float(lin.y),
                float(lin.z),
                float(ang.x),
                float(ang.y),
                float(ang.z),
            )
        except (AttributeError, TypeError, ValueError) as exc:
            raise self._fail(raw, exc) from None

    def camera_info(self, raw: RawMessage) -> CameraIntrinsics:
        """Intrinsics from ``CameraInfo`` (ROS 1 ``K``/``D`` or ROS 2 ``k``/``d``).

        RealSense recordings store ``.../Color_0/info/camera_info`` as a plain CameraInfo,
        so they need nothing special here.

        Raises:
            DecodeError: the message carries no calibration (K is zero or not finite).
        """
        route = self._expect_route(raw, KIND_TYPES["camera_info"], "camera info")
        if route.fast:  # the standard definition: no generated deserializer
            f = self._parse_fast(raw, _parse_camera_info_ros1, _parse_camera_info_cdr)
            return self._intrinsics(raw, f.width, f.height, f.k, f.d, f.distortion_model, f.frame_id)
        msg = self._generic(raw, route)
        k = getattr(msg, "k", None)
        k = getattr(msg, "K", None) if k is None else k
        d: Any = getattr(msg, "d", None)
        d = getattr(msg, "D", ()) if d is None else d
        if k is None or len(k) < 9:
            raise self._fail(raw, "camera info has no 3x3 K matrix")
        return self._intrinsics(
            raw, int(msg.width), int(msg.height), k, d, str(msg.distortion_model), msg.header.frame_id
        )

    def _intrinsics(
        self, raw: RawMessage, width: int, height: int, k: Any, d: Any, model: str, frame_id: str
    ) -> CameraIntrinsics:
        """The record from the fields, whichever parser read them."""
        fx, fy, cx, cy = float(k[0]), float(k[4]), float(k[2]), float(k[5])
        if not all(math.isfinite(x) for x in (fx, fy, cx, cy)) or fx <= 0 or fy <= 0:
            raise self._fail(raw, f"camera info is not calibrated (fx={fx}, fy={fy})")
        if width <= 0 or height <= 0:  # the pipeline scales by the image size: not a calibration
            raise self._fail(raw, f"camera info has no image size ({width}x{height})")
        return CameraIntrinsics(
            width=width,
            height=height,
            fx=fx,
            fy=fy,
            cx=cx,
            cy=cy,
            source="camera_info",
            distortion_model=model,
            distortion=tuple(float(x) for x in d),
            frame_id=frame_id,
        )

    # -- stamps ---------------------------------------------------------------------------

    def header_stamp_ns(self, raw: RawMessage) -> int | None:
        """The header stamp (0 when unset) read straight from the bytes; None without a header.

        Cheap enough to call on every message, which the synchroniser does to look ahead.
        """
        route = self._route(raw)
        mode = route.header
        if mode == "none":
            return None
        try:
            if mode == "fast":
                if raw.encoding == "ros1":
                    sec, nsec = _U32x2.unpack_from(raw.data, 4)
                else:
                    buf = memoryview(raw.data)
                    _, little = _cdr_body(buf)
                    sec, nsec = _CDR_STAMP[little].unpack_from(buf, 4)
            else:
                stamp = self._generic(raw, route).header.stamp
                sec, nsec = stamp.sec, stamp.nanosec
        except (struct.error, DecodeError):
            return None
        return sec * 1_000_000_000 + nsec

    def stamp_ns(self, raw: RawMessage) -> int:
        """The message's time: its header stamp when non-zero, else the record time."""
        t = self.header_stamp_ns(raw)
        return t if t else raw.log_time_ns

    # -- validation -----------------------------------------------------------------------

    def check(self, topic: TopicInfo, kind: str) -> None:
        """Raise when ``topic`` cannot be decoded as ``kind`` (color, depth, odom, cmd, camera_info).

        Image encodings are only known from the messages; an unsupported one raises
        ``UnsupportedEncodingError`` from ``color``/``depth`` on the first message.

        Raises:
            MessageDefinitionError: wrong type, or no (usable) definition for it.
            UnsupportedEncodingError: a serialization other than ros1/cdr.
        """
        if kind not in KIND_TYPES:
            raise ValueError(f"unknown kind {kind!r}; expected one of {', '.join(KIND_TYPES)}")
        self.types.require(topic, path=self.path)
        typename = self._type(topic.msgtype)
        allowed = KIND_TYPES[kind]
        if typename not in allowed:
            raise MessageDefinitionError(
                f"topic {topic.name} has type {topic.msgtype}, which cannot be used as {kind} "
                f"(expected {' or '.join(allowed)})",
                path=self.path,
            )
        fields = {name.lower() for name, _ in self.types.fields(typename, topic.encoding) or []}
        missing = [f for f in _REQUIRED_FIELDS.get(typename, ()) if f not in fields]
        if missing:
            raise MessageDefinitionError(
                f"topic {topic.name}: the log's definition of {topic.msgtype} lacks the fields "
                f"{', '.join(missing)}",
                path=self.path,
            )
        self._checked.add(topic.name)
