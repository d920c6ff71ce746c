"""The annotated MCAP (``--mcap-out``), read back with the readers Foxglove users' tools use.

Every message is decoded twice from the file's own schemas: by ``mcap_ros2`` (what
Foxglove's and PlotJuggler's ROS 2 MCAP loaders do) and by a rosbags type store built only
from the schema text, which must serialize it back to the very same bytes (so the bytes
follow the schema exactly, padding included). Values are checked against ``frames.csv``,
the input log (read with ``mcap_ros2``), the configured intrinsics and extrinsics.
"""

from __future__ import annotations

import csv
import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import yaml

from pvreplay.commands.run import run_log
from pvreplay.io.write.annotate import FULL_TOPICS, TOPICS
from pvreplay.io.write.logs import open_writer
from pvreplay.records import FRAME_COLUMNS
from pvreplay.settings.pipeline import load_config
from tests.test_replay import INTR, draw_scene
from tests.test_runner import BROKEN_DATA, FRAME_NS, T0, write_log

DOCS = Path(__file__).resolve().parents[1] / "docs"
QOS_KEYS = {
    "history",
    "depth",
    "reliability",
    "durability",
    "deadline",
    "lifespan",
    "liveliness",
    "liveliness_lease_duration",
    "avoid_ros_namespace_conventions",
}


def _read_mcap(path: Path) -> SimpleNamespace:
    """Every message, decoded by mcap_ros2, plus the summary; asserts the ros2 profile."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        msgs = [
            SimpleNamespace(topic=c.topic, schema=s, log_time=m.log_time, data=bytes(m.data), msg=d)
            for s, c, m, d in reader.iter_decoded_messages()
        ]
    assert summary is not None
    by_topic: dict[str, list[Any]] = {}
    for m in msgs:
        by_topic.setdefault(m.topic, []).append(m)
    return SimpleNamespace(summary=summary, messages=msgs, topic=by_topic)


def _rows(csv_path: Path) -> list[dict[str, str]]:
    with csv_path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _num(text: str) -> float:
    return float(text) if text != "" else math.nan


def _write_jpeg_log(path: Path, n: int) -> Path:
    """Compressed (jpeg) color as image_transport writes it, aligned depth, no odometry."""
    with open_writer(path, "mcap") as w:
        for i in range(n):
            t = T0 + i * FRAME_NS
            bgr, dep = draw_scene(10.0 - 2 * i, 0.03, seed=i)
            w.add_camera_info(
                "/camera/color/camera_info",
                t,
                width=640,
                height=480,
                fx=INTR.fx,
                fy=INTR.fy,
                cx=INTR.cx,
                cy=INTR.cy,
            )
            w.add_color("/camera/color/image_raw/compressed", t, bgr, compressed="jpeg")
            w.add_depth("/camera/aligned_depth_to_color/image_raw", t, dep)
    return path


@pytest.fixture(scope="module")
def full(tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    """A replay of the runner's 12-frame log (one undecodable frame, one NaN odometry) with inputs."""
    root = tmp_path_factory.mktemp("annotate")
    log = write_log(root / "flight.mcap")
    cfg = load_config()
    result = run_log(log, root / "out", cfg, mcap_out=root / "a.mcap", mcap_options={"full": True})
    return SimpleNamespace(
        log=log, cfg=cfg, out=_read_mcap(root / "a.mcap"), inp=_read_mcap(log), rows=_rows(result.frames_csv)
    )


