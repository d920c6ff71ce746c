"""Log writers for ``simulate``, the tests and the annotated output MCAP.

One ``LogWriter`` API for the four container formats (``FORMATS``). Messages are built as
rosbags type-store objects (``ROS1_NOETIC`` for ROS 1 bags, ``ROS2_HUMBLE`` for ROS 2 and
MCAP) and serialized by rosbags, except images, whose wire bytes are built directly in a
pre-sized buffer (``backends.image_buffer``): at 640x480, 30 Hz, colour plus depth,
the serializer must not be the bottleneck. The record time of every message is its
header stamp, so readers that use either see the same time.

Outputs are never overwritten unless asked (``overwrite=True``, the CLI's ``--force``), and a
ROS 2 bag folder only when pvreplay wrote it (``BAG_MANIFEST`` names every file in it).
Single-file logs are written under a hidden temporary name and renamed on ``close()``, so a
failed run leaves the previous output (if any) intact and no half-written file behind.
"""

from __future__ import annotations

import json
import struct
from abc import ABC, abstractmethod
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np

from pvreplay.errors import InputError
from pvreplay.io.write.backends import (
    DEFAULT_ROS2_DISTRO,
    Backend,
    check_ros2_distro,
    compressed_image_bytes,
    image_buffer,
    make_backend,
    resolve_compression,
)
from pvreplay.version import __version__

FORMATS = ("ros1", "ros2", "ros2-mcap", "mcap")
#: The file that marks a ROS 2 bag folder as written by pvreplay (``--force`` replaces only such).
BAG_MANIFEST = ".pvreplay-manifest.json"

#: A vector argument of the ``add_*`` methods: a sequence of floats or a 1-D array.
FloatVector = Sequence[float] | np.ndarray

#: Raw colour encodings and their channel counts.
COLOR_ENCODINGS: dict[str, int] = {"bgr8": 3, "rgb8": 3, "bgra8": 4, "rgba8": 4, "mono8": 1}
#: Raw depth encodings and their bytes per pixel.
DEPTH_ENCODINGS: dict[str, int] = {"16UC1": 2, "mono16": 2, "32FC1": 4}
#: compressed_depth_image_transport defaults for 32FC1 inverse-depth quantisation.
DEPTH_QUANTIZATION = 100.0
DEPTH_MAX_M = 10.0

_IMAGE = "sensor_msgs/msg/Image"
_COMPRESSED = "sensor_msgs/msg/CompressedImage"
_TIME_TYPES = ("builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration")
_DEFAULT_CAMERA_FRAME = "camera_color_optical_frame"
_DISTORTION_MODELS = {4: "equidistant", 5: "plumb_bob", 8: "rational_polynomial"}


def open_writer(
    path: str | Path,
    fmt: str,
    *,
    compress_chunks: bool = True,
    overwrite: bool = False,
    chunk_compression: str | None = None,
    chunk_size: int | None = None,
    jpeg_quality: int = 90,
    png_level: int = 1,
    ros2_distro: str = DEFAULT_ROS2_DISTRO,
) -> LogWriter:
    """Open a log for writing in ``fmt`` (one of ``FORMATS``).

    Args:
        path: Output file (``ros1``, ``mcap``) or bag directory (``ros2``, ``ros2-mcap``).
        fmt: ``ros1`` bag, ``ros2`` bag (sqlite3), ``ros2-mcap`` bag (mcap storage) or
            plain ``mcap`` (ros2 profile, cdr).
        compress_chunks: Compress chunks (lz4 for ROS 1, zstd for MCAP storage); sqlite3
            storage has no chunks and ignores it.
        overwrite: Replace an existing output instead of refusing.
        chunk_compression: Override the format's default chunk compression
            (``ros1``: lz4, bz2; ``mcap``: zstd, lz4; ``ros2-mcap``: zstd).
        chunk_size: Bytes of messages per chunk for ``ros1`` and ``mcap`` (default 1 MiB);
            small chunks make small test logs span several chunks.
        jpeg_quality: Quality of ``compressed="jpeg"`` colour images.
        png_level: zlib level of PNG payloads (image_transport uses 9; 1 is much faster).
        ros2_distro: the ROS 2 distribution that must read the log (``ROS2_DISTROS``):
            rosbag2 metadata v5 for ``humble`` (read by every later one), v9 for ``jazzy``,
            and the matching ``offered_qos_profiles`` serialization on every channel.

    Raises:
        InputError: Unknown format or compression, output exists, or it cannot be created.
    """
    return LogWriter(
        path,
        fmt,
        compress_chunks=compress_chunks,
        overwrite=overwrite,
        chunk_compression=chunk_compression,
        chunk_size=chunk_size,
        jpeg_quality=jpeg_quality,
        png_level=png_level,
        ros2_distro=ros2_distro,
    )


