"""DJI Onboard-SDK-ROS 3.x (ROS 1 package ``dji_sdk``): the topics DJI's own node publishes.

Conventions from DJI's sources (github.com/dji-sdk/Onboard-SDK-ROS, branch 3.8,
``dji_sdk/src/modules/dji_sdk_node_publisher.cpp`` and ``dji_sdk_node_control.cpp``):

- ``dji_sdk/attitude`` geometry_msgs/QuaternionStamped, "the rotation from body_FLU to
  ground_ENU" (frame_id ``body_FLU``), 100 Hz by default;
- ``dji_sdk/velocity`` geometry_msgs/Vector3Stamped, frame_id ``ground_ENU`` ("x, y are
  swapped from NE to EN", z up), 50 Hz;
- ``dji_sdk/local_position`` geometry_msgs/PointStamped, ENU metres from the reference set
  by ``set_local_pos_ref`` (REP 103), 50 Hz;
- ``dji_sdk/height_above_takeoff`` std_msgs/Float32 (no header: its record time is its
  time), the fused height, which the authors' bridge takes as z;
- ``dji_sdk/imu`` sensor_msgs/Imu, frame_id ``body_FLU`` (rates y and z negated from FRD),
  and ``dji_sdk/angular_velocity_fused`` Vector3Stamped body FLU;
- control ``dji_sdk/flight_control_setpoint_generic`` sensor_msgs/Joy with axes
  ``[x, y, z, yaw, flag]``: flag & 0xC0 horizontal mode (0x40 velocity, 0x80 position,
  0x00 angle, 0xC0 angular rate), & 0x30 vertical (0x00 velocity, 0x10 position, 0x20
  thrust), & 0x08 yaw (0x08 rate, 0x00 angle), & 0x06 frame (0x02 body, 0x00 ground),
  & 0x01 stable. In the ground frame x is east and y north (``xCmd = ySP; yCmd = xSP``),
  in the body frame y is left (``yCmd = -ySP``); the yaw rate is rad/s anticlockwise
  (``yawCmd = RAD2DEG(-yawSP)`` into the FC's clockwise degrees); z is up.
  ``flight_control_setpoint_ENUvelocity_yawrate`` (Joy ``[vx, vy, vz, yaw_rate]``, ground
  ENU) is the same with the flag fixed.
"""

from __future__ import annotations

from typing import Any

from pvreplay.io.messages.platforms.base import (
    NAN,
    Clock,
    CommandSpec,
    PartSpec,
    Profile,
    Setpoint,
    Values,
    header_stamp,
    imu_rates,
    numbers_as,
    quaternion_yaw,
    vec3,
    vector_as,
)
from pvreplay.records import RawMessage

_NS = r"(^|/)dji_sdk/"

HORIZONTAL_MASK, HORIZONTAL_VELOCITY, HORIZONTAL_POSITION = 0xC0, 0x40, 0x80
VERTICAL_MASK, VERTICAL_VELOCITY, VERTICAL_POSITION = 0x30, 0x00, 0x10
YAW_RATE = 0x08
FRAME_MASK, FRAME_BODY = 0x06, 0x02
_HORIZONTAL = {
    0x00: "horizontal angle",
    0x40: "horizontal velocity",
    0x80: "horizontal position",
    0xC0: "horizontal angular rate",
}
_VERTICAL = {
    0x00: "vertical velocity",
    0x10: "vertical position",
    0x20: "vertical thrust",
    0x30: "vertical (reserved)",
}


def _local_position(msg: Any, raw: RawMessage, clock: Clock) -> tuple[int, Values]:
    x, y, z = vec3(msg.point)
    return header_stamp(msg, raw), {"xy": (x, y), "z": (z,)}


def _height(msg: Any, raw: RawMessage, clock: Clock) -> tuple[int, Values]:
    return raw.log_time_ns, {"z": (float(msg.data),)}  # std_msgs/Float32: no header


def decode_flag(flag: int) -> dict[str, Any]:
    """The modes of a DJI control flag byte (``dji_sdk_node_control.cpp``, ``flightControl``)."""
    return {
        "horizontal": _HORIZONTAL[flag & HORIZONTAL_MASK],
        "vertical": _VERTICAL[flag & VERTICAL_MASK],
        "yaw": "yaw rate" if flag & YAW_RATE else "yaw angle",
        "frame": "body" if (flag & FRAME_MASK) == FRAME_BODY else "ground",
        "stable": bool(flag & 0x01),
    }


def joy_setpoint(axes: tuple[float, ...], flag: int, t_ns: int, record_ns: int) -> Setpoint:
    """A generic DJI setpoint as velocities; axes not commanding a velocity are NaN and named."""
    x, y, z, yaw = axes[0], axes[1], axes[2], axes[3]
    modes = decode_flag(flag)
    other: list[str] = []
    if flag & HORIZONTAL_MASK == HORIZONTAL_VELOCITY:
        vx, vy = x, y
    else:
        vx = vy = NAN
        other.append(modes["horizontal"])
    if flag & VERTICAL_MASK == VERTICAL_VELOCITY:
        vz = z
    else:
        vz = NAN
        other.append(modes["vertical"])
    if flag & YAW_RATE:
        wz = yaw
    else:
        wz = NAN
        other.append("yaw angle")
    world = modes["frame"] == "ground"
    return Setpoint(t_ns, record_ns, vx, vy, vz, wz, world, "velocity" if not other else ", ".join(other))


