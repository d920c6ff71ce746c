"""Plain MCAP files (any profile, any encoding) as a ``LogReader``.

Topics come from the summary (channels, schemas and statistics) when it is present and
complete, else from one streaming scan of the file. Messages come through the chunk
index in log-time order when there is one; a file without index is streamed in file
order (MCAP writers write in log-time order; chunks are sorted internally, and when
messages still go backwards across records a warning says so, the messages are yielded
in file order and the consumer's ``time_backwards`` handling applies).

Damage costs only the damaged chunk: a chunk that does not decompress, fails its CRC
(checked by default, ``validate_crcs=False`` skips it) or does not parse is skipped with
``mark_damaged_chunk`` and the next one is found by the chunk index, or without an index
by resynchronising on the next Chunk record. Only a cut-off file (nothing readable after
the damage) ends the stream, with ``mark_truncated``; topics are then re-counted from
what is readable.

The data section's CRC (DataEnd) is checked where a pass reads the whole data section in
order anyway: a file without a usable summary or chunk index. A file read through its chunk
index skips the records between chunks, so checking it there would cost a second pass;
its chunk CRCs are checked instead. A mismatch is a warning, not an error: the chunk CRCs
say which part is damaged.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator, Mapping
from pathlib import Path

from pvreplay.io.formats.base import IndexedReader, LostMessage
from pvreplay.io.formats.mcap_adapter import (
    ChannelRec,
    ChunkRef,
    LostAt,
    McapDamageError,
    McapFile,
    SchemaRec,
    StreamState,
    Summary,
)
from pvreplay.records import RawMessage, TopicInfo

#: MCAP schema encodings whose data is a ROS message definition, and pvreplay's name for it.
DEFINITION_FORMATS = {"ros1msg": "msg", "ros2msg": "msg", "ros2idl": "idl"}


def _definition(schema: SchemaRec | None) -> tuple[str | None, str | None]:
    """The schema's data as text and its format, or (None, None) when it holds no text."""
    if schema is None or not schema.data:
        return None, None
    fmt = DEFINITION_FORMATS.get(schema.encoding)
    try:
        text = schema.data.decode("utf-8")
    except UnicodeDecodeError:
        if fmt is None:
            return None, None  # binary schema (protobuf descriptor set, flatbuffer)
        text = schema.data.decode("utf-8", errors="replace")
    return text, fmt


def _error_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {lines[0] if lines else ''}"


def _message(topic: str, msgtype: str, encoding: str, log_time: int, data: object) -> RawMessage:
    """The message as read, or a ``LostMessage`` where its chunk was damaged (``LostAt``)."""
    if isinstance(data, LostAt):
        return LostMessage(
            topic, msgtype, encoding, log_time, b"", why=f"with the damaged chunk at offset {data.offset}"
        )
    return RawMessage(topic, msgtype, encoding, log_time, data)  # type: ignore[arg-type]


