"""Storage backends of the log writers: one small adapter per container format.

Each backend only moves already-serialized messages into a container (ROS 1 bag,
ROS 2 bag directory, plain MCAP). Message construction and serialization live in
``io.write.logs``; keeping the third-party writer APIs here means an upstream change touches
one file. Every backend registers the full message definition with each connection
(ROS 1 connection header + md5sum, rosbag2 ``message_definitions`` / MCAP schema), so any
reader can decode the log without a default type store.

This module also holds the hand-built wire layouts of ``sensor_msgs/Image`` and
``sensor_msgs/CompressedImage``: image payloads are megabytes, and filling a
pre-sized buffer straight from numpy skips the generic serializer's intermediate copies.
"""

from __future__ import annotations

import json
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

#: The rosbag2 metadata version each supported ROS 2 distribution writes. Humble's
#: rosbag2 (0.15) cannot parse the newer files (v9 stores ``offered_qos_profiles`` as a
#: YAML list with named enums, Humble expects a string with numbers), while every later
#: distribution reads v5, so Humble is the default: the widest-read.
ROS2_DISTROS: dict[str, int] = {"humble": 5, "jazzy": 9}
DEFAULT_ROS2_DISTRO = "humble"

#: The QoS every pvreplay channel offers: a default ROS 2 publisher (keep last 10, reliable,
#: volatile, automatic liveliness), as (name for v9, number for v5) per policy.
_QOS_POLICIES: tuple[tuple[str, str, int], ...] = (
    ("history", "keep_last", 1),
    ("reliability", "reliable", 1),
    ("durability", "volatile", 2),
    ("liveliness", "automatic", 1),
)
_QOS_DEPTH = 10


def check_ros2_distro(distro: str) -> str:
    """``distro`` if pvreplay writes for it, else an ``InputError`` naming the choices."""
    if distro not in ROS2_DISTROS:
        raise InputError(f"unknown ROS 2 distribution {distro!r} (choose: {', '.join(ROS2_DISTROS)})")
    return distro


def qos_profiles_yaml(distro: str) -> str:
    """``offered_qos_profiles`` as rosbag2 of ``distro`` serializes it: a YAML list of one profile.

    Humble (metadata v5) writes the policies as numbers, Jazzy (v9) as lower-case names;
    the same text goes into ``metadata.yaml`` (v5), the sqlite3 ``topics`` table and the
    MCAP channel metadata that the ``ros2`` profile requires.
    """
    named = ROS2_DISTROS[check_ros2_distro(distro)] >= 9
    policy = {key: name if named else str(number) for key, name, number in _QOS_POLICIES}
    zero = ["    sec: 0", "    nsec: 0"]  # zero durations: "unspecified", the rmw default
    return "\n".join(
        [
            f"- history: {policy['history']}",
            f"  depth: {_QOS_DEPTH}",
            f"  reliability: {policy['reliability']}",
            f"  durability: {policy['durability']}",
            "  deadline:",
            *zero,
            "  lifespan:",
            *zero,
            f"  liveliness: {policy['liveliness']}",
            "  liveliness_lease_duration:",
            *zero,
            "  avoid_ros_namespace_conventions: false",
        ]
    )


