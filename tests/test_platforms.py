"""Field platforms: DJI OSDK-ROS 3.x, PX4 ROS 2, MAVROS, PoseStamped + TwistStamped (issue "Field logs").

Logs are built in the tests from the platforms' real message definitions (tests/data/platforms,
SOURCES.md) with the frames their own sources document (tests/platform_logs.py, written apart
from the code under test). A known flight (linear position, constant world velocity, yaw
turning through +-pi at a constant rate) written in each platform's frames must read back as
the same world pose and body twist within 1e-6, and its flown commands as the same body
commands; the bundled inspection flight re-written in each layout must replay as its bridge
layout does.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from pvreplay.errors import TopicError
from pvreplay.io.messages.platforms.dji_osdk3 import decode_flag, joy_setpoint
from pvreplay.io.messages.platforms.frames import ned_to_enu, yaw_frd_ned_quaternion
from pvreplay.io.messages.platforms.mavros import position_target
from pvreplay.io.stream.frames import FrameSource, ReadOptions
from pvreplay.io.stream.select import select_topics
from pvreplay.records import Odometry, TopicInfo
from tests.platform_logs import Flight, write_platform

T0 = 1_700_000_000_000_000_000
V_WORLD = np.array([0.5, 0.2, 0.1])
RATES = np.array([0.01, -0.02, 0.05])
CMD_BODY = np.array([0.3, -0.1, 0.05, 0.1])
EXT = {"dji_osdk3": ".bag", "mavros1": ".bag", "bridge": ".bag", "mavros2": ""}
SETPOINT = {
    "dji_osdk3": "/dji_sdk/flight_control_setpoint_generic",
    "px4": "/fmu/in/trajectory_setpoint",
    "px4_v1_13": "/fmu/trajectory_setpoint/in",
    "mavros1": "/mavros/setpoint_raw/local",
    "mavros2": "/mavros/setpoint_raw/local",
    "pose_twist": "/cmd_vel",
    "bridge": "/m100/velocityControl",
    "psdk": "/psdk_ros2/flight_control_setpoint_ENUvelocity_yawrate",
    "pose_cov": "/cmd_vel",
}


def _truth(t_ns: int) -> tuple[np.ndarray, float]:
    s = (t_ns - T0) / 1e9
    pos = np.array([1.0, -0.5, 2.0]) + V_WORLD * s
    yaw = math.remainder(math.pi - 0.04 + RATES[2] * s, 2 * math.pi)
    return pos, yaw


def _assert_known_pose(odom: Odometry, t_ns: int, what: str = "") -> float:
    """Position and yaw of ``odom`` within 1e-6 of the known flight's at ``t_ns``; that yaw."""
    pos, yaw = _truth(t_ns)
    assert np.allclose((odom.x, odom.y, odom.z), pos, atol=1e-6, rtol=0), what
    assert abs(math.remainder(odom.yaw - yaw, 2 * math.pi)) < 1e-6, what
    return yaw


def _known_flight(seconds: float = 2.0) -> Flight:
    """A flight whose every quantity is linear in time, so interpolation is exact."""
    t = np.arange(T0, T0 + int(seconds * 1e9) + 1, 10_000_000, dtype=np.int64)
    pos = np.array([_truth(int(x))[0] for x in t])
    yaw = np.array([_truth(int(x))[1] for x in t])
    ok, jpeg = cv2.imencode(".jpg", np.zeros((16, 16, 3), np.uint8))
    assert ok
    frames = np.arange(T0 + 200_000_000, t[-1] - 200_000_000, 66_666_667, dtype=np.int64)
    images = [
        ("/camera/color/image_raw/compressed", int(f), "bgr8; jpeg compressed bgr8", jpeg.tobytes())
        for f in frames
    ]
    cmd_t = np.arange(T0 + 50_000_000, t[-1], 50_000_000, dtype=np.int64)
    return Flight(
        t,
        pos,
        yaw,
        np.tile(V_WORLD, (t.size, 1)),
        np.tile(RATES, (t.size, 1)),
        cmd_t,
        np.tile(CMD_BODY, (cmd_t.size, 1)),
        images,
        [],
    )