@dataclass(slots=True)
class _Topic:
    msgtype: str
    channel: Any
    count: int = 0


@contextmanager
def _os_errors(path: Path) -> Iterator[None]:
    """Turn file-system failures (disk full, permissions) into one-line pvreplay errors."""
    try:
        yield
    except OSError as exc:
        raise InputError(f"cannot write the log: {exc.strerror or exc}", path=path) from exc


class Finishing(ABC):
    """An output as a context manager: ``close`` finishes it when the block ends, ``abort`` on a raise."""

    @abstractmethod
    def close(self) -> None: ...

    @abstractmethod
    def abort(self) -> None: ...

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


class LogWriter(Finishing):
    """A log being written; use as a context manager, ``close()`` finalises it."""

    def __init__(
        self,
        path: str | Path,
        fmt: str,
        *,
        compress_chunks: bool = True,
        overwrite: bool = False,
        chunk_compression: str | None = None,
        chunk_size: int | None = None,
        jpeg_quality: int = 90,
        png_level: int = 1,
        ros2_distro: str = DEFAULT_ROS2_DISTRO,
    ) -> None:
        from rosbags.typesys import Stores, get_typestore

        if fmt not in FORMATS:
            raise InputError(f"unknown log format {fmt!r} (choose one of {', '.join(FORMATS)})")
        if not 0 <= jpeg_quality <= 100 or not 0 <= png_level <= 9:
            raise InputError("jpeg quality must be in 0..100 and png level in 0..9")
        if chunk_size is not None and chunk_size < 1:
            raise InputError(f"chunk size must be a positive number of bytes, got {chunk_size}")
        self.path = Path(path)
        self.format = fmt
        self.jpeg_quality = int(jpeg_quality)
        self.png_level = int(png_level)
        self.ros2_distro = check_ros2_distro(ros2_distro)
        compression = resolve_compression(fmt, compress_chunks, chunk_compression)
        # the type store (tens of ms) before the file: a signal meanwhile leaves nothing behind
        self.ros_version = 1 if fmt == "ros1" else 2
        self._store = get_typestore(Stores.ROS1_NOETIC if self.ros_version == 1 else Stores.ROS2_HUMBLE)
        self._final: Path | None = None
        target = _prepare_output(self.path, fmt, overwrite)
        if target != self.path:
            self._final = self.path
        with _os_errors(self.path):
            self._backend: Backend | None = make_backend(
                target, fmt, compression, chunk_size, f"pvreplay {__version__}", self.ros2_distro
            )
        self._serialize = self._store.serialize_ros1 if self.ros_version == 1 else self._store.serialize_cdr
        self._types: dict[str, Any] = self._store.types
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, str] = {}

    # -- lifecycle --------------------------------------------------------------------

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far per topic."""
        return {name: t.count for name, t in self._topics.items()}

    @property
    def closed(self) -> bool:
        return self._backend is None

    def close(self) -> None:
        """Finalise the log (index, summary, ``metadata.yaml``); safe to call twice."""
        backend, self._backend = self._backend, None
        if backend is None:
            return
        with _os_errors(self.path):
            try:
                backend.close()
            except BaseException:
                backend.abort()
                raise
            if self._final is not None:
                backend.path.replace(self._final)
            elif backend.path.is_dir():
                _write_bag_manifest(backend.path)

    def abort(self) -> None:
        """Stop writing and remove the partial output (an existing old output is kept)."""
        backend, self._backend = self._backend, None
        if backend is not None:
            backend.abort()

    # -- types ------------------------------------------------------------------------

    def register_msg(self, msgtype: str, definition: str, *, schema: str | None = None) -> None:
        """Make a custom ``.msg`` type (and the types it defines) known to this writer.

        The full definition is then stored in the log with every connection of that
        type, so readers decode it without knowing the package: the one rosbags
        generates (comments dropped), or ``schema`` verbatim when given (a ROS 2
        ``ros2msg`` text with its dependencies, as rosbag2 stores the upstream files).
        """
        from rosbags.typesys import get_types_from_msg

        try:
            types = get_types_from_msg(definition, _normalize(msgtype))
            self._store.register(types)
        except Exception as exc:  # rosbags raises several unrelated types on bad text
            raise InputError(f"cannot register message type {msgtype}: {exc}") from exc
        if schema is not None:
            self._schemas[_normalize(msgtype)] = schema

    def msgclass(self, msgtype: str) -> type:
        """The type-store class of ``msgtype``, to build messages for ``add_message``."""
        name = _normalize(msgtype)
        if name not in self._store.types:
            raise InputError(f"unknown message type {msgtype} (register it with register_msg first)")
        return self._store.types[name]

    # -- messages ---------------------------------------------------------------------

    def add_color(
        self,
        topic: str,
        t_ns: int,
        bgr: np.ndarray,
        *,
        frame_id: str = _DEFAULT_CAMERA_FRAME,
        encoding: str = "bgr8",
        compressed: str | None = None,
    ) -> None:
        """Write a colour image given as BGR uint8 HxWx3 (or HxW grey).

        Raw ``sensor_msgs/Image`` in ``encoding``, converted from BGR; with
        ``compressed="jpeg"|"png"`` a ``CompressedImage`` as image_transport's compressed
        plugin writes it (format ``"<encoding>; jpeg compressed bgr8"``).
        """
        if encoding not in COLOR_ENCODINGS:
            raise InputError(
                f"unsupported colour encoding {encoding!r} (choose: {', '.join(COLOR_ENCODINGS)})"
            )
        img = _color_input(bgr)
        t_ns = self._time(t_ns)
        if compressed is not None:
            self._add_compressed_color(topic, t_ns, img, frame_id, encoding, compressed)
            return
        channels = COLOR_ENCODINGS[encoding]
        height, width = img.shape[:2]
        st = self._channel(topic, _IMAGE)
        buf, offset = image_buffer(
            self.ros_version, st.count, t_ns, frame_id, height, width, encoding, width * channels
        )
        dst = np.frombuffer(buf, np.uint8, height * width * channels, offset).reshape(height, width, channels)
        _convert_bgr(img, encoding, dst)
        self._emit(st, t_ns, buf)

    def add_image_bytes(
        self,
        topic: str,
        t_ns: int,
        *,
        height: int,
        width: int,
        encoding: str,
        step: int,
        data: bytes | memoryview | np.ndarray,
        is_bigendian: int = 0,
        frame_id: str = _DEFAULT_CAMERA_FRAME,
    ) -> None:
        """Write a ``sensor_msgs/Image`` whose pixel bytes are given as they are (a pass-through)."""
        payload = np.frombuffer(data, np.uint8).data
        if payload.nbytes != height * step:
            raise ValueError(f"image data is {payload.nbytes} bytes, height*step is {height * step}")
        if is_bigendian:  # rare (16-bit images from big-endian hosts): the generic serializer
            header = {"stamp": int(t_ns), "frame_id": frame_id}
            fields = {"height": height, "width": width, "encoding": encoding, "step": step}
            msg = {"header": header, **fields, "is_bigendian": 1, "data": np.asarray(payload)}
            self.add_message(topic, _IMAGE, t_ns, msg)
            return
        t_ns = self._time(t_ns)
        st = self._channel(topic, _IMAGE)
        buf, offset = image_buffer(self.ros_version, st.count, t_ns, frame_id, height, width, encoding, step)
        buf[offset:] = payload
        self._emit(st, t_ns, buf)

    def add_compressed_bytes(
        self, topic: str, t_ns: int, fmt: str, payload: bytes, *, frame_id: str = _DEFAULT_CAMERA_FRAME
    ) -> None:
        """Write a ``sensor_msgs/CompressedImage`` with ``format`` and payload exactly as given."""
        t_ns = self._time(t_ns)
        st = self._channel(topic, _COMPRESSED)
        self._emit(
            st, t_ns, compressed_image_bytes(self.ros_version, st.count, t_ns, frame_id, fmt, bytes(payload))
        )

    def add_depth(
        self,
        topic: str,
        t_ns: int,
        depth: np.ndarray,
        *,
        frame_id: str = _DEFAULT_CAMERA_FRAME,
        encoding: str = "16UC1",
        compressed: bool = False,
    ) -> None:
        """Write a depth image: uint16 millimetres or float metres, HxW.

        ``16UC1``/``mono16`` store millimetres (floats are taken as metres and rounded;
        NaN/inf/negative -> 0), ``32FC1`` metres (uint16 input taken as millimetres).
        ``compressed=True`` writes a ``compressedDepth`` CompressedImage as
        compressed_depth_image_transport does: a 12-byte header (int32 format 0, float32
        depthQuantA, depthQuantB) and a 16-bit PNG of the millimetres, or for ``32FC1`` of
        the quantised inverse depth ``A / z + B``.
        """
        if encoding not in DEPTH_ENCODINGS:
            raise InputError(
                f"unsupported depth encoding {encoding!r} (choose: {', '.join(DEPTH_ENCODINGS)})"
            )
        arr = np.asarray(depth)
        if arr.ndim != 2 or arr.size == 0:
            raise ValueError(f"depth must be a non-empty HxW array, got shape {arr.shape}")
        t_ns = self._time(t_ns)
        values = _depth_metres(arr) if encoding == "32FC1" else _depth_mm(arr)
        if compressed:
            if encoding == "32FC1":
                quant_a, quant_b, payload_img = _inverse_depth(values)
            else:
                quant_a, quant_b, payload_img = 0.0, 0.0, values
            png = self._encode(".png", payload_img, _png_params(self.png_level))
            payload = struct.pack("<iff", 0, quant_a, quant_b) + png
            fmt = f"{encoding}; compressedDepth png"
            st = self._channel(topic, _COMPRESSED)
            self._emit(
                st, t_ns, compressed_image_bytes(self.ros_version, st.count, t_ns, frame_id, fmt, payload)
            )
            return
        height, width = arr.shape
        bpp = DEPTH_ENCODINGS[encoding]
        st = self._channel(topic, _IMAGE)
        buf, offset = image_buffer(
            self.ros_version, st.count, t_ns, frame_id, height, width, encoding, width * bpp
        )
        dtype = "<f4" if encoding == "32FC1" else "<u2"
        np.frombuffer(buf, dtype, height * width, offset).reshape(height, width)[...] = values
        self._emit(st, t_ns, buf)

    def add_odometry(
        self,
        topic: str,
        t_ns: int,
        *,
        position: FloatVector,
        yaw: float,
        linear: FloatVector,
        angular: FloatVector,
        frame_id: str = "world",
        child_frame_id: str = "base_link",
    ) -> None:
        """Write a ``nav_msgs/Odometry`` with zero roll and pitch.

        The twist is written as given: the caller decides its frame (the simulator writes
        the DJI convention, a world-frame linear twist).
        """
        # Built directly from the type-store classes (not via mappings): odometry is the
        # most frequent message after the images.
        ty = self._types
        t_ns = self._time(t_ns)
        st = self._channel(topic, "nav_msgs/msg/Odometry")
        half = 0.5 * float(yaw)
        point = ty["geometry_msgs/msg/Point"](**_vec3(position, "position"))
        quat = ty["geometry_msgs/msg/Quaternion"](0.0, 0.0, float(np.sin(half)), float(np.cos(half)))
        pose = ty["geometry_msgs/msg/PoseWithCovariance"](
            ty["geometry_msgs/msg/Pose"](point, quat), np.zeros(36)
        )
        twist = ty["geometry_msgs/msg/TwistWithCovariance"](self._twist(linear, angular), np.zeros(36))
        msg = ty["nav_msgs/msg/Odometry"](self._header(st, t_ns, frame_id), child_frame_id, pose, twist)
        self._write_obj(st, t_ns, msg)

    def add_twist(
        self,
        topic: str,
        t_ns: int,
        linear: FloatVector,
        angular: FloatVector,
        *,
        stamped: bool = True,
        frame_id: str = "base_link",
    ) -> None:
        """Write a velocity command as ``geometry_msgs/TwistStamped`` (or bare ``Twist``)."""
        t_ns = self._time(t_ns)
        twist = self._twist(linear, angular)
        if stamped:
            st = self._channel(topic, "geometry_msgs/msg/TwistStamped")
            msg = self._types["geometry_msgs/msg/TwistStamped"](self._header(st, t_ns, frame_id), twist)
        else:
            st, msg = self._channel(topic, "geometry_msgs/msg/Twist"), twist
        self._write_obj(st, t_ns, msg)

    def add_camera_info(
        self,
        topic: str,
        t_ns: int,
        *,
        width: int,
        height: int,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        frame_id: str = _DEFAULT_CAMERA_FRAME,
        distortion: FloatVector = (0.0, 0.0, 0.0, 0.0, 0.0),
        distortion_model: str | None = None,
    ) -> None:
        """Write a ``sensor_msgs/CameraInfo`` of an unrectified pinhole camera."""
        dist = np.asarray(distortion, dtype=np.float64).ravel()
        model = distortion_model if distortion_model is not None else _DISTORTION_MODELS.get(dist.size)
        if model is None:
            raise InputError(f"give distortion_model for {dist.size} distortion coefficients")
        msg = {
            "height": int(height),
            "width": int(width),
            "distortion_model": model,
            "d": dist,
            "k": np.array([fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]),
            "r": np.eye(3).ravel(),
            "p": np.array([fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]),
        }
        self._add_stamped(topic, "sensor_msgs/msg/CameraInfo", t_ns, frame_id, msg)

    def add_pose(
        self,
        topic: str,
        t_ns: int,
        position: FloatVector,
        quaternion_xyzw: FloatVector,
        *,
        frame_id: str = "world",
    ) -> None:
        """Write a ``geometry_msgs/PoseStamped`` (e.g. a ground-truth pose)."""
        q = [float(v) for v in quaternion_xyzw]
        if len(q) != 4:
            raise ValueError(f"quaternion_xyzw needs 4 values, got {len(q)}")
        ty = self._types
        t_ns = self._time(t_ns)
        st = self._channel(topic, "geometry_msgs/msg/PoseStamped")
        point = ty["geometry_msgs/msg/Point"](**_vec3(position, "position"))
        pose = ty["geometry_msgs/msg/Pose"](point, ty["geometry_msgs/msg/Quaternion"](*q))
        self._write_obj(st, t_ns, ty["geometry_msgs/msg/PoseStamped"](self._header(st, t_ns, frame_id), pose))

    def add_float_array(self, topic: str, t_ns: int, values: FloatVector, labels: Sequence[str]) -> None:
        """Write ``std_msgs/Float64MultiArray`` whose dimension labels name the values in order.

        One dimension (size 1, stride 1) per value: a self-describing row for truth
        topics that any ROS tool can display.
        """
        data = np.asarray(values, dtype=np.float64).ravel()
        if data.size != len(labels):
            raise ValueError(f"{data.size} values but {len(labels)} labels")
        dims = [{"label": str(label), "size": 1, "stride": 1} for label in labels]
        self.add_message(
            topic,
            "std_msgs/msg/Float64MultiArray",
            t_ns,
            {"layout": {"dim": dims, "data_offset": 0}, "data": data},
        )

    def add_message(self, topic: str, msgtype: str, t_ns: int, msg: object) -> None:
        """Write any message type the type store knows (built-in or ``register_msg``-ed).

        ``msg`` is an instance of ``msgclass(msgtype)`` or a mapping of field names
        (case-insensitive, nested mappings for nested messages, int nanoseconds for
        time fields); missing fields take zero values.
        """
        name = _normalize(msgtype)
        t_ns = self._time(t_ns)
        st = self._channel(topic, name)
        self._write_obj(st, t_ns, _build(self._store, name, msg))

    # -- internals ----------------------------------------------------------------------

    def _header(self, st: _Topic, t_ns: int, frame_id: str) -> Any:
        stamp = self._types["builtin_interfaces/msg/Time"](*divmod(t_ns, 1_000_000_000))
        if self.ros_version == 1:
            return self._types["std_msgs/msg/Header"](seq=st.count, stamp=stamp, frame_id=frame_id)
        return self._types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def _twist(self, linear: FloatVector, angular: FloatVector) -> Any:
        vec = self._types["geometry_msgs/msg/Vector3"]
        return self._types["geometry_msgs/msg/Twist"](
            vec(**_vec3(linear, "linear")), vec(**_vec3(angular, "angular"))
        )

    def _write_obj(self, st: _Topic, t_ns: int, obj: Any) -> None:
        try:
            data = self._serialize(obj, st.msgtype)
        except Exception as exc:  # rosbags' serializers raise struct/Serde/Value errors
            raise InputError(f"cannot serialize a {st.msgtype} message: {exc}") from exc
        self._emit(st, t_ns, data)

    def _add_stamped(
        self, topic: str, msgtype: str, t_ns: int, frame_id: str, fields: dict[str, Any]
    ) -> None:
        t_ns = self._time(t_ns)
        st = self._channel(topic, msgtype)
        header: dict[str, Any] = {"stamp": t_ns, "frame_id": frame_id}
        if self.ros_version == 1:
            header["seq"] = st.count
        self.add_message(topic, msgtype, t_ns, {"header": header, **fields})

    def _add_compressed_color(
        self, topic: str, t_ns: int, img: np.ndarray, frame_id: str, encoding: str, codec: str
    ) -> None:
        import cv2

        if codec not in ("jpeg", "png"):
            raise InputError(f"unsupported image compression {codec!r} (choose: jpeg, png)")
        if encoding == "mono8":
            target, pixels = "mono8", _gray(img)
        elif codec == "png" and COLOR_ENCODINGS[encoding] == 4:
            target, pixels = "bgra8", cv2.cvtColor(_bgr(img), cv2.COLOR_BGR2BGRA)
        else:
            target, pixels = "bgr8", _bgr(img)
        if codec == "jpeg":
            payload = self._encode(".jpg", pixels, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        else:
            payload = self._encode(".png", pixels, _png_params(self.png_level))
        fmt = f"{encoding}; {codec} compressed {target}"
        st = self._channel(topic, _COMPRESSED)
        self._emit(st, t_ns, compressed_image_bytes(self.ros_version, st.count, t_ns, frame_id, fmt, payload))

    @staticmethod
    def _encode(ext: str, img: np.ndarray, params: list[int]) -> bytes:
        import cv2

        ok, out = cv2.imencode(ext, img, params)
        if not ok:
            raise ValueError(f"OpenCV could not encode a {img.shape} {img.dtype} image as {ext}")
        return out.tobytes()

    def _time(self, t_ns: int) -> int:
        if isinstance(t_ns, bool) or not isinstance(t_ns, int | np.integer):
            raise ValueError(f"t_ns must be integer nanoseconds, got {t_ns!r}")
        t = int(t_ns)
        limit = (2**32 if self.ros_version == 1 else 2**31) * 1_000_000_000
        if not 0 <= t < limit:
            raise ValueError(f"t_ns {t} is outside the range a ROS {self.ros_version} time can hold")
        return t

    def _channel(self, topic: str, msgtype: str) -> _Topic:
        if self._backend is None:
            raise ValueError(f"{self.path}: the log writer is closed")
        st = self._topics.get(topic)
        if st is not None:
            if st.msgtype != msgtype:
                raise InputError(f"topic {topic} already carries {st.msgtype}; cannot also write {msgtype}")
            return st
        if msgtype not in self._store.types:
            raise InputError(
                f"unknown message type {msgtype} for {topic} (register it with register_msg first)"
            )
        if self.ros_version == 1:
            msgdef, digest = self._store.generate_msgdef(msgtype)
        else:
            msgdef = self._schemas.get(msgtype) or self._store.generate_msgdef(msgtype, ros_version=2)[0]
            digest = self._store.hash_rihs01(msgtype)
        with _os_errors(self.path):
            st = _Topic(msgtype, self._backend.add_channel(topic, msgtype, msgdef, digest))
        self._topics[topic] = st
        return st

    def _emit(self, st: _Topic, t_ns: int, data: bytes | bytearray | memoryview) -> None:
        assert self._backend is not None
        with _os_errors(self.path):
            self._backend.write(st.channel, t_ns, data)
        st.count += 1


# -- helpers ---------------------------------------------------------------------------------


def _normalize(msgtype: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type`` (the type-store spelling)."""
    parts = msgtype.strip("/").split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return "/".join(parts)