def _rosbags_qos() -> list[Any]:
    """The same profile as rosbags' ``Qos`` (its v9 writer serializes it itself)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    zero = QosTime(0, 0)
    return [
        Qos(
            QosHistory.KEEP_LAST,
            _QOS_DEPTH,
            QosReliability.RELIABLE,
            QosDurability.VOLATILE,
            zero,
            zero,
            QosLiveliness.AUTOMATIC,
            zero,
            False,
        )
    ]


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
    """ROS 2 bag directory for Jazzy (metadata v9) through ``rosbags.rosbag2.Writer``.

    With mcap storage and compression on, chunks are zstd-compressed inside the storage
    file (rosbag2's ``storage`` compression mode, readable by every MCAP reader), which
    keeps the ``metadata.yaml`` free of the deprecated file/message compression modes.
    """

    def __init__(self, path: Path, storage: str, compression: str | None) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

        super().__init__(path)
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self._writer = Writer(path, version=9, storage_plugin=plugin)
        if compression is not None:
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._writer.open()

    def add_channel(self, topic: str, msgtype: str, msgdef: str, digest: str) -> Any:
        return self._writer.add_connection(
            topic, msgtype, msgdef=msgdef, rihs01=digest, offered_qos_profiles=_rosbags_qos()
        )

    def write(self, channel: Any, t_ns: int, data: bytes | bytearray | memoryview) -> None:
        self._writer.write(channel, t_ns, data)

    def close(self) -> None:
        self._writer.close()

    def abort(self) -> None:
        self._writer.abort()
        shutil.rmtree(self.path, ignore_errors=True)


class McapBackend(Backend):
    """Plain MCAP through ``mcap.writer.Writer``: ``ros2`` profile, ``ros2msg`` schemas, ``cdr``.

    Every channel carries the ``offered_qos_profiles`` metadata the ``ros2`` profile
    requires, in the serialization of ``distro``'s rosbag2.
    """

    def __init__(
        self,
        path: Path,
        compression: str | None,
        chunk_size: int | None,
        library: str,
        distro: str = DEFAULT_ROS2_DISTRO,
    ) -> None:
        from mcap.writer import CompressionType, Writer

        super().__init__(path)
        self._qos = qos_profiles_yaml(distro)
        self._stream = path.open("xb")
        kind = CompressionType[compression.upper()] if compression else CompressionType.NONE
        size = chunk_size if chunk_size is not None else 1 << 20
        # the data-section CRC too, so a sequential read of our own files checks every byte
        self._writer = Writer(self._stream, compression=kind, chunk_size=size, enable_data_crcs=True)
        self._writer.start(profile="ros2", library=library)
        self._schemas: dict[str, int] = {}
        self._sequence: dict[int, int] = {}

    def add_channel(self, topic: str, msgtype: str, msgdef: str, digest: str) -> Any:
        schema_id = self._schemas.get(msgtype)
        if schema_id is None:
            schema_id = self._writer.register_schema(msgtype, "ros2msg", msgdef.encode())
            self._schemas[msgtype] = schema_id
        channel = self._writer.register_channel(
            topic, "cdr", schema_id, metadata={"offered_qos_profiles": self._qos}
        )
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


class HumbleBagBackend(Backend):
    """ROS 2 bag directory as Humble's rosbag2 writes it: ``metadata.yaml`` v5.

    rosbags writes only v8/v9, which Humble cannot read, so this is written here: sqlite3
    storage in the schema-3 layout of Humble (``topics`` without a type hash), plus a
    ``message_definitions`` table Humble ignores and newer readers (pvreplay's own) use;
    or mcap storage through ``McapBackend`` (definitions in the MCAP schemas).
    """

    def __init__(
        self, path: Path, storage: str, compression: str | None, chunk_size: int | None, library: str
    ) -> None:
        super().__init__(path)
        self.storage = storage
        self._qos = qos_profiles_yaml("humble")
        path.mkdir(parents=True)
        self._file = path / f"{path.name}_0.{'mcap' if storage == 'mcap' else 'db3'}"
        self._topics: list[tuple[str, str]] = []
        self._counts: list[int] = []
        self._defined: set[str] = set()
        self._t_min, self._t_max = 2**63 - 1, 0
        self._inner: McapBackend | None = None
        self._db: Any = None
        try:
            if storage == "mcap":
                self._inner = McapBackend(self._file, compression, chunk_size, library, "humble")
            else:
                import sqlite3

                self._db = sqlite3.connect(self._file)
                self._db.executescript(_HUMBLE_SQLITE_SCHEMA)
        except BaseException:
            self.abort()
            raise

    def add_channel(self, topic: str, msgtype: str, msgdef: str, digest: str) -> Any:
        cid = len(self._topics)
        self._topics.append((topic, msgtype))
        self._counts.append(0)
        if self._inner is not None:
            return (cid, self._inner.add_channel(topic, msgtype, msgdef, digest))
        self._db.execute(
            "INSERT INTO topics VALUES (?, ?, ?, ?, ?)", (cid + 1, topic, msgtype, "cdr", self._qos)
        )
        if msgtype not in self._defined:
            self._defined.add(msgtype)
            self._db.execute(
                "INSERT INTO message_definitions (topic_type, encoding, encoded_message_definition,"
                " type_description_hash) VALUES (?, 'ros2msg', ?, ?)",
                (msgtype, msgdef, digest),
            )
        return (cid, None)

    def write(self, channel: Any, t_ns: int, data: bytes | bytearray | memoryview) -> None:
        cid, inner = channel
        if self._inner is not None:
            self._inner.write(inner, t_ns, data)
        else:
            self._db.execute(
                "INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)",
                (cid + 1, t_ns, bytes(data)),
            )
        self._counts[cid] += 1
        self._t_min, self._t_max = min(self._t_min, t_ns), max(self._t_max, t_ns)

    def close(self) -> None:
        text = self._metadata()
        if self._inner is not None:
            self._inner.close()
        else:
            self._db.execute("INSERT INTO metadata (metadata_version, metadata) VALUES (5, ?)", (text,))
            self._db.commit()
            self._db.close()
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text("rosbag2_bagfile_information:\n" + _indent(text) + "\n", encoding="utf-8")
        tmp.replace(self.path / "metadata.yaml")

    def abort(self) -> None:
        if self._inner is not None:
            self._inner.abort()
        if self._db is not None:
            self._db.close()
        shutil.rmtree(self.path, ignore_errors=True)

    def _metadata(self) -> str:
        """The ``rosbag2_bagfile_information`` mapping of v5, as Humble's yaml-cpp writes its fields."""
        total = sum(self._counts)
        start = self._t_min if total else 0
        duration = self._t_max - self._t_min if total else 0
        out = [
            "version: 5",
            f"storage_identifier: {self.storage}",
            "duration:",
            f"  nanoseconds: {duration}",
            "starting_time:",
            f"  nanoseconds_since_epoch: {start}",
            f"message_count: {total}",
            "topics_with_message_count:" + ("" if self._topics else " []"),
        ]
        for (topic, msgtype), count in zip(self._topics, self._counts, strict=True):
            out += [
                "  - topic_metadata:",
                f"      name: {json.dumps(topic)}",
                f"      type: {json.dumps(msgtype)}",
                "      serialization_format: cdr",
                f"      offered_qos_profiles: {json.dumps(self._qos)}",
                f"    message_count: {count}",
            ]
        out += [
            'compression_format: ""',
            'compression_mode: ""',
            "relative_file_paths:",
            f"  - {self._file.name}",
            "files:",
            f"  - path: {self._file.name}",
            "    starting_time:",
            f"      nanoseconds_since_epoch: {start}",
            "    duration:",
            f"      nanoseconds: {duration}",
            f"    message_count: {total}",
        ]
        return "\n".join(out)


#: Humble's sqlite3 layout (schema version 3), plus ``message_definitions`` (schema 4's
#: table, which Humble never queries) so the bag still carries its definitions.
_HUMBLE_SQLITE_SCHEMA = """
CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL, metadata TEXT NOT NULL);
CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
  serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);
CREATE TABLE message_definitions(id INTEGER PRIMARY KEY, topic_type TEXT NOT NULL, encoding TEXT NOT NULL,
  encoded_message_definition TEXT NOT NULL, type_description_hash TEXT NOT NULL);
CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, timestamp INTEGER NOT NULL,
  data BLOB NOT NULL);
CREATE INDEX timestamp_idx ON messages (timestamp ASC);
INSERT INTO schema (schema_version, ros_distro) VALUES (3, 'humble');
"""


def _indent(text: str) -> str:
    return "\n".join("  " + line for line in text.splitlines())


def make_backend(
    path: Path,
    fmt: str,
    compression: str | None,
    chunk_size: int | None,
    library: str,
    distro: str = DEFAULT_ROS2_DISTRO,
) -> Backend:
    """The backend for ``fmt`` (one of ``write.FORMATS``) writing to ``path``.

    ``chunk_size`` (bytes before a chunk is closed) applies to ROS 1 bags and plain MCAP
    (and Humble's mcap storage); rosbags' rosbag2 mcap storage uses a fixed 1 MiB.
    ``distro`` picks the rosbag2 metadata version of ROS 2 bags (``ROS2_DISTROS``) and the
    QoS serialization of every ROS 2 channel.
    """
    check_ros2_distro(distro)
    if fmt == "ros1":
        return Ros1Backend(path, compression, chunk_size)
    if fmt in ("ros2", "ros2-mcap"):
        storage = "mcap" if fmt == "ros2-mcap" else "sqlite3"
        if distro == "humble":
            return HumbleBagBackend(path, storage, compression, chunk_size, library)
        return Ros2Backend(path, storage, compression)
    if fmt == "mcap":
        return McapBackend(path, compression, chunk_size, library, distro)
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
