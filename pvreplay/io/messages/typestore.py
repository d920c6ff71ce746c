"""The one adapter to ``rosbags.typesys`` / ``rosbags.serde``: type stores and generic decoding.

Logs carry their own message definitions (ROS 1 connection headers, the Jazzy sqlite3
``message_definitions`` table, MCAP schemas). Registering those first lets custom or
modified types decode exactly as they were recorded. A type the log does not define is
looked up once, when the store is built, in this order (``io.messages.msgpath``):
``--msg-path`` folders, then, for the standard packages, a default store (ROS1_NOETIC for
``ros1``, ROS2_HUMBLE for ``cdr``), then a sourced ROS workspace, then the definitions
pvreplay ships for its platforms. Where each topic's definition came from is kept
(``source``: log, --msg-path, workspace, shipped or missing, with the file or the reason),
for ``pvreplay info`` and for the error that names a needed topic nothing defines; a topic
without a definition is never decoded by guess. A definition that fails to parse is
recorded per type and skipped so one odd schema (a service event with ``---``) cannot stop
the rest of the log.
An upstream API change in rosbags should only ever touch this file.

The default stores are large (building ROS2_HUMBLE's classes was a third of a second of
every ``pvreplay run``), and a log that defines its own types never needs them: they are
merged in only when a type, or a type it refers to, is not defined by the log. Whether the
fast image and header parsers may be used compares the log's layout with the standard
one; for the few types those parsers read the standard layouts are kept here
(``STANDARD_LAYOUTS``, checked against rosbags' stores by the tests), so that comparison
does not build a default store either.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.msg import normalize_msgtype as _rosbags_normalize
from rosbags.typesys.store import Typestore

from pvreplay.errors import DecodeError, MessageDefinitionError, UnsupportedEncodingError
from pvreplay.io.messages.msgpath import DefinitionSearch, MsgFile
from pvreplay.records import RawMessage, TopicInfo

log = logging.getLogger(__name__)

#: Serializations pvreplay decodes, and the default store that backs each one.
DEFAULT_STORES: dict[str, Stores] = {"ros1": Stores.ROS1_NOETIC, "cdr": Stores.ROS2_HUMBLE}

#: ``====...`` line that separates the sections of a concatenated IDL definition (rosbag2, MCAP).
_IDL_SEPARATOR = "=" * 80 + "\n"

#: A rosbags field list: ``[(name, (nodetype, payload)), ...]``.
Fields = list[tuple[str, Any]]

_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4  # rosbags' Nodetype values
_U32 = (_BASE, ("uint32", 0))
_F64 = (_BASE, ("float64", 0))
_STRING = (_BASE, ("string", 0))
_HEADER = (_NAME, "std_msgs/msg/Header")
_TIME = [("sec", (_BASE, ("int32", 0))), ("nanosec", _U32)]
_BYTES = (_SEQUENCE, ((_BASE, ("uint8", 0)), 0))
_IMAGES: dict[str, Fields] = {
    "sensor_msgs/msg/Image": [
        ("header", _HEADER),
        ("height", _U32),
        ("width", _U32),
        ("encoding", _STRING),
        ("is_bigendian", (_BASE, ("uint8", 0))),
        ("step", _U32),
        ("data", _BYTES),
    ],
    "sensor_msgs/msg/CompressedImage": [
        ("header", _HEADER),
        ("format", _STRING),
        ("data", _BYTES),
    ],
    "builtin_interfaces/msg/Time": _TIME,
}
_COVARIANCE = (_ARRAY, (_F64, 36))
_XYZ: Fields = [("x", _F64), ("y", _F64), ("z", _F64)]
_ODOMETRY: dict[str, Fields] = {
    "nav_msgs/msg/Odometry": [
        ("header", _HEADER),
        ("child_frame_id", _STRING),
        ("pose", (_NAME, "geometry_msgs/msg/PoseWithCovariance")),
        ("twist", (_NAME, "geometry_msgs/msg/TwistWithCovariance")),
    ],
    "geometry_msgs/msg/PoseWithCovariance": [
        ("pose", (_NAME, "geometry_msgs/msg/Pose")),
        ("covariance", _COVARIANCE),
    ],
    "geometry_msgs/msg/Pose": [
        ("position", (_NAME, "geometry_msgs/msg/Point")),
        ("orientation", (_NAME, "geometry_msgs/msg/Quaternion")),
    ],
    "geometry_msgs/msg/Point": _XYZ,
    "geometry_msgs/msg/Quaternion": [*_XYZ, ("w", _F64)],
    "geometry_msgs/msg/TwistWithCovariance": [
        ("twist", (_NAME, "geometry_msgs/msg/Twist")),
        ("covariance", _COVARIANCE),
    ],
    "geometry_msgs/msg/Twist": [
        ("linear", (_NAME, "geometry_msgs/msg/Vector3")),
        ("angular", (_NAME, "geometry_msgs/msg/Vector3")),
    ],
    "geometry_msgs/msg/Vector3": _XYZ,
}
_FLOAT64_ARRAY: dict[str, Fields] = {
    "std_msgs/msg/Float64MultiArray": [
        ("layout", (_NAME, "std_msgs/msg/MultiArrayLayout")),
        ("data", (_SEQUENCE, (_F64, 0))),
    ],
    "std_msgs/msg/MultiArrayLayout": [
        ("dim", (_SEQUENCE, ((_NAME, "std_msgs/msg/MultiArrayDimension"), 0))),
        ("data_offset", _U32),
    ],
    "std_msgs/msg/MultiArrayDimension": [("label", _STRING), ("size", _U32), ("stride", _U32)],
}


def _camera_info(d: str, k: str, r: str, p: str) -> dict[str, Fields]:
    """CameraInfo and its ROI; ROS 1 names the matrices ``D K R P``, ROS 2 ``d k r p``."""
    return {
        "sensor_msgs/msg/CameraInfo": [
            ("header", _HEADER),
            ("height", _U32),
            ("width", _U32),
            ("distortion_model", _STRING),
            (d, (_SEQUENCE, (_F64, 0))),
            (k, (_ARRAY, (_F64, 9))),
            (r, (_ARRAY, (_F64, 9))),
            (p, (_ARRAY, (_F64, 12))),
            ("binning_x", _U32),
            ("binning_y", _U32),
            ("roi", (_NAME, "sensor_msgs/msg/RegionOfInterest")),
        ],
        "sensor_msgs/msg/RegionOfInterest": [
            ("x_offset", _U32),
            ("y_offset", _U32),
            ("height", _U32),
            ("width", _U32),
            ("do_rectify", (_BASE, ("bool", 0))),
        ],
    }


_TWIST_STAMPED: dict[str, Fields] = {
    "geometry_msgs/msg/TwistStamped": [
        ("header", _HEADER),
        ("twist", (_NAME, "geometry_msgs/msg/Twist")),
    ],
}
_STAMP_AND_FRAME: Fields = [
    ("stamp", (_NAME, "builtin_interfaces/msg/Time")),
    ("frame_id", _STRING),
]
#: The default stores' layouts of the types the fast parsers read (``matches_default``).
_BOTH = {**_IMAGES, **_ODOMETRY, **_TWIST_STAMPED, **_FLOAT64_ARRAY}  # the same in ROS 1 and ROS 2
STANDARD_LAYOUTS: dict[str, dict[str, Fields]] = {
    "ros1": {
        **_BOTH,
        **_camera_info("D", "K", "R", "P"),
        "std_msgs/msg/Header": [("seq", _U32), *_STAMP_AND_FRAME],
    },
    "cdr": {**_BOTH, **_camera_info("d", "k", "r", "p"), "std_msgs/msg/Header": _STAMP_AND_FRAME},
}


@functools.cache
def default_store(encoding: str) -> Typestore:
    """The default store of a serialization, built once per process (it is only read from)."""
    return get_typestore(DEFAULT_STORES[encoding])


def normalize_msgtype(name: str) -> str:
    """``sensor_msgs/Image`` (ROS 1, MCAP ros1msg) -> ``sensor_msgs/msg/Image``; ROS 2 names unchanged."""
    if name.count("/") == 2:
        return name
    return _rosbags_normalize(name)


def parse_definition(topic: TopicInfo) -> dict[str, Any]:
    """Parse the definition a log stores for ``topic`` into rosbags' ``Typesdict``.

    Parsing is memoised on the text: the same definitions recur in every log of a
    recording setup (and twice per log: topic probing and decoding), and rosbags'
    parser costs ~10 ms per type.

    Raises:
        TypesysError: the text is not a valid ``msg`` / ``idl`` definition.
    """
    return dict(
        _parse_cached(topic.definition or "", (topic.definition_format or "msg").lower(), topic.msgtype)
    )


@functools.lru_cache(maxsize=512)
def _parse_cached(text: str, fmt: str, msgtype: str) -> dict[str, Any]:
    if fmt in {"idl", "ros2idl"}:
        if text.startswith(_IDL_SEPARATOR + "IDL: "):
            types: dict[str, Any] = {}
            for section in text.split(_IDL_SEPARATOR)[1:]:
                _, idl = section.split("\n", 1) if "\n" in section else (section, "")
                types.update(get_types_from_idl(idl))
            return types
        return dict(get_types_from_idl(text))
    return dict(get_types_from_msg(text, normalize_msgtype(msgtype)))


@dataclass(frozen=True, slots=True)
class DefinitionSource:
    """Where one type's definition came from: ``kind`` (``msgpath.SOURCES``) and what exactly.

    ``detail`` is the file or store it was read from, or, for ``missing``, why none was found.
    """

    kind: str
    detail: str = ""

    def text(self) -> str:
        """``shipped (px4_msgs v1.15: .../VehicleOdometry.msg)``, as ``pvreplay info`` prints it."""
        return f"{self.kind} ({self.detail})" if self.detail else self.kind


#: Why a shipped type with several layouts has none chosen yet.
_CHOSEN_BY_MESSAGE = "the layout its first message fits"


def _field_key(fields: Fields) -> list[tuple[str, Any]]:
    """Field names compared case-insensitively, as rosbags does when it detects conflicts."""
    return [(name.lower(), desc) for name, desc in fields]


@dataclass
class TypeStore:
    """Per-serialization rosbags type stores built from a log's own definitions.

    Attributes:
        stores: one rosbags ``Typestore`` per encoding (``ros1``, ``cdr``).
        defaults: which default store backs each encoding (e.g. ``{"cdr": "ros2_humble"}``).
        problems: type name -> why the log's definition of it was not used.
        from_log: (encoding, type name) pairs registered from the log's definitions.
    """

    stores: dict[str, Typestore] = field(default_factory=dict)
    defaults: dict[str, str] = field(default_factory=dict)
    problems: dict[str, str] = field(default_factory=dict)
    from_log: set[tuple[str, str]] = field(default_factory=set)
    #: Where definitions the log lacks are looked for (``io.messages.msgpath``).
    search: DefinitionSearch = field(default_factory=DefinitionSearch)
    #: (encoding, type name) -> where its definition came from (``source``).
    sources: dict[tuple[str, str], DefinitionSource] = field(default_factory=dict)
    #: (encoding, type) -> shipped layouts still to choose from by the first message (``choose_layout``).
    _choices: dict[tuple[str, str], list[tuple[MsgFile, dict[str, Any]]]] = field(
        default_factory=dict, repr=False
    )
    #: (encoding, type) -> the type hash (``RIHS01_...``) the log records for it (``TopicInfo.type_hash``).
    hashes: dict[tuple[str, str], str] = field(default_factory=dict)
    #: (encoding, type) -> a topic whose log gives the type an empty definition (used if nothing else).
    _empty: dict[tuple[str, str], TopicInfo] = field(default_factory=dict, repr=False)
    #: (encoding, type) of topics still to look up in a workspace and the shipped definitions (``_settle``).
    _unsettled: set[tuple[str, str]] = field(default_factory=set, repr=False)
    #: Encodings whose default types are not merged into ``stores`` yet (``_with_defaults``).
    _pending: set[str] = field(default_factory=set, repr=False)
    #: (encoding, type) whose nested types are all in the store.
    _closed: set[tuple[str, str]] = field(default_factory=set, repr=False)

    # -- the default store, merged in when needed --------------------------------------------

    def _with_defaults(self, encoding: str) -> Typestore | None:
        """The store of ``encoding`` with every default type the log does not define merged in."""
        store = self.stores.get(encoding)
        if store is not None and encoding in self._pending:
            self._pending.discard(encoding)
            default = default_store(encoding)
            missing = default.fielddefs.keys() - store.fielddefs.keys()
            store.fielddefs.update({name: default.fielddefs[name] for name in missing})
            store.types.update({name: default.types[name] for name in missing})
        return store

    def _settle(self, name: str, encoding: str) -> None:
        """Look a topic's type up in the workspace and the shipped definitions when first needed."""
        key = (encoding, name)
        if key in self._unsettled:
            self._unsettled.discard(key)
            self.sources[key] = _find_elsewhere(self, self.stores[encoding], name, encoding)

    def _entry(self, name: str, encoding: str) -> Any:
        """The store's definition of ``name`` (a normalised name), from the defaults if the log has none."""
        if self._unsettled:
            self._settle(name, encoding)
        store = self.stores.get(encoding)
        if store is None:
            return None
        entry = store.fielddefs.get(name)
        if entry is None and encoding in self._pending:
            store = self._with_defaults(encoding)
            entry = None if store is None else store.fielddefs.get(name)
        return entry

    def _close(self, name: str, encoding: str) -> None:
        """Make sure ``name`` and every type it refers to are in the store (defaults if need be)."""
        if (encoding, name) in self._closed or encoding not in self._pending:
            return
        store = self.stores[encoding]
        seen: set[str] = set()
        todo = [name]
        while todo:
            current = todo.pop()
            if current in seen:
                continue
            seen.add(current)
            entry = store.fielddefs.get(current)
            if entry is None:
                self._with_defaults(encoding)
                return
            todo.extend(_nested_names(list(entry[1])))
        self._closed.add((encoding, name))

    def _standard(self, name: str, encoding: str) -> Fields | None:
        layout = STANDARD_LAYOUTS.get(encoding, {}).get(name)
        if layout is not None:
            return layout
        entry = default_store(encoding).fielddefs.get(name) if encoding in DEFAULT_STORES else None
        return None if entry is None else list(entry[1])

    # -- queries --------------------------------------------------------------------------

    def has_type(self, msgtype: str, encoding: str) -> bool:
        """True when ``msgtype`` can be decoded in ``encoding`` (a layout to choose by message included)."""
        name = normalize_msgtype(msgtype)
        self._settle(name, encoding)
        return (encoding, name) in self._choices or self._entry(name, encoding) is not None

    def source(self, msgtype: str, encoding: str) -> DefinitionSource:
        """Where the definition of ``msgtype`` in ``encoding`` comes from (``missing``: why none does)."""
        name = normalize_msgtype(msgtype)
        self._settle(name, encoding)
        known = self.sources.get((encoding, name))
        if known is not None:
            return known
        if encoding not in DEFAULT_STORES:
            return DefinitionSource("missing", f"pvreplay does not decode the serialization {encoding!r}")
        if (encoding, name) in self.from_log:
            return DefinitionSource("log")
        if self._entry(name, encoding) is not None:
            return DefinitionSource("shipped", f"rosbags {self.defaults.get(encoding, '')} store")
        return DefinitionSource("missing", self._nowhere(name, encoding))

    def _nowhere(self, name: str, encoding: str) -> str:
        """Why ``name`` has no definition (the places looked in), for a ``missing`` source and its error."""
        known = self.sources.get((encoding, name))
        if known is not None and known.kind == "missing" and known.detail:
            return known.detail
        why = self.problems.get(name)
        if why:
            return f"the log stores no definition for it (its definition could not be parsed: {why})"
        paths = ", ".join(str(p) for p in self.search.msg_paths)
        sourced = self.search.ament or self.search.ros_package_path
        return (
            "the log stores no definition for it, "
            + (f"none is under --msg-path {paths}, " if paths else "no --msg-path is given, ")
            + ("none is in the sourced ROS workspace" if sourced else "no ROS workspace is sourced")
            + ", and pvreplay ships none"
        )

    def pending_layout(self, msgtype: str, encoding: str) -> bool:
        """True while several shipped layouts of ``msgtype`` wait for a message to choose between."""
        name = normalize_msgtype(msgtype)
        self._settle(name, encoding)
        return (encoding, name) in self._choices

    def choose_layout(self, raw: RawMessage) -> DefinitionSource:
        """Settle which shipped layout ``raw``'s type has: the only one its bytes fit exactly.

        Layouts of one type differ between a platform's releases (``px4_msgs`` v1.13 to
        v1.16) while the name stays; a log without definitions does not say which it
        used, but a message decodes, field for field and to its last byte, under one.

        Raises:
            MessageDefinitionError: no shipped layout fits, or several do (then ``--msg-path``
                must name the release's definitions).
        """
        key = (raw.encoding, normalize_msgtype(raw.msgtype))
        self._settle(key[1], key[0])
        options = self._choices.get(key)
        if options is None:
            return self.source(raw.msgtype, raw.encoding)
        store = self._with_defaults(raw.encoding)
        assert store is not None
        fits = [(f, types) for f, types in options if _fits(raw, key[1], types, store)]
        releases = ", ".join(f.release or f.origin for f, _ in options)
        if len(fits) != 1:
            found = ", ".join(f.release or f.origin for f, _ in fits)
            why = (
                f"its {len(raw.data)} bytes fit none of the layouts pvreplay ships ({releases})"
                if not fits
                else f"its {len(raw.data)} bytes fit the layouts of {found} alike"
            )
            raise MessageDefinitionError(
                f"topic {raw.topic}: type {raw.msgtype}: the log stores no definition and {why}; "
                "give the platform's own with --msg-path DIR (a folder of <package>/msg/*.msg)"
            )
        chosen, types = fits[0]
        del self._choices[key]
        store.register({name: entry for name, entry in types.items() if name not in store.fielddefs})
        self._closed.discard(key)
        package = key[1].split("/", 1)[0]
        where = f"{package} {chosen.release}, {_CHOSEN_BY_MESSAGE}: {chosen.origin}"
        source = DefinitionSource(chosen.source, where)
        self.sources[key] = source
        return source

    def fields(self, msgtype: str, encoding: str) -> Fields | None:
        """The field list the store will decode ``msgtype`` with, or None when unknown."""
        entry = self._entry(normalize_msgtype(msgtype), encoding)
        return None if entry is None else list(entry[1])

    def matches_default(self, msgtype: str, encoding: str) -> bool:
        """True when the layout of ``msgtype`` (nested types included) equals the default store's.

        Used to decide whether a hand-written fast parser may be trusted for a topic: a log
        that redefines ``sensor_msgs/Image`` must go through the generic path.
        """
        if encoding not in self.stores or encoding not in DEFAULT_STORES:
            return False
        seen: set[str] = set()
        todo = [normalize_msgtype(msgtype)]
        while todo:
            name = todo.pop()
            if name in seen:
                continue
            seen.add(name)
            mine, ref = self.fields(name, encoding), self._standard(name, encoding)
            if mine is None or ref is None or _field_key(mine) != _field_key(ref):
                return False
            todo.extend(_nested_names(mine))
        return True

    def require(self, topic: TopicInfo, *, path: str | None = None) -> None:
        """Raise when ``topic`` cannot be decoded at all (unknown serialization or definition).

        Raises:
            UnsupportedEncodingError: the serialization is neither ``ros1`` nor ``cdr``.
            MessageDefinitionError: neither the log nor the default store defines the type.
        """
        if topic.encoding not in DEFAULT_STORES:
            raise UnsupportedEncodingError(
                f"topic {topic.name} uses the serialization {topic.encoding!r}; "
                f"pvreplay decodes {', '.join(sorted(DEFAULT_STORES))}",
                path=path,
            )
        if not self.has_type(topic.msgtype, topic.encoding):
            raise MessageDefinitionError(
                f"topic {topic.name}: type {topic.msgtype} has no definition: "
                f"{self._nowhere(normalize_msgtype(topic.msgtype), topic.encoding)}",
                path=path,
                hint="give it with --msg-path DIR, a folder of <package>/msg/*.msg",
            )

    # -- decoding -------------------------------------------------------------------------

    def deserialize(self, raw: RawMessage) -> object:
        """Decode ``raw`` into a rosbags message object (numpy arrays for numeric sequences).

        Raises:
            MessageDefinitionError: no definition of the type was found (``source`` says where
                it was looked for), or no shipped layout fits it.
            DecodeError: anything else (unknown serialization, corrupt or short data).
        """
        return self.deserializer(raw)(raw)

    def deserializer(self, raw: RawMessage) -> Callable[[RawMessage], object]:
        """The decoding function of ``raw``'s topic, resolved once: call it on each of its messages.

        Settles a shipped layout by this message when several wait (``choose_layout``) and
        merges the default types it refers to, so the function only deserializes.

        Raises:
            MessageDefinitionError, DecodeError: as ``deserialize``.
        """
        store = self.stores.get(raw.encoding)
        if store is None:
            raise DecodeError(
                f"{raw.topic}: {raw.msgtype}: unsupported serialization {raw.encoding!r} "
                "(expected ros1 or cdr)"
            )
        typename = normalize_msgtype(raw.msgtype)
        self._settle(typename, raw.encoding)
        if (raw.encoding, typename) in self._choices:
            self.choose_layout(raw)
        if self._entry(typename, raw.encoding) is None:
            why = self._nowhere(typename, raw.encoding)
            raise MessageDefinitionError(f"topic {raw.topic}: type {raw.msgtype} has no definition: {why}")
        self._close(typename, raw.encoding)
        decode = store.deserialize_ros1 if raw.encoding == "ros1" else store.deserialize_cdr

        def run(message: RawMessage) -> object:
            try:
                return decode(message.data, typename)
            except (SerdeError, TypesysError, ValueError, TypeError, IndexError, KeyError) as exc:
                why = " ".join(str(exc).split()) or type(exc).__name__
                raise DecodeError(f"{message.topic}: {message.msgtype}: {why}") from exc

        return run


