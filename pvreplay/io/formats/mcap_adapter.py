"""MCAP reading for pvreplay: record framing, summary, chunks and messages.

The one module that imports the ``mcap`` library for reading. It does not use
``mcap.reader.make_reader`` for messages because that reader fails with ``KeyError`` on
valid files whose channels appear only inside chunks (conformance ``*-ch-chx-mx``),
copies every payload twice, and raises library exceptions in the middle of a stream.
Here the framing (opcode, length, body) is read by hand, so unknown bytes after the known
fields of a record (padding) are skipped by construction, damage is raised as
``McapDamageError`` naming the offset where it was found, and large payloads are views into
the chunk buffer. The library parses the summary-only record bodies (Header,
Statistics, ChunkIndex) and supplies the opcodes.

Every ``iter_*`` call opens its own file handle, so several message streams of one file
can be consumed side by side (a synchroniser reading color and odometry at once).
"""

from __future__ import annotations

import heapq
import io
import itertools
import struct
import threading
import zlib
from collections.abc import Callable, Collection, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import ChunkIndex, Header, Statistics

from pvreplay.errors import LogFormatError

_MAGIC_PREFIX = b"\x89MCAP"
_MAGIC_SUFFIX = b"\r\n"
_REC = struct.Struct("<BQ")  # opcode, body length
_MSG = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_MSG_HEAD = _MSG.size  # 22
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_FOOTER = struct.Struct("<BQQQI")  # opcode, length(=20), summary start, summary offset start, crc
_FOOTER_SIZE = _FOOTER.size  # 29

#: Payloads at least this large are yielded as views into their chunk (no copy); smaller
#: ones are copied so that keeping e.g. every odometry message does not pin whole chunks
#: of images in memory.
VIEW_MIN_BYTES = 1 << 16

_OP_MESSAGE = int(Opcode.MESSAGE)
_OP_CHUNK = int(Opcode.CHUNK)
_OP_SCHEMA = int(Opcode.SCHEMA)
_OP_CHANNEL = int(Opcode.CHANNEL)
_OP_FOOTER = int(Opcode.FOOTER)
_OP_HEADER = int(Opcode.HEADER)
_OP_STATISTICS = int(Opcode.STATISTICS)
_OP_CHUNK_INDEX = int(Opcode.CHUNK_INDEX)
_OP_DATA_END = int(Opcode.DATA_END)
_OP_MESSAGE_INDEX = int(Opcode.MESSAGE_INDEX)
_INDEX_HEAD = struct.Struct("<HI")  # MessageIndex: channel id, byte length of its records
_INDEX_ENTRY = struct.Struct("<QQ")  # log time, offset inside the uncompressed chunk
#: Largest MessageIndex record read after a chunk (16 bytes a message).
_MAX_INDEX_BYTES = 1 << 24
#: Most messages the MessageIndex of one chunk may list (a 1 MiB chunk of the smallest
#: messages holds 34 000); more is damage.
MAX_INDEXED_MESSAGES = 1 << 18

#: Largest uncompressed chunk pvreplay accepts: a sane limit on an allocation sized by a
#: field of the file (the MCAP writers' default chunk is 4 MiB; ours 1 MiB).
MAX_CHUNK_BYTES = 1 << 30
#: Most output one input byte can give: lz4 (at most about 255:1) and zstd (a 128 KiB RLE
#: block from 4 bytes). A declared size beyond this ratio is damage, not data.
_MAX_RATIO = {"lz4": 256, "zstd": 1 << 15}
#: Bytes read per step while resynchronising on the next Chunk record after damage.
_RESYNC_WINDOW = 1 << 20

#: Called with (offset, size, why) for each chunk skipped as damaged.
DamageHook = Callable[[int, int, str], None]


class McapDamageError(Exception):
    """Damage found while reading (truncation, bad chunk); ``str`` is one line."""


@dataclass(frozen=True, slots=True)
class LostAt:
    """The payload of a message lost with the damaged chunk at ``offset`` (``McapFile.keep_lost``)."""

    offset: int


@dataclass(frozen=True, slots=True)
class SchemaRec:
    """A Schema record: ``data`` is the message definition in ``encoding``."""

    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True, slots=True)
class ChannelRec:
    """A Channel record (metadata map dropped: pvreplay does not use it)."""

    id: int
    schema_id: int
    topic: str
    message_encoding: str


@dataclass(frozen=True, slots=True)
class ChunkRef:
    """Where a chunk is and what it holds, from a ChunkIndex record."""

    offset: int
    length: int
    start: int
    end: int
    #: Channels with messages in the chunk, None when the index does not say.
    channel_ids: frozenset[int] | None


