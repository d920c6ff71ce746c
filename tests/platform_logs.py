"""Logs of field platforms built for the tests from the platforms' real message definitions.

``rewrite_sample`` re-writes the bundled inspection flight (its camera images byte for
byte, its bridge odometry and flown commands converted) into the topics and frames a
platform records: DJI Onboard-SDK-ROS 3.x, PX4 ROS 2, MAVROS 1/2, PoseStamped + TwistStamped.
The conversions here are written from the platforms' sources independently of
``pvreplay.io.messages.platforms`` (the code under test), so a round trip checks both.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pvreplay.io.formats.open import open_log
from pvreplay.io.messages.decoder import MessageDecoder
from pvreplay.io.write.logs import LogWriter, open_writer
from pvreplay.records import CameraIntrinsics

DATA = Path(__file__).parent / "data" / "platforms"
SAMPLE = Path(__file__).resolve().parents[1] / "data" / "samples" / "inspection.mcap"
COLOR = "/camera/color/image_raw/compressed"
DEPTH = "/camera/aligned_depth_to_color/image_raw/compressedDepth"
INFO = "/camera/color/camera_info"
BRIDGE_ODOM = "/dji_sdk/odometry"
BRIDGE_CMD = "/m100/velocityControl"
PLATFORMS = ("dji_osdk3", "px4", "px4_v1_13", "mavros1", "mavros2", "pose_twist", "bridge")


def definition(package: str, name: str) -> str:
    return (DATA / package / "msg" / f"{name}.msg").read_text()


@dataclass
class Flight:
    """The sample's flight: odometry (world ENU, body FLU rates) and flown body commands, with the images."""

    t: np.ndarray  # odometry stamps ns
    pos: np.ndarray  # n x 3 ENU
    yaw: np.ndarray  # n
    vel_world: np.ndarray  # n x 3 ENU
    rates: np.ndarray  # n x 3 body FLU
    cmd_t: np.ndarray
    cmd_body: np.ndarray  # m x 4 (u, v, w, r)
    images: list[tuple[str, int, str, bytes]]  # topic, t, format, payload
    infos: list[tuple[int, CameraIntrinsics]]
    #: the log to copy the camera topics from as they are (streamed, for long flights), else ``images``
    source: Path | None = None

    def yaw_at(self, t_ns: int) -> float:
        unwrapped = np.unwrap(self.yaw)
        return float(np.interp(t_ns, self.t, unwrapped))

    def at(self, t_ns: int) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
        pos = np.array([np.interp(t_ns, self.t, self.pos[:, k]) for k in range(3)])
        vel = np.array([np.interp(t_ns, self.t, self.vel_world[:, k]) for k in range(3)])
        rates = np.array([np.interp(t_ns, self.t, self.rates[:, k]) for k in range(3)])
        return pos, self.yaw_at(t_ns), vel, rates


def read_sample(path: Path = SAMPLE) -> Flight:
    """The bridge layout's flight as arrays (its linear twist is world ENU); the images stay in ``path``."""
    with open_log(path) as reader:
        topics = reader.topics()
        dec = MessageDecoder(topics)
        t, pos, yaw, vel, rates, ct, cb = [], [], [], [], [], [], []
        images: list[tuple[str, int, str, bytes]] = []
        infos: list[tuple[int, CameraIntrinsics]] = []
        for raw in reader.messages([BRIDGE_ODOM, BRIDGE_CMD]):
            if raw.topic == BRIDGE_ODOM:
                m = dec.deserialize(raw)
                p, q, lin, ang = (
                    m.pose.pose.position,
                    m.pose.pose.orientation,
                    m.twist.twist.linear,
                    m.twist.twist.angular,
                )
                t.append(raw.log_time_ns)
                pos.append((p.x, p.y, p.z))
                yaw.append(math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2)))
                vel.append((lin.x, lin.y, lin.z))
                rates.append((ang.x, ang.y, ang.z))
            else:
                c = dec.twist(raw)
                ct.append(c.t_ns)
                cb.append((c.vx, c.vy, c.vz, c.wz))
    return Flight(
        np.array(t, dtype=np.int64),
        np.array(pos),
        np.array(yaw),
        np.array(vel),
        np.array(rates),
        np.array(ct, dtype=np.int64),
        np.array(cb),
        images,
        infos,
        path,
    )