def _nested_names(fields: Fields) -> Iterable[str]:
    """Names of the message types a field list refers to (directly or as array elements)."""
    for _, (nodetype, payload) in fields:
        kind = int(nodetype)
        if kind == 2:  # NAME
            yield payload
        elif kind in (3, 4):  # ARRAY, SEQUENCE
            inner_type, inner = payload[0]
            if int(inner_type) == 2:
                yield inner


def build_typestore(topics: list[TopicInfo], search: DefinitionSearch | None = None) -> TypeStore:
    """Register every type defined by the log, then find each other topic's type once.

    The log's definitions take precedence (they say how the bytes were written); a topic's
    type the log does not define is looked up in ``search`` (``--msg-path``, the default
    store for standard types, a workspace, pvreplay's shipped definitions; see the module
    docstring) and its source recorded. A definition that fails to parse, or that
    conflicts with one registered from another topic, is recorded in ``problems`` and skipped.
    """
    result = TypeStore(search=search or DefinitionSearch())
    for encoding in sorted({t.encoding for t in topics if t.encoding in DEFAULT_STORES}):
        result.defaults[encoding] = DEFAULT_STORES[encoding].value
        store = get_typestore(Stores.EMPTY)
        for topic in topics:
            if topic.encoding != encoding or topic.definition is None or not topic.msgtype:
                continue
            if not topic.definition.strip():
                # An empty text is how some writers say "no definition" (rosbag2's MCAP storage
                # when the recording machine lacked the package): the type is looked up like
                # one the log does not define, and taken as empty only when nothing defines it.
                if not _default_has(encoding, topic.msgtype):
                    result._empty.setdefault((encoding, normalize_msgtype(topic.msgtype)), topic)
                continue
            _register_topic(result, store, topic, encoding)
        result.stores[encoding] = store
        result._pending.add(encoding)  # the defaults join when a type is missing
        for topic in topics:
            if topic.encoding == encoding and topic.type_hash:
                result.hashes.setdefault((encoding, normalize_msgtype(topic.msgtype)), topic.type_hash)
        for typename in sorted({normalize_msgtype(t.msgtype) for t in topics if t.encoding == encoding}):
            if typename and (encoding, typename) not in result.from_log and typename not in result.problems:
                source = _find_first(result, store, typename, encoding)
                if source is None:
                    result._unsettled.add((encoding, typename))
                else:
                    result.sources[(encoding, typename)] = source
    return result


