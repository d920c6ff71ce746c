"""Message definitions the log lacks: --msg-path, a sourced workspace, pvreplay's shipped ones, or missing.

The logs are built here: a Humble-style rosbag2 sqlite3 bag (metadata version 5, no
``message_definitions`` table) carrying ``px4_msgs/msg/VehicleOdometry`` messages
serialised by rosbags from the PX4 release's own ``.msg`` (the shipped files, copied from
PX4/px4_msgs at the tags SOURCES.md names), so the bytes are what that release writes.
"""

from __future__ import annotations

import os
import re
import sqlite3
import tomllib
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from pvreplay.commands.info import inspect_log
from pvreplay.errors import InputError, MessageDefinitionError
from pvreplay.io.formats.ros2bag import Ros2BagReader
from pvreplay.io.messages import msgpath
from pvreplay.io.messages.decoder import MessageDecoder
from pvreplay.io.messages.msgpath import DefinitionSearch, shipped_definitions, shipped_releases
from pvreplay.records import RawMessage, TopicInfo
from tests.conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]
DEFS = ROOT / "pvreplay/io/messages/definitions"
ODOM = "px4_msgs/msg/VehicleOdometry"
STATUS = "px4_msgs/msg/VehicleStatus"


@pytest.fixture(autouse=True)
def _no_workspace(monkeypatch: pytest.MonkeyPatch) -> None:
    """The tests say which workspace and --msg-path exist; the machine's environment does not."""
    for name in ("AMENT_PREFIX_PATH", "ROS_PACKAGE_PATH", msgpath.MSG_PATH_ENV):
        monkeypatch.delenv(name, raising=False)


# -- the shipped files ------------------------------------------------------------------------


def _shipped_files() -> list[Path]:
    return sorted(DEFS.rglob("*.msg"))


def test_every_shipped_definition_parses_and_is_found_as_package_data() -> None:
    files = _shipped_files()
    assert len(files) > 40
    root = msgpath.shipped_root()
    for path in files:
        package, name = path.parent.parent.name, path.stem
        get_types_from_msg(path.read_text(), f"{package}/msg/{name}")  # raises on a bad file
        rel = path.relative_to(DEFS).parts
        assert (root.joinpath(*rel)).read_text() == path.read_text()  # importlib.resources finds it


def test_pyproject_ships_every_definition_and_sources_names_every_folder() -> None:
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    globs = data["pvreplay.io.messages.definitions"]
    assert "SOURCES.md" in globs
    for path in _shipped_files():
        rel = path.relative_to(DEFS)
        assert any(rel.match(g) and len(rel.parts) == len(Path(g).parts) for g in globs), rel
    sources = (DEFS / "SOURCES.md").read_text()
    folders = {str(p.parent.relative_to(DEFS)) for p in _shipped_files()}
    for folder in folders:
        assert f"`{folder}/`" in sources, folder
    assert len(re.findall(r"`[0-9a-f]{40}`", sources)) == 8  # one commit per folder row


def test_px4_releases_are_shipped_newest_first() -> None:
    assert shipped_releases(ODOM) == ("v1.16", "v1.15", "v1.14", "v1.13")
    assert shipped_releases("mavros_msgs/msg/PositionTarget") == ()
    assert [f.source for f in shipped_definitions("psdk_interfaces/PositionFused")] == ["shipped"]
    assert shipped_definitions("acme_msgs/msg/Nothing") == ()
    assert msgpath.shipped_definition(ODOM, "v1.13").text.count("q_offset") == 1


# -- a Humble-style bag without definitions -----------------------------------------------------


def _px4_text(release: str, name: str) -> str:
    folder = DEFS if release == "v1.16" else DEFS / f"releases/px4-{release}"
    return (folder / f"px4_msgs/msg/{name}.msg").read_text()


