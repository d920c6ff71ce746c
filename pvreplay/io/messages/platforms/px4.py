"""PX4 over ROS 2 (``px4_msgs``, uXRCE-DDS from v1.14, the microRTPS bridge in v1.13).

Conventions from github.com/PX4/px4_msgs (``msg/VehicleOdometry.msg`` and
``msg/TrajectorySetpoint.msg``, branches release/1.13 to release/1.16):

- ``VehicleOdometry`` (v1.14+): ``position`` float32[3] in ``pose_frame`` (1 NED, 2 FRD
  world), ``q`` float32[4] "rotation from FRD body frame to reference frame", **w first**
  (PX4's Quatf order), ``velocity`` in ``velocity_frame`` (1 NED, 2 FRD world, 3 FRD
  body), ``angular_velocity`` body FRD, ``timestamp`` uint64 microseconds since system
  start. v1.13 has ``x y z``, ``vx vy vz``, ``rollspeed pitchspeed yawspeed``,
  ``local_frame`` and ``velocity_frame`` (0 NED, 1 FRD world, 3 FRD body).
- ``TrajectorySetpoint`` (v1.14+): ``velocity`` float32[3] NED m/s, ``yawspeed`` rad/s
  about the NED z axis (down), "setting a value to NaN means the state should not be
  controlled"; v1.13 has ``vx vy vz``.
- Topic names: v1.13 ``/fmu/vehicle_odometry/out`` and ``/fmu/trajectory_setpoint/in``;
  v1.14+ ``/fmu/out/vehicle_odometry`` and ``/fmu/in/trajectory_setpoint``; from v1.16 a
  message whose ``MESSAGE_VERSION`` is above 0 gets a ``_v<N>`` suffix, so the names are
  matched with an optional one (and an optional namespace before ``/fmu``).

Converted: NED -> ENU ``(y, x, -z)``, FRD -> FLU ``(x, -y, -z)``, yaw = pi/2 - heading,
``r = -yawspeed``; the PX4 clock is mapped to log time by one offset, the minimum of
log time minus PX4 time over the first second of odometry (``base.Clock``,
``io.stream.assemble.measure_clock_offset``).
"""

from __future__ import annotations

import math
from typing import Any

from pvreplay.io.messages.platforms.base import Clock, CommandSpec, PartSpec, Profile, Setpoint, Values
from pvreplay.io.messages.platforms.frames import frd_to_flu, ned_to_enu, yaw_frd_ned_quaternion

_ODOM_NAMES = (r"(^|/)fmu/out/vehicle_odometry(_v\d+)?$", r"(^|/)fmu/vehicle_odometry/out(_v\d+)?$")
_SETPOINT_NAMES = (r"(^|/)fmu/in/trajectory_setpoint(_v\d+)?$", r"(^|/)fmu/trajectory_setpoint/in(_v\d+)?$")

#: velocity_frame values: v1.14+ 1 NED, 2 FRD world, 3 FRD body; v1.13 0 NED, 1 FRD world, 3 FRD body.
_BODY_FRD = 3


def _stamp(msg: Any, raw: Any, clock: Clock) -> int:
    us = int(msg.timestamp)
    return clock.to_log(us * 1000, raw.log_time_ns) if us else raw.log_time_ns


def _odometry(msg: Any, raw: Any, clock: Clock) -> tuple[int, Values]:
    if hasattr(msg, "position"):  # v1.14+
        px, py, pz = (float(v) for v in msg.position)
        vx, vy, vz = (float(v) for v in msg.velocity)
        wx, wy, wz = (float(v) for v in msg.angular_velocity)
        body = int(msg.velocity_frame) == _BODY_FRD
    else:  # v1.13
        px, py, pz = float(msg.x), float(msg.y), float(msg.z)
        vx, vy, vz = float(msg.vx), float(msg.vy), float(msg.vz)
        wx, wy, wz = float(msg.rollspeed), float(msg.pitchspeed), float(msg.yawspeed)
        body = int(msg.velocity_frame) == _BODY_FRD
    qw, qx, qy, qz = (float(v) for v in msg.q)  # w first (VehicleOdometry.msg, PX4 Quatf)
    values: Values = {
        "xy": ned_to_enu(px, py, pz)[:2],
        "z": (-pz,),
        "yaw": (yaw_frd_ned_quaternion(qw, qx, qy, qz),),
        "ang_body": frd_to_flu(wx, wy, wz),
    }
    if body:
        values["lin_body"] = frd_to_flu(vx, vy, vz)
    else:
        values["lin_world"] = ned_to_enu(vx, vy, vz)
    return _stamp(msg, raw, clock), values


def _setpoint(msg: Any, raw: Any, clock: Clock) -> Setpoint:
    if hasattr(msg, "velocity"):
        vn, ve, vd = (float(v) for v in msg.velocity)
    else:  # v1.13
        vn, ve, vd = float(msg.vx), float(msg.vy), float(msg.vz)
    yawspeed = float(msg.yawspeed)
    controlled = [not math.isnan(x) for x in (vn, ve, vd, yawspeed)]
    kind = "velocity"
    if not all(controlled):
        missing = [n for n, c in zip(("vx", "vy", "vz", "yawspeed"), controlled, strict=True) if not c]
        kind = "not controlled: " + ", ".join(missing)
    vx, vy, vz = ned_to_enu(vn, ve, vd)
    return Setpoint(_stamp(msg, raw, clock), raw.log_time_ns, vx, vy, vz, -yawspeed, True, kind)


PROFILE = Profile(
    key="px4",
    title="PX4 ROS 2 (px4_msgs)",
    parts=(
        PartSpec(
            "vehicle_odometry",
            _ODOM_NAMES,
            frozenset({"px4_msgs/VehicleOdometry"}),
            ("xy", "z", "yaw", "lin_body", "lin_world", "ang_body"),
            _odometry,
            "NED/FRD, q w first, velocity per velocity_frame, PX4 clock",
        ),
    ),
    commands=(
        CommandSpec(
            "trajectory_setpoint",
            _SETPOINT_NAMES,
            frozenset({"px4_msgs/TrajectorySetpoint"}),
            _setpoint,
            "NED velocity, r = -yawspeed, NaN = not controlled",
        ),
    ),
    source="github.com/PX4/px4_msgs release/1.13..1.16: msg/VehicleOdometry.msg, msg/TrajectorySetpoint.msg",
    own_clock=True,
)