def _find_first(result: TypeStore, store: Typestore, typename: str, encoding: str) -> DefinitionSource | None:
    """A type the log does not define, from ``--msg-path`` or the default store; None: look further later.

    Done as the store is built, before the default types may be merged in, so that a
    ``--msg-path`` definition of a standard type is the one registered.
    """
    found = result.search.from_msg_path(typename)
    if found is not None:
        return _register_file(result, store, found, encoding)
    if _default_has(encoding, typename):
        return DefinitionSource("shipped", f"rosbags {DEFAULT_STORES[encoding].value} store")
    return None


def _find_elsewhere(result: TypeStore, store: Typestore, typename: str, encoding: str) -> DefinitionSource:
    """A type neither the log, ``--msg-path`` nor the default store defines: the workspace, the shipped ones.

    Done when the type is first needed (parsing a few shipped releases' layouts costs
    ~10 ms each, and a run needs the few topics it decodes, not every topic of the log).
    """
    search = result.search
    found = search.from_workspace(typename, encoding)
    if found is not None:
        return _register_file(result, store, found, encoding)
    layouts = _distinct_layouts(result, search.from_shipped(typename), encoding)
    empty = result._empty.get((encoding, typename))
    if not layouts and empty is not None:
        _register_topic(result, store, empty, encoding)
        return DefinitionSource("log", "an empty definition, and nothing else defines the type")
    if not layouts:
        return DefinitionSource("missing", result._nowhere(typename, encoding))
    recorded = result.hashes.get((encoding, typename))
    if recorded is not None and len(layouts) > 1:
        named = [(f, types) for f, types in layouts if _rihs01(typename, types, store) == recorded]
        if len(named) == 1:  # the log's type hash names the release's layout
            found = dataclasses.replace(named[0][0], release=f"{named[0][0].release}, by the log's type hash")
            return _register_file(result, store, found, encoding)
    if len(layouts) == 1:
        return _register_file(result, store, layouts[0][0], encoding)
    result._choices[(encoding, typename)] = layouts
    releases = ", ".join(f.release or f.origin for f, _ in layouts)
    return DefinitionSource("shipped", f"{typename.split('/', 1)[0]} {releases}: {_CHOSEN_BY_MESSAGE}")