class McapFileReader(IndexedReader):
    """Reader for ``.mcap`` files; ``version`` is the magic's version character."""

    format = "mcap"

    def __init__(self, path: str | Path, *, validate_crcs: bool = True) -> None:
        super().__init__(path)
        self._file = McapFile(self.path, validate_crcs=validate_crcs)
        self.version = self._file.version
        #: Header profile (``ros1``, ``ros2``, ``""``) and writing library.
        self.profile = self._file.profile
        self.library = self._file.library
        self._damaged = False
        self._topics: list[TopicInfo] | None = None
        self._range: tuple[int | None, int | None] | None = None
        #: From the last scan: its state, and its record index when the file is out of order.
        self._scan_state: StreamState | None = None
        self._scan_refs: list[ChunkRef] | None = None

    # -- topics -------------------------------------------------------------------------

    def _complete_summary(self) -> Summary | None:
        if self._damaged:
            return None
        summary = self._file.summary()
        if summary is not None and summary.complete():
            if self._file.summary_problem:
                self.warn(self._file.summary_problem)
            return summary
        return None

    def topics(self) -> list[TopicInfo]:
        if self._topics is None:
            summary = self._complete_summary()
            if summary is not None:
                stats = summary.statistics
                assert stats is not None
                counts = {cid: stats.channel_message_counts.get(cid, 0) for cid in summary.channels}
                self._topics = self._merge(summary.channels, summary.schemas, counts)
                if stats.message_count:
                    self._range = (stats.message_start_time, stats.message_end_time)
                    checked = self._file.checked_range(summary, *self._range)
                    if checked is not None:
                        self.warn(
                            "the summary gives the log a time range its chunks' messages do not have; "
                            "used the messages' own times"
                        )
                        self._range = checked
                else:
                    self._range = (None, None)
            else:
                self._topics = self._scan()
        return list(self._topics)

    def _scan(self) -> list[TopicInfo]:
        state = StreamState()
        refs: list[ChunkRef] = []
        try:
            for _ in self._file.iter_stream(state, want_data=False, index=refs, on_damage=self._skip):
                pass
        except McapDamageError as exc:
            self._damage(str(exc))
        except Exception as exc:  # never crash on a damaged file
            self._damage(f"unexpected {_error_line(exc)}")
        self._report(state)
        problem = self._file.summary_problem
        if problem and not self.truncated:
            self.warn(f"{problem}; topics come from a scan of the file")
        self._range = (state.start, state.end)
        self._scan_state = state
        self._scan_refs = refs if state.out_of_order else None
        return self._merge(state.channels, state.schemas, state.counts)

    def _merge(
        self, channels: Mapping[int, ChannelRec], schemas: Mapping[int, SchemaRec], counts: Mapping[int, int]
    ) -> list[TopicInfo]:
        """One TopicInfo per (topic, schema name, encoding); channels sharing it add up."""
        merged: dict[tuple[str, str, str], TopicInfo] = {}
        for cid in sorted(channels):
            channel = channels[cid]
            schema = self._schema_of(channel, schemas)
            key = (channel.topic, schema.name if schema else "", channel.message_encoding)
            n = counts.get(cid, 0)
            old = merged.get(key)
            if old is None:
                text, fmt = _definition(schema)
                merged[key] = TopicInfo(key[0], key[1], key[2], n, text, fmt)
            else:
                definition, fmt = old.definition, old.definition_format
                if definition is None:
                    definition, fmt = _definition(schema)
                merged[key] = TopicInfo(key[0], key[1], key[2], old.count + n, definition, fmt)
        return sorted(merged.values(), key=lambda t: (t.name, t.msgtype, t.encoding))

    def _schema_of(self, channel: ChannelRec, schemas: Mapping[int, SchemaRec]) -> SchemaRec | None:
        if channel.schema_id == 0:
            return None
        schema = schemas.get(channel.schema_id)
        if schema is None:
            self.warn(f"channel {channel.topic!r} names schema id {channel.schema_id}, which the file lacks")
        return schema

    def _skip(self, offset: int, size: int, why: str) -> None:
        self.mark_damaged_chunk(offset, size, why)

    def _damage(self, why: str) -> None:
        self._damaged = True
        self.mark_truncated(why)

    def _report(self, state: StreamState) -> None:
        if self._file.data_crc_problem:
            self.warn(self._file.data_crc_problem)
        if state.unknown_channel_messages:
            self.warn(
                f"{state.unknown_channel_messages} messages name a channel the file does not define; skipped"
            )

    # -- messages -------------------------------------------------------------------------

    def _messages(
        self, topics: Collection[str] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[RawMessage]:
        """With a chunk index, only the chunks whose message times meet the range are read."""
        wanted = None if topics is None else frozenset(topics)
        summary = self._complete_summary()
        damaged_before = self._damaged
        state: StreamState | None = None
        self._file.keep_lost = self.report_lost
        try:
            if summary is not None and summary.chunks:
                meta = {c.id: self._meta(c, summary.schemas) for c in summary.channels.values()}
                chunks = self._file.iter_indexed(summary, wanted, self._skip, (start_ns, end_ns))
                for problem in (self._file.span_problem, self._file.channel_problem):
                    if problem:
                        self.warn(problem)
                for log_time, cid, data in chunks:
                    topic, msgtype, encoding = meta[cid]
                    yield _message(topic, msgtype, encoding, log_time, data)
            elif self._scan_order() is not None:
                scan = self._scan_state
                assert scan is not None and self._scan_refs is not None
                meta = {c.id: self._meta(c, scan.schemas) for c in scan.channels.values()}
                for log_time, cid, data in self._file.iter_refs(
                    self._scan_refs, scan.channels, scan.schemas, wanted, self._skip
                ):
                    topic, msgtype, encoding = meta[cid]
                    yield _message(topic, msgtype, encoding, log_time, data)
            else:
                state = StreamState(topics=wanted)
                meta = {}
                for log_time, cid, data in self._file.iter_stream(state, on_damage=self._skip):
                    info = meta.get(cid)
                    if info is None:
                        info = meta[cid] = self._meta(state.channels[cid], state.schemas)
                    yield _message(info[0], info[1], info[2], log_time, data)
        except McapDamageError as exc:
            self._damage(str(exc))
        except Exception as exc:  # never crash on a damaged file
            self._damage(f"unexpected {_error_line(exc)}")
        if state is not None:
            self._report(state)
        if self._damaged and not damaged_before:
            self._topics = None  # re-count from what is readable
            self._range = None

    def _scan_order(self) -> list[ChunkRef] | None:
        """The scan's record index when the file is out of log-time order (scans when needed)."""
        if self._scan_state is None:
            topics = self._scan()
            if self._topics is None:
                self._topics = topics
        return self._scan_refs

    def _meta(self, channel: ChannelRec, schemas: Mapping[int, SchemaRec]) -> tuple[str, str, str]:
        schema = self._schema_of(channel, schemas)
        return channel.topic, schema.name if schema else "", channel.message_encoding

    def time_range(self) -> tuple[int | None, int | None]:
        if self._range is None:
            self.topics()
        assert self._range is not None
        return self._range