def _px4_store(release: str, name: str = "VehicleOdometry") -> tuple[object, str]:
    """A rosbags store holding one px4_msgs type as ``release`` defines it."""
    text = _px4_text(release, name)
    store = get_typestore(Stores.EMPTY)
    typename = f"px4_msgs/msg/{name}"
    store.register(get_types_from_msg(text, typename))
    return store, typename


def _odometry_cdr(release: str, x: float) -> bytes:
    """A VehicleOdometry of ``release`` at north position ``x`` (the other fields distinct too)."""
    store, typename = _px4_store(release)
    fields = store.fielddefs[typename][1]
    values: dict[str, object] = {}
    for i, (name, (kind, payload)) in enumerate(fields):
        if int(kind) == 1:
            values[name] = i if payload[0].startswith(("uint", "int")) else float(i)
        else:
            (_, (base, _)), n = payload
            values[name] = np.arange(n, dtype={"float32": np.float32}.get(base, np.uint8)) + i
    values["x" if "x" in values else "position"] = (
        x if "x" in values else np.array([x, 2.0, 3.0], dtype=np.float32)
    )
    msg = store.types[typename](**values)
    return bytes(store.serialize_cdr(msg, typename))


def _humble_bag(
    path: Path, topics: list[tuple[str, str, list[bytes]]], hashes: dict[str, str] | None = None
) -> Path:
    """A rosbag2 bag as Humble writes it: sqlite3, metadata version 5, no message definitions.

    ``hashes`` (topic -> ``RIHS01_...``): metadata version 8's ``type_description_hash``, as
    a bag of a later distribution records it, still without definitions in the storage.
    """
    path.mkdir()
    con = sqlite3.connect(path / "flight_0.db3")
    con.execute(
        "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, "
        "serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL)"
    )
    con.execute(
        "CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, "
        "timestamp INTEGER NOT NULL, data BLOB NOT NULL)"
    )
    row = 0
    for tid, (name, msgtype, payloads) in enumerate(topics, 1):
        con.execute("INSERT INTO topics VALUES (?, ?, ?, 'cdr', '')", (tid, name, msgtype))
        for k, data in enumerate(payloads):
            row += 1
            con.execute("INSERT INTO messages VALUES (?, ?, ?, ?)", (row, tid, 1_000 + 10 * k, data))
    con.commit()
    con.close()
    meta = {
        "rosbag2_bagfile_information": {
            "version": 8 if hashes else 5,
            "storage_identifier": "sqlite3",
            "relative_file_paths": ["flight_0.db3"],
            "message_count": row,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": n,
                        "type": t,
                        "serialization_format": "cdr",
                        "type_description_hash": (hashes or {}).get(n, ""),
                    },
                    "message_count": len(p),
                }
                for n, t, p in topics
            ],
        }
    }
    (path / "metadata.yaml").write_text(yaml.safe_dump(meta))
    return path


def _decoded_x(decoder: MessageDecoder, raw: RawMessage) -> float:
    msg = decoder.deserialize(raw)
    return float(msg.x) if hasattr(msg, "x") else float(msg.position[0])


@pytest.mark.parametrize("release", ["v1.13", "v1.15", "v1.16"])
def test_humble_bag_px4_odometry_decodes_with_the_shipped_layout_it_fits(
    tmp_path: Path, release: str
) -> None:
    bag = _humble_bag(tmp_path / "px4", [("/fmu/out/vehicle_odometry", ODOM, [_odometry_cdr(release, 7.5)])])
    with Ros2BagReader(bag) as reader:
        topics = reader.topics()
        assert topics[0].definition is None  # Humble stores none
        decoder = MessageDecoder(topics, path=bag, search=DefinitionSearch())
        before = decoder.definition_source(topics[0])
        assert before.kind == "shipped" and "first message" in before.detail
        decoder.types.require(topics[0])
        raw = next(iter(reader.messages()))
        assert _decoded_x(decoder, raw) == 7.5
    after = decoder.definition_source(topics[0])
    assert after.kind == "shipped"
    expected = "v1.13" if release == "v1.13" else "v1.16/v1.15/v1.14"  # one layout since 1.14
    assert f"px4_msgs {expected}," in after.detail, after.detail
    assert after.detail.endswith("VehicleOdometry.msg")


