"""Our own reader of ROS 1 bags (format 2.0), so that damage handling, streaming and zero-copy are ours.

Format (http://wiki.ros.org/Bags/Format/2.0): after the magic ``#ROSBAG V2.0\\n`` come records
``header_len | header (len-prefixed name=value fields) | data_len | data``. The bag header
(op 0x03) points to the index at the end of the file: connection records (0x07) and chunk
infos (0x06, per chunk: position, time span, message count per connection). Messages
(0x02) live in chunks (0x05, compression ``none``/``bz2``/``lz4``), each followed by index
data records (0x04, per connection: time and offset of every message in the chunk).

The index is trusted only after every chunk it names has been checked to be a chunk
record inside the data section. When it is missing (a killed recording), damaged or points
past the end of the file, the data section is scanned record by record instead, chunks
are decompressed once to learn their connections and messages. Damage costs only the
damaged chunk: a chunk that does not decompress or parse is skipped (``mark_damaged_chunk``)
and the scan resynchronises on the next record that parses as a chunk header; only a
cut-off file (nothing after the damage) ends with ``truncated`` set. Streaming holds one decompressed chunk at
a time (more only where chunks overlap in time) and yields payloads as memoryview slices
of it, so a 3000-image bag never sits in memory and image bytes are not copied.
"""

from __future__ import annotations

import bz2
import heapq
import struct
from collections import Counter
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import lz4.frame
import numpy as np

from pvreplay.errors import LogFormatError
from pvreplay.io.formats.base import IndexedReader, LostMessage
from pvreplay.records import RawMessage, TopicInfo

MAGIC = b"#ROSBAG V2.0\n"
_MAGIC_PREFIX = b"#ROSBAG V"

OP_MSG_DATA = 0x02
OP_BAG_HEADER = 0x03
OP_INDEX_DATA = 0x04
OP_CHUNK = 0x05
OP_CHUNK_INFO = 0x06
OP_CONNECTION = 0x07

COMPRESSIONS = ("none", "bz2", "lz4")

_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_TIME = struct.Struct("<II")
_IDX_ENTRY = struct.Struct("<III")
_NS = 1_000_000_000
#: Largest chunk pvreplay decompresses: a sane limit on an allocation sized by a field of
#: the file (rosbag's default chunk is 768 KiB).
MAX_CHUNK_BYTES = 1 << 30
#: Bytes searched per step, and the longest chunk header, when resynchronising after damage.
_RESYNC_WINDOW = 1 << 20
_MAX_CHUNK_HEADER = 256
_CHUNK_OP_FIELD = b"\x04\x00\x00\x00op=\x05"


class _DamageError(Exception):
    """Internal: a record that cannot be what the format says; turned into a PvreplayError or truncation."""


class _ResyncError(Exception):
    """Internal: damage at ``pos`` that the scan skips, going on at ``resume``."""

    def __init__(self, pos: int, resume: int, why: str) -> None:
        super().__init__(why)
        self.pos, self.resume, self.why = pos, resume, why


#: Everything parsing hostile bytes can raise: struct/bounds/unicode errors, bz2 (OSError,
#: EOFError) and lz4 (RuntimeError) failures, and our own ``_DamageError``.
_PARSE_ERRORS: tuple[type[BaseException], ...] = (
    _DamageError,
    struct.error,
    KeyError,
    ValueError,
    IndexError,
    OSError,
    EOFError,
    RuntimeError,
    OverflowError,
    MemoryError,
)


