"""rosbag2 bags (sqlite3 or MCAP storage, metadata.yaml versions 1 to 9) as a ``LogReader``.

Topics and counts come from the STORAGE (the sqlite ``topics`` table with a COUNT of
``messages`` per topic id; the MCAP channels), never from metadata.yaml: rosbags 0.11.9
matches storage connections to metadata entries on exact QoS equality and silently yields
no messages when they differ (conformance ``talker``, ``rewriter_a``/``_b``). metadata.yaml
only supplies the file list, compression, the serialization format of version 1 and type
names the storage lacks; where it declares other counts than the storage holds, a warning
says so.

Also read: split bags (merged in time order with ``heapq.merge``), file-level zstd
(decompressed into a temporary directory removed on close), message-level zstd, a bare
``.db3``/``.mcap`` file, and a directory without metadata.yaml that is one bag by the rule of
``io.formats.folder`` (one storage file, or the numbered files of one split bag).
"""

from __future__ import annotations

import contextlib
import dataclasses
import heapq
import shutil
import sqlite3
import struct
import tempfile
import weakref
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass, field
from operator import attrgetter
from pathlib import Path
from typing import Any, Protocol
from urllib.parse import quote

import yaml
import zstandard

from pvreplay.errors import LogFormatError, PvreplayError
from pvreplay.io.formats.base import LogReader
from pvreplay.io.formats.folder import storage_files_without_metadata, unlisted_recordings
from pvreplay.io.formats.mcapfile import McapFileReader
from pvreplay.records import RawMessage, TopicInfo

SQLITE_MAGIC = b"SQLite format 3\x00"
MCAP_MAGIC = b"\x89MCAP"
#: rosbag2 message-definition encodings and pvreplay's name for their format.
DEFINITION_FORMATS = {"ros2msg": "msg", "ros2idl": "idl"}
_log_time = attrgetter("log_time_ns")
#: Most problems ``PRAGMA quick_check`` lists (one warning names the first and counts them).
QUICK_CHECK_ROWS = 20
#: libyaml's safe loader when built (50 ms -> 2 ms for a metadata.yaml), else the Python one.
_YAML_LOADER: type[yaml.SafeLoader] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _one_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {lines[0] if lines else ''}".rstrip(": ")


# -- metadata.yaml ----------------------------------------------------------------------------


@dataclass(slots=True)
class BagMetadata:
    """What pvreplay takes from metadata.yaml (all of it optional)."""

    version: str | None = None
    storage: str | None = None
    files: list[str] = field(default_factory=list)
    compression_mode: str = ""
    compression_format: str = ""
    #: Version 1 keeps the serialization format here, not per topic.
    serialization_format: str | None = None
    topic_types: dict[str, str] = field(default_factory=dict)
    topic_formats: dict[str, str] = field(default_factory=dict)
    declared_counts: dict[str, int] = field(default_factory=dict)
    ros_distro: str | None = None
    #: Version 8 on: the type hash (``RIHS01_...``) of each topic's type.
    topic_hashes: dict[str, str] = field(default_factory=dict)


def read_metadata(path: Path) -> BagMetadata:
    """Parse metadata.yaml; anything that is not a rosbag2 metadata mapping is ``LogFormatError``."""
    try:
        doc = yaml.load(path.read_text(encoding="utf-8", errors="replace"), Loader=_YAML_LOADER)
    except yaml.YAMLError as exc:
        raise LogFormatError(f"is not valid YAML: {_one_line(exc)}", path=path) from None
    except OSError as exc:
        raise LogFormatError(f"cannot be read: {exc.strerror or exc}", path=path) from None
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise LogFormatError("has no 'rosbag2_bagfile_information' mapping", path=path)
    meta = BagMetadata()
    if info.get("version") is not None:
        meta.version = str(info["version"])
    meta.storage = _opt_str(info.get("storage_identifier"))
    files = info.get("relative_file_paths") or []
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        raise LogFormatError("'relative_file_paths' is not a list of file names", path=path)
    meta.files = files
    meta.compression_mode = (_opt_str(info.get("compression_mode")) or "").lower()
    meta.compression_format = (_opt_str(info.get("compression_format")) or "").lower()
    meta.serialization_format = _opt_str(info.get("serialization_format"))
    meta.ros_distro = _opt_str(info.get("ros_distro"))
    entries = info.get("topics_with_message_count") or []
    for entry in entries if isinstance(entries, list) else []:
        if not isinstance(entry, dict):
            continue
        topic = entry.get("topic_metadata") or entry.get("topic_and_type")  # v1: topic_and_type
        if not isinstance(topic, dict) or not isinstance(topic.get("name"), str):
            continue
        name = topic["name"]
        if isinstance(topic.get("type"), str):
            meta.topic_types[name] = topic["type"]
        if isinstance(topic.get("serialization_format"), str):
            meta.topic_formats[name] = topic["serialization_format"]
        type_hash = topic.get("type_description_hash")
        if isinstance(type_hash, str) and type_hash.startswith("RIHS01_"):
            meta.topic_hashes[name] = type_hash
        count = entry.get("message_count")
        if isinstance(count, int):
            meta.declared_counts[name] = meta.declared_counts.get(name, 0) + count
    return meta