def _generic_axes(t_ns: int, record_ns: int, axes: tuple[float, ...]) -> Setpoint:
    if len(axes) < 5:
        raise ValueError(f"a generic setpoint has 5 axes [x, y, z, yaw, flag], this one {len(axes)}")
    return joy_setpoint(axes, int(axes[4]) & 0xFF, t_ns or record_ns, record_ns)


def _generic(msg: Any, raw: RawMessage, clock: Clock) -> Setpoint:
    return _generic_axes(header_stamp(msg, raw), raw.log_time_ns, tuple(float(a) for a in msg.axes))


def _enu_axes(t_ns: int, record_ns: int, axes: tuple[float, ...]) -> Setpoint:
    if len(axes) < 4:
        raise ValueError(f"an ENU velocity setpoint has 4 axes [vx, vy, vz, yaw_rate], this one {len(axes)}")
    flag = HORIZONTAL_VELOCITY | VERTICAL_VELOCITY | YAW_RATE
    return joy_setpoint(axes, flag, t_ns or record_ns, record_ns)


def _enu_velocity(msg: Any, raw: RawMessage, clock: Clock) -> Setpoint:
    return _enu_axes(header_stamp(msg, raw), raw.log_time_ns, tuple(float(a) for a in msg.axes))


_QUAT = frozenset({"geometry_msgs/QuaternionStamped"})
_VEC3 = frozenset({"geometry_msgs/Vector3Stamped"})
_JOY = frozenset({"sensor_msgs/Joy"})


def _parts(ns: str) -> tuple[PartSpec, ...]:
    """The telemetry topics under ``ns`` (3.x ``dji_sdk/``; 4.x ``dji_osdk_ros/``, same frames)."""
    return (
        PartSpec(
            "attitude",
            (ns + "attitude$",),
            _QUAT,
            ("yaw",),
            quaternion_yaw,
            "yaw, FLU -> ENU",
            numbers_as("yaw"),
        ),
        PartSpec(
            "height_above_takeoff",
            (ns + "height_above_takeoff$",),
            frozenset({"std_msgs/Float32"}),
            ("z",),
            _height,
            "z, no header: log time",
            numbers_as("z"),
        ),
        PartSpec(
            "local_position",
            (ns + "local_position$",),
            frozenset({"geometry_msgs/PointStamped"}),
            ("xy", "z"),
            _local_position,
            "x y (z) ENU",
            numbers_as("xy", "z"),
        ),
        PartSpec(
            "velocity",
            (ns + "velocity$",),
            _VEC3,
            ("lin_world",),
            vector_as("lin_world"),
            "velocity ground ENU",
            numbers_as("lin_world"),
        ),
        PartSpec(
            "imu",
            (ns + "imu$",),
            frozenset({"sensor_msgs/Imu"}),
            ("ang_body",),
            imu_rates,
            "rates body FLU",
            numbers_as("ang_body"),
        ),
        PartSpec(
            "angular_velocity_fused",
            (ns + "angular_velocity_fused$",),
            _VEC3,
            ("ang_body",),
            vector_as("ang_body"),
            "rates body FLU",
            numbers_as("ang_body"),
        ),
    )


PROFILE = Profile(
    key="dji_osdk3",
    title="DJI Onboard-SDK-ROS 3.x (dji_sdk)",
    parts=_parts(_NS),
    commands=(
        CommandSpec(
            "flight_control_setpoint_generic",
            (_NS + "flight_control_setpoint_generic$",),
            _JOY,
            _generic,
            "Joy [x, y, z, yaw, flag], flag decoded",
            _generic_axes,
        ),
        CommandSpec(
            "flight_control_setpoint_ENUvelocity_yawrate",
            (_NS + "flight_control_setpoint_ENUvelocity_yawrate$",),
            _JOY,
            _enu_velocity,
            "Joy [vx, vy, vz, yaw_rate] ground ENU",
            _enu_axes,
        ),
    ),
    source=(
        "github.com/dji-sdk/Onboard-SDK-ROS 3.8: "
        "dji_sdk/src/modules/dji_sdk_node_publisher.cpp, dji_sdk_node_control.cpp"
    ),
)


#: DJI OSDK-ROS 4.x (package ``dji_osdk_ros``, github.com/dji-sdk/Onboard-SDK-ROS master 4.1.0,
#: ``src/dji_osdk_ros/modules/dji_vehicle_node_publisher.cpp``): the same telemetry and frames
#: as 3.x under ``dji_osdk_ros/``; flight control is by services (``flight_task_control``,
#: joystick actions), which a bag does not record, so no command topic.
PROFILE_4 = Profile(
    key="dji_osdk4",
    title="DJI OSDK-ROS 4.x (dji_osdk_ros)",
    parts=_parts(r"(^|/)dji_osdk_ros/"),
    commands=(),
    source=(
        "github.com/dji-sdk/Onboard-SDK-ROS 4.1.0: src/dji_osdk_ros/modules/dji_vehicle_node_publisher.cpp"
    ),
)