def _prepare_output(path: Path, fmt: str, overwrite: bool) -> Path:
    """Check the output location and return where the backend writes.

    Refuses an existing output unless ``overwrite``; an existing directory is only
    deleted when it looks like a ROS 2 bag, so a mistyped path cannot wipe a folder.
    """
    bag_dir = fmt in ("ros2", "ros2-mcap")
    if path.exists() or path.is_symlink():
        if not overwrite:
            raise InputError("output exists", path=path, hint="pass --force to overwrite it")
        if path.is_dir() and not path.is_symlink():
            if not bag_dir:
                raise InputError(f"output is a directory, a {fmt} log is a single file", path=path)
            _remove_own_bag(path)
        elif path.is_file() and not path.is_symlink():
            _check_replaceable_file(path, fmt)
        elif bag_dir:  # a link: the link goes, never the file it names
            with _os_errors(path):
                path.unlink()
    with _os_errors(path):
        path.parent.mkdir(parents=True, exist_ok=True)
    if bag_dir:
        return path
    partial = path.with_name(f".{path.name}.partial")
    partial.unlink(missing_ok=True)
    return partial


#: The first bytes of a log of each single-file format (``--force`` replaces only such a file).
_MAGIC = {"ros1": b"#ROSBAG V", "mcap": b"\x89MCAP"}


