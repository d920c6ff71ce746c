"""Any robot that records ``PoseStamped`` / ``PoseWithCovarianceStamped`` and ``TwistStamped``.

The pose is taken as world ENU (REP 103), the twist as body FLU (REP 105's convention for
a twist beside a pose; a world-frame twist needs the configuration's ``[topics.odom]``
mapping). Topics whose names say they are a setpoint, a command or the simulator's truth
are not odometry.
"""

from __future__ import annotations

from typing import Any

from pvreplay.io.messages.platforms.base import (
    Clock,
    PartSpec,
    Profile,
    Values,
    header_stamp,
    numbers_as,
    quat_xyzw,
    vec3,
)
from pvreplay.io.messages.platforms.frames import yaw_of
from pvreplay.records import RawMessage

#: Names that are not telemetry (setpoints, commands, the simulator's truth).
_NOT_ODOM = r"^(?!.*(setpoint|cmd|command|goal|target|/pvreplay/|velocityControl))"


def _pose(msg: Any, raw: RawMessage, clock: Clock) -> tuple[int, Values]:
    pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
    x, y, z = vec3(pose.position)
    return header_stamp(msg, raw), {"xy": (x, y), "z": (z,), "yaw": (yaw_of(*quat_xyzw(pose.orientation)),)}


def _twist(msg: Any, raw: RawMessage, clock: Clock) -> tuple[int, Values]:
    return header_stamp(msg, raw), {"lin_body": vec3(msg.twist.linear), "ang_body": vec3(msg.twist.angular)}


PROFILE = Profile(
    key="pose_twist",
    title="PoseStamped + TwistStamped",
    parts=(
        PartSpec(
            "pose",
            (_NOT_ODOM + ".*pose.*$", _NOT_ODOM),
            frozenset({"geometry_msgs/PoseStamped", "geometry_msgs/PoseWithCovarianceStamped"}),
            ("xy", "z", "yaw"),
            _pose,
            "pose world ENU",
            numbers_as("xy", "z", "yaw"),
        ),
        PartSpec(
            "twist",
            (_NOT_ODOM + ".*(vel|twist).*$", _NOT_ODOM),
            frozenset({"geometry_msgs/TwistStamped"}),
            ("lin_body", "ang_body"),
            _twist,
            "twist body FLU",
            numbers_as("lin_body", "ang_body"),
        ),
    ),
    commands=(),
    source="REP 103 / REP 105",
)