def _copy_camera(source: Path, w: LogWriter) -> None:
    """Every image and camera-info message of ``source`` into ``w``, pixels byte for byte."""
    with open_log(source) as reader:
        topics = reader.topics()
        dec = MessageDecoder(topics)
        kinds = {t.name: t.msgtype.replace("/msg/", "/") for t in topics}
        wanted = [
            n
            for n, k in kinds.items()
            if k in ("sensor_msgs/Image", "sensor_msgs/CompressedImage", "sensor_msgs/CameraInfo")
        ]
        for raw in reader.messages(wanted):
            kind, t = kinds[raw.topic], raw.log_time_ns
            if kind == "sensor_msgs/CompressedImage":
                f = dec.compressed_fields(raw)
                w.add_compressed_bytes(raw.topic, t, f.format, bytes(f.data), frame_id=f.frame_id)
            elif kind == "sensor_msgs/Image":
                g = dec.image_fields(raw)
                w.add_image_bytes(
                    raw.topic,
                    t,
                    height=g.height,
                    width=g.width,
                    encoding=g.encoding,
                    step=g.step,
                    data=g.data,
                    frame_id=g.frame_id,
                )
            else:
                cam = dec.camera_info(raw)
                w.add_camera_info(
                    raw.topic,
                    t,
                    width=cam.width,
                    height=cam.height,
                    fx=cam.fx,
                    fy=cam.fy,
                    cx=cam.cx,
                    cy=cam.cy,
                )


def _quat_z(yaw: float) -> tuple[float, float, float, float]:
    """x, y, z, w of a rotation by ``yaw`` about z."""
    return 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)


def _quat_frd_ned(yaw_enu: float) -> tuple[float, float, float, float]:
    """w, x, y, z of the FRD body -> NED rotation of a level FLU body at ENU yaw (PX4 order)."""
    heading = math.pi / 2 - yaw_enu  # NED heading, clockwise from north
    return math.cos(heading / 2), 0.0, 0.0, math.sin(heading / 2)


def _stamped(t: int, frame_id: str = "") -> dict[str, object]:
    return {"header": {"stamp": int(t), "frame_id": frame_id}}


def _quaternion_stamped(w: LogWriter, topic: str, t: int, xyzw: tuple[float, ...], frame_id: str) -> None:
    x, y, z, qw = xyzw
    quaternion = {"x": x, "y": y, "z": z, "w": qw}
    w.add_message(
        topic, "geometry_msgs/QuaternionStamped", int(t), {**_stamped(t, frame_id), "quaternion": quaternion}
    )


def _vector3_stamped(w: LogWriter, topic: str, t: int, xyz: Iterable[float], frame_id: str) -> None:
    vector = dict(zip("xyz", xyz, strict=True))
    w.add_message(topic, "geometry_msgs/Vector3Stamped", int(t), {**_stamped(t, frame_id), "vector": vector})


def _pose(pos: Iterable[float], yaw: float) -> dict[str, object]:
    """A level pose at ``pos`` (ENU) and ``yaw``."""
    x, y, z, qw = _quat_z(yaw)
    return {"position": dict(zip("xyz", pos, strict=True)), "orientation": {"x": x, "y": y, "z": z, "w": qw}}


def _body_twist_stamped(
    w: LogWriter, topic: str, t: int, yaw: float, vel: np.ndarray, rates: Iterable[float]
) -> None:
    """The world velocity ``vel`` as a TwistStamped in the body (FLU) at ``yaw``, with the body ``rates``."""
    u = math.cos(yaw) * vel[0] + math.sin(yaw) * vel[1]
    v = -math.sin(yaw) * vel[0] + math.cos(yaw) * vel[1]
    twist = {"linear": {"x": u, "y": v, "z": vel[2]}, "angular": dict(zip("xyz", rates, strict=True))}
    w.add_message(topic, "geometry_msgs/TwistStamped", int(t), {**_stamped(t, "base_link"), "twist": twist})


def _joy(w: LogWriter, topic: str, t: int, axes: list[float]) -> None:
    w.add_message(topic, "sensor_msgs/Joy", int(t), {**_stamped(t), "axes": np.array(axes, dtype=np.float32)})