@pytest.fixture(scope="module")
def known_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("known")
    flight = _known_flight()
    return {p: write_platform(flight, p, out / (p + EXT.get(p, ".mcap"))) for p in SETPOINT}


@pytest.mark.parametrize("platform", list(SETPOINT))
def test_known_flight_round_trip(known_logs: dict[str, Path], platform: str) -> None:
    """Pose and body twist, and the flown body command, read back within 1e-6 in pvreplay's frames."""
    with FrameSource(known_logs[platform], ReadOptions()) as source:
        assert source.selection.cmd == SETPOINT[platform]
        frames = list(source)
    assert len(frames) > 20
    for f in frames:
        assert f.odom is not None, (platform, f.index, f.issues)
        yaw = _assert_known_pose(f.odom, f.t_ns, platform)
        c, s = math.cos(yaw), math.sin(yaw)
        body = (c * V_WORLD[0] + s * V_WORLD[1], -s * V_WORLD[0] + c * V_WORLD[1], V_WORLD[2])
        got = f.odom
        assert np.allclose((got.u, got.v, got.w), body, atol=1e-6, rtol=0), platform
        assert np.allclose((got.p, got.q, got.r), RATES, atol=1e-6, rtol=0), platform
        assert f.cmd is not None
        assert np.allclose((f.cmd.vx, f.cmd.vy, f.cmd.vz, f.cmd.wz), CMD_BODY, atol=1e-6, rtol=0), platform


def test_each_platform_is_recognised(known_logs: dict[str, Path]) -> None:
    expect = {
        "dji_osdk3": "dji_osdk3",
        "px4": "px4",
        "px4_v1_13": "px4",
        "mavros1": "mavros",
        "mavros2": "mavros",
        "pose_twist": "pose_twist",
        "bridge": "bridge",
        "psdk": "psdk",
        "pose_cov": "pose_twist",
    }
    for platform, profile in expect.items():
        with FrameSource(known_logs[platform]) as source:
            assert source.selection.profile == profile, platform


def test_a_part_further_than_the_gap_is_no_odom(tmp_path: Path) -> None:
    """DJI velocity missing for 600 ms: the frames in the hole have no odometry, not a stale one."""
    flight = _known_flight(3.0)
    path = write_platform(flight, "dji_osdk3", tmp_path / "full.bag")
    hole = (T0 + 1_200_000_000, T0 + 1_800_000_000)
    from pvreplay.io.formats.open import open_log
    from pvreplay.io.write.logs import open_writer

    cut = tmp_path / "hole.bag"
    with open_log(path) as reader, open_writer(cut, "ros1") as w:
        topics = {t.name: t for t in reader.topics()}
        channels = {}
        for raw in reader.messages(list(topics)):
            if raw.topic == "/dji_sdk/velocity" and hole[0] <= raw.log_time_ns <= hole[1]:
                continue
            info = topics[raw.topic]
            if raw.topic not in channels:
                channels[raw.topic] = w._channel(
                    raw.topic,
                    info.msgtype.replace("/", "/msg/", 1) if "/msg/" not in info.msgtype else info.msgtype,
                )
            w._emit(channels[raw.topic], raw.log_time_ns, bytes(raw.data))
    with FrameSource(cut, ReadOptions(odom_max_gap_ns=200_000_000)) as source:
        frames = list(source)
    inside = [f for f in frames if hole[0] + 200_000_000 < f.t_ns < hole[1] - 200_000_000]
    outside = [f for f in frames if f.t_ns < hole[0] - 50_000_000 or f.t_ns > hole[1] + 50_000_000]
    assert inside and all(f.odom is None for f in inside)
    assert outside and all(f.odom is not None for f in outside)