def _opt_str(value: Any) -> str | None:
    return value if isinstance(value, str) else None


# -- damaged sqlite3 storage -------------------------------------------------------------------

#: Row ids probed per query while salvaging, and empty blocks in a row that end the probe.
_SALVAGE_BLOCK = 256
_SALVAGE_EMPTY_BLOCKS = 16
_Row = tuple[int, int, int]  # (timestamp, id, topic_id)


def salvage_rows(con: sqlite3.Connection) -> tuple[list[_Row], list[tuple[int, int]]]:
    """Every readable message row as (timestamp, id, topic_id), sorted, and the unreadable id ranges.

    Why by id ranges: a damaged B-tree page fails every query that touches it, so a full
    scan (or COUNT) loses the whole file; a range query on the rowid only visits the
    leaves holding those ids, so bisecting a failing range isolates the damaged page and
    keeps every row outside it. Ids are rosbag2's dense autoincrement; the probe ends after
    ``_SALVAGE_EMPTY_BLOCKS`` blocks in a row without a readable row.
    """
    rows: list[_Row] = []
    bad: list[int] = []
    query = "SELECT timestamp, id, topic_id FROM messages WHERE id >= ? AND id < ?"

    def probe(lo: int, hi: int) -> bool:
        try:
            got = con.execute(query, (lo, hi)).fetchall()
        except sqlite3.DatabaseError:
            if hi - lo == 1:
                bad.append(lo)
                return False
            mid = (lo + hi) // 2
            left = probe(lo, mid)
            return probe(mid, hi) or left
        rows.extend((t, i, tid) for t, i, tid in got if type(t) is int and type(tid) is int)
        return bool(got)

    lo, empty = 0, 0
    while empty < _SALVAGE_EMPTY_BLOCKS:
        empty = 0 if probe(lo, lo + _SALVAGE_BLOCK) else empty + 1
        lo += _SALVAGE_BLOCK
    rows.sort()
    found = {r[1] for r in rows}
    ranges = _ranges(i for i in bad if i not in found)
    if ranges and ranges[-1][1] == lo - 1:
        ranges[-1] = (ranges[-1][0], -1)  # runs to the end of the probe: "from id N on"
    return rows, ranges


def _ranges(ids: Iterator[int]) -> list[tuple[int, int]]:
    """Consecutive ids as inclusive (first, last) ranges."""
    out: list[tuple[int, int]] = []
    for i in sorted(ids):
        if out and out[-1][1] == i - 1:
            out[-1] = (out[-1][0], i)
        else:
            out.append((i, i))
    return out


# -- storage backends --------------------------------------------------------------------------


class _Storage(Protocol):
    path: Path

    def topics(self) -> list[TopicInfo]: ...

    def messages(
        self, topics: frozenset[str] | None, between: tuple[int | None, int | None] = (None, None)
    ) -> Iterator[RawMessage]: ...

    def time_range(self) -> tuple[int | None, int | None]: ...

    def close(self) -> None: ...