@dataclass(slots=True)
class Summary:
    """The summary section: schemas, channels, statistics and the chunk index."""

    schemas: dict[int, SchemaRec] = field(default_factory=dict)
    channels: dict[int, ChannelRec] = field(default_factory=dict)
    statistics: Statistics | None = None
    chunks: list[ChunkRef] = field(default_factory=list)

    def complete(self) -> bool:
        """True when statistics and channels alone give every topic and count.

        Why: files written without repeated channels (``-ch-chx-mx``) carry counts per
        channel id but no names for them; a scan is then the only way to list topics.
        """
        stats = self.statistics
        if stats is None:
            return False
        counts = stats.channel_message_counts
        if sum(counts.values()) != stats.message_count:
            return False
        if any(cid not in self.channels for cid, n in counts.items() if n):
            return False
        return all(c.schema_id == 0 or c.schema_id in self.schemas for c in self.channels.values())


@dataclass(slots=True)
class StreamState:
    """Schemas, channels and counts collected while streaming through a file."""

    topics: frozenset[str] | None = None
    schemas: dict[int, SchemaRec] = field(default_factory=dict)
    channels: dict[int, ChannelRec] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    wanted: set[int] = field(default_factory=set)
    unknown_channel_messages: int = 0
    out_of_order: bool = False
    start: int | None = None
    end: int | None = None

    def add_channel(self, channel: ChannelRec) -> None:
        self.channels[channel.id] = channel
        self.counts.setdefault(channel.id, 0)
        if self.topics is None or channel.topic in self.topics:
            self.wanted.add(channel.id)
        else:
            self.wanted.discard(channel.id)


def _is_magic(head: bytes) -> bool:
    return len(head) >= 8 and head.startswith(_MAGIC_PREFIX) and head[6:8] == _MAGIC_SUFFIX


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


def _read_str(buf: bytes | memoryview, p: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, p)
    p += 4
    end = p + n
    if end > len(buf):
        raise ValueError("string runs past the end of its record")
    return bytes(buf[p:end]).decode("utf-8"), end


def parse_schema(body: bytes | memoryview) -> SchemaRec:
    """Parse a Schema record body; extra bytes after the known fields are ignored."""
    (sid,) = _U16.unpack_from(body, 0)
    name, p = _read_str(body, 2)
    encoding, p = _read_str(body, p)
    (n,) = _U32.unpack_from(body, p)
    p += 4
    if p + n > len(body):
        raise ValueError("schema data runs past the end of its record")
    return SchemaRec(sid, name, encoding, bytes(body[p : p + n]))


def parse_channel(body: bytes | memoryview) -> ChannelRec:
    """Parse a Channel record body; the metadata map and any padding are skipped."""
    cid, schema_id = struct.unpack_from("<HH", body, 0)
    topic, p = _read_str(body, 4)
    encoding, p = _read_str(body, p)
    return ChannelRec(cid, schema_id, topic, encoding)


def _library_parse(cls: type, body: bytes) -> object:
    return cls.read(ReadDataStream(io.BytesIO(body)))  # type: ignore[attr-defined]


_local = threading.local()


def _zstd() -> zstandard.ZstdDecompressor:
    """One decompressor per thread: creating one per chunk costs about 1 ms."""
    dctx = getattr(_local, "zstd", None)
    if dctx is None:
        dctx = _local.zstd = zstandard.ZstdDecompressor()
    return dctx


def _decompress(compression: str, data: memoryview, size: int) -> bytes | memoryview:
    """Decompress one chunk, never allocating more than its declared (and checked) ``size``."""
    if compression == "":
        return data
    if compression not in _MAX_RATIO:
        raise McapDamageError(f"chunk compression {compression!r} is not supported (only none, lz4, zstd)")
    if size > MAX_CHUNK_BYTES or size > _MAX_RATIO[compression] * len(data) + 4096:
        raise McapDamageError(f"declares {size} uncompressed bytes from {len(data)} ({compression})")
    if compression == "zstd":
        # decompress() allocates the frame's own content size when it has one: it must agree.
        declared = zstandard.frame_content_size(data)
        if declared not in (-1, size):
            raise McapDamageError(f"zstd frame declares {declared} bytes, the chunk header {size}")
        return _zstd().decompress(data, max_output_size=size)
    out: bytes = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size)
    return out


def open_chunk(body: bytes, offset: int, *, validate_crc: bool) -> bytes | memoryview:
    """The uncompressed records of a Chunk record body, checked for size and CRC.

    The CRC (when the writer stored one) is checked unless ``validate_crc`` is False:
    an uncompressed chunk with flipped pixel bytes passes every other check.
    """
    try:
        _start, _end, usize, crc, clen = _CHUNK_HEAD.unpack_from(body, 0)
        p = _CHUNK_HEAD.size
        compression = bytes(body[p : p + clen]).decode("utf-8")
        p += clen
        (rlen,) = _U64.unpack_from(body, p)
        p += 8
    except (struct.error, UnicodeDecodeError) as exc:
        raise McapDamageError(f"bad chunk header at offset {offset}: {_one_line(exc)}") from None
    if p + rlen > len(body):
        raise McapDamageError(f"chunk at offset {offset} declares more data than its record holds")
    try:
        buf = _decompress(compression, memoryview(body)[p : p + rlen], usize)
    except McapDamageError:
        raise
    except Exception as exc:
        raise McapDamageError(
            f"chunk at offset {offset} does not decompress ({compression}): {_one_line(exc)}"
        ) from None
    if len(buf) != usize:
        raise McapDamageError(f"chunk at offset {offset} holds {len(buf)} bytes, its header says {usize}")
    if crc and validate_crc and zlib.crc32(buf) != crc:
        raise McapDamageError(f"chunk at offset {offset} fails its CRC check")
    return buf