def _check_replaceable_file(path: Path, fmt: str) -> None:
    """Refuse to replace an existing file that is not a log of ``fmt`` (a ROS 2 bag is a folder).

    Why: ``--force`` replaces an output pvreplay would write, not any file a mistyped
    ``--out`` names (a thesis, a config); a log of the same format is such an output.
    """
    magic = _MAGIC.get(fmt)
    try:
        with path.open("rb") as fh:
            head = fh.read(16)
    except OSError as exc:
        raise InputError(f"cannot read the existing output: {exc.strerror or exc}", path=path) from exc
    if magic is None or not head.startswith(magic):
        what = "a ROS 2 bag is a folder" if magic is None else f"it is not a {fmt} log"
        raise InputError(
            f"output is an existing file and {what}; --force does not replace it",
            path=path,
            hint="remove or rename it yourself, or choose another --out",
        )


def _write_bag_manifest(folder: Path) -> None:
    """Mark a finished ROS 2 bag folder as pvreplay's: ``BAG_MANIFEST`` lists its files.

    Why: ``--force`` must delete only what pvreplay wrote. A folder holding ``.mcap`` or
    ``.yaml`` files may be two recordings or a folder of configurations; only one whose
    every file this manifest names (and which has its ``metadata.yaml``) is replaced.
    """
    files = sorted(p.name for p in folder.iterdir() if p.name != BAG_MANIFEST)
    data = {"tool": "pvreplay", "version": __version__, "command": "write", "files": files}
    (folder / BAG_MANIFEST).write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")