def test_height_without_header_takes_its_log_time(known_logs: dict[str, Path]) -> None:
    """The height (Float32, no header) is logged 1 ms after the position; its log time is its time."""
    with FrameSource(known_logs["dji_osdk3"]) as source:
        assert source.selection.recognition is not None
        assert source.selection.recognition.providers["z"] == "/dji_sdk/height_above_takeoff"
        frames = list(source)
    for f in frames:  # z(t) exact: had the height been put at the position's stamp, it would be 1e-4 off
        assert f.odom is not None
        assert abs(f.odom.z - _truth(f.t_ns)[0][2]) < 1e-6


# -- commands -------------------------------------------------------------------------------


def test_dji_flag_bits() -> None:
    assert decode_flag(0x4B) == {
        "horizontal": "horizontal velocity",
        "vertical": "vertical velocity",
        "yaw": "yaw rate",
        "frame": "body",
        "stable": True,
    }
    body = joy_setpoint((0.3, 0.2, 0.1, 0.05), 0x4A, 5, 5)
    assert (body.vx, body.vy, body.vz, body.wz, body.world, body.kind) == (
        0.3,
        0.2,
        0.1,
        0.05,
        False,
        "velocity",
    )
    pos = joy_setpoint(
        (1.0, 2.0, 3.0, 0.5), 0x80 | 0x10 | 0x00, 5, 5
    )  # position, position, yaw angle, ground
    assert all(math.isnan(x) for x in (pos.vx, pos.vy, pos.vz, pos.wz))
    assert pos.kind == "horizontal position, vertical position, yaw angle" and pos.world


def test_position_target_type_mask() -> None:
    sp = position_target(8 | 2048, 8, (0.1, 0.2, 0.3), 0.4, 1, 1)
    assert math.isnan(sp.vx) and math.isnan(sp.wz) and sp.vy == 0.2 and sp.vz == 0.3
    assert not sp.world and sp.kind == "type_mask ignores vx, yaw_rate"
    assert position_target(0, 1, (0.1, 0.2, 0.3), 0.4, 1, 1).world


def test_ned_conversions_against_a_rotation_matrix() -> None:
    """FRD->NED quaternion yaw equals the ENU yaw of R_ENU<-NED R_NED<-FRD R_FRD<-FLU's x axis."""
    rng = np.random.default_rng(3)
    for heading in rng.uniform(-math.pi, math.pi, 20):
        w, z = math.cos(heading / 2), math.sin(heading / 2)
        r_ned_frd = np.array([[1 - 2 * z * z, -2 * w * z, 0], [2 * w * z, 1 - 2 * z * z, 0], [0, 0, 1]])
        flip = np.diag([1.0, -1.0, -1.0])  # FLU <-> FRD
        swap = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])  # NED <-> ENU
        forward = swap @ r_ned_frd @ flip @ np.array([1.0, 0, 0])
        assert (
            abs(
                math.remainder(
                    yaw_frd_ned_quaternion(w, 0, 0, z) - math.atan2(forward[1], forward[0]), 2 * math.pi
                )
            )
            < 1e-12
        )
        assert ned_to_enu(1.0, 2.0, 3.0) == tuple(swap @ np.array([1.0, 2.0, 3.0]))


def _store_name(msgtype: str) -> str:
    return msgtype if "/msg/" in msgtype else msgtype.replace("/", "/msg/", 1)


def _t(name: str, msgtype: str, count: int = 10) -> TopicInfo:
    return TopicInfo(name=name, msgtype=msgtype, encoding="ros1", count=count)