def chunk_messages(
    buf: bytes | memoryview, offset: int, state: StreamState, *, want_data: bool = True
) -> list[tuple[int, int, bytes | memoryview | None]]:
    """``(log_time, channel_id, data)`` of the wanted messages of one chunk, in log-time order.

    Schema and Channel records inside the chunk are added to ``state``; counts of every
    channel are updated. Sorting is stable, so messages with equal times keep file order.
    """
    view = memoryview(buf)
    size = len(view)
    out: list[tuple[int, int, bytes | memoryview | None]] = []
    append = out.append
    counts = state.counts
    wanted = state.wanted
    unpack_rec = _REC.unpack_from
    unpack_msg = _MSG.unpack_from
    p = 0
    ordered = True
    last = -1
    while p < size:
        if p + 9 > size:
            raise McapDamageError(f"chunk at offset {offset} ends inside a record header")
        op, length = unpack_rec(view, p)
        body = p + 9
        nxt = body + length
        if nxt > size:
            raise McapDamageError(f"record inside the chunk at offset {offset} runs past the chunk's end")
        if op == _OP_MESSAGE:
            if length < _MSG_HEAD:
                raise McapDamageError(f"message record inside the chunk at offset {offset} is too short")
            cid, _seq, log_time, _pub = unpack_msg(view, body)
            if cid in counts:
                counts[cid] += 1
                if cid in wanted:
                    data: bytes | memoryview | None = None
                    if want_data:
                        data = view[body + _MSG_HEAD : nxt]
                        if length < VIEW_MIN_BYTES:
                            data = bytes(data)
                    append((log_time, cid, data))
                    if log_time < last:
                        ordered = False
                    last = log_time
                _track_time(state, log_time)
            else:
                state.unknown_channel_messages += 1
        elif op in (_OP_SCHEMA, _OP_CHANNEL):
            _add_definition(state, op, view[body:nxt], offset)
        p = nxt
    if not ordered:
        out.sort(key=_time_key)
    return out


def _time_key(item: tuple[int, int, object]) -> int:
    return item[0]


def _track_time(state: StreamState, t: int) -> None:
    if state.start is None or t < state.start:
        state.start = t
    if state.end is None or t > state.end:
        state.end = t


def _add_definition(state: StreamState, op: int, body: memoryview | bytes, offset: int) -> None:
    try:
        if op == _OP_SCHEMA:
            schema = parse_schema(body)
            state.schemas[schema.id] = schema
        else:
            state.add_channel(parse_channel(body))
    except (struct.error, ValueError) as exc:
        kind = "schema" if op == _OP_SCHEMA else "channel"
        raise McapDamageError(f"bad {kind} record near offset {offset}: {_one_line(exc)}") from None


class _DataCrc:
    """The CRC-32 of the data section so far (MCAP: every byte from the magic up to DataEnd)."""

    def __init__(self) -> None:
        self.value = 0

    def add(self, data: bytes | memoryview) -> None:
        self.value = zlib.crc32(data, self.value)

    def skip(self, f: BinaryIO, length: int) -> None:
        """Read past a record pvreplay does not use, into the CRC (in 1 MiB pieces: bounded memory)."""
        while length > 0:
            piece = f.read(min(length, 1 << 20))
            if not piece:
                return  # cut short: the next read reports the truncation
            self.add(piece)
            length -= len(piece)