def normalize_msgtype(name: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type``, the ROS 2 style that rosbags and the conformance manifest use."""
    parts = name.split("/")
    if len(parts) >= 2 and parts[-2] not in ("msg", "action", "srv"):
        parts.insert(len(parts) - 1, "msg")
    return "/".join(parts)


def normalize_topic(name: str) -> str:
    """Collapse repeated and trailing slashes, keeping a leading one (as rosbags reports topics)."""
    body = "/".join(part for part in name.split("/") if part)
    return "/" + body if name.startswith("/") else body


def parse_header(buf: bytes, start: int, end: int) -> dict[str, bytes]:
    """Parse the ``len | name=value`` fields of a record header in ``buf[start:end]``."""
    fields: dict[str, bytes] = {}
    pos = start
    while pos < end:
        if pos + 4 > end:
            raise _DamageError("header field length runs past the header")
        (size,) = _U32.unpack_from(buf, pos)
        pos += 4
        if size > end - pos:
            raise _DamageError("header field runs past the header")
        name, sep, value = buf[pos : pos + size].partition(b"=")
        if not sep:
            raise _DamageError("header field without '='")
        fields[name.decode("ascii")] = value
        pos += size
    return fields


def _op(fields: dict[str, bytes]) -> int:
    value = fields.get("op")
    if value is None or len(value) != 1:
        raise _DamageError("record header without a one-byte 'op' field")
    return value[0]


def _u32(fields: dict[str, bytes], name: str) -> int:
    return _U32.unpack(fields[name])[0]


def _u64(fields: dict[str, bytes], name: str) -> int:
    return _U64.unpack(fields[name])[0]


def _time(fields: dict[str, bytes], name: str) -> int:
    sec, nsec = _TIME.unpack(fields[name])
    return sec * _NS + nsec


def decompress(compression: str, data: bytes, size: int) -> bytes:
    """Decompress chunk data, never producing more than the declared ``size`` bytes.

    ROS's lz4 is the LZ4 *frame* format. The incremental decompressors also return what a
    truncated stream holds, which the scan uses to salvage the start of a cut-off chunk.
    """
    if compression == "none":
        return data
    if size > MAX_CHUNK_BYTES:
        raise _DamageError(f"chunk declares {size} uncompressed bytes (more than {MAX_CHUNK_BYTES})")
    if compression == "bz2":
        return bz2.BZ2Decompressor().decompress(data, max_length=size)
    if compression == "lz4":
        return lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size)
    raise _DamageError(f"unknown chunk compression {compression!r}")


@dataclass(slots=True)
class _Connection:
    conn_id: int
    topic: str
    msgtype: str
    definition: str
    md5sum: str


@dataclass(slots=True)
class _Chunk:
    """Where a chunk's data lies and what it holds.

    ``entries`` (time, data start, data end, conn) is filled by a scan; with an intact
    index it stays None and the chunk's index data records (from ``index_data_pos`` to
    ``index_data_end``) or, failing those, its own records give the offsets.
    """

    pos: int
    compression: str
    data_pos: int
    data_size: int
    size: int
    start_ns: int
    end_ns: int
    counts: dict[int, int]
    index_data_pos: int = 0
    index_data_end: int = 0
    entries: list[tuple[int, int, int, int]] | None = None
    #: Whether ``start_ns``/``end_ns`` are the messages' own times (index data or a scan):
    #: only a checked span lets ``messages_between`` skip the chunk unread.
    span_checked: bool = True


@dataclass(slots=True)
class _Layout:
    """What the constructor learnt about the file; shared by topics(), messages() and time_range()."""

    connections: dict[int, _Connection] = field(default_factory=dict)
    chunks: list[_Chunk] = field(default_factory=list)


def parse_chunk_records(
    buf: bytes, connections: dict[int, _Connection] | None
) -> tuple[list[tuple[int, int, int, int]], str | None]:
    """Walk the records of decompressed chunk data: message entries and the first damage, if any.

    Connection records found here are added to ``connections`` when it is given (the scan
    learns connections this way; with an index they are already known). Only complete
    records are returned, so a cut-off chunk yields the messages before the cut.
    """
    entries: list[tuple[int, int, int, int]] = []
    total = len(buf)
    pos = 0
    try:
        while pos < total:
            if total - pos < 8:
                raise _DamageError(f"{total - pos} stray bytes at the end of the chunk")
            (hlen,) = _U32.unpack_from(buf, pos)
            hstart = pos + 4
            if hlen > total - hstart - 4:
                raise _DamageError("record header runs past the chunk")
            hend = hstart + hlen
            (dlen,) = _U32.unpack_from(buf, hend)
            dstart = hend + 4
            if dlen > total - dstart:
                raise _DamageError("record data runs past the chunk")
            fields = parse_header(buf, hstart, hend)
            op = _op(fields)
            if op == OP_MSG_DATA:
                entries.append((_time(fields, "time"), dstart, dstart + dlen, _u32(fields, "conn")))
            elif op == OP_CONNECTION and connections is not None:
                conn = _connection(fields, buf[dstart : dstart + dlen])
                connections.setdefault(conn.conn_id, conn)
            pos = dstart + dlen
    except _PARSE_ERRORS as exc:
        return entries, f"bad record at chunk offset {pos}: {exc}"
    return entries, None


def _connection(fields: dict[str, bytes], data: bytes) -> _Connection:
    """A connection from its record header (``conn``, ``topic``) and data (the connection header)."""
    info = parse_header(data, 0, len(data))
    topic = fields.get("topic", info.get("topic"))  # the record's topic, as rosbag files it
    if topic is None:
        raise _DamageError("connection record without a topic")
    return _Connection(
        conn_id=_u32(fields, "conn"),
        topic=normalize_topic(topic.decode()),
        msgtype=normalize_msgtype(info["type"].decode()),
        definition=info.get("message_definition", b"").decode(),
        md5sum=info.get("md5sum", b"").decode(),
    )


def _chunk_info(fields: dict[str, bytes], data: bytes) -> tuple[int, int, int, dict[int, int]]:
    """(chunk position, start ns, end ns, messages per connection) of a chunk info record."""
    if _u32(fields, "ver") != 1:
        raise _DamageError(f"chunk info version {_u32(fields, 'ver')} is not supported")
    count = _u32(fields, "count")
    if len(data) != 8 * count:
        raise _DamageError("chunk info data does not match its connection count")
    counts: dict[int, int] = {}
    for conn_id, n in struct.iter_unpack("<II", data):
        counts[conn_id] = counts.get(conn_id, 0) + n
    return _u64(fields, "chunk_pos"), _time(fields, "start_time"), _time(fields, "end_time"), counts


_INDEX_ENTRIES = np.dtype([("sec", "<u4"), ("nsec", "<u4"), ("offset", "<u4")])


def _index_data_span(stream: BinaryIO, chunk: _Chunk) -> tuple[int | None, int | None, int]:
    """Earliest and latest message time in a chunk's index data records, and where they end."""
    pos, end = chunk.index_data_pos, chunk.index_data_end
    lo: int | None = None
    hi: int | None = None
    for _ in range(len(chunk.counts)):
        fields, dpos, dlen = _read_record_head(stream, pos, end)
        if _op(fields) != OP_INDEX_DATA or _u32(fields, "ver") != 1:
            raise _DamageError("expected an index data record, version 1")
        count = _u32(fields, "count")
        if dlen != 12 * count or dlen > end - dpos or chunk.counts.get(_u32(fields, "conn")) != count:
            raise _DamageError("index data disagrees with the chunk info")
        if count:
            e = np.frombuffer(_read_exact(stream, dpos, dlen), _INDEX_ENTRIES)
            t = e["sec"].astype(np.int64) * _NS + e["nsec"].astype(np.int64)
            t_lo, t_hi = int(t.min()), int(t.max())
            lo = t_lo if lo is None else min(lo, t_lo)
            hi = t_hi if hi is None else max(hi, t_hi)
        pos = dpos + dlen
    return lo, hi, pos