def _file_types(result: TypeStore, found: MsgFile, encoding: str, seen: set[str]) -> dict[str, Any]:
    """The types of one ``.msg`` file and of every type it refers to that nothing else defines.

    Raises:
        MessageDefinitionError: a type it refers to is defined nowhere.
    """
    types = dict(_parse_cached(found.text, "msg", found.msgtype))
    seen.add(found.msgtype)
    store = result.stores.get(encoding)
    for nested in sorted({n for entry in types.values() for n in _nested_names(list(entry[1]))}):
        if nested in seen or nested in types or (store is not None and nested in store.fielddefs):
            continue
        inner = result.search.from_msg_path(nested)
        if inner is None and _default_has(encoding, nested):
            continue
        inner = inner or result.search.from_workspace(nested, encoding)
        if inner is None:
            shipped = result.search.from_shipped(nested)
            inner = shipped[0] if len(shipped) == 1 else None
        if inner is None:
            raise MessageDefinitionError(f"{found.origin} refers to {nested}, which is defined nowhere")
        types.update({k: v for k, v in _file_types(result, inner, encoding, seen).items() if k not in types})
    return types


def _register_file(result: TypeStore, store: Typestore, found: MsgFile, encoding: str) -> DefinitionSource:
    """Register a definition found outside the log; its source, or ``missing`` with the parse error."""
    try:
        types = _file_types(result, found, encoding, set())
        store.register({name: entry for name, entry in types.items() if name not in store.fielddefs})
    except MessageDefinitionError as exc:
        return DefinitionSource("missing", exc.message)
    except (TypesysError, ValueError, KeyError, IndexError, SyntaxError) as exc:
        why = " ".join(str(exc).split())[:160] or type(exc).__name__
        return DefinitionSource("missing", f"{found.origin} could not be parsed: {why}")
    package = found.msgtype.split("/", 1)[0]
    where = f"{package} {found.release}: {found.origin}" if found.release else found.origin
    return DefinitionSource(found.source, where)