def test_telemetry_is_never_the_command() -> None:
    """MAVROS: velocity_body is telemetry; with a setpoint topic that one is the command, else none."""
    base = [
        _t("/camera/color/image_raw", "sensor_msgs/msg/Image"),
        _t("/mavros/local_position/pose", "geometry_msgs/msg/PoseStamped", 300),
        _t("/mavros/local_position/velocity_body", "geometry_msgs/msg/TwistStamped", 500),
        _t("/mavros/local_position/velocity_local", "geometry_msgs/msg/TwistStamped", 500),
    ]
    sel = select_topics(base)
    assert sel.profile == "mavros" and sel.cmd is None
    sel = select_topics(
        [*base, _t("/mavros/setpoint_velocity/cmd_vel", "geometry_msgs/msg/TwistStamped", 20)]
    )
    assert sel.cmd == "/mavros/setpoint_velocity/cmd_vel" and sel.command is not None
    # MAVROS 2 with local_position/odom: the plain Odometry path, the command still a setpoint
    odom = [*base, _t("/mavros/local_position/odom", "nav_msgs/msg/Odometry", 50)]
    sel = select_topics(odom)
    assert sel.odom == "/mavros/local_position/odom" and sel.cmd is None
    sel = select_topics([*odom, _t("/mavros/setpoint_velocity/cmd_vel", "geometry_msgs/msg/TwistStamped")])
    assert sel.cmd == "/mavros/setpoint_velocity/cmd_vel" and sel.command is not None  # ENU, rotated
    # anywhere: a twist named like telemetry is not taken as a command by type
    other = [
        _t("/camera/color/image_raw", "sensor_msgs/msg/Image"),
        _t("/uav/odom", "nav_msgs/msg/Odometry"),
        _t("/uav/velocity", "geometry_msgs/msg/TwistStamped"),
    ]
    assert select_topics(other).cmd is None


def test_odom_topic_names_a_part_or_is_refused() -> None:
    topics = [
        _t("/camera/color/image_raw", "sensor_msgs/msg/Image"),
        _t("/dji_sdk/attitude", "geometry_msgs/msg/QuaternionStamped"),
        _t("/dji_sdk/velocity", "geometry_msgs/msg/Vector3Stamped"),
        _t("/dji_sdk/local_position", "geometry_msgs/msg/PointStamped"),
        _t("/dji_sdk/imu", "sensor_msgs/msg/Imu"),
        _t("/dji_sdk/rc", "sensor_msgs/msg/Joy"),
    ]
    sel = select_topics(topics, overrides={"odom": "/dji_sdk/attitude"})
    assert sel.profile == "dji_osdk3" and "named on the command line" in sel.reasons["odom"]
    assert sel.cmd is None  # /dji_sdk/rc is the remote, not a setpoint
    with pytest.raises(TopicError, match="not usable as odometry"):
        select_topics(topics, overrides={"odom": "/dji_sdk/rc"})
    sel = select_topics(topics, overrides={"cmd": "/dji_sdk/rc"})
    assert sel.command is not None  # a Joy named on the command line is read as DJI's generic setpoint
    generic = [*topics, _t("/dji_sdk/flight_control_setpoint_generic", "sensor_msgs/msg/Joy")]
    generic.append(_t("/my/cmd", "geometry_msgs/msg/TwistStamped"))
    assert select_topics(generic).command is not None
    sel = select_topics(generic, overrides={"cmd": "/my/cmd"})
    assert sel.cmd == "/my/cmd" and sel.command is None  # a body-frame Twist, not the Joy converter


def test_px4_clock_offset_is_measured_on_the_first_message() -> None:
    """PX4 stamps keep PX4's own intervals, shifted by the first message's log-minus-PX4 offset."""
    from pvreplay.io.messages.platforms.base import Clock

    clock = Clock()
    boot = 1_700_000_000_000_000_000
    jitter = [2_000_000, 5_000_000, 3_000_000]
    stamps = [clock.to_log(k * 10_000_000, boot + k * 10_000_000 + j) for k, j in enumerate(jitter)]
    assert clock.offset_ns == boot + 2_000_000
    assert np.diff(stamps).tolist() == [10_000_000, 10_000_000]


# -- the bundled flight in each platform's layout -----------------------------------------