def _world(flight: Flight, i: int) -> tuple[float, float]:
    """The flown body command i in the world frame (ENU), by the yaw of its time."""
    u, v = flight.cmd_body[i, 0], flight.cmd_body[i, 1]
    yaw = flight.yaw_at(int(flight.cmd_t[i]))
    return math.cos(yaw) * u - math.sin(yaw) * v, math.sin(yaw) * u + math.cos(yaw) * v


def _grid(flight: Flight, hz: float, offset_ns: int) -> np.ndarray:
    step = int(1e9 / hz)
    return np.arange(int(flight.t[0]) + offset_ns, int(flight.t[-1]), step, dtype=np.int64)


def write_platform(flight: Flight, platform: str, path: Path, *, compress: bool = True) -> Path:
    """The flight as ``platform`` records it (one of ``PLATFORMS``); ``compress``: chunk compression."""
    fmt = {
        "dji_osdk3": "ros1",
        "dji_osdk4": "ros1",
        "mavros1": "ros1",
        "bridge": "ros1",
        "mavros2": "ros2-mcap",
    }.get(platform, "mcap")
    with open_writer(path, fmt, overwrite=True, compress_chunks=compress) as w:
        if flight.source is not None:
            _copy_camera(flight.source, w)
        for topic, t, form, payload in flight.images:
            w.add_compressed_bytes(topic, t, form, payload)
        for t, cam in flight.infos:
            w.add_camera_info(
                INFO, t, width=cam.width, height=cam.height, fx=cam.fx, fy=cam.fy, cx=cam.cx, cy=cam.cy
            )
        {
            "dji_osdk3": _dji,
            "dji_osdk4": _dji4,
            "psdk": _psdk,
            "pose_cov": _pose_cov,
            "px4": _px4,
            "px4_v1_13": _px4_13,
            "mavros1": _mavros,
            "mavros2": _mavros,
            "pose_twist": _pose_twist,
            "bridge": _bridge,
        }[platform](flight, w)
    return path


def _bridge(flight: Flight, w: LogWriter) -> None:
    for k, t in enumerate(flight.t):
        w.add_odometry(
            BRIDGE_ODOM,
            int(t),
            position=flight.pos[k],
            yaw=float(flight.yaw[k]),
            linear=flight.vel_world[k],
            angular=flight.rates[k],
        )
    for i, t in enumerate(flight.cmd_t):
        u, v, ww, r = flight.cmd_body[i]
        w.add_twist(BRIDGE_CMD, int(t), (u, v, ww), (0.0, 0.0, r))


def _psdk(flight: Flight, w: LogWriter) -> None:
    """psdk_ros2: attitude + rates 100 Hz, velocity and position fused 50 Hz, ENU velocity setpoints."""
    w.register_msg("psdk_interfaces/msg/PositionFused", definition("psdk_interfaces", "PositionFused"))
    add = w.add_message
    ns = "/psdk_ros2/"
    for t in _grid(flight, 100.0, 3_000_000):
        _, yaw, _, rates = flight.at(int(t))
        _quaternion_stamped(w, ns + "attitude", t, _quat_z(yaw), "psdk_base_link")
        _vector3_stamped(w, ns + "angular_rate_body_raw", t, rates, "psdk_base_link")
    for t in _grid(flight, 50.0, 7_000_000):
        pos, _, vel, _ = flight.at(int(t))
        _vector3_stamped(w, ns + "velocity_ground_fused", t, vel, "psdk_map_enu")
        add(
            ns + "position_fused",
            "psdk_interfaces/msg/PositionFused",
            int(t),
            {**_stamped(t, "psdk_map_enu"), "position": dict(zip("xyz", pos, strict=True))},
        )
    for i, t in enumerate(flight.cmd_t):
        ex, ny = _world(flight, i)
        axes = [ex, ny, float(flight.cmd_body[i, 2]), float(flight.cmd_body[i, 3])]
        _joy(w, ns + "flight_control_setpoint_ENUvelocity_yawrate", t, axes)


def _dji4(flight: Flight, w: LogWriter) -> None:
    """DJI OSDK-ROS 4.x: the 3.x telemetry under dji_osdk_ros/ (control is by services: no setpoint)."""
    _dji(flight, w, "/dji_osdk_ros/", setpoints=False)