def _distinct_layouts(
    result: TypeStore, candidates: Iterable[MsgFile], encoding: str
) -> list[tuple[MsgFile, dict[str, Any]]]:
    """One candidate per layout, its ``release`` naming every release that has it (``v1.16/v1.15``).

    Releases that changed only comments or constants share a layout, and a message cannot
    tell them apart: the source names them all rather than one of them.
    """
    out: list[tuple[MsgFile, dict[str, Any]]] = []
    keys: list[Any] = []
    for candidate in candidates:
        try:
            types = _file_types(result, candidate, encoding, set())
        except (MessageDefinitionError, TypesysError, ValueError, KeyError, IndexError):
            continue
        key = {name: _field_key(list(entry[1])) for name, entry in types.items()}
        if key in keys:
            first, first_types = out[keys.index(key)]
            if first.release and candidate.release:
                release = f"{first.release}/{candidate.release}"
                out[keys.index(key)] = (dataclasses.replace(first, release=release), first_types)
            continue
        keys.append(key)
        out.append((candidate, types))
    return out


def _scratch(types: dict[str, Any], store: Typestore, encoding: str) -> Typestore:
    """A store of ``types`` and the types they refer to, from ``store`` or else ``encoding``'s default."""
    scratch = get_typestore(Stores.EMPTY)
    wanted = dict(types)
    todo = [n for entry in types.values() for n in _nested_names(list(entry[1])) if n not in wanted]
    while todo:
        name = todo.pop()
        entry = store.fielddefs.get(name)
        if entry is None and encoding in DEFAULT_STORES:
            entry = default_store(encoding).fielddefs.get(name)
        if name in wanted or entry is None:
            continue
        wanted[name] = entry
        todo.extend(_nested_names(list(entry[1])))
    scratch.register(wanted)
    return scratch


