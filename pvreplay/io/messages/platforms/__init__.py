"""Platform profiles: what DJI, PX4, MAVROS and other platforms record, read in pvreplay's frames.

One module per platform (``dji_osdk3``, ``px4``, ``mavros``, ``pose_twist``); the frame
conversions they share are in ``frames``, the profile structure in ``base``. The authors'
bridge (``/dji_sdk/odometry`` + ``/m100/velocityControl``) and any ``nav_msgs/Odometry``
(REP 105) keep the single-topic path of ``io.messages.decoder`` (``bridge``). ``recognise``
tries the profiles in ``ORDER`` and returns the first whose parts cover the state.
"""

from __future__ import annotations

from collections.abc import Sequence

from pvreplay.io.messages.platforms import dji_osdk3, mavros, pose_twist, psdk, px4
from pvreplay.io.messages.platforms.base import Profile, Recognition, base_type, recognise_profile
from pvreplay.records import TopicInfo

#: The assembled profiles, in the order they are tried after the single-topic Odometry ones.
PROFILES: dict[str, Profile] = {
    p.key: p
    for p in (
        px4.PROFILE,
        dji_osdk3.PROFILE,
        dji_osdk3.PROFILE_4,
        psdk.PROFILE,
        mavros.PROFILE,
        pose_twist.PROFILE,
    )
}
#: Tried before a plain nav_msgs/Odometry topic (their platform records one only by accident).
BEFORE_ODOMETRY = ("px4", "dji_osdk3", "dji_osdk4", "psdk")
#: Tried when the log has no nav_msgs/Odometry topic.
AFTER_ODOMETRY = ("mavros", "pose_twist")

#: Types that look like odometry or a command: such topics pvreplay cannot use are warned about.
ODOM_LIKE_TYPES = frozenset(
    {
        "nav_msgs/Odometry",
        "geometry_msgs/PoseStamped",
        "geometry_msgs/PoseWithCovarianceStamped",
        "geometry_msgs/QuaternionStamped",
        "geometry_msgs/TwistStamped",
        "px4_msgs/VehicleOdometry",
        "px4_msgs/VehicleLocalPosition",
        "px4_msgs/VehicleAttitude",
        "mavros_msgs/PositionTarget",
        "px4_msgs/TrajectorySetpoint",
        "sensor_msgs/Joy",
        "psdk_interfaces/PositionFused",
    }
)


def recognise(topics: Sequence[TopicInfo], keys: Sequence[str]) -> Recognition | None:
    """The first profile of ``keys`` whose parts the log's topics cover, else None."""
    for key in keys:
        found = recognise_profile(PROFILES[key], topics)
        if found is not None:
            return found
    return None


def recognise_with(topics: Sequence[TopicInfo], topic: str) -> Recognition | None:
    """A profile one of whose parts is ``topic`` (``--odom-topic`` naming a part), else None."""
    for profile in PROFILES.values():
        found = recognise_profile(profile, topics)
        if found is not None and topic in found.topics:
            return found
    return None


__all__ = ["PROFILES", "Recognition", "base_type", "recognise", "recognise_with"]