def _own_bag_files(folder: Path) -> list[Path] | None:
    """The files of a bag folder pvreplay wrote, or None when it is not one (or holds more)."""
    try:
        data = json.loads((folder / BAG_MANIFEST).read_text(encoding="utf-8"))
        listed = set(data["files"]) if isinstance(data, dict) and data.get("tool") == "pvreplay" else None
        entries = list(folder.iterdir())
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if listed is None or "metadata.yaml" not in listed or not (folder / "metadata.yaml").is_file():
        return None
    files = [e for e in entries if e.name != BAG_MANIFEST]
    if any(e.name not in listed or e.is_symlink() or not e.is_file() for e in files):
        return None
    return files


def _remove_own_bag(path: Path) -> None:
    """Delete a ROS 2 bag folder pvreplay wrote (``_own_bag_files``); refuse any other folder whole."""
    files = _own_bag_files(path)
    if files is None:
        raise InputError(
            "output is a folder that is not a ROS 2 bag pvreplay wrote (its metadata.yaml and a "
            f"{BAG_MANIFEST} naming every file in it); refusing to delete it",
            path=path,
            hint="remove or rename it yourself, or choose another --out",
        )
    with _os_errors(path):
        for f in files:
            f.unlink()
        (path / BAG_MANIFEST).unlink(missing_ok=True)
        path.rmdir()


