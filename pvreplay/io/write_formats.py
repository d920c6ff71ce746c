"""Storage backends of the log writers: one small adapter per container format.

Each backend only moves already-serialized messages into a container (ROS 1 bag,
ROS 2 bag directory, plain MCAP). Message construction and serialization live in
``io.write``; keeping the third-party writer APIs here means an upstream change touches
one file. Every backend registers the full message definition with each connection
(ROS 1 connection header + md5sum, rosbag2 ``message_definitions`` / MCAP schema), so any
reader can decode the log without a default type store.

This module also holds the hand-built wire layouts of ``sensor_msgs/Image`` and
``sensor_msgs/CompressedImage``: image payloads are megabytes, and filling a
pre-sized buffer straight from numpy skips the generic serializer's intermediate copies.
"""

from __future__ import annotations

import shutil
import struct
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any

from pvreplay.errors import InputError

#: Chunk compression each format accepts; the first is the default.
CHUNK_COMPRESSIONS: dict[str, tuple[str, ...]] = {
    "ros1": ("lz4", "bz2"),
    "ros2": (),
    "ros2-mcap": ("zstd",),
    "mcap": ("zstd", "lz4"),
}

_CDR_LE_HEADER = b"\x00\x01\x00\x00"


class Backend(ABC):
    """A container being written; ``ros_version`` says which serialization it stores."""

    ros_version: int = 2

    def __init__(self, path: Path) -> None:
        self.path = path

    @abstractmethod
    def add_channel(self, topic: str, msgtype: str, msgdef: str, digest: str) -> Any:
        """Register ``topic`` with its full definition; returns the handle ``write`` takes."""

    @abstractmethod
    def write(self, channel: Any, t_ns: int, data: bytes | bytearray | memoryview) -> None:
        """Append one serialized message with record time ``t_ns``."""

    @abstractmethod
    def close(self) -> None:
        """Write the index / summary / metadata; the log is complete afterwards."""

    @abstractmethod
    def abort(self) -> None:
        """Stop without finalising and remove what was written."""


class Ros1Backend(Backend):
    """ROS 1 bag 2.0 through ``rosbags.rosbag1.Writer`` (chunks lz4, bz2 or uncompressed)."""

    ros_version = 1

    def __init__(self, path: Path, compression: str | None, chunk_size: int | None) -> None:
        from rosbags.rosbag1 import Writer

        super().__init__(path)
        self._writer = Writer(path)
        if chunk_size is not None:
            self._writer.chunk_threshold = chunk_size
        if compression is not None:
            self._writer.set_compression(Writer.CompressionFormat[compression.upper()])
        self._writer.open()

    def add_channel(self, topic: str, msgtype: str, msgdef: str, digest: str) -> Any:
        return self._writer.add_connection(topic, msgtype, msgdef=msgdef, md5sum=digest)

    def write(self, channel: Any, t_ns: int, data: bytes | bytearray | memoryview) -> None:
        self._writer.write(channel, t_ns, data)

    def close(self) -> None:
        self._writer.close()

    def abort(self) -> None:
        bio = self._writer.bio
        if bio is not None and not bio.closed:
            bio.close()
        self.path.unlink(missing_ok=True)


class Ros2Backend(Backend):
    """ROS 2 bag directory through ``rosbags.rosbag2.Writer`` (sqlite3 or mcap storage).

    The latest metadata version rosbags writes is used; with mcap storage and
    compression on, chunks are zstd-compressed inside the storage file (rosbag2's
    ``storage`` compression mode, readable by every MCAP reader), which keeps the
    ``metadata.yaml`` free of the deprecated file/message compression modes.
    """

    def __init__(self, path: Path, storage: str, compression: str | None) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

        super().__init__(path)
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self._writer = Writer(path, version=Writer.VERSION_LATEST, storage_plugin=plugin)
        if compression is not None:
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._writer.open()

    def add_channel(self, topic: str, msgtype: str, msgdef: str, digest: str) -> Any:
        return self._writer.add_connection(topic, msgtype, msgdef=msgdef, rihs01=digest)

    def write(self, channel: Any, t_ns: int, data: bytes | bytearray | memoryview) -> None:
        self._writer.write(channel, t_ns, data)

    def close(self) -> None:
        self._writer.close()

    def abort(self) -> None:
        self._writer.abort()
        shutil.rmtree(self.path, ignore_errors=True)