def test_shipped_layouts_are_parsed_only_for_the_topics_that_are_used(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    asked: list[str] = []
    real = msgpath.shipped_definitions
    monkeypatch.setattr(msgpath, "shipped_definitions", lambda t: asked.append(t) or real(t))
    used, unused = TopicInfo("/o", ODOM, "cdr", 1), TopicInfo("/s", STATUS, "cdr", 1)
    decoder = MessageDecoder([used, unused], search=DefinitionSearch())
    assert asked == []
    decoder.require(used)
    assert asked == [ODOM] and decoder.fields(used) is None  # the layout waits for a message
    decoder.deserialize(RawMessage("/o", ODOM, "cdr", 0, _odometry_cdr("v1.16", 1.0)))
    assert [name for name, _ in decoder.fields(used) or []][:3] == [
        "timestamp",
        "timestamp_sample",
        "pose_frame",
    ]
    assert asked == [ODOM]


def test_two_releases_a_message_fits_alike_are_refused_not_guessed(tmp_path: Path) -> None:
    """VehicleStatus v1.15 is 2 bytes longer than v1.16: the end padding CDR allows lets it fit both."""
    store, typename = _px4_store("v1.15", "VehicleStatus")
    msg = store.types[typename](
        **{n: 0 if int(k) == 1 else None for n, (k, _) in store.fielddefs[typename][1]}
    )
    data = bytes(store.serialize_cdr(msg, typename))
    decoder = MessageDecoder(
        [TopicInfo("/fmu/out/vehicle_status", STATUS, "cdr", 1)], search=DefinitionSearch()
    )
    raw = RawMessage("/fmu/out/vehicle_status", STATUS, "cdr", 0, data)
    with pytest.raises(MessageDefinitionError, match=r"fit the layouts of v1\.16, v1\.15 alike.*--msg-path"):
        decoder.deserialize(raw)
    # a caller that knows the release (PX4 1.16's _v1 topics) names it
    known = MessageDecoder(
        [TopicInfo("/fmu/out/vehicle_status", STATUS, "cdr", 1)],
        search=DefinitionSearch(releases={"px4_msgs": "v1.15"}),
    )
    assert known.deserialize(raw).nav_state == 0
    assert "v1.15" in known.definition_source(TopicInfo("/s", STATUS, "cdr", 1)).detail


def test_the_log_type_hash_names_the_release_a_message_cannot(tmp_path: Path) -> None:
    """The v1.15 VehicleStatus fits the v1.16 layout too; the metadata's RIHS01 hash tells them apart."""
    store, typename = _px4_store("v1.15", "VehicleStatus")
    fields = store.fielddefs[typename][1]
    msg = store.types[typename](**{n: 0 if int(k) == 1 else None for n, (k, _) in fields})
    data = bytes(store.serialize_cdr(msg, typename))
    full = get_typestore(Stores.ROS2_HUMBLE)
    full.register(get_types_from_msg(_px4_text("v1.15", "VehicleStatus"), typename))
    recorded = full.hash_rihs01(typename)
    topic = "/fmu/out/vehicle_status"
    bag = _humble_bag(tmp_path / "px4", [(topic, STATUS, [data])], hashes={topic: recorded})
    with Ros2BagReader(bag) as reader:
        topics = reader.topics()
        assert topics[0].type_hash == recorded and topics[0].definition is None
        decoder = MessageDecoder(topics, search=DefinitionSearch())
        source = decoder.definition_source(topics[0])
        assert source.kind == "shipped" and "px4_msgs v1.15, by the log's type hash" in source.detail
        assert not decoder.types.pending_layout(STATUS, "cdr")
        assert decoder.deserialize(next(iter(reader.messages()))).nav_state == 0
    other = _humble_bag(tmp_path / "px4b", [(topic, STATUS, [data])], hashes={topic: "RIHS01_" + "0" * 64})
    with Ros2BagReader(other) as reader:  # a hash no shipped layout has: the message decides, or refuses
        decoder = MessageDecoder(reader.topics(), search=DefinitionSearch())
        with pytest.raises(MessageDefinitionError, match="alike"):
            decoder.deserialize(next(iter(reader.messages())))


def test_msg_path_overrides_the_shipped_definition(tmp_path: Path) -> None:
    mine = tmp_path / "defs/px4_msgs/msg"
    mine.mkdir(parents=True)
    (mine / "VehicleOdometry.msg").write_text(
        (DEFS / "releases/px4-v1.13/px4_msgs/msg/VehicleOdometry.msg").read_text()
    )
    bag = _humble_bag(tmp_path / "px4", [("/fmu/out/vehicle_odometry", ODOM, [_odometry_cdr("v1.13", -2.0)])])
    with Ros2BagReader(bag) as reader:
        topics = reader.topics()
        decoder = MessageDecoder(topics, search=DefinitionSearch(msg_paths=(tmp_path / "defs",)))
        source = decoder.definition_source(topics[0])
        assert (source.kind, source.detail) == ("--msg-path", str(mine / "VehicleOdometry.msg"))
        assert _decoded_x(decoder, next(iter(reader.messages()))) == -2.0
    # a --msg-path that lacks the type leaves the shipped ones to answer
    other = tmp_path / "other/acme_msgs/msg"
    other.mkdir(parents=True)
    (other / "Blob.msg").write_text("uint8 a\n")
    search = DefinitionSearch(msg_paths=(tmp_path / "other",))
    assert (
        MessageDecoder([TopicInfo("/o", ODOM, "cdr", 1)], search=search)
        .definition_source(TopicInfo("/o", ODOM, "cdr", 1))
        .kind
        == "shipped"
    )


def test_msg_path_resolves_the_types_a_definition_refers_to(tmp_path: Path) -> None:
    pkg = tmp_path / "acme_msgs/msg"
    pkg.mkdir(parents=True)
    (pkg / "Pose2.msg").write_text("std_msgs/Header header\nPoint2 where\n")
    (pkg / "Point2.msg").write_text("float64 x\nfloat64 y\n")
    topic = TopicInfo("/p", "acme_msgs/msg/Pose2", "cdr", 1)
    decoder = MessageDecoder([topic], search=DefinitionSearch(msg_paths=(tmp_path,)))
    assert decoder.definition_source(topic).kind == "--msg-path"
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg((pkg / "Point2.msg").read_text(), "acme_msgs/msg/Point2"))
    store.register(get_types_from_msg((pkg / "Pose2.msg").read_text(), "acme_msgs/msg/Pose2"))
    t = store.types
    msg = t["acme_msgs/msg/Pose2"](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=4, nanosec=5), frame_id="m"
        ),
        where=t["acme_msgs/msg/Point2"](x=1.5, y=-0.5),
    )
    raw = RawMessage("/p", topic.msgtype, "cdr", 9, bytes(store.serialize_cdr(msg, topic.msgtype)))
    out = decoder.deserialize(raw)
    assert (out.where.x, out.where.y) == (1.5, -0.5) and decoder.stamp_ns(raw) == 4_000_000_005
    # a nested type defined nowhere makes the topic missing, with that reason
    (pkg / "Broken.msg").write_text("Nowhere n\n")
    broken = TopicInfo("/b", "acme_msgs/msg/Broken", "cdr", 1)
    source = MessageDecoder([broken], search=DefinitionSearch(msg_paths=(tmp_path,))).definition_source(
        broken
    )
    assert source.kind == "missing" and "acme_msgs/msg/Nowhere" in source.detail