def _color_input(bgr: np.ndarray) -> np.ndarray:
    img = np.asarray(bgr)
    if img.dtype != np.uint8 or not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)) or img.size == 0:
        raise ValueError(f"colour image must be uint8 HxWx3 (BGR) or HxW, got {img.dtype} {img.shape}")
    return img


def _bgr(img: np.ndarray) -> np.ndarray:
    return np.repeat(img[:, :, None], 3, axis=2) if img.ndim == 2 else img


def _gray(img: np.ndarray) -> np.ndarray:
    import cv2

    return img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)


def _convert_bgr(img: np.ndarray, encoding: str, dst: np.ndarray) -> None:
    """Write ``img`` (BGR or grey) into ``dst`` (HxWxC view of the message) in ``encoding``."""
    if encoding == "mono8":
        dst[:, :, 0] = _gray(img)
        return
    if img.ndim == 2:
        dst[:, :, :3] = img[:, :, None]
    elif encoding.startswith("bgr"):
        dst[:, :, :3] = img
    else:
        dst[:, :, :3] = img[:, :, ::-1]
    if dst.shape[2] == 4:
        dst[:, :, 3] = 255


def _depth_mm(arr: np.ndarray) -> np.ndarray:
    if arr.dtype == np.uint16:
        return arr
    if np.issubdtype(arr.dtype, np.floating):
        with np.errstate(invalid="ignore"):
            mm = np.rint(arr * 1000.0)
            mm[~np.isfinite(mm) | (mm < 0)] = 0
        return np.minimum(mm, 65535).astype(np.uint16)
    raise ValueError(f"depth must be uint16 millimetres or float metres, got {arr.dtype}")