def _dji(flight: Flight, w: LogWriter, ns: str = "/dji_sdk/", setpoints: bool = True) -> None:
    """DJI's node: attitude + imu at 100 Hz, velocity + local_position at 50 Hz, height headerless."""
    add = w.add_message
    for t in _grid(flight, 100.0, 3_000_000):
        _, yaw, _, rates = flight.at(int(t))
        x, y, z, qw = _quat_z(yaw)
        _quaternion_stamped(w, ns + "attitude", t, (x, y, z, qw), "body_FLU")
        add(
            ns + "imu",
            "sensor_msgs/Imu",
            int(t),
            {
                **_stamped(t, "body_FLU"),
                "orientation": {"x": x, "y": y, "z": z, "w": qw},
                "angular_velocity": dict(zip("xyz", rates, strict=True)),
            },
        )
    for t in _grid(flight, 50.0, 7_000_000):
        pos, _, vel, _ = flight.at(int(t))
        _vector3_stamped(w, ns + "velocity", t, vel, "ground_ENU")
        add(
            ns + "local_position",
            "geometry_msgs/PointStamped",
            int(t),
            {**_stamped(t, "/local"), "point": dict(zip("xyz", pos, strict=True))},
        )
        late = int(t) + 1_000_000  # logged 1 ms after the position; no header: its log time is its time
        add(ns + "height_above_takeoff", "std_msgs/Float32", late, {"data": float(flight.at(late)[0][2])})
    for i, t in enumerate(flight.cmd_t if setpoints else ()):
        ex, ny = _world(flight, i)
        flag = (
            0x40 | 0x00 | 0x08 | 0x00 | 0x01
        )  # horizontal velocity, vertical velocity, yaw rate, ground, stable
        axes = [ex, ny, float(flight.cmd_body[i, 2]), float(flight.cmd_body[i, 3]), float(flag)]
        _joy(w, "/dji_sdk/flight_control_setpoint_generic", t, axes)


BOOT_NS = 1_700_000_000_000_000_000 - 42_000_000_000  # the autopilot booted 42 s before the flight
LATENCY_NS = 0  # the DDS transport delay (the measured offset absorbs a constant one)


def _px4_types(w: LogWriter, package: str) -> None:
    for name in ("VehicleOdometry", "TrajectorySetpoint"):
        w.register_msg(f"px4_msgs/msg/{name}", definition(package, name))


def _px4(flight: Flight, w: LogWriter, v113: bool = False) -> None:
    """PX4's uXRCE-DDS topics: odometry NED/FRD (velocity NED) at 100 Hz, setpoints NED, PX4 clock."""
    _px4_types(w, "px4_msgs_v1_13" if v113 else "px4_msgs")
    add = w.add_message
    odom_topic = "/fmu/vehicle_odometry/out" if v113 else "/fmu/out/vehicle_odometry"
    sp_topic = "/fmu/trajectory_setpoint/in" if v113 else "/fmu/in/trajectory_setpoint"
    for t in _grid(flight, 100.0, 0):
        pos, yaw, vel, rates = flight.at(int(t))
        us = (int(t) - BOOT_NS) // 1000
        ned = (pos[1], pos[0], -pos[2])
        vned = (vel[1], vel[0], -vel[2])
        frd = (rates[0], -rates[1], -rates[2])
        q = _quat_frd_ned(yaw)
        if v113:
            msg = {
                "timestamp": us,
                "timestamp_sample": us,
                "local_frame": 0,
                "x": ned[0],
                "y": ned[1],
                "z": ned[2],
                "q": q,
                "velocity_frame": 0,
                "vx": vned[0],
                "vy": vned[1],
                "vz": vned[2],
                "rollspeed": frd[0],
                "pitchspeed": frd[1],
                "yawspeed": frd[2],
            }
        else:
            msg = {
                "timestamp": us,
                "timestamp_sample": us,
                "pose_frame": 1,
                "position": ned,
                "q": q,
                "velocity_frame": 1,
                "velocity": vned,
                "angular_velocity": frd,
            }
        add(odom_topic, "px4_msgs/msg/VehicleOdometry", int(t) + LATENCY_NS, _float32(msg))
    for i, t in enumerate(flight.cmd_t):
        ex, ny = _world(flight, i)
        us = (int(t) - BOOT_NS) // 1000
        vsp = (ny, ex, -float(flight.cmd_body[i, 2]))
        nan3 = (math.nan, math.nan, math.nan)
        if v113:
            msg = {
                "timestamp": us,
                "x": math.nan,
                "y": math.nan,
                "z": math.nan,
                "yaw": math.nan,
                "yawspeed": -float(flight.cmd_body[i, 3]),
                "vx": vsp[0],
                "vy": vsp[1],
                "vz": vsp[2],
                "acceleration": nan3,
                "jerk": nan3,
                "thrust": nan3,
            }
        else:
            msg = {
                "timestamp": us,
                "position": nan3,
                "velocity": vsp,
                "acceleration": nan3,
                "jerk": nan3,
                "yaw": math.nan,
                "yawspeed": -float(flight.cmd_body[i, 3]),
            }
        add(sp_topic, "px4_msgs/msg/TrajectorySetpoint", int(t) + LATENCY_NS, _float32(msg))