class McapFile:
    """One MCAP file: magic and header checked at open, summary read on demand."""

    def __init__(self, path: str | Path, *, validate_crcs: bool = True) -> None:
        self.path = Path(path)
        self.validate_crcs = validate_crcs
        try:
            with self.path.open("rb") as f:
                self.size = f.seek(0, io.SEEK_END)
                f.seek(0)
                head = f.read(8 + 9)
                self._check_magic(head)
                self.version = chr(head[5])
                (op, length) = _REC.unpack_from(head, 8) if len(head) >= 17 else (None, 0)
                if op != _OP_HEADER:
                    raise LogFormatError(
                        "MCAP file does not start with a Header record",
                        path=self.path,
                        hint="file is damaged",
                    )
                if 17 + length > self.size:
                    raise LogFormatError("MCAP file ends inside its Header record", path=self.path)
                header = _library_parse(Header, f.read(length))
        except OSError as exc:
            raise LogFormatError(f"cannot be read: {exc.strerror or exc}", path=self.path) from None
        except LogFormatError:
            raise
        except Exception as exc:
            raise LogFormatError(f"bad MCAP Header record: {_one_line(exc)}", path=self.path) from None
        self.profile: str = header.profile  # type: ignore[attr-defined]
        self.library: str = header.library  # type: ignore[attr-defined]
        self._summary: Summary | None = None
        self._summary_read = False
        #: Why the summary was not used (None when it was, or there is none).
        self.summary_problem: str | None = None
        #: The data section's CRC against its DataEnd record, once a sequential pass has
        #: read all of it: None until then (or when there is nothing to check), else a
        #: sentence when they differ (``data_crc_checked`` says whether a check was made).
        self.data_crc_problem: str | None = None
        self.data_crc_checked = False
        self._data_crc_todo = validate_crcs
        self._stored_crc: int | None = None  # DataEnd's CRC as the footer locates it; -1: not found
        #: After a damaged chunk, yield ``(log_time, channel, LostAt)`` for each wanted message
        #: its MessageIndex records list (``LogReader.report_lost``): its frames get rows.
        self.keep_lost = False
        #: Set when a chunk index time span proved false (``iter_indexed``): a warning.
        self.span_problem: str | None = None
        #: Set when a chunk index left out a channel a chunk holds (``iter_indexed``): a warning.
        self.channel_problem: str | None = None

    def _check_magic(self, head: bytes) -> None:
        if not head:
            raise LogFormatError("file is empty", path=self.path, hint="the recording holds no data")
        if not _is_magic(head):
            hint = "not an MCAP file"
            if head.startswith(_MAGIC_PREFIX) and head[6:7] == b"\n":
                hint = "the CR byte is missing: the file was damaged by line-ending conversion"
            raise LogFormatError(f"bad MCAP magic {head[:8]!r}", path=self.path, hint=hint)

    # -- summary ---------------------------------------------------------------------

    def summary(self) -> Summary | None:
        """The summary section, or None when absent or unusable (``summary_problem`` says why)."""
        if not self._summary_read:
            self._summary_read = True
            try:
                self._summary = self._read_summary()
            except Exception as exc:
                self.summary_problem = f"summary section unreadable: {_one_line(exc)}"
                self._summary = None
        return self._summary

    def _read_summary(self) -> Summary | None:
        if self.size < 8 + _FOOTER_SIZE + 8:
            self.summary_problem = "file too short for a footer"
            return None
        footer_at = self.size - 8 - _FOOTER_SIZE
        with self.path.open("rb") as f:
            f.seek(footer_at)
            tail = f.read(_FOOTER_SIZE + 8)
            if not _is_magic(tail[_FOOTER_SIZE:]):
                self.summary_problem = "no footer magic at the end of the file (truncated?)"
                return None
            op, length, start, _offsets, crc = _FOOTER.unpack_from(tail, 0)
            if op != _OP_FOOTER or length != 20:
                self.summary_problem = "no Footer record at the end of the file"
                return None
            if start == 0:
                return None
            if not 8 < start <= footer_at:
                self.summary_problem = (
                    f"footer points at summary offset {start}, which is not between the magic "
                    f"(byte 8) and the footer (byte {footer_at})"
                )
                return None
            f.seek(start)
            data = f.read(footer_at - start)
        if crc and zlib.crc32(tail[: 9 + 16], zlib.crc32(data)) != crc:
            self.summary_problem = "summary section fails its CRC check"
            return None
        summary = Summary()
        view = memoryview(data)
        p = 0
        while p < len(view):
            op, length = _REC.unpack_from(view, p)
            body = view[p + 9 : p + 9 + length]
            if len(body) != length:
                raise ValueError("summary record runs past the footer")
            if op == _OP_SCHEMA:
                schema = parse_schema(body)
                summary.schemas[schema.id] = schema
            elif op == _OP_CHANNEL:
                channel = parse_channel(body)
                summary.channels[channel.id] = channel
            elif op == _OP_STATISTICS:
                summary.statistics = _library_parse(Statistics, bytes(body))  # type: ignore[assignment]
            elif op == _OP_CHUNK_INDEX:
                ci: ChunkIndex = _library_parse(ChunkIndex, bytes(body))  # type: ignore[assignment]
                ids = frozenset(ci.message_index_offsets) or None
                summary.chunks.append(
                    ChunkRef(
                        ci.chunk_start_offset,
                        ci.chunk_length,
                        ci.message_start_time,
                        ci.message_end_time,
                        ids,
                    )
                )
            p += 9 + length
        for ref in summary.chunks:
            if not 8 <= ref.offset < start or ref.offset + ref.length > start:
                self.summary_problem = f"chunk index points at offset {ref.offset} outside the data section"
                return None
        unique = list({ref.offset: ref for ref in summary.chunks}.values())
        if len(unique) < len(summary.chunks):
            self.summary_problem = (
                f"chunk index lists {len(summary.chunks) - len(unique)} chunk offsets twice; "
                "the duplicates are ignored"
            )
            summary.chunks = unique
        return summary

    def _stored_data_crc(self) -> int | None:
        """DataEnd's ``data_section_crc`` where the footer says it is (0: not computed), else None.

        Why: computing the CRC costs about as much as the chunk CRCs; a writer that stored
        none (the ``mcap`` library's default) should not pay for it. DataEnd is the
        13-byte record just before the summary (or the footer when there is none); a file
        laid out otherwise (a padded DataEnd) returns None and the CRC is computed.
        """
        if self.size < 8 + 13 + _FOOTER_SIZE + 8:
            return None
        footer_at = self.size - 8 - _FOOTER_SIZE
        with self.path.open("rb") as f:
            f.seek(footer_at)
            op, length, start, _offsets, _crc = _FOOTER.unpack(f.read(_FOOTER_SIZE))
            end = start if op == _OP_FOOTER and length == 20 and 8 + 13 <= start <= footer_at else footer_at
            f.seek(end - 13)
            head = f.read(13)
        op, length = _REC.unpack_from(head)
        if op != _OP_DATA_END or length != 4:
            return None
        (stored,) = _U32.unpack_from(head, 9)
        return int(stored)

    def _data_crc(self) -> _DataCrc | None:
        """The running data-section CRC of a sequential pass, or None when none is to be made."""
        if not self._data_crc_todo:
            return None
        if self._stored_crc is None:
            stored = self._stored_data_crc()
            self._stored_crc = -1 if stored is None else stored
        if self._stored_crc == 0:
            self._data_crc_todo = False
            return None
        return _DataCrc()

    def _drop_data_crc(self) -> None:
        """No data-section check after damage: it has been reported where it was found."""
        self._data_crc_todo = False

    def _end_data_crc(self, crc: _DataCrc, body: bytes) -> None:
        """At DataEnd: compare; a mismatch is a sentence for the reader's warning, never fatal."""
        (stored,) = _U32.unpack_from(body, 0)
        self._data_crc_todo = False  # one complete pass checks it; later passes read the same bytes
        self.data_crc_checked = bool(stored)
        if stored and stored != crc.value:
            self.data_crc_problem = (
                f"data section CRC mismatch: DataEnd records 0x{stored:08x}, the bytes give "
                f"0x{crc.value:08x} (damage outside the chunks, or in chunks written without a CRC)"
            )

    # -- streaming (any file) --------------------------------------------------------------

    def iter_stream(
        self,
        state: StreamState,
        *,
        want_data: bool = True,
        index: list[ChunkRef] | None = None,
        on_damage: DamageHook | None = None,
    ) -> Iterator[tuple[int, int, bytes | memoryview | None]]:
        """``(log_time, channel_id, data)`` of wanted messages in file order; raises ``McapDamageError``.

        With ``index``, one ``ChunkRef`` per chunk or top-level message that holds messages
        is appended to it, so that a file found out of order can be re-read in log-time
        order with ``iter_refs`` without holding its messages in memory.

        With ``on_damage``, a chunk that does not open or parse is reported to it and
        skipped, and a record whose length runs past the end of the file is skipped up to
        the next record that looks like a Chunk (or DataEnd); only when none follows
        (a cut-off file) is ``McapDamageError`` raised.

        The first pass that reaches DataEnd also checks the data section's CRC (when the
        writer stored one and CRCs are validated): every byte before DataEnd is read here
        anyway, so it costs one ``zlib.crc32`` over them (``data_crc_problem``). After
        damage the check is dropped: the damage has been reported where it is.
        """
        last = -1
        with self.path.open("rb", buffering=1 << 16) as f:
            crc = self._data_crc()
            if crc is not None:
                crc.add(f.read(8))
            f.seek(8)
            pos = 8
            size = self.size
            while True:
                head = f.read(9)
                if len(head) < 9:
                    raise McapDamageError(f"file ends at offset {pos} without a Footer record (truncated)")
                op, length = _REC.unpack_from(head)
                if pos + 9 + length > size:
                    nxt = self._resync(f, pos + 1) if on_damage is not None else None
                    if nxt is None or on_damage is None:
                        raise McapDamageError(
                            f"record at offset {pos} runs past the end of the file (truncated)"
                        )
                    on_damage(
                        pos, nxt - pos, f"its length runs past the end of the file; resumed at byte {nxt}"
                    )
                    crc = None
                    self._drop_data_crc()
                    pos = nxt
                    f.seek(pos)
                    continue
                if op == _OP_FOOTER:
                    return
                if crc is not None:
                    if op == _OP_DATA_END and length >= 4:
                        self._end_data_crc(crc, f.read(4))
                        crc = None
                        f.seek(pos + 9 + length)
                        pos += 9 + length
                        continue
                    crc.add(head)
                if op in (_OP_CHUNK, _OP_MESSAGE, _OP_SCHEMA, _OP_CHANNEL):
                    body = f.read(length)
                    if len(body) != length:
                        raise McapDamageError(f"record at offset {pos} is cut short (truncated)")
                    if crc is not None:
                        crc.add(body)
                    if op == _OP_CHUNK:
                        try:
                            buf = open_chunk(body, pos, validate_crc=self.validate_crcs)
                            items = chunk_messages(buf, pos, state, want_data=want_data)
                        except McapDamageError as exc:
                            if on_damage is None:
                                raise
                            on_damage(pos, 9 + length, str(exc))
                            crc = None
                            self._drop_data_crc()
                            items = self.lost_messages(f, pos, state) if want_data else []  # type: ignore[assignment]
                            if index is not None:  # a later pass in time order finds it (and its lost frames)
                                self._index_damaged(f, pos, length, index)
                            f.seek(pos + 9 + length)
                        if items:
                            if items[0][0] < last:
                                state.out_of_order = True
                            last = items[-1][0]
                            if index is not None:
                                ids = frozenset(item[1] for item in items)
                                index.append(ChunkRef(pos, length, items[0][0], items[-1][0], ids))
                            yield from items
                    elif op == _OP_MESSAGE:
                        item = self._top_message(body, pos, state, want_data)
                        if item is not None:
                            if item[0] < last:
                                state.out_of_order = True
                            last = item[0]
                            if index is not None:
                                index.append(ChunkRef(pos, length, item[0], item[0], frozenset((item[1],))))
                            yield item
                    else:
                        _add_definition(state, op, body, pos)
                elif crc is not None:
                    crc.skip(f, length)
                else:
                    f.seek(length, io.SEEK_CUR)
                pos += 9 + length

    def _index_damaged(self, f: BinaryIO, pos: int, length: int, index: list[ChunkRef]) -> None:
        """A ``ChunkRef`` for the damaged chunk at ``pos``, with the times its MessageIndex gives."""
        entries = self.message_index(f, pos)
        if entries:
            times = [t for t, _ in entries]
            index.append(ChunkRef(pos, length, min(times), max(times), frozenset(c for _, c in entries)))

    def _resync(self, f: BinaryIO, start: int) -> int | None:
        """Offset of the first record at or after ``start`` that parses as a Chunk or DataEnd.

        Why: a damaged length field hides where the next record starts; a Chunk record's
        header is self-checking (its compression name and records length must add up to
        the record length), so a false match in compressed bytes is very unlikely.
        """
        pos = start
        while pos < self.size - 9:
            f.seek(pos)
            window = f.read(_RESYNC_WINDOW + 64)
            for i in range(min(len(window) - 9, _RESYNC_WINDOW)):
                op = window[i]
                if op not in (_OP_CHUNK, _OP_DATA_END):
                    continue
                _op, length = _REC.unpack_from(window, i)
                if pos + i + 9 + length > self.size:
                    continue
                if op == _OP_DATA_END:
                    if length == 4:
                        return pos + i
                    continue
                if i + 53 > len(window):
                    continue
                t0, t1, usize, _crc, clen = _CHUNK_HEAD.unpack_from(window, i + 9)
                if t0 > t1 or usize > MAX_CHUNK_BYTES or clen > 4:
                    continue
                if bytes(window[i + 41 : i + 41 + clen]) not in (b"", b"lz4", b"zstd"):
                    continue
                (rlen,) = _U64.unpack_from(window, i + 41 + clen)
                if 32 + clen + 8 + rlen == length:
                    return pos + i
            pos += _RESYNC_WINDOW
        return None

    @staticmethod
    def _top_message(
        body: bytes, pos: int, state: StreamState, want_data: bool
    ) -> tuple[int, int, bytes | memoryview | None] | None:
        if len(body) < _MSG_HEAD:
            raise McapDamageError(f"message record at offset {pos} is too short")
        cid, _seq, log_time, _pub = _MSG.unpack_from(body)
        if cid not in state.counts:
            state.unknown_channel_messages += 1
            return None
        state.counts[cid] += 1
        _track_time(state, log_time)
        if cid not in state.wanted:
            return None
        data: bytes | memoryview | None = None
        if want_data:
            data = memoryview(body)[_MSG_HEAD:] if len(body) >= VIEW_MIN_BYTES else body[_MSG_HEAD:]
        return log_time, cid, data

    # -- indexed (summary chunk index, or the index of a scan) ----------------------------------

    def iter_indexed(
        self,
        summary: Summary,
        topics: Collection[str] | None,
        on_damage: DamageHook | None = None,
        between: tuple[int | None, int | None] = (None, None),
    ) -> Iterator[tuple[int, int, bytes | memoryview | None]]:
        """Wanted messages in log-time order using the summary's chunk index.

        ``between`` (log times, None: open) leaves out the chunks whose message time range
        does not meet it, unread; messages outside it in the chunks read are still yielded.
        """
        lo, hi = between
        refs = [r for r in summary.chunks if (lo is None or r.end >= lo) and (hi is None or r.start <= hi)]
        if len(refs) < len(summary.chunks):
            refs = self._checked_spans(summary.chunks, lo, hi)
        if topics is not None:
            wanted = frozenset(c.id for c in summary.channels.values() if c.topic in set(topics))
            refs = self._checked_channels(refs, wanted)
        return self.iter_refs(refs, summary.channels, summary.schemas, topics, on_damage)

    def _checked_channels(self, refs: list[ChunkRef], wanted: frozenset[int]) -> list[ChunkRef]:
        """The chunks with their channels checked where the index says they hold none wanted.

        Why: ``iter_refs`` leaves out, unread, a chunk whose index entry names none of the
        wanted channels; an index that left the colour channel out would drop its frames
        without a word. Such a chunk's MessageIndex records (after it; nothing decompressed)
        say which channels it really holds; where they name a wanted one, or cannot be
        read, the chunk is read after all (``channel_problem`` says so).
        """
        out: list[ChunkRef] = []
        lied = 0
        with self.path.open("rb") as f:
            for r in refs:
                if r.channel_ids is None or r.channel_ids & wanted:
                    out.append(r)
                    continue
                held = frozenset(cid for _, cid in self.message_index(f, r.offset))
                if held and not held & wanted:
                    out.append(r)  # truly none wanted: left out as before
                    continue
                lied += 1
                out.append(ChunkRef(r.offset, r.length, r.start, r.end, None))
        if lied:
            self.channel_problem = (
                f"the chunk index leaves channels out of {lied} chunk(s) that hold them; read those chunks"
            )
        return out

    def _checked_spans(self, chunks: list[ChunkRef], lo: int | None, hi: int | None) -> list[ChunkRef]:
        """The chunks that meet ``[lo, hi]``, a chunk left out only once its own records agree.

        Why: the chunk index's time spans decide which chunks a ``--start``/``--end`` reads;
        one lying span would drop its frames without a word. A chunk the index puts outside
        the range is checked against the MessageIndex records after it (its messages' log
        times; nothing is decompressed), or failing those its Chunk header's times: where
        they differ it is kept by its real span and ``span_problem`` says so.
        """
        out: list[ChunkRef] = []
        lied = 0
        with self.path.open("rb") as f:
            for r in chunks:
                if (lo is None or r.end >= lo) and (hi is None or r.start <= hi):
                    out.append(r)
                    continue
                start, end = self._own_span(f, r)
                if (start, end) == (r.start, r.end):
                    continue
                lied += 1
                if (lo is None or end >= lo) and (hi is None or start <= hi):
                    out.append(ChunkRef(r.offset, r.length, start, end, r.channel_ids))
        if lied:
            self.span_problem = (
                f"the chunk index gives {lied} chunk(s) a time span their messages do not have; "
                "used the messages' own times"
            )
        return out

    def checked_range(self, summary: Summary, start: int, end: int) -> tuple[int, int] | None:
        """The log's message time range by the chunks' own records, where the summary's is false.

        Why: a relative ``--start``/``--end`` counts from the log's start, which comes from
        the Statistics record; a false one would move the range off the log. The first and
        last chunks (by the chunk index) are checked against their MessageIndex records;
        where either disagrees, every chunk is, and their span is returned. None: it held.
        """
        chunks = summary.chunks
        if not chunks:
            return None
        first = min(chunks, key=lambda r: r.start)
        last = max(chunks, key=lambda r: r.end)
        with self.path.open("rb") as f:
            held = self._own_span(f, first) == (first.start, first.end)
            held = held and self._own_span(f, last) == (last.start, last.end)
            if held and (first.start, last.end) == (start, end):
                return None
            spans = [self._own_span(f, r) for r in chunks]
        lo, hi = min(a for a, _ in spans), max(b for _, b in spans)
        return None if (lo, hi) == (start, end) else (lo, hi)

    def _own_span(self, f: BinaryIO, ref: ChunkRef) -> tuple[int, int]:
        """A chunk's message time span by its MessageIndex records, else its header (else the index's)."""
        times = [t for t, _ in self.message_index(f, ref.offset)]
        if times:
            return min(times), max(times)
        try:
            f.seek(ref.offset)
            head = f.read(9 + 16)
            if len(head) == 25 and head[0] == _OP_CHUNK:
                start, end = struct.unpack_from("<QQ", head, 9)
                return int(start), int(end)
        except OSError:
            pass
        return ref.start, ref.end

    def iter_refs(
        self,
        refs: Collection[ChunkRef],
        channels: Mapping[int, ChannelRec],
        schemas: Mapping[int, SchemaRec],
        topics: Collection[str] | None,
        on_damage: DamageHook | None = None,
    ) -> Iterator[tuple[int, int, bytes | memoryview | None]]:
        """Wanted messages of the records in ``refs`` in log-time order; raises ``McapDamageError``.

        Records are opened lazily in start-time order and merged on a heap, so only those
        whose time ranges overlap are held at once; ties keep file order (the order of
        the ``mcap`` library's ``log_time_order=True``). With ``on_damage``, a record that
        does not open is reported to it and skipped: the index says where the next one is.
        """
        state = StreamState(topics=None if topics is None else frozenset(topics))
        for channel in channels.values():
            state.add_channel(channel)
        state.schemas.update(schemas)
        wanted = frozenset(state.wanted)
        unique = {r.offset: r for r in refs}.values()  # a duplicated index entry is read once
        todo = [r for r in unique if r.channel_ids is None or topics is None or r.channel_ids & wanted]
        todo.sort(key=lambda r: (r.start, r.offset))
        with self.path.open("rb") as f:
            # Fast path: records that do not overlap in time stream one after the other.
            if all(b.start > a.end for a, b in itertools.pairwise(todo)):
                for ref in todo:
                    yield from self._load_or_skip(f, ref, state, on_damage)
                return
            heap: list[tuple[int, int, int, int, object]] = [(r.start, 0, r.offset, 0, r) for r in todo]
            heapq.heapify(heap)
            while heap:
                _t, kind, off, _i, item = heapq.heappop(heap)
                if kind == 0:
                    loaded = self._load_or_skip(f, item, state, on_damage)  # type: ignore[arg-type]
                    for i, msg in enumerate(loaded):
                        heapq.heappush(heap, (msg[0], 1, off, i, msg))
                else:
                    yield item  # type: ignore[misc]

    def _load_or_skip(
        self, f: BinaryIO, ref: ChunkRef, state: StreamState, on_damage: DamageHook | None
    ) -> list[tuple[int, int, bytes | memoryview | None]]:
        try:
            return self._load(f, ref, state)
        except McapDamageError as exc:
            if on_damage is None:
                raise
            on_damage(ref.offset, ref.length, str(exc))
            return self.lost_messages(f, ref.offset, state)  # type: ignore[return-value]

    def lost_messages(self, f: BinaryIO, offset: int, state: StreamState) -> list[tuple[int, int, LostAt]]:
        """``(log_time, channel, LostAt)`` of the wanted messages of the damaged chunk at ``offset``.

        Why: a chunk that fails its CRC is unreadable, but the MessageIndex records that
        follow it (one per channel: each message's log time) are records of their own, so
        the frames it held can still get their rows. Empty unless ``keep_lost``, or when no
        well-formed MessageIndex follows the chunk; ``f``'s position is left anywhere.
        """
        if not self.keep_lost:
            return []
        lost = LostAt(offset)
        out = [(t, cid, lost) for t, cid in self.message_index(f, offset) if cid in state.wanted]
        out.sort(key=_time_key)
        return out

    def message_index(self, f: BinaryIO, offset: int) -> list[tuple[int, int]]:
        """``(log_time, channel)`` of each message listed by the MessageIndex records after a chunk.

        Bounded: a chunk holds at most ``uncompressed size / 31`` messages (the smallest
        Message record), and at most ``MAX_INDEXED_MESSAGES``; an index listing more is
        damage, not data, and gives nothing.
        """
        out: list[tuple[int, int]] = []
        try:
            f.seek(offset)
            head = f.read(9 + 24)
            if len(head) < 9:
                return []
            _op, length = _REC.unpack_from(head)
            most = MAX_INDEXED_MESSAGES
            if _op == _OP_CHUNK and len(head) == 33:
                most = min(most, _U64.unpack_from(head, 25)[0] // (9 + _MSG_HEAD))
            pos = offset + 9 + length
            while pos + 9 <= self.size:
                f.seek(pos)
                head = f.read(9)
                op, length = _REC.unpack_from(head)
                if (
                    op != _OP_MESSAGE_INDEX
                    or not 6 <= length <= _MAX_INDEX_BYTES
                    or pos + 9 + length > self.size
                ):
                    break
                body = f.read(length)
                cid, rlen = _INDEX_HEAD.unpack_from(body)
                if 6 + rlen > length or rlen % _INDEX_ENTRY.size:
                    break
                if len(out) + rlen // _INDEX_ENTRY.size > most:
                    return []
                out.extend((t, cid) for t, _off in _INDEX_ENTRY.iter_unpack(body[6 : 6 + rlen]))
                pos += 9 + length
        except (OSError, struct.error):
            return []
        return out

    def _load(
        self, f: BinaryIO, ref: ChunkRef, state: StreamState
    ) -> list[tuple[int, int, bytes | memoryview | None]]:
        """The wanted messages of the Chunk or Message record at ``ref.offset``."""
        f.seek(ref.offset)
        head = f.read(9)
        if len(head) < 9:
            raise McapDamageError(f"index points past the end of the file (offset {ref.offset})")
        op, length = _REC.unpack_from(head)
        if op not in (_OP_CHUNK, _OP_MESSAGE):
            raise McapDamageError(f"index points at offset {ref.offset}, which holds no Chunk record")
        if ref.offset + 9 + length > self.size:
            raise McapDamageError(f"record at offset {ref.offset} runs past the end of the file (truncated)")
        body = f.read(length)
        if op == _OP_MESSAGE:
            item = self._top_message(body, ref.offset, state, True)
            return [] if item is None else [item]
        buf = open_chunk(body, ref.offset, validate_crc=self.validate_crcs)
        return chunk_messages(buf, ref.offset, state)
