"""DJI Payload-SDK over ROS 2 (``psdk_ros2``'s ``psdk_wrapper``, messages ``psdk_interfaces``).

Conventions from github.com/umdlife/psdk_ros2 (053f3577), ``psdk_wrapper/src/modules/telemetry.cpp``
and ``flight_control.cpp``, which follow REP 103:

- ``psdk_ros2/attitude`` QuaternionStamped: DJI's FRD -> NED quaternion "transformed in FLU
  in body frame wrt. to a ENU ground coordinate frame";
- ``psdk_ros2/velocity_ground_fused`` Vector3Stamped: ENU ("Original DJI twist msg is given
  as NEU", x and y swapped);
- ``psdk_ros2/position_fused`` psdk_interfaces/PositionFused: ``position`` ENU (from DJI's NED);
- ``psdk_ros2/angular_rate_body_raw`` Vector3Stamped and ``psdk_ros2/imu``: body FLU rates;
- setpoints (sensor_msgs/Joy): ``flight_control_setpoint_ENUvelocity_yawrate``
  ``[vx, vy, vz, yaw_rate]`` ground ENU, ``flight_control_setpoint_FLUvelocity_yawrate`` the
  same in the body FLU, yaw rate rad/s about z up (``yaw_cmd = rad_to_deg(-yaw_setpoint)``
  into DJI's FRD); ``flight_control_setpoint_ENUposition_yaw`` is a position setpoint (named,
  left out of the divergence). The generic setpoint is not implemented by the wrapper.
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

_NS = r"(^|/)psdk_ros2/"
_VEC3 = frozenset({"geometry_msgs/Vector3Stamped"})
_JOY = frozenset({"sensor_msgs/Joy"})


def _position(msg: Any, raw: RawMessage, clock: Clock) -> tuple[int, Values]:
    x, y, z = vec3(msg.position)
    return header_stamp(msg, raw), {"xy": (x, y), "z": (z,)}


def _axes(msg: Any) -> tuple[float, ...]:
    axes = tuple(float(a) for a in msg.axes)
    if len(axes) < 4:
        raise ValueError(f"a setpoint has 4 axes [x, y, z, yaw], this one {len(axes)}")
    return axes


def _velocity_axes(world: bool) -> Any:
    def convert(t_ns: int, record_ns: int, axes: tuple[float, ...]) -> Setpoint:
        if len(axes) < 4:
            raise ValueError(f"a velocity setpoint has 4 axes [vx, vy, vz, yaw_rate], this one {len(axes)}")
        x, y, z, r = axes[:4]
        return Setpoint(t_ns or record_ns, record_ns, x, y, z, r, world)

    return convert


def _enu_velocity(msg: Any, raw: RawMessage, clock: Clock) -> Setpoint:
    return _velocity_axes(True)(header_stamp(msg, raw), raw.log_time_ns, _axes(msg))


def _flu_velocity(msg: Any, raw: RawMessage, clock: Clock) -> Setpoint:
    return _velocity_axes(False)(header_stamp(msg, raw), raw.log_time_ns, _axes(msg))


def _position_yaw(msg: Any, raw: RawMessage, clock: Clock) -> Setpoint:
    _axes(msg)
    return Setpoint(header_stamp(msg, raw), raw.log_time_ns, NAN, NAN, NAN, NAN, True, "ENU position and yaw")


PROFILE = Profile(
    key="psdk",
    title="DJI PSDK ROS 2 (psdk_ros2)",
    parts=(
        PartSpec(
            "attitude",
            (_NS + "attitude$",),
            frozenset({"geometry_msgs/QuaternionStamped"}),
            ("yaw",),
            quaternion_yaw,
            "yaw, FLU -> ENU",
            numbers_as("yaw"),
        ),
        PartSpec(
            "position_fused",
            (_NS + "position_fused$",),
            frozenset({"psdk_interfaces/PositionFused"}),
            ("xy", "z"),
            _position,
            "position ENU",
        ),
        PartSpec(
            "velocity_ground_fused",
            (_NS + "velocity_ground_fused$",),
            _VEC3,
            ("lin_world",),
            vector_as("lin_world"),
            "velocity ENU",
            numbers_as("lin_world"),
        ),
        PartSpec(
            "angular_rate_body_raw",
            (_NS + "angular_rate_body_raw$",),
            _VEC3,
            ("ang_body",),
            vector_as("ang_body"),
            "rates body FLU",
            numbers_as("ang_body"),
        ),
        PartSpec(
            "imu",
            (_NS + "imu$",),
            frozenset({"sensor_msgs/Imu"}),
            ("ang_body",),
            imu_rates,
            "rates body FLU",
            numbers_as("ang_body"),
        ),
    ),
    commands=(
        CommandSpec(
            "flight_control_setpoint_ENUvelocity_yawrate",
            (_NS + "flight_control_setpoint_ENUvelocity_yawrate$",),
            _JOY,
            _enu_velocity,
            "Joy [vx, vy, vz, yaw_rate] ground ENU",
            _velocity_axes(True),
        ),
        CommandSpec(
            "flight_control_setpoint_FLUvelocity_yawrate",
            (_NS + "flight_control_setpoint_FLUvelocity_yawrate$",),
            _JOY,
            _flu_velocity,
            "Joy [vx, vy, vz, yaw_rate] body FLU",
            _velocity_axes(False),
        ),
        CommandSpec(
            "flight_control_setpoint_ENUposition_yaw",
            (_NS + "flight_control_setpoint_ENUposition_yaw$",),
            _JOY,
            _position_yaw,
            "Joy [x, y, z, yaw] position: named, not a velocity",
        ),
    ),
    source="github.com/umdlife/psdk_ros2: psdk_wrapper/src/modules/telemetry.cpp, flight_control.cpp",
)