def test_a_sourced_workspace_is_used_after_msg_path_and_before_shipped(tmp_path: Path) -> None:
    ament = tmp_path / "install/px4_msgs"
    (ament / "share/px4_msgs/msg").mkdir(parents=True)
    ws_file = ament / "share/px4_msgs/msg/VehicleOdometry.msg"
    ws_file.write_text((DEFS / "px4_msgs/msg/VehicleOdometry.msg").read_text())
    ros1 = tmp_path / "catkin/src"
    (ros1 / "dji_sdk/msg").mkdir(parents=True)
    (ros1 / "dji_sdk/msg/VOPosition.msg").write_text((DEFS / "dji_sdk/msg/VOPosition.msg").read_text())
    env = {"AMENT_PREFIX_PATH": f"{tmp_path / 'nothing'}:{ament}", "ROS_PACKAGE_PATH": str(ros1)}
    search = DefinitionSearch.from_environment(environ=env)
    cdr = TopicInfo("/fmu/out/vehicle_odometry", ODOM, "cdr", 1)
    vo = TopicInfo("/dji_sdk/vo_position", "dji_sdk/VOPosition", "ros1", 1)
    decoder = MessageDecoder([cdr, vo], search=search)
    assert decoder.definition_source(cdr).text() == f"workspace ({ws_file})"
    assert decoder.definition_source(vo).kind == "workspace"
    # the ROS 2 workspace does not answer for a ROS 1 log, nor ROS_PACKAGE_PATH for ROS 2
    ros1_odom = TopicInfo("/o", ODOM, "ros1", 1)
    assert MessageDecoder([ros1_odom], search=search).definition_source(ros1_odom).kind == "shipped"
    # --msg-path (here through PVREPLAY_MSG_PATH) still wins
    mine = tmp_path / "mine/px4_msgs/msg"
    mine.mkdir(parents=True)
    (mine / "VehicleOdometry.msg").write_text(ws_file.read_text())
    env[msgpath.MSG_PATH_ENV] = str(tmp_path / "mine")
    assert (
        MessageDecoder([cdr], search=DefinitionSearch.from_environment(environ=env))
        .definition_source(cdr)
        .kind
        == "--msg-path"
    )