def _lost_entries(stream: BinaryIO, chunk: _Chunk, wanted: set[int]) -> list[tuple[int, int, int, int]]:
    """``(time, 0, 0, conn)`` of the wanted messages of a damaged chunk, from its index data records.

    Why: the chunk's bytes are gone but its index data records (after it, records of their
    own) still say which connection had a message when, so its colour frames get rows.
    Empty when the chunk came from a scan or its index data is damaged too.
    """
    if chunk.entries is not None:
        return []
    out: list[tuple[int, int, int, int]] = []
    pos, end = chunk.index_data_pos, chunk.index_data_end
    try:
        for _ in range(len(chunk.counts)):
            fields, dpos, dlen = _read_record_head(stream, pos, end)
            if _op(fields) != OP_INDEX_DATA or _u32(fields, "ver") != 1 or dlen != 12 * _u32(fields, "count"):
                return []
            cid = _u32(fields, "conn")
            if cid in wanted:
                e = np.frombuffer(_read_exact(stream, dpos, dlen), _INDEX_ENTRIES)
                t = e["sec"].astype(np.int64) * _NS + e["nsec"].astype(np.int64)
                out.extend((int(x), 0, 0, cid) for x in t)
            pos = dpos + dlen
    except _PARSE_ERRORS:
        return []
    out.sort()
    return out


def _read_exact(stream: BinaryIO, pos: int, size: int) -> bytes:
    stream.seek(pos)
    data = stream.read(size)
    if len(data) != size:
        raise _DamageError(f"file ends {size - len(data)} bytes short of a record at byte {pos}")
    return data


def _read_record_head(stream: BinaryIO, pos: int, limit: int) -> tuple[dict[str, bytes], int, int]:
    """Header fields, data position and data length of the record at ``pos``, within ``limit``."""
    if limit - pos < 8:
        raise _DamageError(f"record at byte {pos} is cut off by the end of the file")
    (hlen,) = _U32.unpack(_read_exact(stream, pos, 4))
    if hlen > limit - pos - 8:
        raise _DamageError(f"record header at byte {pos} runs past the end of the file")
    raw = stream.read(hlen + 4)
    if len(raw) != hlen + 4:
        raise _DamageError(f"record at byte {pos} is cut off by the end of the file")
    fields = parse_header(raw, 0, hlen)
    (dlen,) = _U32.unpack_from(raw, hlen)
    return fields, pos + 8 + hlen, dlen