class _Sqlite3Storage:
    """One ``.db3`` file, opened read-only and immutable."""

    def __init__(self, path: Path, owner: Ros2BagReader, tmpdir: Path) -> None:
        self.path = path
        self._owner = owner
        self._con = self._connect(self._check_size(tmpdir), tmpdir)
        try:
            if owner.check_db:
                self._quick_check()
            self._load(owner.metadata)
        except sqlite3.Error as exc:
            self.close()
            raise LogFormatError(
                f"is not a readable rosbag2 sqlite3 file: {_one_line(exc)}", path=path
            ) from None
        except BaseException:
            self.close()
            raise

    @staticmethod
    def _connect(path: Path, tmpdir: Path) -> sqlite3.Connection:
        wal = path.with_name(path.name + "-wal")
        if wal.is_file() and wal.stat().st_size > 0:
            # Committed data still in the write-ahead log: immutable mode would miss it, and
            # a plain read-only open needs write access beside the file; read a copy.
            copy = tmpdir / path.name
            shutil.copyfile(path, copy)
            shutil.copyfile(wal, tmpdir / wal.name)
            uri = f"file:{quote(str(copy))}?mode=ro"
        else:
            uri = f"file:{quote(str(path))}?mode=ro&immutable=1"
        try:
            con = sqlite3.connect(uri, uri=True, check_same_thread=False)
            # Memory-mapped reads of the (immutable) file: about 1.6x faster on image bags,
            # which makes the stdlib binding faster than rosbags' apsw reader.
            con.execute(f"PRAGMA mmap_size = {max(path.stat().st_size, 1 << 20)}")
        except sqlite3.Error as exc:
            raise LogFormatError(f"cannot be opened as sqlite3: {_one_line(exc)}", path=path) from None
        return con

    def _check_size(self, tmpdir: Path) -> Path:
        """sqlite's own cheap integrity check: the header's page count against the file size.

        A file cut short (a copy that did not finish) declares more pages than it holds,
        and sqlite then refuses even its schema; a copy with the count set to what the
        file holds reads every page that is there, the rows of the lost pages being
        skipped as damaged. Returns the file to open. (``PRAGMA quick_check``, which reads
        every page, runs after it: ``_quick_check``.)
        """
        with self.path.open("rb") as f:
            head = f.read(100)
        if len(head) < 100:
            return self.path
        (page,) = struct.unpack_from(">H", head, 16)
        page = 65536 if page == 1 else page
        (counter,) = struct.unpack_from(">I", head, 24)
        (pages,) = struct.unpack_from(">I", head, 28)
        (valid_for,) = struct.unpack_from(">I", head, 92)  # the page count is valid when equal
        size = self.path.stat().st_size
        if counter != valid_for or size >= pages * page or size < page:
            return self.path
        self._owner.mark_truncated(
            f"{self.path.name} is {size} bytes, its header declares {pages} pages of {page} bytes"
        )
        copy = tmpdir / f"cut-{self.path.name}"
        shutil.copyfile(self.path, copy)
        with copy.open("r+b") as f:
            f.seek(28)
            f.write(struct.pack(">I", size // page))
        return copy

    def _quick_check(self) -> None:
        """sqlite's ``PRAGMA quick_check``: a warning when it finds damage, never fatal.

        It finds damage where a read does not look (tables and indexes the replay does not
        use, free pages); the pages a read touches are checked by reading them (damaged rows
        are skipped). On by default (``--no-check-db`` skips it): through the memory map it
        reads every page at about 2 GB/s, 0.1 % of the read of the bundled flight as a
        sqlite3 bag, and a read of raw images after it is no slower in
        ``benchmarks/bench_read.py --checks`` (its pages are then mapped already).
        """
        try:
            rows = [str(r[0]) for r in self._con.execute(f"PRAGMA quick_check({QUICK_CHECK_ROWS})")]
        except sqlite3.DatabaseError as exc:
            rows = [_one_line(exc)]
        if rows != ["ok"]:
            more = f" (and {len(rows) - 1} more)" if len(rows) > 1 else ""
            self._owner.warn(f"{self.path.name}: sqlite3 quick_check finds damage: {rows[0]}{more}")

    def _tables(self) -> set[str]:
        return {row[0] for row in self._con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}

    def _load(self, meta: BagMetadata) -> None:
        tables = self._tables()
        if "topics" not in tables or "messages" not in tables:
            raise LogFormatError(
                "is an sqlite3 file without rosbag2 'topics' and 'messages' tables", path=self.path
            )
        columns = {row[1] for row in self._con.execute("PRAGMA table_info(topics)")}
        fmt_col = "serialization_format" if "serialization_format" in columns else "''"
        rows = self._con.execute(f"SELECT id, name, type, {fmt_col} FROM topics ORDER BY id").fetchall()
        #: Readable rows of a damaged file (None while no damage was found).
        self._salvaged: list[_Row] | None = None
        try:
            counts = dict(
                self._con.execute("SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id").fetchall()
            )
        except sqlite3.DatabaseError as exc:
            counts = {}
            for _t, _i, tid in self._salvage(exc):
                counts[tid] = counts.get(tid, 0) + 1
        definitions = self._definitions() if "message_definitions" in tables else {}
        #: The v8 ``schema`` table's distribution name (``humble``, ``rolling``), when present.
        self.ros_distro: str | None = None
        if "schema" in tables:
            row = self._con.execute("SELECT ros_distro FROM schema LIMIT 1").fetchone()
            self.ros_distro = str(row[0]) if row and row[0] else None
        default_fmt = meta.serialization_format or "cdr"
        self._meta: dict[int, tuple[str, str, str]] = {}
        self._topics: list[TopicInfo] = []
        for tid, name, msgtype, fmt in rows:
            name, msgtype, fmt = str(name), str(msgtype or ""), str(fmt or "")
            msgtype = msgtype or meta.topic_types.get(name, "")
            fmt = fmt or meta.topic_formats.get(name) or default_fmt
            text, def_fmt = _lookup_definition(definitions, msgtype)
            self._meta[tid] = (name, msgtype, fmt)
            self._topics.append(TopicInfo(name, msgtype, fmt, int(counts.get(tid, 0)), text, def_fmt))
        orphans = sum(n for tid, n in counts.items() if tid not in self._meta)
        if orphans:
            self._owner.warn(
                f"{self.path.name}: {orphans} messages name a topic id missing from 'topics'; skipped"
            )

    def _definitions(self) -> dict[str, tuple[str | None, str | None]]:
        out: dict[str, tuple[str | None, str | None]] = {}
        query = "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"
        for msgtype, encoding, text in self._con.execute(query):
            if isinstance(msgtype, str) and isinstance(text, str) and text.strip():
                out[msgtype] = (text, DEFINITION_FORMATS.get(str(encoding)))
        return out

    def topics(self) -> list[TopicInfo]:
        return self._topics

    def _salvage(self, exc: sqlite3.Error) -> list[_Row]:
        """Switch to reading the rows that survive damage; warn once per unreadable id range."""
        if self._salvaged is None:
            self._salvaged, bad = salvage_rows(self._con)
            self._owner.warn(
                f"{self.path.name}: sqlite3 storage is damaged ({_one_line(exc)}); reading the rows around it"
            )
            for first, last in bad:
                ids = f"from {first} on" if last < 0 else f"{first} to {last}"
                self._owner.mark_damaged(
                    (self.path.name, first),
                    f"{self.path.name}: message row ids {ids} are unreadable (a damaged page); skipped",
                )
        return self._salvaged

    def messages(
        self, topics: frozenset[str] | None, between: tuple[int | None, int | None] = (None, None)
    ) -> Iterator[RawMessage]:
        """Rows of ``topics`` in time order; ``between`` is a ``timestamp`` range sqlite seeks to."""
        meta = self._meta
        ids = [tid for tid, info in meta.items() if topics is None or info[0] in topics]
        if not ids:
            return
        if self._salvaged is not None:
            yield from self._salvaged_messages(set(ids), None)
            return
        sql = "SELECT topic_id, timestamp, data FROM messages"
        params: list[int] = []
        where = []
        if topics is not None:
            where.append(f"topic_id IN ({','.join('?' * len(ids))})")
            params = list(ids)
        lo, hi = between
        if lo is not None:
            where.append("timestamp >= ?")
            params.append(lo)
        if hi is not None:
            where.append("timestamp <= ?")
            params.append(hi)
        if where:
            sql += " WHERE " + " AND ".join(where)
        sql += " ORDER BY timestamp, id"
        sql = sql.replace("SELECT topic_id,", "SELECT id, topic_id,")
        bad = 0
        last: tuple[int, int] | None = None
        cursor = self._con.cursor()
        try:
            for rid, tid, stamp, data in cursor.execute(sql, params):
                info = meta.get(tid)
                if info is None:
                    continue  # orphan rows, reported at open
                if type(stamp) is not int or type(data) is not bytes:
                    bad += 1
                    continue
                last = (stamp, rid)
                yield RawMessage(info[0], info[1], info[2], stamp, data)
        except sqlite3.DatabaseError as exc:
            cursor.close()
            self._salvage(exc)
            yield from self._salvaged_messages(set(ids), last)
        except sqlite3.Error as exc:
            self._owner.mark_truncated(f"{self.path.name}: {_one_line(exc)}")
        finally:
            cursor.close()
        if bad:
            self._owner.warn(
                f"{self.path.name}: {bad} message rows have a non-integer timestamp or no data; skipped"
            )

    def _salvaged_messages(self, ids: set[int], after: tuple[int, int] | None) -> Iterator[RawMessage]:
        """The salvaged rows of ``ids`` after ``after`` (timestamp, id), each fetched by its id."""
        assert self._salvaged is not None
        lost: list[int] = []
        for stamp, rid, tid in self._salvaged:
            if tid not in ids or (after is not None and (stamp, rid) <= after):
                continue
            try:
                row = self._con.execute("SELECT data FROM messages WHERE id = ?", (rid,)).fetchone()
            except sqlite3.DatabaseError:
                row = None
            if row is None or type(row[0]) is not bytes:
                lost.append(rid)
                continue
            name, msgtype, fmt = self._meta[tid]
            yield RawMessage(name, msgtype, fmt, stamp, row[0])
        for first, last in _ranges(iter(lost)):
            self._owner.mark_damaged(
                (self.path.name, first),
                f"{self.path.name}: the data of {last - first + 1} message rows (ids {first} to {last}) "
                "lies in a damaged page; skipped",
            )

    def time_range(self) -> tuple[int | None, int | None]:
        if self._salvaged is not None:
            times = [r[0] for r in self._salvaged if r[2] in self._meta]
            return (min(times), max(times)) if times else (None, None)
        try:
            start, end = self._con.execute("SELECT MIN(timestamp), MAX(timestamp) FROM messages").fetchone()
        except sqlite3.Error as exc:
            self._owner.mark_truncated(f"{self.path.name}: {_one_line(exc)}")
            return None, None
        return (start if type(start) is int else None), (end if type(end) is int else None)

    def close(self) -> None:
        self._con.close()


def _lookup_definition(
    definitions: dict[str, tuple[str | None, str | None]], msgtype: str
) -> tuple[str | None, str | None]:
    """A type's stored definition; a service event falls back to its service's (``---`` text)."""
    found = definitions.get(msgtype)
    if found is None and msgtype.endswith("_Event") and "/srv/" in msgtype:
        found = definitions.get(msgtype[: -len("_Event")])
    return found if found is not None else (None, None)


class _McapStorage:
    """One ``.mcap`` storage file, through ``McapFileReader``."""

    def __init__(self, path: Path, owner: Ros2BagReader) -> None:
        self.path = path
        self._owner = owner
        self._reader = McapFileReader(path, validate_crcs=owner.validate_crcs)
        self._reader.log_warnings = False  # forwarded to the bag reader, which logs them
        types = owner.metadata.topic_types
        self._fill: dict[str, str] = {}
        self._topics: list[TopicInfo] = []
        for t in self._reader.topics():
            if not t.msgtype and types.get(t.name):
                self._fill[t.name] = types[t.name]
                t = TopicInfo(t.name, types[t.name], t.encoding, t.count, t.definition, t.definition_format)
            self._topics.append(t)
        self._forward()

    def _forward(self) -> None:
        self._owner.adopt_damage(self._reader, self.path.name)
        for text in self._reader.warnings:
            self._owner.warn(f"{self.path.name}: {text}")
        if self._reader.truncated:
            self._owner.truncated = True

    def topics(self) -> list[TopicInfo]:
        return self._topics

    def messages(
        self, topics: frozenset[str] | None, between: tuple[int | None, int | None] = (None, None)
    ) -> Iterator[RawMessage]:
        fill = self._fill
        lo, hi = between
        ranged = lo is not None or hi is not None
        self._reader.report_lost = self._owner.report_lost
        try:
            for msg in (
                self._reader.messages_between(topics, lo, hi) if ranged else self._reader.messages(topics)
            ):
                if fill and not msg.msgtype and msg.topic in fill:
                    msg = dataclasses.replace(msg, msgtype=fill[msg.topic])  # a LostMessage stays one
                yield msg
        finally:
            self._forward()

    def time_range(self) -> tuple[int | None, int | None]:
        return self._reader.time_range()

    def close(self) -> None:
        self._reader.close()


#: Most bytes one compressed byte may give (zstd's own limit: a 128 KiB RLE block from 4
#: bytes); a larger declared size is damage, and bounds every allocation sized by it.
ZSTD_MAX_RATIO = 1 << 15
#: Largest message that message-level zstd may give (a 4K float RGBA image is 133 MB).
MAX_MESSAGE_BYTES = 1 << 28
_ZSTD_PIECE = 1 << 20
#: Compressed bytes fed per call: at zstd's maximum ratio one call gives at most 32 MiB.
_ZSTD_INPUT_PIECE = 1 << 10


class _ZstdLimitError(Exception):
    """File-level zstd gives more than the frame declares (or the ratio bound allows)."""


def _zstd_limit(src: Path) -> int:
    """Output bound of file-level zstd: the frame's declared content size, else the ratio bound."""
    size = src.stat().st_size
    with src.open("rb") as f:
        head = f.read(18)
    try:
        declared = zstandard.get_frame_parameters(head).content_size
    except zstandard.ZstdError:
        declared = 0
    if 0 < declared <= ZSTD_MAX_RATIO * size:
        return int(declared)
    return ZSTD_MAX_RATIO * size


def _unzstd(src: Path, dst: Path, check: Callable[[bytes], None]) -> bool:
    """Stream the zstd frames of ``src`` into ``dst``; False when the last frame is cut short.

    Why fed in small pieces: a small damaged or hostile file can decompress to gigabytes.
    Memory stays at what one 1 KiB input piece gives (32 MiB at most), ``check`` sees the first output (the
    storage magic) before more is read, and the output stops at ``_zstd_limit``
    (``_ZstdLimitError``).
    """
    limit = _zstd_limit(src)
    dctx = zstandard.ZstdDecompressor()
    written = 0
    with src.open("rb") as fin, dst.open("wb") as fout:
        dobj = dctx.decompressobj()
        while piece := fin.read(_ZSTD_INPUT_PIECE):
            while piece:
                if dobj.eof:  # another frame follows
                    dobj = dctx.decompressobj()
                out = dobj.decompress(piece)
                if written == 0 and out:
                    check(out)
                written += len(out)
                if written > limit:
                    raise _ZstdLimitError(f"decompresses to more than {limit} bytes")
                fout.write(out)
                piece = dobj.unused_data if dobj.eof else b""
        return written > 0 and dobj.eof


def unzstd_message(dctx: zstandard.ZstdDecompressor, data: bytes | memoryview) -> bytes:
    """One message-level zstd payload, its size bounded (raises ``zstandard.ZstdError``)."""
    declared = zstandard.frame_content_size(data)
    limit = min(MAX_MESSAGE_BYTES, ZSTD_MAX_RATIO * len(data) + 4096)
    if declared > limit:
        raise zstandard.ZstdError(f"frame declares {declared} bytes")
    if declared >= 0:
        out: bytes = dctx.decompress(data)
        return out
    pieces = []
    total = 0
    reader = dctx.stream_reader(data)
    while piece := reader.read(_ZSTD_PIECE):
        total += len(piece)
        if total > limit:
            raise zstandard.ZstdError(f"decompresses to more than {limit} bytes")
        pieces.append(piece)
    return b"".join(pieces)


# -- the reader ------------------------------------------------------------------------------------


class Ros2BagReader(LogReader):
    """A rosbag2 bag directory, or a bare ``.db3``/``.mcap`` storage file."""

    format = "ros2"

    def __init__(self, path: str | Path, *, validate_crcs: bool = True, check_db: bool = True) -> None:
        super().__init__(path)
        #: Check the CRCs of MCAP storage chunks (sqlite3 storage has no checksums).
        self.validate_crcs = validate_crcs
        #: Run ``PRAGMA quick_check`` on each sqlite3 storage file at open (``--no-check-db``: not).
        self.check_db = check_db
        self.metadata = BagMetadata()
        self._storages: list[_Storage] = []
        self._tmp = Path(tempfile.mkdtemp(prefix="pvreplay-ros2-"))
        self._cleanup = weakref.finalize(self, shutil.rmtree, self._tmp, True)
        self._topics: list[TopicInfo] | None = None
        try:
            self._open()
        except PvreplayError:
            self.close()
            raise
        except Exception as exc:
            self.close()
            raise LogFormatError(
                f"cannot be read as a rosbag2 bag: {_one_line(exc)}", path=self.path
            ) from None

    # -- opening ----------------------------------------------------------------------

    def _open(self) -> None:
        files = self._storage_files()
        mode = self.metadata.compression_mode
        fmt = self.metadata.compression_format
        if mode in ("file", "message") and fmt not in ("zstd", ""):
            raise LogFormatError(f"compression format {fmt!r} is not supported (only zstd)", path=self.path)
        self._message_zstd = mode == "message"
        for source in files:
            file = self._decompress_file(source) if source.name.endswith(".zstd") else source
            try:
                kind = self._kind(file)
                storage: _Storage = (
                    _Sqlite3Storage(file, self, self._tmp) if kind == "sqlite3" else _McapStorage(file, self)
                )
            except LogFormatError as exc:
                if file is source:
                    raise
                raise LogFormatError(f"decompressed: {exc.message}", path=source, hint=exc.hint) from None
            self._storages.append(storage)
        kinds = {"mcap" if isinstance(s, _McapStorage) else "sqlite3" for s in self._storages}
        self.storage = kinds.pop() if len(kinds) == 1 else (self.metadata.storage or "mixed")
        self.format = f"ros2 {self.storage}"
        self.version = self.metadata.version
        #: ROS distribution that wrote the bag (metadata v8 ``ros_distro`` or the sqlite schema table).
        self.ros_distro = self.metadata.ros_distro or next(
            (d for s in self._storages if (d := getattr(s, "ros_distro", None))), None
        )
        self._check_declared()

    def _storage_files(self) -> list[Path]:
        path = self.path
        if path.is_file():
            return [path]
        if not path.is_dir():
            raise LogFormatError("no such file or directory", path=path)
        meta_path = path / "metadata.yaml"
        if meta_path.is_file():
            self.metadata = read_metadata(meta_path)
            if self.metadata.version and self.metadata.version.isdigit() and int(self.metadata.version) > 9:
                self.warn(f"metadata.yaml version {self.metadata.version} is newer than pvreplay knows (1-9)")
            if not self.metadata.files:
                raise LogFormatError("metadata.yaml lists no storage files (relative_file_paths)", path=path)
            files = self._listed_once([self._resolve(name) for name in self.metadata.files])
            stray = unlisted_recordings(path, files)
            if stray:
                self.warn(
                    f"the bag folder also holds {len(stray)} recording(s) its metadata.yaml does not list "
                    f"({', '.join(p.name for p in stray[:6])}); not read: pass them as LOGs of their own"
                )
            return files
        files = storage_files_without_metadata(path)
        self.warn(f"no metadata.yaml; reading the {len(files)} storage files of the directory")
        return files

    def _listed_once(self, files: list[Path]) -> list[Path]:
        """The storage files metadata.yaml lists, each once: a file listed twice is read once."""
        seen: dict[Path, Path] = {}
        for f in files:
            seen.setdefault(f.resolve(), f)
        if len(seen) < len(files):
            twice = sorted({f.name for f in files if files.count(f) > 1} or {f.name for f in files})
            self.warn(
                f"metadata.yaml lists {len(files) - len(seen)} storage file(s) more than once "
                f"({', '.join(twice[:6])}); each is read once"
            )
        return list(seen.values())

    def _resolve(self, name: str) -> Path:
        if Path(name).is_absolute() or ".." in Path(name).parts:
            raise LogFormatError(
                f"metadata.yaml names storage file {name!r} outside the bag folder; not read",
                path=self.path,
                hint="a bag's storage files lie in its folder: pass that file as a LOG of its own",
            )
        file = self.path / name
        for candidate in (
            file,
            file.with_name(file.name + ".zstd"),
            file.with_name(file.name.removesuffix(".zstd")),
        ):
            if candidate.is_file():
                return candidate
        raise LogFormatError(
            f"metadata.yaml names storage file {name!r}, which does not exist", path=self.path
        )

    def _decompress_file(self, src: Path) -> Path:
        dst = self._tmp / src.name.removesuffix(".zstd")

        def check(head: bytes) -> None:
            if not head.startswith((SQLITE_MAGIC, MCAP_MAGIC)):
                raise LogFormatError(
                    f"decompressed: storage file is neither sqlite3 nor MCAP (starts with {head[:8]!r})",
                    path=src,
                )

        try:
            complete = _unzstd(src, dst, check)
            problem = None if complete else "the zstd stream ends early"
        except _ZstdLimitError as exc:
            raise LogFormatError(
                f"does not decompress (zstd): {exc}", path=src, hint="the file is damaged"
            ) from None
        except zstandard.ZstdError as exc:
            problem = _one_line(exc)
        if problem is None:
            return dst
        if self._kind(dst, quiet=True) == "mcap":
            self.mark_truncated(f"{src.name} does not decompress to the end: {problem}")
            return dst
        raise LogFormatError(f"does not decompress (zstd): {problem}", path=src)

    def _kind(self, file: Path, *, quiet: bool = False) -> str:
        with file.open("rb") as f:
            head = f.read(16)
        if head.startswith(SQLITE_MAGIC):
            return "sqlite3"
        if head.startswith(MCAP_MAGIC):
            return "mcap"
        if quiet:
            return ""
        if not head:
            raise LogFormatError("storage file is empty", path=file)
        raise LogFormatError(
            f"storage file is neither sqlite3 nor MCAP (starts with {head[:8]!r})", path=file
        )

    def _check_declared(self) -> None:
        declared = self.metadata.declared_counts
        stored: dict[str, int] = {}
        for t in self.topics():
            stored[t.name] = stored.get(t.name, 0) + t.count
        for name, n in sorted(declared.items()):
            held = stored.get(name, 0)
            if n != held:
                self.warn(
                    f"metadata.yaml declares {n} messages on {name}, the storage holds {held}; "
                    "using the storage"
                )

    # -- LogReader ---------------------------------------------------------------------

    def topics(self) -> list[TopicInfo]:
        if self._topics is None:
            merged: dict[tuple[str, str, str], TopicInfo] = {}
            for storage in self._storages:
                for t in storage.topics():
                    key = (t.name, t.msgtype, t.encoding)
                    old = merged.get(key)
                    if old is None:
                        merged[key] = t
                    else:
                        definition = old.definition if old.definition is not None else t.definition
                        def_fmt = old.definition_format if old.definition is not None else t.definition_format
                        merged[key] = TopicInfo(*key, old.count + t.count, definition, def_fmt)
            hashes = self.metadata.topic_hashes
            self._topics = sorted(
                (
                    dataclasses.replace(t, type_hash=hashes[t.name])
                    if t.type_hash is None and t.name in hashes
                    else t
                    for t in merged.values()
                ),
                key=lambda t: (t.name, t.msgtype, t.encoding),
            )
        return list(self._topics)

    def messages(self, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
        return self._messages(topics, (None, None))

    def messages_between(
        self, topics: Collection[str] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[RawMessage]:
        """Each storage seeks (sqlite3: ``WHERE timestamp``; mcap: its chunk index)."""
        for msg in self._messages(topics, (start_ns, end_ns)):
            t = msg.log_time_ns
            if (start_ns is None or t >= start_ns) and (end_ns is None or t <= end_ns):
                yield msg  # salvaged rows of a damaged database come unfiltered

    def _messages(
        self, topics: Collection[str] | None, between: tuple[int | None, int | None]
    ) -> Iterator[RawMessage]:
        wanted = None if topics is None else frozenset(topics)
        streams = [s.messages(wanted, between) for s in self._storages]
        if not streams:
            return
        merged = streams[0] if len(streams) == 1 else heapq.merge(*streams, key=_log_time)
        try:
            if self._message_zstd:
                yield from self._decompressed(merged)
            else:
                yield from merged
        except PvreplayError:
            raise
        except Exception as exc:  # never let a library error escape mid-stream
            self.mark_truncated(_one_line(exc))

    def _decompressed(self, stream: Iterator[RawMessage]) -> Iterator[RawMessage]:
        dctx = zstandard.ZstdDecompressor()
        bad = 0
        for msg in stream:
            try:
                data = unzstd_message(dctx, msg.data)
            except zstandard.ZstdError:
                bad += 1
                continue
            yield RawMessage(msg.topic, msg.msgtype, msg.encoding, msg.log_time_ns, data)
        if bad:
            self.warn(f"{bad} messages do not decompress (message-level zstd); skipped")

    def time_range(self) -> tuple[int | None, int | None]:
        starts, ends = [], []
        for storage in self._storages:
            start, end = storage.time_range()
            if start is not None:
                starts.append(start)
            if end is not None:
                ends.append(end)
        return (min(starts) if starts else None), (max(ends) if ends else None)

    def close(self) -> None:
        for storage in self._storages:
            with contextlib.suppress(Exception):  # closing must not fail
                storage.close()
        self._storages = []
        self._cleanup()