def _depth_metres(arr: np.ndarray) -> np.ndarray:
    if arr.dtype == np.uint16:
        return arr.astype(np.float32) / np.float32(1000.0)
    if np.issubdtype(arr.dtype, np.floating):
        return arr.astype(np.float32, copy=False)
    raise ValueError(f"depth must be uint16 millimetres or float metres, got {arr.dtype}")


def _inverse_depth(metres: np.ndarray) -> tuple[float, float, np.ndarray]:
    """Quantised inverse depth as compressed_depth_image_transport encodes 32FC1.

    ``q = A / z + B`` truncated to uint16 with ``A = Z0 (Z0 + 1)``, ``B = 1 - A / z_max``;
    depths that are not finite, not positive or beyond ``z_max`` become 0 (no measurement).
    """
    z0 = np.float32(DEPTH_QUANTIZATION)
    quant_a = np.float32(z0 * (z0 + np.float32(1.0)))
    quant_b = np.float32(np.float32(1.0) - quant_a / np.float32(DEPTH_MAX_M))
    valid = np.isfinite(metres) & (metres > 0) & (metres < np.float32(DEPTH_MAX_M))
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = quant_a / metres + quant_b
    inv = np.where(valid, np.clip(inv, 0, 65535), 0)
    return float(quant_a), float(quant_b), inv.astype(np.uint16)