@pytest.fixture(scope="module")
def sample_replays(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[str | None, pd.DataFrame]]:
    """The inspection sample re-written per platform (images byte for byte) and replayed (preset sim)."""
    from pvreplay.api import replay
    from tests.platform_logs import read_sample

    out = tmp_path_factory.mktemp("sample")
    flight = read_sample()
    result: dict[str, tuple[str | None, pd.DataFrame]] = {}
    for platform in ("bridge", "dji_osdk3", "px4", "mavros1", "mavros2", "pose_twist", "psdk"):
        path = write_platform(flight, platform, out / (platform + EXT.get(platform, ".mcap")))
        with FrameSource(path) as source:
            cmd = source.selection.cmd
        result[platform] = (cmd, replay(path, preset="sim"))
    return result


@pytest.mark.parametrize("platform", ["dji_osdk3", "px4", "mavros1", "mavros2", "pose_twist", "psdk"])
def test_sample_replays_as_its_bridge_layout(
    sample_replays: dict[str, tuple[str | None, pd.DataFrame]], platform: str
) -> None:
    """>= 90 % ok, the command from the setpoint topic, NMPC correlating >= 0.9, vx error within 10 %."""
    bridge = sample_replays["bridge"][1]
    cmd, df = sample_replays[platform]
    assert cmd == SETPOINT[platform]
    assert (df.status == "ok").mean() >= 0.9
    ok = df[df.status == "ok"]
    for computed, flown in (
        ("nu_ref_u", "cmd_vx"),
        ("nu_ref_v", "cmd_vy"),
        ("nu_ref_w", "cmd_vz"),
        ("nu_ref_r", "cmd_wz"),
    ):
        pair = ok[[computed, flown]].dropna()
        assert len(pair) >= 0.9 * len(df)
        assert np.corrcoef(pair[computed], pair[flown])[0, 1] >= 0.9, (platform, computed)
    err, err_bridge = ok.err_vx.abs().mean(), bridge[bridge.status == "ok"].err_vx.abs().mean()
    assert abs(err - err_bridge) <= 0.1 * err_bridge