def _px4_13(flight: Flight, w: LogWriter) -> None:
    _px4(flight, w, v113=True)


def _float32(msg: dict[str, object]) -> dict[str, object]:
    return {k: (np.array(v, dtype=np.float32) if isinstance(v, tuple) else v) for k, v in msg.items()}


def _mavros(flight: Flight, w: LogWriter) -> None:
    """MAVROS: local_position/pose (ENU) at 30 Hz, velocity_body (FLU) at 50 Hz, setpoint_raw/local ENU."""
    w.register_msg("mavros_msgs/msg/PositionTarget", definition("mavros_msgs", "PositionTarget"))
    add = w.add_message
    for t in _grid(flight, 30.0, 4_000_000):
        pos, yaw, _, _ = flight.at(int(t))
        add(
            "/mavros/local_position/pose",
            "geometry_msgs/PoseStamped",
            int(t),
            {**_stamped(t, "map"), "pose": _pose(pos, yaw)},
        )
    for t in _grid(flight, 50.0, 9_000_000):
        _, yaw, vel, rates = flight.at(int(t))
        _body_twist_stamped(w, "/mavros/local_position/velocity_body", t, yaw, vel, rates)
        add(
            "/mavros/local_position/velocity_local",
            "geometry_msgs/TwistStamped",
            int(t),
            {**_stamped(t, "base_link"), "twist": {"linear": dict(zip("xyz", vel, strict=True))}},
        )
    mask = 1 | 2 | 4 | 64 | 128 | 256 | 1024  # position, acceleration and yaw ignored
    for i, t in enumerate(flight.cmd_t):
        ex, ny = _world(flight, i)
        add(
            "/mavros/setpoint_raw/local",
            "mavros_msgs/msg/PositionTarget",
            int(t),
            {
                **_stamped(t),
                "coordinate_frame": 1,
                "type_mask": mask,
                "velocity": {"x": ex, "y": ny, "z": float(flight.cmd_body[i, 2])},
                "yaw_rate": float(flight.cmd_body[i, 3]),
            },
        )


def _pose_cov(flight: Flight, w: LogWriter) -> None:
    """A robot recording PoseWithCovarianceStamped (world ENU) and TwistStamped (body FLU)."""
    _pose_twist(flight, w, covariance=True)


def _pose_twist(flight: Flight, w: LogWriter, covariance: bool = False) -> None:
    add = w.add_message
    for t in _grid(flight, 40.0, 2_000_000):
        pos, yaw, vel, rates = flight.at(int(t))
        pose = _pose(pos, yaw)
        if covariance:
            add(
                "/robot/pose",
                "geometry_msgs/PoseWithCovarianceStamped",
                int(t),
                {**_stamped(t, "map"), "pose": {"pose": pose}},
            )
        else:
            add("/robot/pose", "geometry_msgs/PoseStamped", int(t), {**_stamped(t, "map"), "pose": pose})
        _body_twist_stamped(w, "/robot/velocity", t, yaw, vel, rates)
    for i, t in enumerate(flight.cmd_t):
        u, v, ww, r = flight.cmd_body[i]
        w.add_twist("/cmd_vel", int(t), (u, v, ww), (0.0, 0.0, r))
