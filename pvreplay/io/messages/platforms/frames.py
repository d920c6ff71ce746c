"""Frame conversions every platform profile uses (one place, as MAVROS keeps its ``frame_tf.hpp``).

pvreplay's conventions (DESIGN "Frames and conventions"): world ENU (z up), body FLU
(x forward, y left, z up), yaw about z up from the world x axis, roll and pitch taken as zero.
Platforms that record NED (PX4) or FRD (PX4, DJI's flight controller) are converted here:
NED -> ENU is ``(y, x, -z)``, FRD -> FLU is ``(x, -y, -z)`` (MAVROS
``mavros/src/lib/ftf_frame_conversions.cpp``, ``transform_frame_ned_enu`` and
``transform_frame_aircraft_baselink``).
"""

from __future__ import annotations

import math


def yaw_of(x: float, y: float, z: float, w: float) -> float:
    """Yaw of a quaternion in the ZYX (yaw-pitch-roll) convention."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def ned_to_enu(x: float, y: float, z: float) -> tuple[float, float, float]:
    """A vector in a North-East-Down frame as East-North-Up."""
    return y, x, -z


def frd_to_flu(x: float, y: float, z: float) -> tuple[float, float, float]:
    """A vector in a Forward-Right-Down body frame as Forward-Left-Up."""
    return x, -y, -z


def yaw_ned_to_enu(yaw_ned: float) -> float:
    """A heading from north, clockwise (NED, FRD body) as yaw from east, anticlockwise (ENU, FLU)."""
    return wrap(math.pi / 2.0 - yaw_ned)


def yaw_frd_ned_quaternion(w: float, x: float, y: float, z: float) -> float:
    """ENU yaw of the FLU body from a quaternion FRD body -> NED world (w first, as PX4 writes it)."""
    return yaw_ned_to_enu(yaw_of(x, y, z, w))


def world_to_body(vx: float, vy: float, yaw: float) -> tuple[float, float]:
    """A horizontal world (ENU) vector in the yaw-rotated body frame (roll, pitch zero)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return c * vx + s * vy, -s * vx + c * vy


def body_to_world(u: float, v: float, yaw: float) -> tuple[float, float]:
    """The inverse of ``world_to_body``."""
    c, s = math.cos(yaw), math.sin(yaw)
    return c * u - s * v, s * u + c * v


def wrap(angle: float) -> float:
    """Angle to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