def _png_params(level: int) -> list[int]:
    import cv2

    return [cv2.IMWRITE_PNG_COMPRESSION, level]


def _vec3(values: FloatVector, name: str) -> dict[str, float]:
    v = [float(x) for x in values]
    if len(v) != 3:
        raise ValueError(f"{name} needs 3 values, got {len(v)}")
    return {"x": v[0], "y": v[1], "z": v[2]}


# -- building type-store objects from plain mappings ------------------------------------------


def _build(store: Any, msgtype: str, value: object) -> Any:
    """A ``store`` instance of ``msgtype`` from ``value`` (instance, mapping or int ns time)."""
    from rosbags.interfaces import Nodetype

    cls = store.types[msgtype]
    if isinstance(value, cls):
        return value
    if msgtype in _TIME_TYPES and isinstance(value, int | np.integer) and not isinstance(value, bool):
        sec, nsec = divmod(int(value), 1_000_000_000)
        return cls(sec, nsec)
    if not isinstance(value, Mapping):
        raise InputError(
            f"a {msgtype} must be given as {cls.__name__} or a mapping, not {type(value).__name__}"
        )
    given = {str(k).lower(): k for k in value}
    kwargs: dict[str, Any] = {}
    for field, (node, detail) in store.fielddefs[msgtype][1]:
        key = given.pop(field.lower(), None)
        raw = value[key] if key is not None else None
        try:
            kwargs[field] = _field(store, node, detail, raw, Nodetype)
        except (TypeError, ValueError) as exc:
            raise InputError(f"bad value for {msgtype}.{field}: {exc}") from exc
    if given:
        raise InputError(f"{msgtype} has no field(s) {', '.join(sorted(map(str, given.values())))}")
    return cls(**kwargs)


def _field(store: Any, node: int, detail: Any, raw: Any, nodetype: Any) -> Any:
    if node == nodetype.BASE:
        return _base(detail[0], raw)
    if node == nodetype.NAME:
        return _build(store, detail, {} if raw is None else raw)
    sub, length = detail
    out: list[Any] | np.ndarray
    if sub[0] == nodetype.NAME:
        items = [] if raw is None else list(raw)
        if node == nodetype.ARRAY and raw is None:
            items = [{}] * length
        out = [_build(store, sub[1], item) for item in items]
    elif sub[1][0] == "string":
        blank = [""] * length if node == nodetype.ARRAY else []
        out = blank if raw is None else [str(s) for s in raw]
    else:
        dtype = np.dtype({"bool": "bool_", "char": "uint8"}.get(sub[1][0], sub[1][0]))
        if raw is None:
            out = np.zeros(length if node == nodetype.ARRAY else 0, dtype=dtype)
        else:
            out = np.ascontiguousarray(np.asarray(raw).ravel(), dtype=dtype)
    if node == nodetype.ARRAY and len(out) != length:
        raise ValueError(f"needs exactly {length} items, got {len(out)}")
    return out


def _base(typename: str, raw: Any) -> Any:
    if typename == "string":
        if raw is not None and not isinstance(raw, str):
            raise TypeError(f"expected str, got {type(raw).__name__}")
        return raw or ""
    if typename == "bool":
        return bool(raw)
    if typename.startswith("float"):
        return 0.0 if raw is None else float(raw)
    return 0 if raw is None else int(raw)