def test_a_type_nothing_defines_is_named_missing_and_refused(tmp_path: Path) -> None:
    topic = TopicInfo("/acme/state", "acme_msgs/msg/State", "cdr", 1)
    decoder = MessageDecoder([topic], path="flight", search=DefinitionSearch())
    source = decoder.definition_source(topic)
    assert source.kind == "missing"
    assert "no --msg-path is given" in source.detail and "pvreplay ships none" in source.detail
    with pytest.raises(
        MessageDefinitionError, match=r"acme_msgs/msg/State has no definition.*--msg-path DIR"
    ):
        decoder.types.require(topic, path="flight")
    with pytest.raises(MessageDefinitionError, match="has no definition"):
        decoder.deserialize(RawMessage("/acme/state", topic.msgtype, "cdr", 0, b"\x00\x01\x00\x00"))


def test_the_log_definition_wins_and_is_named_log() -> None:
    text = (DEFS / "releases/px4-v1.13/px4_msgs/msg/VehicleOdometry.msg").read_text()
    topic = TopicInfo("/o", ODOM, "cdr", 1, text, "msg")
    decoder = MessageDecoder([topic], search=DefinitionSearch())
    assert decoder.definition_source(topic).kind == "log"
    raw = RawMessage("/o", ODOM, "cdr", 0, _odometry_cdr("v1.13", 4.0))
    assert _decoded_x(decoder, raw) == 4.0


# -- info and the CLI -----------------------------------------------------------------------------