def test_unusable_odometry_and_commands_are_warned_about(
    known_logs: dict[str, Path], tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """A DJI log without its velocity topic: a warning names the topics and what is missing."""
    from pvreplay.commands.info import inspect_log
    from pvreplay.io.formats.open import open_log
    from pvreplay.io.write.logs import open_writer

    cut = tmp_path / "no_velocity.bag"
    with open_log(known_logs["dji_osdk3"]) as reader, open_writer(cut, "ros1") as w:
        topics = {t.name: t for t in reader.topics()}
        channels = {}
        for raw in reader.messages([n for n in topics if n != "/dji_sdk/velocity"]):
            if raw.topic not in channels:
                channels[raw.topic] = w._channel(raw.topic, _store_name(topics[raw.topic].msgtype))
            w._emit(channels[raw.topic], raw.log_time_ns, bytes(raw.data))
    info = inspect_log(cut)
    assert info.selection.odom is None and info.selection.cmd is None
    odom_note = next(n for n in info.warnings if n.startswith("odometry-like"))
    assert "/dji_sdk/attitude" in odom_note and "linear velocity" in odom_note
    assert any("/dji_sdk/flight_control_setpoint_generic" in n for n in info.warnings)
    with caplog.at_level("WARNING"), FrameSource(cut):
        pass
    assert "odometry-like topics pvreplay cannot use" in caplog.text
    full = inspect_log(known_logs["dji_osdk3"]).as_json()
    assert full["profile"]["key"] == "dji_osdk3" and not full["warnings"]


@pytest.mark.parametrize("platform", ["bridge", "dji_osdk3", "px4", "mavros1", "pose_twist"])
def test_dynamics_reads_the_same_velocities_through_the_profiles(
    known_logs: dict[str, Path], platform: str
) -> None:
    """``identify --dynamics`` input: body velocities at every odometry sample and the flown body commands."""
    from pvreplay.io.stream.velocities import read_velocities

    got = read_velocities(known_logs[platform], {})
    assert got.selection.cmd == SETPOINT[platform]
    assert got.odom_t.size >= 55 and got.cmd_t.size > 20
    inner = (got.odom_t > T0 + 100_000_000) & (
        got.odom_t < got.odom_t[-1] - 100_000_000
    )  # parts on both sides
    for t, (u, v, w, r) in zip(got.odom_t[inner], got.odom[inner], strict=True):
        _, yaw = _truth(int(t))
        c, s = math.cos(yaw), math.sin(yaw)
        body = (c * V_WORLD[0] + s * V_WORLD[1], -s * V_WORLD[0] + c * V_WORLD[1], V_WORLD[2], RATES[2])
        assert np.allclose((u, v, w, r), body, atol=1e-6, rtol=0), platform
    assert np.allclose(got.cmd, CMD_BODY, atol=1e-6, rtol=0), platform


def test_identify_dynamics_runs_on_a_px4_log(tmp_path: Path) -> None:
    from pvreplay.commands.identify import IdentifyOptions, identify
    from tests.platform_logs import read_sample

    log = write_platform(read_sample(), "px4", tmp_path / "px4.mcap")
    res = identify([log], tmp_path / "out", IdentifyOptions(dynamics_only=True, plots=False))
    report = json.loads(next((tmp_path / "out").rglob("*.json")).read_text())
    assert res is not None and report


def test_configured_message_paths_read_another_robot(known_logs: dict[str, Path]) -> None:
    """``[topics.odom]``: the PX4 log mapped by hand (NED, FRD, w-first array) reads back as the truth."""
    from pvreplay.settings.pipeline import from_mapping

    topic = "/fmu/out/vehicle_odometry"
    config = from_mapping(
        {
            "topics": {
                "odom": {
                    "position": f"{topic}.position",
                    "orientation": f"{topic}.q",
                    "linear": f"{topic}.velocity",
                    "angular": f"{topic}.angular_velocity",
                    "position_frame": "ned",
                    "orientation_frame": "frd_ned",
                    "linear_frame": "ned",
                    "angular_frame": "frd",
                }
            }
        }
    )
    with FrameSource(known_logs["px4"], config.read_options()) as source:
        assert source.selection.profile == "mapping"
        frames = list(source)
    for f in frames:
        assert f.odom is not None
        _assert_known_pose(f.odom, f.t_ns)
        assert np.allclose((f.odom.p, f.odom.q, f.odom.r), RATES, atol=1e-6, rtol=0)


def test_configured_message_paths_are_checked() -> None:
    from pvreplay.errors import ConfigError
    from pvreplay.settings.pipeline import from_mapping

    with pytest.raises(ConfigError, match="all four or none"):
        from_mapping({"topics": {"odom": {"position": "/a.pose.position"}}})
    with pytest.raises(ConfigError, match="unknown key"):
        from_mapping({"topics": {"odom": {"pose": "/a.pose"}}})
    with pytest.raises(ConfigError, match="not a message path"):
        paths = {k: "/a.b" for k in ("position", "orientation", "linear")}
        from_mapping({"topics": {"odom": {**paths, "angular": "no_slash"}}})
    with pytest.raises(ConfigError, match=r"topics\.odom_linear_frame"):
        from_mapping({"topics": {"odom": {"linear_frame": "sideways"}}})


def test_dji_osdk4_telemetry_reads_as_3x(tmp_path: Path) -> None:
    """OSDK-ROS 4.x publishes 3.x's telemetry under dji_osdk_ros/; it commands by services (no command)."""
    path = write_platform(_known_flight(), "dji_osdk4", tmp_path / "osdk4.bag")
    with FrameSource(path) as source:
        assert source.selection.profile == "dji_osdk4" and source.selection.cmd is None
        frames = list(source)
    for f in frames:
        assert f.odom is not None
        _assert_known_pose(f.odom, f.t_ns)


@pytest.mark.parametrize("platform", ["dji_osdk3", "mavros2", "psdk", "pose_twist"])
def test_fast_parsers_equal_the_generic_path(known_logs: dict[str, Path], platform: str) -> None:
    """The hand-written parsers of the small standard types give the generic decoder's values, bit for bit."""
    from pvreplay.io.formats.open import open_log
    from pvreplay.io.messages.decoder import MessageDecoder
    from pvreplay.io.messages.platforms.base import Clock
    from pvreplay.io.stream.assemble import OdomAssembler

    with FrameSource(known_logs[platform]) as source:
        recognition = source.selection.recognition
    assert recognition is not None
    with open_log(known_logs[platform]) as reader:
        decoder = MessageDecoder(reader.topics())
        fast, generic = (OdomAssembler(recognition, decoder, Clock()) for _ in range(2))
        for part in generic._parts.values():
            part.fast = ""
        for raw in reader.messages(list(recognition.topics)):
            assert fast.add(raw) == generic.add(raw)
    assert all(p.fast for p in fast._parts.values() if p.numbers is not None), platform
    for topic in recognition.topics:
        a, b = fast._parts[topic], generic._parts[topic]
        assert list(a.stamps) == list(b.stamps)
        assert all(np.array_equal(x, y, equal_nan=True) for x, y in zip(a.values, b.values, strict=True))


def test_fast_layouts_are_rosbags_standard_ones() -> None:
    """The md5sums and layouts ``platforms.fast`` trusts are those of rosbags' Noetic and Humble stores."""
    from rosbags.typesys import Stores, get_typestore

    from pvreplay.io.messages.platforms import fast

    noetic, humble = get_typestore(Stores.ROS1_NOETIC), get_typestore(Stores.ROS2_HUMBLE)
    for name, (md5, fields, _, _) in fast.LAYOUTS.items():
        assert noetic.generate_msgdef(name)[1] == md5, name
        assert fast._key(list(humble.fielddefs[name][1])) == fast._key(fields), name
    assert noetic.generate_msgdef(fast.FLOAT32)[1] == fast._FLOAT32_MD5
    for name, fields in fast._NESTED.items():
        assert fast._key(list(humble.fielddefs[name][1])) == fast._key(fields), name


def test_px4_clock_offset_is_shown_by_info(known_logs: dict[str, Path]) -> None:
    from pvreplay.commands.info import inspect_log
    from tests.platform_logs import BOOT_NS, LATENCY_NS

    info = inspect_log(known_logs["px4"]).as_json()
    assert info["profile"]["clock_offset_ns"] == BOOT_NS + LATENCY_NS
    assert inspect_log(known_logs["dji_osdk3"]).as_json()["profile"]["clock_offset_ns"] is None


def test_position_setpoints_are_named_and_left_out(
    known_logs: dict[str, Path], tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """DJI setpoints in horizontal-position mode: their vx, vy are NaN, counted and warned about once."""
    from pvreplay.io.formats.open import open_log
    from pvreplay.io.write.logs import open_writer

    joy = "/dji_sdk/flight_control_setpoint_generic"
    out = tmp_path / "position.bag"
    with open_log(known_logs["dji_osdk3"]) as reader, open_writer(out, "ros1") as w:
        topics = {t.name: t for t in reader.topics()}
        channels = {}
        for raw in reader.messages(list(topics)):
            if raw.topic == joy:
                flag = 0x80 | 0x00 | 0x08  # horizontal position, vertical velocity, yaw rate, ground
                axes = np.array([1.0, 2.0, 0.05, 0.1, float(flag)], dtype=np.float32)
                w.add_message(
                    joy,
                    "sensor_msgs/Joy",
                    raw.log_time_ns,
                    {"header": {"stamp": raw.log_time_ns}, "axes": axes},
                )
                continue
            if raw.topic not in channels:
                channels[raw.topic] = w._channel(raw.topic, _store_name(topics[raw.topic].msgtype))
            w._emit(channels[raw.topic], raw.log_time_ns, bytes(raw.data))
    with caplog.at_level("WARNING"), FrameSource(out) as source:
        frames = list(source)
        stats = source.stats
    cmds = [f.cmd for f in frames if f.cmd is not None]
    assert cmds and all(math.isnan(c.vx) and math.isnan(c.vy) for c in cmds)
    assert all(abs(c.vz - 0.05) < 1e-6 and abs(c.wz - 0.1) < 1e-6 for c in cmds)
    assert stats is not None and stats.setpoint_kinds == {"horizontal position": stats.cmd_messages}
    assert "not velocity setpoints in every axis (" in caplog.text and "horizontal position" in caplog.text


@pytest.mark.parametrize("platform", ["dji_osdk3", "psdk"])
def test_fast_joy_setpoints_equal_the_generic_path(known_logs: dict[str, Path], platform: str) -> None:
    import dataclasses

    from pvreplay.io.formats.open import open_log
    from pvreplay.io.messages.decoder import MessageDecoder
    from pvreplay.io.messages.platforms.base import Clock
    from pvreplay.io.stream.assemble import setpoint_reader

    with FrameSource(known_logs[platform]) as source:
        spec, topic = source.selection.command, source.selection.cmd
    assert spec is not None and spec.from_axes is not None and topic is not None
    with open_log(known_logs[platform]) as reader:
        decoder = MessageDecoder(reader.topics())
        fast = setpoint_reader(spec, decoder, Clock())
        generic = setpoint_reader(dataclasses.replace(spec, from_axes=None), decoder, Clock())
        points = [(fast(raw), generic(raw)) for raw in reader.messages([topic])]
    assert points and all(a == b for a, b in points)


def test_sweep_reads_a_platform_log_through_its_profile(tmp_path: Path) -> None:
    """``sweep`` reads through io/stream/frames.py: a PX4 log's rows have odometry and the flown commands."""
    from pvreplay.commands import sweep as sweeper

    grid = tmp_path / "grid.toml"
    grid.write_text("servo.vx_max = [0.3, 0.4]\n", encoding="utf-8")
    from tests.platform_logs import read_sample

    log = write_platform(read_sample(), "px4", tmp_path / "px4.mcap")
    result = sweeper.sweep([log], grid, tmp_path / "out", keep_frames=False, preset="sim")
    assert not result.failures and len(result.rows) == 2
    for row in result.rows:  # every frame had odometry, and the flown setpoints were compared
        assert row["n_no_odom"] == 0 and row["n_ok"] >= 135
        assert row["div_nu_ref_u_n"] >= row["n_ok"] - 1 and math.isfinite(row["div_nu_ref_u_rms"])


def test_px4_topic_names_of_every_release() -> None:
    """v1.13 (microRTPS), v1.14+ (uXRCE-DDS), v1.16's _v<N> suffixes and a namespace are all recognised."""
    odom, sp = "px4_msgs/msg/VehicleOdometry", "px4_msgs/msg/TrajectorySetpoint"
    image = _t("/camera/color/image_raw", "sensor_msgs/msg/Image")
    for o, c in (
        ("/fmu/vehicle_odometry/out", "/fmu/trajectory_setpoint/in"),
        ("/fmu/out/vehicle_odometry", "/fmu/in/trajectory_setpoint"),
        ("/fmu/out/vehicle_odometry_v1", "/fmu/in/trajectory_setpoint_v1"),
        ("/px4_1/fmu/out/vehicle_odometry", "/px4_1/fmu/in/trajectory_setpoint"),
    ):
        sel = select_topics([image, _t(o, odom), _t(c, sp)])
        assert (sel.profile, sel.odom, sel.cmd) == ("px4", o, c)


def test_info_names_the_parts_and_what_each_gives(known_logs: dict[str, Path]) -> None:
    from pvreplay.commands.info import inspect_log

    profile = inspect_log(known_logs["dji_osdk3"]).as_json()["profile"]
    assert profile["odom_topics"][0] == "/dji_sdk/attitude"
    assert profile["providers"] == {
        "yaw": "/dji_sdk/attitude",
        "z": "/dji_sdk/height_above_takeoff",
        "xy": "/dji_sdk/local_position",
        "lin_world": "/dji_sdk/velocity",
        "ang_body": "/dji_sdk/imu",
    }