class Ros1BagReader(IndexedReader):
    """ROS 1 bag 2.0 reader: index when intact, linear scan when not, time-ordered streaming."""

    format = "ros1 bag"

    def __init__(self, path: str | Path, *, validate_crcs: bool = True) -> None:
        """``validate_crcs`` is accepted for a uniform ``open_log``: ROS 1 bags hold no checksums."""
        super().__init__(path)
        self.version = "2.0"
        self._layout = _Layout()
        try:
            self._size = self.path.stat().st_size
            stream = self.path.open("rb")
        except OSError as exc:
            raise LogFormatError(f"cannot be read: {exc.strerror or exc}", path=self.path) from exc
        try:
            with stream:
                self._open(stream)
        except LogFormatError:
            raise
        except _PARSE_ERRORS as exc:
            raise LogFormatError(
                f"not a readable ROS 1 bag: {exc}", path=self.path, hint="the file is damaged; re-record it"
            ) from exc

    # -- opening ---------------------------------------------------------------------------

    def _fail(self, what: str, hint: str) -> LogFormatError:
        return LogFormatError(what, path=self.path, hint=hint)

    def _open(self, stream: BinaryIO) -> None:
        head = stream.read(len(MAGIC))
        if not head:
            raise self._fail(
                "file is empty (0 bytes), not a ROS 1 bag", "the recording holds no data; record again"
            )
        if head != MAGIC:
            if head.startswith(_MAGIC_PREFIX):
                version = head[len(_MAGIC_PREFIX) :].split(b"\n")[0].decode("ascii", "replace")
                raise self._fail(
                    f"ROS bag version {version} is not supported, only version 2.0 is",
                    "convert it on a ROS 1 machine, e.g. `rosbag fix in.bag out.bag`",
                )
            raise self._fail(
                "not a ROS 1 bag (bad magic, expected '#ROSBAG V2.0')", "pass a .bag, .db3 or .mcap log"
            )
        try:
            fields, data_pos, dlen = _read_record_head(stream, len(MAGIC), self._size)
            if _op(fields) != OP_BAG_HEADER:
                raise _DamageError("first record is not the bag header")
            index_pos = _u64(fields, "index_pos")
            conn_count = _u32(fields, "conn_count")
            chunk_count = _u32(fields, "chunk_count")
            if dlen > self._size - data_pos:
                raise _DamageError("bag header padding runs past the end of the file")
        except _PARSE_ERRORS as exc:
            raise self._fail(
                f"bag header is truncated or corrupt ({exc})",
                "the file is damaged or not a bag; re-record it",
            ) from exc
        if fields.get("encryptor"):
            encryptor = fields["encryptor"].decode(errors="replace")
            raise self._fail(
                f"encrypted bags are not supported (encryptor {encryptor})",
                "decrypt it with `rosbag decrypt` first",
            )
        data_start = data_pos + dlen
        if index_pos == 0:
            self.warn("bag has no index (the recording was not closed cleanly); scanned its records instead")
        elif index_pos > self._size:
            self.mark_truncated(f"the file ends at byte {self._size}, before its index at byte {index_pos}")
        elif index_pos < data_start:
            self.warn(f"bag header points to an index at byte {index_pos} inside the header; scanned instead")
        else:
            try:
                self._layout = self._read_index(stream, data_start, index_pos, conn_count, chunk_count)
            except _PARSE_ERRORS as exc:
                self.warn(f"bag index is damaged ({exc}); scanned its records instead")
            else:
                return
        self._layout = self._scan(stream, data_start)
        if not self._layout.connections and not self._layout.chunks and (conn_count or chunk_count):
            raise self._fail(
                f"bag header announces {conn_count} connections and {chunk_count} chunks "
                "but no record of them could be read",
                "the file is truncated or damaged; re-record or restore it",
            )

    def _read_index(
        self, stream: BinaryIO, data_start: int, index_pos: int, conn_count: int, chunk_count: int
    ) -> _Layout:
        """Connections and chunks from the index, each chunk checked to be a chunk record."""
        blob = _read_exact(stream, index_pos, self._size - index_pos)
        layout = _Layout()
        infos: list[tuple[int, int, int, dict[int, int]]] = []
        pos = 0
        n_conns = 0
        while n_conns < conn_count or len(infos) < chunk_count:
            if len(blob) - pos < 8:
                raise _DamageError(
                    f"index ends after {n_conns} of {conn_count} connections, {len(infos)} chunks"
                )
            (hlen,) = _U32.unpack_from(blob, pos)
            if hlen > len(blob) - pos - 8:
                raise _DamageError(f"index record at byte {index_pos + pos} runs past the end of the file")
            fields = parse_header(blob, pos + 4, pos + 4 + hlen)
            (dlen,) = _U32.unpack_from(blob, pos + 4 + hlen)
            dstart = pos + 8 + hlen
            if dlen > len(blob) - dstart:
                raise _DamageError(f"index record at byte {index_pos + pos} runs past the end of the file")
            data = blob[dstart : dstart + dlen]
            op = _op(fields)
            if op == OP_CONNECTION:
                conn = _connection(fields, data)
                layout.connections.setdefault(conn.conn_id, conn)
                n_conns += 1
            elif op == OP_CHUNK_INFO:
                infos.append(_chunk_info(fields, data))
            else:
                raise _DamageError(f"unexpected record op {op:#04x} in the index")
            pos = dstart + dlen
        skipped: list[str] = []  # reported only once the whole index has proved intact
        positions = sorted({info[0] for info in infos})
        if len(positions) < len(infos):  # one chunk read twice, another never: the index lies
            twice = min(p for p, n in Counter(info[0] for info in infos).items() if n > 1)
            raise _DamageError(
                f"{len(infos) - len(positions)} chunk info(s) repeat another's position (byte {twice})"
            )
        next_pos = dict(zip(positions, [*positions[1:], index_pos], strict=False))
        for chunk_pos, start_ns, end_ns, counts in infos:
            unknown = set(counts) - set(layout.connections)
            if unknown:
                raise _DamageError(f"chunk info names unknown connection ids {sorted(unknown)}")
            if not data_start <= chunk_pos < index_pos:
                raise _DamageError(f"chunk position {chunk_pos} lies outside the data section")
            fields, cdata, cdlen = _read_record_head(stream, chunk_pos, index_pos)
            if _op(fields) != OP_CHUNK:
                raise _DamageError(f"chunk info points to a non-chunk record at byte {chunk_pos}")
            if cdlen > next_pos[chunk_pos] - cdata:
                raise _DamageError(f"chunk at byte {chunk_pos} overlaps the next record")
            compression = fields["compression"].decode()
            if compression not in COMPRESSIONS:
                skipped.append(
                    f"chunk at byte {chunk_pos} uses unknown compression {compression!r}; "
                    f"its {sum(counts.values())} messages are skipped"
                )
                continue
            layout.chunks.append(
                _Chunk(
                    pos=chunk_pos,
                    compression=compression,
                    data_pos=cdata,
                    data_size=cdlen,
                    size=_u32(fields, "size"),
                    start_ns=start_ns,
                    end_ns=end_ns,
                    counts=counts,
                    index_data_pos=cdata + cdlen,
                    index_data_end=next_pos[chunk_pos],
                )
            )
        self._check_spans(stream, layout.chunks)
        for note in skipped:
            self.mark_truncated(note)
        return layout

    def _check_spans(self, stream: BinaryIO, chunks: list[_Chunk]) -> None:
        """Check each chunk's time span and extent against its index data records.

        Why: ``--start``/``--end`` skip a chunk by its chunk info's span without reading it,
        so one lying span would empty the range without a word. The index data records (12
        bytes per message, no decompression) give the messages' own times: a span that
        differs is replaced with them (one warning). They also end where the next chunk
        begins; anything left between is a record no chunk info names (an intact chunk
        the index lost), so the index is not trusted and the file is scanned instead.
        A chunk whose index data is damaged keeps its span, unchecked: it is always read.
        """
        lied: list[int] = []
        for chunk in chunks:
            try:
                lo, hi, end = _index_data_span(stream, chunk)
            except _PARSE_ERRORS:
                chunk.span_checked = False
                continue
            if end != chunk.index_data_end:
                raise _DamageError(
                    f"bytes {end}..{chunk.index_data_end} after the chunk at byte {chunk.pos} "
                    "belong to no chunk the index names"
                )
            if lo is not None and hi is not None and (lo, hi) != (chunk.start_ns, chunk.end_ns):
                lied.append(chunk.pos)
                chunk.start_ns, chunk.end_ns = lo, hi
        if lied:
            self.warn(
                f"the chunk info of {len(lied)} chunk(s) gives a time span its messages do not have "
                f"(first: the chunk at byte {lied[0]}); used the messages' own times"
            )

    def _scan(self, stream: BinaryIO, data_start: int) -> _Layout:
        """Walk the file record by record from the data section to the end or the first damage.

        The scan does not stop at ``index_pos``: a damaged index may hold a wrong position,
        and the index's own records (connections, chunk infos) are harmless to walk over.
        """
        layout = _Layout()
        end = self._size
        pos = data_start
        while True:
            try:
                self._scan_records(stream, layout, pos, end)
                break
            except _ResyncError as exc:
                self.mark_damaged_chunk(
                    exc.pos, exc.resume - exc.pos, f"{exc.why}; resumed at byte {exc.resume}"
                )
                pos = exc.resume
        for chunk in layout.chunks:
            assert chunk.entries is not None
            kept = [e for e in chunk.entries if e[3] in layout.connections]
            if len(kept) < len(chunk.entries):
                self.mark_truncated(
                    f"{len(chunk.entries) - len(kept)} messages of the chunk at byte {chunk.pos} "
                    "belong to connections never defined"
                )
                self._set_entries(chunk, kept)
        layout.chunks = [c for c in layout.chunks if c.entries]
        return layout

    def _scan_records(self, stream: BinaryIO, layout: _Layout, pos: int, end: int) -> None:
        """Scan from ``pos``; raises ``_ResyncError`` where damage is followed by another chunk."""
        loose_start = -1  # start of a run of top-level message records (killed uncompressed recording)
        loose: list[tuple[int, int, int, int]] = []

        def flush_loose(stop: int) -> None:
            nonlocal loose_start, loose
            if loose:
                self._add_scanned(layout, loose_start, "none", loose_start, stop - loose_start, loose)
            loose_start, loose = -1, []

        try:
            while pos < end:
                try:
                    fields, dpos, dlen = _read_record_head(stream, pos, end)
                    op = _op(fields)
                except _PARSE_ERRORS as exc:
                    resume = self._resync(stream, pos + 1, end)
                    if resume is None:
                        raise
                    flush_loose(pos)
                    raise _ResyncError(pos, resume, f"bad record header ({exc})") from None
                if op == OP_CHUNK:
                    flush_loose(pos)
                    available = min(dlen, end - dpos)
                    resume = self._resync(stream, dpos, end) if available < dlen else None
                    if resume is not None:
                        # The data length is damaged, not the file cut: the chunk ends where
                        # the next one starts (decompression stops at the end of its data).
                        self._scan_chunk(stream, layout, pos, fields, dpos, resume - dpos)
                        raise _ResyncError(
                            pos, resume, f"its data length {dlen} runs past the end of the file"
                        )
                    self._scan_chunk(stream, layout, pos, fields, dpos, available)
                    if available < dlen:
                        raise _DamageError(f"chunk at byte {pos} is cut off by the end of the file")
                elif op in (OP_CONNECTION, OP_MSG_DATA):
                    if dlen > end - dpos:
                        raise _DamageError(f"record at byte {pos} is cut off by the end of the file")
                    if loose_start < 0:
                        loose_start = pos
                    if op == OP_CONNECTION:
                        conn = _connection(fields, _read_exact(stream, dpos, dlen))
                        layout.connections.setdefault(conn.conn_id, conn)
                    else:
                        base = dpos - loose_start
                        loose.append((_time(fields, "time"), base, base + dlen, _u32(fields, "conn")))
                elif dlen > end - dpos:
                    raise _DamageError(f"record at byte {pos} is cut off by the end of the file")
                else:
                    flush_loose(pos)
                pos = dpos + dlen
            flush_loose(pos)
        except _PARSE_ERRORS as exc:
            flush_loose(pos)
            self.mark_truncated(str(exc))

    def _resync(self, stream: BinaryIO, start: int, end: int) -> int | None:
        """Byte offset of the first record at or after ``start`` whose header parses as a chunk's.

        Why: a damaged length hides where the next record starts. A chunk header is found
        by its ``op=\x05`` field; the record start is the one before it whose header length
        frames fields that parse (op, compression, size) and whose data fits in the file.
        """
        pos = start
        while pos < end:
            stream.seek(pos)
            window = stream.read(_RESYNC_WINDOW + _MAX_CHUNK_HEADER)
            at = window.find(_CHUNK_OP_FIELD)
            while 0 <= at < _RESYNC_WINDOW:
                for head in range(max(0, at - _MAX_CHUNK_HEADER), at - 3):
                    if pos + head >= start and self._is_chunk_head(window, head, at, pos + head, end):
                        return pos + head
                at = window.find(_CHUNK_OP_FIELD, at + 1)
            pos += _RESYNC_WINDOW
        return None

    @staticmethod
    def _is_chunk_head(window: bytes, head: int, field_at: int, file_pos: int, end: int) -> bool:
        if head + 4 > len(window):
            return False
        (hlen,) = _U32.unpack_from(window, head)
        hend = head + 4 + hlen
        if not field_at < hend <= len(window) - 4 or hlen > _MAX_CHUNK_HEADER:
            return False
        try:
            fields = parse_header(window, head + 4, hend)
            ok = _op(fields) == OP_CHUNK and fields["compression"].decode() in COMPRESSIONS
            _u32(fields, "size")
        except _PARSE_ERRORS:
            return False
        (dlen,) = _U32.unpack_from(window, hend)
        return ok and file_pos + 8 + hlen + dlen <= end

    def _scan_chunk(
        self, stream: BinaryIO, layout: _Layout, pos: int, fields: dict[str, bytes], dpos: int, available: int
    ) -> None:
        """Decompress one chunk found by the scan and record its connections and messages."""
        compression = fields["compression"].decode()
        if compression not in COMPRESSIONS:
            self.mark_damaged_chunk(pos, available, f"unknown compression {compression!r}")
            return
        size = _u32(fields, "size")
        data = _read_exact(stream, dpos, available)
        try:
            raw = decompress(compression, data, size)
        except _PARSE_ERRORS as exc:
            self.mark_damaged_chunk(pos, available, f"does not decompress ({compression}): {exc}")
            return
        entries, damage = parse_chunk_records(raw, layout.connections)
        self._add_scanned(layout, pos, compression, dpos, available, entries, size)
        if damage:
            self.mark_damaged_chunk(pos, available, f"{damage}; kept the {len(entries)} messages before it")

    def _add_scanned(
        self,
        layout: _Layout,
        pos: int,
        compression: str,
        dpos: int,
        dsize: int,
        entries: list[tuple[int, int, int, int]],
        size: int = 0,
    ) -> None:
        chunk = _Chunk(pos, compression, dpos, dsize, size or dsize, 0, 0, {})
        self._set_entries(chunk, entries)
        layout.chunks.append(chunk)

    @staticmethod
    def _set_entries(chunk: _Chunk, entries: list[tuple[int, int, int, int]]) -> None:
        entries.sort()
        chunk.entries = entries
        chunk.counts = {}
        for entry in entries:
            chunk.counts[entry[3]] = chunk.counts.get(entry[3], 0) + 1
        if entries:
            chunk.start_ns, chunk.end_ns = entries[0][0], max(e[0] for e in entries)

    # -- the LogReader interface -----------------------------------------------------------

    def topics(self) -> list[TopicInfo]:
        """One TopicInfo per (topic, type); connections sharing both are merged, counts summed."""
        counts: dict[int, int] = {}
        for chunk in self._layout.chunks:
            for conn_id, count in chunk.counts.items():
                counts[conn_id] = counts.get(conn_id, 0) + count
        merged: dict[tuple[str, str], TopicInfo] = {}
        for conn in self._layout.connections.values():
            key = (conn.topic, conn.msgtype)
            prev = merged.get(key)
            total = counts.get(conn.conn_id, 0) + (prev.count if prev else 0)
            merged[key] = TopicInfo(
                name=conn.topic,
                msgtype=conn.msgtype,
                encoding="ros1",
                count=total,
                definition=prev.definition if prev else conn.definition,
                definition_format="msg",
                md5sum=prev.md5sum if prev else conn.md5sum,
            )
        return [merged[key] for key in sorted(merged)]

    def time_range(self) -> tuple[int | None, int | None]:
        """From the chunk infos (or the scan): no chunk is decompressed."""
        spans = [(c.start_ns, c.end_ns) for c in self._layout.chunks if any(c.counts.values())]
        if not spans:
            return None, None
        return min(s for s, _ in spans), max(e for _, e in spans)

    def _messages(
        self, topics: Collection[str] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[RawMessage]:
        """Log-time order (ties: chunk start, then record order).

        Only the chunks whose [start_time, end_time] (chunk info) meets the range are read.
        """
        conns = self._layout.connections
        if topics is None:
            wanted = set(conns)
        else:
            names = set(topics)
            wanted = {cid for cid, conn in conns.items() if conn.topic in names}
        chunks = [
            c
            for c in self._layout.chunks
            if any(cid in wanted for cid in c.counts)
            and (not c.span_checked or start_ns is None or c.end_ns >= start_ns)
            and (not c.span_checked or end_ns is None or c.start_ns <= end_ns)
        ]
        chunks.sort(key=lambda c: (c.start_ns, c.pos))
        if not chunks:
            return
        labels = {cid: (conns[cid].topic, conns[cid].msgtype) for cid in wanted}
        with self.path.open("rb") as stream:
            yield from self._merge(stream, chunks, wanted, labels)

    # -- streaming -------------------------------------------------------------------------

    def _merge(
        self,
        stream: BinaryIO,
        chunks: list[_Chunk],
        wanted: set[int],
        labels: dict[int, tuple[str, str]],
    ) -> Iterator[RawMessage]:
        """Merge chunks by time, opening a chunk only once the stream has reached its start time."""
        heap: list[tuple[int, int, int, list[tuple[int, int, int, int]], memoryview | None]] = []
        nxt = 0
        while True:
            while nxt < len(chunks) and (not heap or chunks[nxt].start_ns <= heap[0][0]):
                loaded: tuple[list[tuple[int, int, int, int]], memoryview | None] | None
                loaded = self._load(stream, chunks[nxt], wanted)
                if loaded is None and self.report_lost:  # damaged: its messages' times, if indexed
                    lost = _lost_entries(stream, chunks[nxt], wanted)
                    loaded = (lost, None) if lost else None
                if loaded is not None:  # None: damaged and skipped; the next chunk is read
                    entries, view = loaded
                    if entries:
                        heapq.heappush(heap, (entries[0][0], nxt, 0, entries, view))
                nxt += 1
            if not heap:
                return
            _, seq, i, entries, held = heap[0]
            if held is None:  # a damaged chunk's messages: LostMessage, one at a time
                t, _ds, _de, cid = entries[i]
                topic, msgtype = labels[cid]
                why = f"with the damaged chunk at offset {chunks[seq].pos}"
                yield LostMessage(topic, msgtype, "ros1", t, b"", why=why)
            elif len(heap) == 1 and (nxt == len(chunks) or chunks[nxt].start_ns > entries[-1][0]):
                # The common case, chunks in time order: no other chunk can interleave.
                view = held
                heapq.heappop(heap)
                for t, ds, de, cid in entries[i:] if i else entries:
                    topic, msgtype = labels[cid]
                    yield RawMessage(topic, msgtype, "ros1", t, view[ds:de])
                continue
            else:
                t, ds, de, cid = entries[i]
                topic, msgtype = labels[cid]
                yield RawMessage(topic, msgtype, "ros1", t, held[ds:de])
            if i + 1 < len(entries):
                heapq.heapreplace(heap, (entries[i + 1][0], seq, i + 1, entries, held))
            else:
                heapq.heappop(heap)

    def _load(
        self, stream: BinaryIO, chunk: _Chunk, wanted: set[int]
    ) -> tuple[list[tuple[int, int, int, int]], memoryview] | None:
        """Read and decompress one chunk; its wanted entries sorted by (time, offset). None on damage."""
        try:
            raw = decompress(
                chunk.compression, _read_exact(stream, chunk.data_pos, chunk.data_size), chunk.size
            )
        except _PARSE_ERRORS as exc:
            self._skip(chunk, f"cannot be read: {exc}")
            return None
        if chunk.entries is not None:
            entries = [e for e in chunk.entries if e[3] in wanted]
            if entries and max(e[2] for e in entries) > len(raw):
                self._skip(chunk, "changed since the bag was opened")
                return None
            return entries, memoryview(raw)
        try:
            entries = self._indexed_entries(stream, chunk, raw, wanted)
        except _PARSE_ERRORS as exc:
            self.warn(f"index data of the chunk at byte {chunk.pos} is damaged ({exc}); parsed its records")
            scanned, damage = parse_chunk_records(raw, None)
            entries = sorted(e for e in scanned if e[3] in wanted)
            if damage:
                self.mark_damaged_chunk(
                    chunk.pos, chunk.data_size, f"{damage}; kept the {len(scanned)} messages before it"
                )
        return entries, memoryview(raw)

    def _skip(self, chunk: _Chunk, why: str) -> None:
        self.mark_damaged_chunk(chunk.pos, chunk.data_size, why, messages=sum(chunk.counts.values()))

    @staticmethod
    def _indexed_entries(
        stream: BinaryIO, chunk: _Chunk, raw: bytes, wanted: set[int]
    ) -> list[tuple[int, int, int, int]]:
        """Message offsets from the index data records that follow the chunk, checked against the data."""
        blob = _read_exact(stream, chunk.index_data_pos, chunk.index_data_end - chunk.index_data_pos)
        total = len(raw)
        entries: list[tuple[int, int, int, int]] = []
        pos = 0
        seen = 0
        while seen < len(chunk.counts):
            (hlen,) = _U32.unpack_from(blob, pos)
            if hlen > len(blob) - pos - 8:
                raise _DamageError("index data record runs past its chunk's area")
            fields = parse_header(blob, pos + 4, pos + 4 + hlen)
            if _op(fields) != OP_INDEX_DATA or _u32(fields, "ver") != 1:
                raise _DamageError("expected an index data record, version 1")
            (dlen,) = _U32.unpack_from(blob, pos + 4 + hlen)
            dstart = pos + 8 + hlen
            cid, count = _u32(fields, "conn"), _u32(fields, "count")
            if dlen != 12 * count or dlen > len(blob) - dstart or chunk.counts.get(cid) != count:
                raise _DamageError(f"index data of connection {cid} disagrees with the chunk info")
            if cid in wanted:
                for sec, nsec, off in _IDX_ENTRY.iter_unpack(blob[dstart : dstart + dlen]):
                    if off > total - 8:
                        raise _DamageError(f"message offset {off} lies outside the chunk")
                    (hl,) = _U32.unpack_from(raw, off)
                    he = off + 4 + hl
                    if he > total - 4 or raw.find(b"op=\x02", off + 4, he) < 0:
                        raise _DamageError(f"offset {off} is not a message record")
                    (dl,) = _U32.unpack_from(raw, he)
                    if dl > total - he - 4:
                        raise _DamageError(f"message at offset {off} runs past the chunk")
                    entries.append((sec * _NS + nsec, he + 4, he + 4 + dl, cid))
            pos = dstart + dlen
            seen += 1
        entries.sort()
        return entries