def test_info_names_each_topics_definition(tmp_path: Path) -> None:
    bag = _humble_bag(
        tmp_path / "px4",
        [
            ("/fmu/out/vehicle_odometry", ODOM, [_odometry_cdr("v1.15", 1.0)]),
            ("/acme/state", "acme_msgs/msg/State", [b"\x00\x01\x00\x00"]),
            ("/chatter", "std_msgs/msg/String", [b"\x00\x01\x00\x00\x01\x00\x00\x00\x00"]),
        ],
    )
    info = inspect_log(bag)
    rows = {t.name: t for t in info.topics}
    assert rows["/fmu/out/vehicle_odometry"].definition == "shipped"
    assert "v1.16/v1.15/v1.14" in rows["/fmu/out/vehicle_odometry"].definition_detail
    assert rows["/acme/state"].definition == "missing"
    assert rows["/chatter"].definition == "shipped" and "rosbags" in rows["/chatter"].definition_detail

    result = run_cli("info", str(bag), "--json")
    assert result.code == 0, result.err
    topics = {t["name"]: t for t in result.json()["topics"]}
    assert topics["/acme/state"]["definition"] == "missing"

    mine = tmp_path / "mine/acme_msgs/msg"
    mine.mkdir(parents=True)
    (mine / "State.msg").write_text("uint8 mode\n")
    result = run_cli("info", str(bag), "--json", "--msg-path", str(tmp_path / "mine"))
    assert result.code == 0, result.err
    topics = {t["name"]: t for t in result.json()["topics"]}
    assert topics["/acme/state"]["definition"] == "--msg-path"
    assert msgpath.MSG_PATH_ENV not in os.environ  # restored after the command

    table = run_cli("info", str(bag))
    assert table.code == 0 and "missing:" in table.out and "definition" in table.out


def test_msg_path_that_is_not_a_definitions_folder_is_one_error_line(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="is not a folder"):
        msgpath.check_msg_paths([tmp_path / "absent"])
    (tmp_path / "pkg/msg").mkdir(parents=True)
    (tmp_path / "pkg/msg/A.msg").write_text("uint8 a\n")
    with pytest.raises(InputError, match=r"is a package itself: pass its parent"):
        msgpath.check_msg_paths([tmp_path / "pkg"])
    assert msgpath.check_msg_paths([tmp_path]) == (tmp_path,)
    for command in (["info", str(tmp_path)], ["run", str(tmp_path), "--out", str(tmp_path / "o")]):
        result = run_cli(*command, "--msg-path", str(tmp_path / "absent"))
        assert result.code == 2, result.err
        assert result.err.count("error:") == 1 and "is not a folder" in result.err
        assert "Traceback" not in result.err


def _mcap(path: Path, schemas: list[tuple[str, str, bytes, bytes]]) -> Path:
    """An MCAP (ros2 profile) with one channel per ``(topic, type, schema text, message)``."""
    from mcap.writer import Writer

    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        for k, (topic, msgtype, text, data) in enumerate(schemas):
            channel = w.register_channel(topic, "cdr", w.register_schema(msgtype, "ros2msg", text))
            w.add_message(channel, log_time=1_000 + k, data=data, publish_time=1_000 + k, sequence=k)
        w.finish()
    return path


def test_mcap_schemas_are_the_log_source_and_an_empty_one_is_looked_up(tmp_path: Path) -> None:
    """rosbag2's MCAP storage writes an empty schema when the recorder lacked the package."""
    v113 = (DEFS / "releases/px4-v1.13/px4_msgs/msg/VehicleOdometry.msg").read_bytes()
    log = _mcap(
        tmp_path / "px4.mcap",
        [
            ("/with_schema", ODOM, v113, _odometry_cdr("v1.13", 3.0)),
            ("/empty_schema", "px4_msgs/msg/VehicleLocalPosition", b"", b"\x00\x01\x00\x00"),
            ("/empty_unknown", "acme_msgs/msg/Nothing", b"", b"\x00\x01\x00\x00"),
        ],
    )
    rows = {t.name: t for t in inspect_log(log).topics}
    assert rows["/with_schema"].definition == "log"
    empty = rows["/empty_schema"]
    # its 4 bytes fit no shipped layout of VehicleLocalPosition: named, not decoded by guess
    assert (
        empty.definition == "missing" and "fit none of the layouts pvreplay ships" in empty.definition_detail
    )
    assert rows["/empty_unknown"].definition == "missing"  # the reader gives an empty schema as none