@pytest.fixture(scope="module")
def jpeg(tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    root = tmp_path_factory.mktemp("annotate_jpeg")
    log = _write_jpeg_log(root / "jpeg.mcap", 3)
    result = run_log(
        log, root / "out", load_config(), mcap_out=root / "a.mcap", mcap_options={"ros2_distro": "jazzy"}
    )
    return SimpleNamespace(
        out=_read_mcap(root / "a.mcap"), inp=_read_mcap(log), rows=_rows(result.frames_csv)
    )


# -- the container: schemas, QoS, decoding ------------------------------------------------------


@pytest.mark.parametrize("name", ["full", "jpeg"])
def test_every_message_follows_its_schema(name: str, request: pytest.FixtureRequest) -> None:
    """Re-serialized by a type store built from the file's schema text alone: the same bytes."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    out = request.getfixturevalue(name).out
    stores: dict[int, Any] = {}
    for schema in out.summary.schemas.values():
        assert schema.encoding == "ros2msg"
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(schema.data.decode(), schema.name))
        stores[schema.id] = store
    assert out.messages
    for m in out.messages:
        store = stores[m.schema.id]
        obj = store.deserialize_cdr(m.data, m.schema.name)
        assert store.serialize_cdr(obj, m.schema.name) == m.data, m.topic


def test_channels_offer_qos_and_cdr(full: SimpleNamespace, jpeg: SimpleNamespace) -> None:
    for out, named in ((full.out, False), (jpeg.out, True)):  # humble (default), jazzy
        assert out.summary.channels
        for channel in out.summary.channels.values():
            assert channel.message_encoding == "cdr"
            (qos,) = yaml.safe_load(channel.metadata["offered_qos_profiles"])
            assert set(qos) == QOS_KEYS
            assert qos["reliability"] == ("reliable" if named else 1)


def test_topics_and_types(full: SimpleNamespace, jpeg: SimpleNamespace) -> None:
    types = {c.topic: full.out.summary.schemas[c.schema_id].name for c in full.out.summary.channels.values()}
    assert types == {
        TOPICS["color"]: "sensor_msgs/msg/Image",
        TOPICS["camera_info"]: "sensor_msgs/msg/CameraInfo",
        TOPICS["mask_rgb"]: "sensor_msgs/msg/CompressedImage",
        TOPICS["mask_depth"]: "sensor_msgs/msg/CompressedImage",
        TOPICS["annotations"]: "foxglove_msgs/msg/ImageAnnotations",
        TOPICS["state"]: "pvreplay_msgs/msg/FrameState",
        TOPICS["nu_c"]: "geometry_msgs/msg/TwistStamped",
        TOPICS["nu_ref"]: "geometry_msgs/msg/TwistStamped",
        TOPICS["tf"]: "tf2_msgs/msg/TFMessage",
        TOPICS["depth"]: "sensor_msgs/msg/Image",
        TOPICS["odom"]: "nav_msgs/msg/Odometry",
        TOPICS["cmd"]: "geometry_msgs/msg/TwistStamped",
    }
    # without --mcap-out-full no input topic; a compressed input stays a CompressedImage
    jpeg_types = {
        c.topic: jpeg.out.summary.schemas[c.schema_id].name for c in jpeg.out.summary.channels.values()
    }
    assert not {TOPICS[k] for k in FULL_TOPICS} & set(jpeg_types)
    assert jpeg_types[TOPICS["color"]] == "sensor_msgs/msg/CompressedImage"


def test_schemas_embed_the_foxglove_definitions(full: SimpleNamespace) -> None:
    schemas = {s.name: s.data.decode() for s in full.out.summary.schemas.values()}
    text = schemas["foxglove_msgs/msg/ImageAnnotations"]
    for header in ("CircleAnnotation", "PointsAnnotation", "TextAnnotation", "Point2", "Color"):
        assert f"\n{'=' * 80}\nMSG: foxglove_msgs/{header}\n" in text
    assert f"\n{'=' * 80}\nMSG: builtin_interfaces/Time\n" in text
    assert "uint8 LINE_STRIP=3" in text and "foxglove_msgs/TextAnnotation[] texts" in text


# -- pass-through of the input image ---------------------------------------------------------------


@pytest.mark.parametrize("name", ["full", "jpeg"])
def test_color_is_the_input_unchanged(name: str, request: pytest.FixtureRequest) -> None:
    fx = request.getfixturevalue(name)
    (inp_topic,) = [t for t in fx.inp.topic if t.startswith("/camera/color/image_raw")]
    inputs = [m.msg for i, m in enumerate(fx.inp.topic[inp_topic]) if name == "jpeg" or i != BROKEN_DATA]
    outputs = [m.msg for m in fx.out.topic[TOPICS["color"]]]
    # the output is in stamp order (the log time is the frame's stamp), the input in record order
    inputs.sort(key=lambda msg: _stamp(msg.header.stamp))
    assert len(outputs) == len(inputs) > 0  # the undecodable frame is not passed through
    for a, b in zip(inputs, outputs, strict=True):
        assert bytes(b.data) == bytes(a.data)
        assert _stamp(b.header.stamp) == _stamp(a.header.stamp) and b.header.frame_id == a.header.frame_id
        if name == "jpeg":
            assert b.format == a.format == "bgr8; jpeg compressed bgr8"
        else:
            assert (b.encoding, b.height, b.width, b.step) == (a.encoding, a.height, a.width, a.step)


def test_masks_are_png_images(full: SimpleNamespace) -> None:
    import cv2

    for topic in (TOPICS["mask_rgb"], TOPICS["mask_depth"]):
        for m in full.out.topic[topic]:
            assert m.msg.format == "png"
            img = cv2.imdecode(np.frombuffer(bytes(m.msg.data), np.uint8), cv2.IMREAD_UNCHANGED)
            assert img.shape == (480, 640) and set(np.unique(img)) <= {0, 255}


# -- annotations, state, camera, tf -------------------------------------------------------------------


def _stamp(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def test_annotations_are_stamped_with_the_image(full: SimpleNamespace) -> None:
    image_stamps = [_stamp(m.msg.header.stamp) for m in full.out.topic[TOPICS["color"]]]
    anns = full.out.topic[TOPICS["annotations"]]
    assert [m.log_time for m in anns] == image_stamps
    for m in anns:
        items = [*m.msg.circles, *m.msg.points, *m.msg.texts]
        assert items and {_stamp(i.timestamp) for i in items} == {m.log_time}


def _on_line(p: Any, vx: float, vy: float, x0: float, y0: float) -> float:
    """Distance (px) of an annotation point (pixel-corner origin) from the line (pixel centres)."""
    return abs((p.x - 0.5 - x0) * vy - (p.y - 0.5 - y0) * vx) / math.hypot(vx, vy)


def test_annotations_draw_the_csv_values(full: SimpleNamespace) -> None:
    rows = {int(r["t_ns"]): r for r in full.rows}
    for m in full.out.topic[TOPICS["annotations"]]:
        row = rows[m.log_time]
        a = m.msg
        kinds = [
            (p.type, len(p.points), (p.outline_color.r, p.outline_color.g, p.outline_color.b))
            for p in a.points
        ]
        dots = [k for k in kinds if k[0] == 1]
        strips = [k for k in kinds if k[0] == 3]
        assert len(dots) == 2 and all(n > 10 for _, n, _ in dots)  # the edge points, both sides
        assert len(strips) == 5 and all(n == 2 for _, n, _ in strips)  # 2 raw, 2 filtered, centre
        assert len({c for _, _, c in strips}) == 3  # raw, filtered and centre lines differ
        lines = [p for p in a.points if p.type == 3]
        for p, prefix in ((lines[0], "l"), (lines[1], "r"), (lines[2], "lf"), (lines[3], "rf")):
            vals = [_num(row[f"{prefix}_{k}"]) for k in ("vx", "vy", "x0", "y0")]
            assert max(_on_line(q, *vals) for q in p.points) < 1e-6
            assert [q.y for q in p.points] == [0.5, 479.5]  # top row to bottom row
        z = [(c.position.x, c.position.y) for c in a.circles]
        want = [
            (_num(row["u1"]) + INTR.cx + 0.5, _num(row["v1"]) + INTR.cy + 0.5),
            (_num(row["u2"]) + INTR.cx + 0.5, _num(row["v2"]) + INTR.cy + 0.5),
        ]
        assert np.allclose(z, want, rtol=0, atol=1e-9)
        status, errors = (t.text for t in a.texts)
        assert status.startswith(f"#{row['frame']} {row['status']}")
        assert f"r~={_num(row['err_r']):+.4g} px" in errors


def test_state_is_the_csv_row_with_named_fields(full: SimpleNamespace) -> None:
    states = sorted(full.out.topic[TOPICS["state"]], key=lambda m: m.msg.frame)  # log time is not frame order
    assert len(states) == len(full.rows) == 12  # every frame, the undecodable one included
    for m, row in zip(states, full.rows, strict=True):
        s = m.msg
        assert _stamp(s.header.stamp) == m.log_time == int(row["t_ns"])
        for name in FRAME_COLUMNS:
            got, text = getattr(s, name), row[name]
            if isinstance(got, str):
                assert got == text, name
            elif isinstance(got, int):
                assert got == int(text), name
            else:
                want = _num(text)
                assert (math.isnan(got) and math.isnan(want)) or got == want, name


def test_camera_info_is_the_intrinsics_used(full: SimpleNamespace) -> None:
    infos = full.out.topic[TOPICS["camera_info"]]
    assert len(infos) == 12
    for m in infos:
        k = list(m.msg.k)
        assert (m.msg.width, m.msg.height) == (640, 480)
        assert k == pytest.approx([INTR.fx, 0, INTR.cx, 0, INTR.fy, INTR.cy, 0, 0, 1], abs=1e-9)


def _quat_matrix(q: Any) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_tf_world_body_camera(full: SimpleNamespace) -> None:
    rows = {int(r["t_ns"]): r for r in full.rows}
    R_bc = np.array(full.cfg.camera.R_bc).reshape(3, 3)
    for m in full.out.topic[TOPICS["tf"]]:
        row = rows[m.log_time]
        by_child = {t.child_frame_id: t for t in m.msg.transforms}
        cam = by_child["camera_color_optical_frame"]
        assert cam.header.frame_id == "base_link"
        assert np.allclose(_quat_matrix(cam.transform.rotation), R_bc, atol=1e-12)
        tr = cam.transform.translation
        assert [tr.x, tr.y, tr.z] == list(full.cfg.camera.t_bc)
        if row["x"] == "":  # NaN odometry: no world -> body on that frame
            assert "base_link" not in by_child
            continue
        body = by_child["base_link"]
        assert body.header.frame_id == "world"
        t = body.transform.translation
        assert [t.x, t.y, t.z] == [_num(row[k]) for k in ("x", "y", "z")]
        Rz = _quat_matrix(body.transform.rotation)
        psi = _num(row["psi"])
        assert np.allclose(
            Rz, [[math.cos(psi), -math.sin(psi), 0], [math.sin(psi), math.cos(psi), 0], [0, 0, 1]]
        )


def test_full_holds_the_inputs(full: SimpleNamespace) -> None:
    depth_in = {
        _stamp(m.msg.header.stamp): bytes(m.msg.data)
        for m in full.inp.topic["/camera/aligned_depth_to_color/image_raw"]
    }
    depth_out = full.out.topic[TOPICS["depth"]]
    assert depth_out and len({m.log_time for m in depth_out}) == len(depth_out)  # each image once
    for m in depth_out:
        assert m.msg.encoding == "16UC1" and bytes(m.msg.data) == depth_in[m.log_time]
    odom = full.out.topic[TOPICS["odom"]]
    rows = {int(r["t_ns"]): r for r in full.rows}
    assert len(odom) == sum(r["x"] != "" for r in full.rows)  # every frame with finite odometry
    for m in odom:
        p = m.msg.pose.pose.position
        assert [p.x, p.y, p.z] == [_num(rows[m.log_time][k]) for k in ("x", "y", "z")]

    def values(twist: Any) -> list[float]:
        return [getattr(getattr(twist, p), k) for p in ("linear", "angular") for k in "xyz"]

    logged = {
        _stamp(m.msg.header.stamp): values(m.msg.twist) for m in full.inp.topic["/m100/velocityControl"]
    }
    cmds = full.out.topic[TOPICS["cmd"]]
    assert cmds and len({m.log_time for m in cmds}) == len(cmds)  # each command once
    for m in cmds:
        assert values(m.msg.twist) == logged[m.log_time]


# -- the layouts in docs/ open this file -------------------------------------------------------------


def _state_fields() -> set[str]:
    return set(FRAME_COLUMNS)


def test_foxglove_layout_uses_the_written_topics(full: SimpleNamespace) -> None:
    layout = json.loads((DOCS / "foxglove_layout.json").read_text())
    topics = set(full.out.topic)
    panels = layout["configById"]
    image = panels["Image!pvcolor"]["imageMode"]
    assert image["imageTopic"] == TOPICS["color"] and image["calibrationTopic"] == TOPICS["camera_info"]
    assert set(image["annotations"]) == {TOPICS["annotations"]}
    paths = [p["value"] for cfg in panels.values() for p in cfg.get("paths", [])]
    assert paths
    for path in paths:
        topic, _, field = path.partition(".")
        assert topic == TOPICS["state"] and field in _state_fields(), path
    for cfg in panels.values():
        for key in ("imageTopic", "topicPath"):
            for value in (cfg.get(key), cfg.get("imageMode", {}).get(key)):
                assert value is None or value in topics
    ids: list[str] = []

    def leaves(node: Any) -> None:
        if isinstance(node, str):
            ids.append(node)
        else:
            leaves(node["first"])
            leaves(node["second"])

    leaves(layout["layout"])
    assert sorted(ids) == sorted(panels)


def test_plotjuggler_layout_uses_state_fields() -> None:
    root = ET.parse(DOCS / "plotjuggler_layout.xml").getroot()
    curves = [c.get("name", "") for c in root.iter("curve")]
    assert curves
    for name in curves:
        assert name.startswith(TOPICS["state"] + "/") and name.split("/")[-1] in _state_fields(), name
    assert [p.get("ID") for p in root.iter("plugin")] == ["DataLoad MCAP"]


def test_cli_options(tmp_path: Path) -> None:
    """``run --mcap-out-full --ros2-distro`` reach the writer (the options the CLI adds)."""
    from tests.conftest import run_cli

    log = write_log(tmp_path / "flight.mcap", n=3, broken=False)
    mcap = tmp_path / "a.mcap"
    args = ("run", str(log), "--out", str(tmp_path / "out"), "--mcap-out", str(mcap))
    r = run_cli(*args, "--mcap-out-full", "--ros2-distro", "jazzy")
    assert r.code == 0, r.err
    out = _read_mcap(mcap)
    assert {TOPICS[k] for k in FULL_TOPICS} <= set(out.topic)
    for channel in out.summary.channels.values():
        assert yaml.safe_load(channel.metadata["offered_qos_profiles"])[0]["durability"] == "volatile"
    bad = run_cli(*args, "--force", "--ros2-distro", "iron")
    assert bad.code == 2 and bad.err.startswith("error: invalid value for '--ros2-distro': 'iron'")