def _rihs01(typename: str, types: dict[str, Any], store: Typestore) -> str | None:
    """ROS 2's type hash of ``typename`` as ``types`` define it (None when it cannot be computed)."""
    try:
        return str(_scratch(types, store, "cdr").hash_rihs01(typename))
    except (TypesysError, ValueError, KeyError, TypeError, IndexError):
        return None


def _fits(raw: RawMessage, typename: str, types: dict[str, Any], store: Typestore) -> bool:
    """True when ``raw`` decodes under ``types`` to its last byte (CDR's 3 bytes of padding allowed)."""
    try:
        scratch = _scratch(types, store, raw.encoding)
        if raw.encoding == "ros1":
            scratch.deserialize_ros1(raw.data, typename)
        else:
            scratch.deserialize_cdr(raw.data, typename)
    except (SerdeError, TypesysError, ValueError, TypeError, IndexError, KeyError, struct.error):
        return False
    return True


def _default_has(encoding: str, msgtype: str) -> bool:
    return normalize_msgtype(msgtype) in default_store(encoding).fielddefs


def _register_topic(result: TypeStore, store: Typestore, topic: TopicInfo, encoding: str) -> None:
    """Parse and register one topic's definition, recording (not raising) any problem."""
    typename = normalize_msgtype(topic.msgtype)
    try:
        types = parse_definition(topic)
    except (TypesysError, ValueError, KeyError, IndexError) as exc:
        why = " ".join(str(exc).split())[:160] or type(exc).__name__
        result.problems.setdefault(typename, f"topic {topic.name}: {why}")
        log.debug("definition of %s on %s not parsed: %s", typename, topic.name, why)
        return
    fresh: dict[str, Any] = {}
    for name, entry in types.items():
        have = store.fielddefs.get(name)
        if have is None:
            fresh[name] = entry
        elif _field_key(list(have[1])) != _field_key(list(entry[1])):
            result.problems.setdefault(
                name, f"topic {topic.name} defines it differently from another topic; the first is used"
            )
    if not fresh:
        return
    try:
        store.register(fresh)
    except (TypesysError, ValueError, KeyError, SyntaxError) as exc:
        why = " ".join(str(exc).split())[:160] or type(exc).__name__
        result.problems.setdefault(typename, f"topic {topic.name}: {why}")
        return
    result.from_log.update((encoding, name) for name in fresh)