class McapBackend(Backend):
    """Plain MCAP through ``mcap.writer.Writer``: ``ros2`` profile, ``ros2msg`` schemas, ``cdr``."""

    def __init__(self, path: Path, compression: str | None, chunk_size: int | None, library: str) -> None:
        from mcap.writer import CompressionType, Writer

        super().__init__(path)
        self._stream = path.open("xb")
        kind = CompressionType[compression.upper()] if compression else CompressionType.NONE
        size = chunk_size if chunk_size is not None else 1 << 20
        self._writer = Writer(self._stream, compression=kind, chunk_size=size)
        self._writer.start(profile="ros2", library=library)
        self._schemas: dict[str, int] = {}
        self._sequence: dict[int, int] = {}

    def add_channel(self, topic: str, msgtype: str, msgdef: str, digest: str) -> Any:
        schema_id = self._schemas.get(msgtype)
        if schema_id is None:
            schema_id = self._writer.register_schema(msgtype, "ros2msg", msgdef.encode())
            self._schemas[msgtype] = schema_id
        channel = self._writer.register_channel(topic, "cdr", schema_id)
        self._sequence[channel] = 0
        return channel

    def write(self, channel: Any, t_ns: int, data: bytes | bytearray | memoryview) -> None:
        seq = self._sequence[channel]
        self._sequence[channel] = seq + 1
        self._writer.add_message(channel, log_time=t_ns, data=data, publish_time=t_ns, sequence=seq)

    def close(self) -> None:
        try:
            self._writer.finish()
        finally:
            self._stream.close()

    def abort(self) -> None:
        self._stream.close()
        self.path.unlink(missing_ok=True)


def make_backend(
    path: Path, fmt: str, compression: str | None, chunk_size: int | None, library: str
) -> Backend:
    """The backend for ``fmt`` (one of ``write.FORMATS``) writing to ``path``.

    ``chunk_size`` (bytes before a chunk is closed) applies to ROS 1 bags and plain MCAP;
    rosbags' rosbag2 mcap storage uses a fixed 1 MiB.
    """
    if fmt == "ros1":
        return Ros1Backend(path, compression, chunk_size)
    if fmt == "ros2":
        return Ros2Backend(path, "sqlite3", compression)
    if fmt == "ros2-mcap":
        return Ros2Backend(path, "mcap", compression)
    if fmt == "mcap":
        return McapBackend(path, compression, chunk_size, library)
    raise InputError(f"unknown log format {fmt!r} (choose one of ros1, ros2, ros2-mcap, mcap)")


def resolve_compression(fmt: str, compress: bool, name: str | None) -> str | None:
    """Resolve the chunk compression for ``fmt``: ``name`` if given, else the format's default."""
    allowed = CHUNK_COMPRESSIONS.get(fmt, ())
    if not compress:
        return None
    if name is None:
        return allowed[0] if allowed else None
    if name not in allowed:
        choices = ", ".join(allowed) or "none"
        raise InputError(f"chunk compression {name!r} is not available for {fmt} logs (choose: {choices})")
    return name


# -- hand-built wire layouts of the image messages ----------------------------------------


class _Cdr:
    """Little-endian CDR writer for the few field kinds of the image messages."""

    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray(_CDR_LE_HEADER)

    def _align(self, size: int) -> None:
        pad = -(len(self.buf) - 4) % size
        if pad:
            self.buf += b"\x00" * pad

    def u32(self, value: int) -> None:
        self._align(4)
        self.buf += struct.pack("<I", value)

    def i32(self, value: int) -> None:
        self._align(4)
        self.buf += struct.pack("<i", value)

    def u8(self, value: int) -> None:
        self.buf.append(value)

    def string(self, text: str) -> None:
        raw = text.encode()
        self.u32(len(raw) + 1)
        self.buf += raw + b"\x00"


def _ros1_string(text: str) -> bytes:
    raw = text.encode()
    return struct.pack("<I", len(raw)) + raw


def _header_prefix(ros_version: int, seq: int, t_ns: int, frame_id: str) -> bytes | _Cdr:
    sec, nsec = divmod(t_ns, 1_000_000_000)
    if ros_version == 1:
        return struct.pack("<III", seq, sec, nsec) + _ros1_string(frame_id)
    cdr = _Cdr()
    cdr.i32(sec)
    cdr.u32(nsec)
    cdr.string(frame_id)
    return cdr


def image_buffer(
    ros_version: int,
    seq: int,
    t_ns: int,
    frame_id: str,
    height: int,
    width: int,
    encoding: str,
    step: int,
) -> tuple[bytearray, int]:
    """A serialized ``sensor_msgs/Image`` with its pixel bytes still to be filled in.

    Returns the whole message buffer (pixel area zeroed) and the offset where the
    ``height * step`` pixel bytes start, so the caller converts straight into it.
    """
    nbytes = height * step
    head = _header_prefix(ros_version, seq, t_ns, frame_id)
    if isinstance(head, bytes):
        prefix = head + struct.pack("<II", height, width) + _ros1_string(encoding)
        prefix += struct.pack("<BII", 0, step, nbytes)
    else:
        head.u32(height)
        head.u32(width)
        head.string(encoding)
        head.u8(0)
        head.u32(step)
        head.u32(nbytes)
        prefix = bytes(head.buf)
    buf = bytearray(len(prefix) + nbytes)
    buf[: len(prefix)] = prefix
    return buf, len(prefix)


def compressed_image_bytes(
    ros_version: int, seq: int, t_ns: int, frame_id: str, fmt: str, payload: bytes
) -> bytes:
    """A serialized ``sensor_msgs/CompressedImage`` carrying ``payload`` in ``format`` ``fmt``."""
    head = _header_prefix(ros_version, seq, t_ns, frame_id)
    if isinstance(head, bytes):
        return b"".join((head, _ros1_string(fmt), struct.pack("<I", len(payload)), payload))
    head.string(fmt)
    head.u32(len(payload))
    return b"".join((head.buf, payload))
