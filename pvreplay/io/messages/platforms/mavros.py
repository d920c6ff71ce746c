"""MAVROS 1 and 2 (``mavros`` plugins ``local_position``, ``setpoint_velocity``, ``setpoint_raw``).

Conventions from github.com/mavlink/mavros (branch ros2, ``mavros/src/plugins/local_position.cpp``,
``setpoint_velocity.cpp``, ``setpoint_raw.cpp``; MAVROS 1 on master publishes the same):

- ``local_position/pose`` geometry_msgs/PoseStamped: ENU position, orientation base_link ->
  ENU (frame_id ``map``);
- ``local_position/velocity_body`` TwistStamped: linear and angular in base_link (FLU);
- ``local_position/velocity_local`` TwistStamped: linear ENU (the frame_id says
  ``base_link`` but the values are ``enu_velocity``), angular ENU;
- ``local_position/odom`` nav_msgs/Odometry: pose ENU, twist base_link (REP 105), read by the
  plain Odometry path;
- ``setpoint_velocity/cmd_vel`` TwistStamped: ENU (``mav_frame`` LOCAL_NED by default; the
  plugin converts ENU -> NED), yaw rate about z up;
- ``setpoint_raw/local`` mavros_msgs/PositionTarget: ``coordinate_frame`` 1/7 local (ENU
  values) or 8/9 body (FLU values), ``type_mask`` bits 8/16/32 ignore vx/vy/vz and 2048 the
  yaw rate; ``yaw_rate`` about z up.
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
    numbers_as,
    pose_enu,
    twist_body,
    vec3,
)
from pvreplay.records import RawMessage

_NS = r"(^|/)mavros/"
_TWIST = frozenset({"geometry_msgs/TwistStamped"})

IGNORE_VX, IGNORE_VY, IGNORE_VZ, IGNORE_YAW_RATE = 8, 16, 32, 2048
_BODY_FRAMES = (8, 9)  # FRAME_BODY_NED, FRAME_BODY_OFFSET_NED (PositionTarget.msg)


def _velocity_local(msg: Any, raw: RawMessage, clock: Clock) -> tuple[int, Values]:
    return header_stamp(msg, raw), {"lin_world": vec3(msg.twist.linear)}


def _cmd_vel(msg: Any, raw: RawMessage, clock: Clock) -> Setpoint:
    vx, vy, vz = vec3(msg.twist.linear)
    return Setpoint(header_stamp(msg, raw), raw.log_time_ns, vx, vy, vz, float(msg.twist.angular.z), True)


def position_target(
    mask: int, frame: int, velocity: tuple[float, float, float], yaw_rate: float, t_ns: int, record_ns: int
) -> Setpoint:
    """A PositionTarget as velocities: the axes its ``type_mask`` ignores are NaN, and named."""
    vx, vy, vz = velocity
    ignored = []
    if mask & IGNORE_VX:
        vx = NAN
        ignored.append("vx")
    if mask & IGNORE_VY:
        vy = NAN
        ignored.append("vy")
    if mask & IGNORE_VZ:
        vz = NAN
        ignored.append("vz")
    if mask & IGNORE_YAW_RATE:
        yaw_rate = NAN
        ignored.append("yaw_rate")
    kind = "velocity" if not ignored else "type_mask ignores " + ", ".join(ignored)
    return Setpoint(t_ns, record_ns, vx, vy, vz, yaw_rate, frame not in _BODY_FRAMES, kind)


def _raw_local(msg: Any, raw: RawMessage, clock: Clock) -> Setpoint:
    return position_target(
        int(msg.type_mask),
        int(msg.coordinate_frame),
        vec3(msg.velocity),
        float(msg.yaw_rate),
        header_stamp(msg, raw),
        raw.log_time_ns,
    )


PROFILE = Profile(
    key="mavros",
    title="MAVROS (local_position)",
    parts=(
        PartSpec(
            "local_position/pose",
            (_NS + "local_position/pose$",),
            frozenset({"geometry_msgs/PoseStamped"}),
            ("xy", "z", "yaw"),
            pose_enu,
            "pose ENU",
            numbers_as("xy", "z", "yaw"),
        ),
        PartSpec(
            "local_position/velocity_body",
            (_NS + "local_position/velocity_body$",),
            _TWIST,
            ("lin_body", "ang_body"),
            twist_body,
            "twist body FLU",
            numbers_as("lin_body", "ang_body"),
        ),
        PartSpec(
            "local_position/velocity_local",
            (_NS + "local_position/velocity_local$",),
            _TWIST,
            ("lin_world",),
            _velocity_local,
            "linear ENU",
            numbers_as("lin_world", "skip3"),
        ),
    ),
    commands=(
        CommandSpec(
            "setpoint_raw/local",
            (_NS + "setpoint_raw/local$",),
            frozenset({"mavros_msgs/PositionTarget"}),
            _raw_local,
            "PositionTarget, type_mask and coordinate_frame decoded",
        ),
        CommandSpec(
            "setpoint_velocity/cmd_vel",
            (_NS + "setpoint_velocity/cmd_vel$",),
            _TWIST,
            _cmd_vel,
            "TwistStamped ENU",
        ),
    ),
    source=(
        "github.com/mavlink/mavros ros2: "
        "mavros/src/plugins/local_position.cpp, setpoint_velocity.cpp, setpoint_raw.cpp"
    ),
)

#: MAVROS's command topics, also used when its odometry is the plain local_position/odom.
COMMANDS = PROFILE.commands