def test_an_empty_definition_text_is_looked_up_elsewhere_and_kept_only_as_a_last_resort() -> None:
    shipped = TopicInfo("/o", ODOM, "cdr", 1, "", "msg")
    unknown = TopicInfo("/n", "acme_msgs/msg/Nothing", "ros1", 1, "", "msg")
    decoder = MessageDecoder([shipped, unknown], search=DefinitionSearch())
    assert decoder.definition_source(shipped).kind == "shipped"
    assert decoder.definition_source(unknown).text() == (
        "log (an empty definition, and nothing else defines the type)"
    )
    assert [name for name, _ in decoder.fields(unknown) or [("?", 0)]] == [
        "structure_needs_at_least_one_member"
    ]


def test_the_type_store_is_asked_once_per_topic_not_per_message(monkeypatch: pytest.MonkeyPatch) -> None:
    from pvreplay.io.messages.typestore import TypeStore

    asked: list[str] = []
    for name in ("fields", "matches_default", "deserializer", "deserialize", "has_type", "pending_layout"):
        real = getattr(TypeStore, name)
        monkeypatch.setattr(
            TypeStore, name, lambda self, *a, _r=real, _n=name, **k: asked.append(_n) or _r(self, *a, **k)
        )
    store = get_typestore(Stores.ROS2_HUMBLE)
    t, twist = store.types, "geometry_msgs/msg/TwistStamped"

    def raw(topic: str, k: int) -> RawMessage:
        msg = t[twist](
            header=t["std_msgs/msg/Header"](
                stamp=t["builtin_interfaces/msg/Time"](sec=k, nanosec=0), frame_id=""
            ),
            twist=t["geometry_msgs/msg/Twist"](
                linear=t["geometry_msgs/msg/Vector3"](x=float(k), y=0.0, z=0.0),
                angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
            ),
        )
        return RawMessage(topic, twist, "cdr", k, bytes(store.serialize_cdr(msg, twist)))

    decoder = MessageDecoder([TopicInfo("/fast", twist, "cdr", 40), TopicInfo("/generic", twist, "cdr", 40)])
    decoder._fast[("/generic", twist, "cdr")] = False  # the rosbags path, as for a custom layout
    after_first = 0
    for k in range(1, 41):
        for topic in ("/fast", "/generic"):
            message = raw(topic, k)
            assert decoder.twist(message).vx == float(k) and decoder.stamp_ns(message) == k * 10**9
        after_first = after_first or len(asked)
    assert asked.count("deserializer") == 1 and "deserialize" not in asked  # the generic topic's, once
    assert len(asked) == after_first, asked[after_first:]  # nothing asked after each topic's first message


def test_the_type_hash_pvreplay_computes_is_the_one_rosbag2_records() -> None:
    """rosbags' RIHS01 against the hashes real bags' metadata.yaml carry (the conformance corpus)."""
    from tests.conftest import require_conformance

    corpus = require_conformance()
    compared = 0
    store = get_typestore(Stores.ROS2_HUMBLE)
    for meta in sorted(corpus.glob("ros2/**/metadata.yaml")):
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        for entry in info.get("topics_with_message_count") or []:
            topic = entry.get("topic_metadata") or {}
            recorded, msgtype = topic.get("type_description_hash") or "", topic.get("type", "")
            if recorded.startswith("RIHS01_") and msgtype in store.fielddefs:
                assert store.hash_rihs01(msgtype) == recorded, (meta, msgtype)
                compared += 1
    assert compared > 0
