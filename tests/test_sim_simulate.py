"""End-to-end ``simulate()``: every format read back with the peer libraries (rosbags, mcap)."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from pvreplay.commands.simulate import simulate
from pvreplay.errors import ConfigError
from pvreplay.settings.simulate import load_sim_config, to_toml
from pvreplay.sim.flight import ScriptedPilot
from pvreplay.sim.truth import LABELS

COLOR = "/camera/color/image_raw"
DEPTH = "/camera/aligned_depth_to_color/image_raw"
SHORT = {"flight.duration_s": 1.0, "flight.fps": 15}


def _expected(compress: bool, fps: int = 15, duration: float = 1.0) -> dict[str, tuple[str, int]]:
    frames, odom = round(duration * fps), round(duration * 50)
    image, cimage = "sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"
    return {
        COLOR + ("/compressed" if compress else ""): (cimage if compress else image, frames),
        DEPTH + ("/compressedDepth" if compress else ""): (cimage if compress else image, frames),
        "/camera/color/camera_info": ("sensor_msgs/msg/CameraInfo", frames),
        "/dji_sdk/odometry": ("nav_msgs/msg/Odometry", odom),
        "/m100/velocityControl": ("geometry_msgs/msg/TwistStamped", odom),
        "/pvreplay/truth/pose": ("geometry_msgs/msg/PoseStamped", frames),
        "/pvreplay/truth/features": ("std_msgs/msg/Float64MultiArray", frames),
    }


def _read_rosbags(path: Path) -> dict[str, list[tuple[str, int, object]]]:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: dict[str, list[tuple[str, int, object]]] = {}
    # a Humble (default) sqlite3 bag has no definitions rosbags reads: Humble users give the store
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((conn.msgtype, t, reader.deserialize(raw, conn.msgtype)))
    return out


def _read_mcap(path: Path) -> dict[str, list[tuple[str, int, object]]]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[tuple[str, int, object]]] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((schema.name, message.log_time, decoded))
    return out


@pytest.mark.parametrize(
    ("fmt", "name", "compress"),
    [
        ("ros1", "f.bag", True),
        ("ros2", "bagdir", False),
        ("ros2-mcap", "bagmcap", True),
        ("mcap", "f.mcap", True),
    ],
)
def test_every_format_reads_back_with_expected_topics(
    tmp_path: Path, fmt: str, name: str, compress: bool
) -> None:
    cfg = load_sim_config(None, {**SHORT, "output.compress": compress, "seed": 2})
    out = tmp_path / name
    result = simulate(cfg, out, fmt)
    msgs = _read_mcap(out) if fmt == "mcap" else _read_rosbags(out)
    expected = _expected(compress)
    got = {
        topic: (rows[0][0].replace("/msg/", "/") if fmt != "mcap" else rows[0][0], len(rows))
        for topic, rows in msgs.items()
    }
    assert {t: (ty.replace("/msg/", "/"), n) for t, (ty, n) in expected.items()} == {
        t: (ty.replace("/msg/", "/"), n) for t, (ty, n) in got.items()
    }
    assert result.topics == {t: n for t, (_, n) in expected.items()}
    # rates: camera 15 Hz, odometry 50 Hz, stamps integer ns
    cam_t = np.array([t for _, t, _ in msgs["/camera/color/camera_info"]])
    odo_t = np.array([t for _, t, _ in msgs["/dji_sdk/odometry"]])
    assert np.allclose(np.diff(cam_t), 1e9 / 15, atol=1)
    assert np.allclose(np.diff(odo_t), 1e9 / 50, atol=1)
    color = msgs[next(t for t in msgs if t.startswith(COLOR))][0][2]
    depth = msgs[next(t for t in msgs if t.startswith(DEPTH))][0][2]
    if compress:
        assert "jpeg" in color.format
        img = cv2.imdecode(np.frombuffer(bytes(color.data), np.uint8), cv2.IMREAD_COLOR)
        assert img.shape == (480, 640, 3)
        assert "compressedDepth" in depth.format
        payload = bytes(depth.data)
        assert payload[12:20] == b"\x89PNG\r\n\x1a\n"
        d = cv2.imdecode(np.frombuffer(payload[12:], np.uint8), cv2.IMREAD_UNCHANGED)
    else:
        assert (color.encoding, color.height, color.width, color.step) == ("bgr8", 480, 640, 1920)
        assert (depth.encoding, depth.height, depth.width) == ("16UC1", 480, 640)
        d = np.frombuffer(bytes(depth.data), "<u2").reshape(480, 640)
    assert d.dtype == np.uint16 and d.shape == (480, 640)
    assert 2500 < np.median(d[d > 0]) < 4500  # the array ~3 m and ground ~4.3 m below the camera
    feat = msgs["/pvreplay/truth/features"][0][2]
    assert [dim.label for dim in feat.layout.dim] == list(LABELS)
    assert len(feat.data) == len(LABELS)


def test_same_seed_same_bytes_and_other_seed_differs(tmp_path: Path) -> None:
    def digest(seed: int, name: str) -> str:
        out = tmp_path / name
        simulate(load_sim_config(None, {**SHORT, "seed": seed, "output.compress": True}), out, "mcap")
        return hashlib.sha256(out.read_bytes()).hexdigest()

    assert digest(7, "a.mcap") == digest(7, "b.mcap")
    assert digest(7, "a2.mcap") != digest(8, "c.mcap")


def test_odometry_is_dji_world_twist_and_commands_drive_it(tmp_path: Path) -> None:
    traj = tmp_path / "t.csv"
    traj.write_text("t_s,u,v,w,r\n0,0.8,0,0,0\n0.5,0,0.6,0,0.3\n")
    cfg = load_sim_config(
        None,
        {
            "flight.mode": "scripted",
            "flight.trajectory": str(traj),
            "flight.duration_s": 1.5,
            "flight.yaw_offset_deg": 90.0,
            "noise.odom_position_sigma_m": 0.0,
            "noise.odom_yaw_sigma_rad": 0.0,
            "noise.odom_velocity_sigma_mps": 0.0,
        },
    )
    out = tmp_path / "o.mcap"
    simulate(cfg, out, "mcap")
    msgs = _read_mcap(out)
    cmds = [m for _, _, m in msgs["/m100/velocityControl"]]
    assert (
        cmds[0].twist.linear.x == 0.8 and cmds[30].twist.linear.y == 0.6 and cmds[30].twist.angular.z == 0.3
    )
    odo = msgs["/dji_sdk/odometry"]
    # heading +90 deg: body forward u is world +y, with the closed-form first-order response
    # of the authors' model u' = (u_ref - X10 u) / X1 from rest (r = 0 so no coupling)
    m = odo[24][2]
    x1, x10 = 0.6756, 0.5941
    u_true = 0.8 / x10 * (1 - math.exp(-x10 * 0.48 / x1))
    yaw = 2 * math.atan2(m.pose.pose.orientation.z, m.pose.pose.orientation.w)
    assert yaw == pytest.approx(math.pi / 2, abs=1e-9)
    assert m.twist.twist.linear.y == pytest.approx(u_true, rel=1e-7)
    assert abs(m.twist.twist.linear.x) < 1e-9
    # independent Euler integration of world velocities reproduces the positions
    ys = np.array([o.pose.pose.position.y for _, _, o in odo[:25]])
    vys = np.array([o.twist.twist.linear.y for _, _, o in odo[:25]])
    assert ys[-1] - ys[0] == pytest.approx(np.trapezoid(vys, dx=0.02), rel=0.02)


def test_scripted_pilot_holds_each_row(tmp_path: Path) -> None:
    traj = tmp_path / "t.csv"
    traj.write_text("# comment\nt_s,u,v,w,r\n0,1,0,0,0\n2,0,1,0,0\n")
    p = ScriptedPilot(traj)
    assert list(p.reference(1.99, np.zeros(8))) == [1, 0, 0, 0]
    assert list(p.reference(2.0, np.zeros(8))) == [0, 1, 0, 0]
    traj.write_text("t_s,u,v,w\n0,1,0,0\n")
    with pytest.raises(ConfigError, match="lacks column"):
        ScriptedPilot(traj)
    traj.write_text("t_s,u,v,w,r\n1,1,0,0,0\n0,1,0,0,0\n")
    with pytest.raises(ConfigError, match="increasing"):
        ScriptedPilot(traj)


def test_config_rejects_unknown_keys_and_bad_values(tmp_path: Path) -> None:
    toml = tmp_path / "c.toml"
    toml.write_text("[flight]\nfps = 20\n")
    with pytest.raises(ConfigError, match="fps"):
        load_sim_config(toml)
    toml.write_text("[scene]\npanels = 3\n")
    with pytest.raises(ConfigError, match=r"scene\.panels: unknown key"):
        load_sim_config(toml)
    toml.write_text('[flight]\nmode = "scripted"\ntrajectory = "t.csv"\n')
    cfg = load_sim_config(toml, {"flight.duration_s": 4, "seed": None})
    assert cfg.flight.trajectory == str(tmp_path / "t.csv") and cfg.flight.duration_s == 4.0
    with pytest.raises(ConfigError, match=r"flight\.duration_s: expected a number"):
        load_sim_config(None, {"flight.duration_s": "x"})
    toml.write_text("[camera]\nwidth = 100000\n")  # issue 8: every number has a range
    with pytest.raises(ConfigError, match=r"camera\.width: expected an integer >= 16 and <= 3840"):
        load_sim_config(toml)


def test_config_prints_and_reads_back(tmp_path: Path) -> None:
    """``to_toml`` (``simulate --print-config``) is read back to the same configuration."""
    cfg = load_sim_config(None, {"seed": 7, "flight.fps": 30, "pipeline.servo.K": [100, 0.4]})
    toml = tmp_path / "printed.toml"
    toml.write_text(to_toml(cfg))
    assert load_sim_config(toml) == cfg
