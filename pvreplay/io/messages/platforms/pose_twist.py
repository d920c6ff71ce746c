"""Any robot that records ``PoseStamped`` / ``PoseWithCovarianceStamped`` and ``TwistStamped``.

The pose is taken as world ENU (REP 103), the twist as body FLU (REP 105's convention for
a twist beside a pose; a world-frame twist needs the configuration's ``[topics.odom]``
mapping). Topics whose names say they are a setpoint, a command or the simulator's truth
are not odometry.
"""

from __future__ import annotations

from pvreplay.io.messages.platforms.base import PartSpec, Profile, numbers_as, pose_enu, twist_body

#: Names that are not telemetry (setpoints, commands, the simulator's truth).
_NOT_ODOM = r"^(?!.*(setpoint|cmd|command|goal|target|/pvreplay/|velocityControl))"

PROFILE = Profile(
    key="pose_twist",
    title="PoseStamped + TwistStamped",
    parts=(
        PartSpec(
            "pose",
            (_NOT_ODOM + ".*pose.*$", _NOT_ODOM),
            frozenset({"geometry_msgs/PoseStamped", "geometry_msgs/PoseWithCovarianceStamped"}),
            ("xy", "z", "yaw"),
            pose_enu,
            "pose world ENU",
            numbers_as("xy", "z", "yaw"),
        ),
        PartSpec(
            "twist",
            (_NOT_ODOM + ".*(vel|twist).*$", _NOT_ODOM),
            frozenset({"geometry_msgs/TwistStamped"}),
            ("lin_body", "ang_body"),
            twist_body,
            "twist body FLU",
            numbers_as("lin_body", "ang_body"),
        ),
    ),
    commands=(),
    source="REP 103 / REP 105",
)
