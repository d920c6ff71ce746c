"""Which topics feed the pipeline, and why.

Order of preference for each role (DESIGN, issue "Topic selection"): a topic named on the
command line; the reference topic names of the authors' setup (realsense-ros + DJI SDK);
the RealSense-viewer recording layout; then any topic of the right message type and
encoding (color vs depth told apart by the image encoding of the first message). Every
choice carries a human-readable reason that ``pvreplay info`` prints.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from pvreplay.errors import TopicError
from pvreplay.io.messages.platforms import (
    AFTER_ODOMETRY,
    BEFORE_ODOMETRY,
    ODOM_LIKE_TYPES,
    PROFILES,
    recognise,
    recognise_with,
)
from pvreplay.io.messages.platforms.base import CommandSpec, Recognition, find_topic, partial_match
from pvreplay.records import TopicInfo

ROLES = ("color", "depth", "odom", "camera_info", "cmd")

REFERENCE_TOPICS: dict[str, tuple[str, ...]] = {
    "color": (
        "/camera/color/image_raw",
        "/camera/color/image_raw/compressed",
        "/camera/color/image_rect_color",
        "/camera/color/image_rect_color/compressed",
    ),
    "depth": (
        "/camera/aligned_depth_to_color/image_raw",
        "/camera/aligned_depth_to_color/image_raw/compressedDepth",
        "/camera/depth/image_rect_raw",
        "/camera/depth/image_rect_raw/compressedDepth",
    ),
    "odom": ("/dji_sdk/odometry", "/odom", "/odometry"),
    "camera_info": ("/camera/color/camera_info", "/camera/aligned_depth_to_color/camera_info"),
    "cmd": ("/m100/velocityControl", "/cmd_vel"),
}

REALSENSE_PATTERNS: dict[str, re.Pattern[str]] = {
    "color": re.compile(r"^/device_\d+/sensor_\d+/Color_\d+/image/data$"),
    "depth": re.compile(r"^/device_\d+/sensor_\d+/Depth_\d+/image/data$"),
    "camera_info": re.compile(r"^/device_\d+/sensor_\d+/Color_\d+/info/camera_info$"),
}

IMAGE_TYPES = {"sensor_msgs/Image", "sensor_msgs/CompressedImage"}
TYPES: dict[str, set[str]] = {
    "color": IMAGE_TYPES,
    "depth": IMAGE_TYPES,
    "odom": {"nav_msgs/Odometry"},
    "camera_info": {"sensor_msgs/CameraInfo"},
    "cmd": {"geometry_msgs/TwistStamped", "geometry_msgs/Twist"},
}
#: Command types read through a platform profile's setpoint converter.
SETPOINT_TYPES = {"sensor_msgs/Joy", "px4_msgs/TrajectorySetpoint", "mavros_msgs/PositionTarget"}
#: Telemetry names, never a command: MAVROS's local_position/*, velocities, odometry, the truth.
_TELEMETRY = re.compile(r"(local_position|velocity_body|velocity_local|/velocity$|odom|/pose$|/pvreplay/)")
#: A MAVROS log: its commands are its setpoint topics, whatever carries its odometry.
_MAVROS = re.compile(r"(^|/)mavros/")

COLOR_ENCODINGS = {"bgr8", "rgb8", "bgra8", "rgba8", "mono8", "8uc3", "8uc1", "8uc4"}
DEPTH_ENCODINGS = {"16uc1", "mono16", "32fc1"}
_NOT_COLOR_WORDS = ("depth", "infra", "ir/", "mask", "disparity", "confidence", "overlay")

#: Returns the encoding (Image) or format (CompressedImage) of a topic's first message, or None.
ImageProbe = Callable[[TopicInfo], str | None]


def base_type(msgtype: str) -> str:
    """``sensor_msgs/msg/Image`` and ``sensor_msgs/Image`` both become ``sensor_msgs/Image``."""
    return msgtype.replace("/msg/", "/")


@dataclass(frozen=True, slots=True)
class Selection:
    """The chosen topic per role (None when the log has none) and the reason for each."""

    color: str | None = None
    depth: str | None = None
    odom: str | None = None
    camera_info: str | None = None
    cmd: str | None = None
    reasons: dict[str, str] = field(default_factory=dict)
    #: The platform profile recognised (``bridge``, ``odometry``, ``px4``, ``dji_osdk3``, ``mavros``, ...).
    profile: str = ""
    #: Odometry assembled from several topics (``odom`` is then the first of them), else None.
    recognition: Recognition | None = None
    #: The converter of the command topic when it is a platform setpoint, else None (a body-frame Twist).
    command: CommandSpec | None = None

    @property
    def odom_topics(self) -> tuple[str, ...]:
        """Every topic that makes the odometry."""
        if self.recognition is not None:
            return self.recognition.topics
        return (self.odom,) if self.odom else ()

    def as_dict(self) -> dict[str, str | None]:
        return {role: getattr(self, role) for role in ROLES}


def image_kind(encoding: str | None) -> str | None:
    """``color``, ``depth`` or None (unknown) for an Image encoding or CompressedImage format."""
    if encoding is None:
        return None
    text = encoding.lower()
    if "compresseddepth" in text:
        return "depth"
    first = text.split(";")[0].strip()
    if first in DEPTH_ENCODINGS:
        return "depth"
    if first in COLOR_ENCODINGS or first in ("jpeg", "jpg", "png") or "compressed" in text:
        return "color"
    return None


def _name_guess(name: str) -> str:
    lowered = name.lower()
    if "depth" in lowered:
        return "depth"
    if any(word in lowered for word in _NOT_COLOR_WORDS):
        return "other"
    return "color"


def _existing(topics: Sequence[TopicInfo], name: str, path: str | None) -> TopicInfo:
    found = next((t for t in topics if t.name == name), None)
    if found is None:
        listing = ", ".join(sorted({t.name for t in topics})) or "none"
        raise TopicError(f"topic {name!r} does not exist; topics in the log: {listing}", path=path)
    return found


def _pick_images(
    role: str, topics: Sequence[TopicInfo], probe: ImageProbe | None, taken: set[str]
) -> tuple[str, str] | None:
    """Choose an image topic for ``role`` by type and encoding, preferring the most messages."""
    candidates = [t for t in topics if base_type(t.msgtype) in IMAGE_TYPES and t.name not in taken]
    scored: list[tuple[int, int, str, str]] = []
    for topic in candidates:
        kind = image_kind(probe(topic)) if probe is not None and topic.count > 0 else None
        if kind is not None:
            if kind != role:
                continue
            why = "first message encoding is {}".format("depth" if role == "depth" else "color")
            rank = 0
        else:
            guess = _name_guess(topic.name)
            if guess != role:
                continue
            why = f"{base_type(topic.msgtype)} topic whose name suggests {role}"
            rank = 1
        if role == "depth" and "aligned" in topic.name:
            rank -= 1  # depth registered to the color image is what the extractor expects
        scored.append((rank, -topic.count, topic.name, why))
    if not scored:
        return None
    rank, _, name, why = min(scored)
    return name, f"by type and encoding: {why}"


def select_topics(
    topics: Sequence[TopicInfo],
    *,
    overrides: dict[str, str | None] | None = None,
    probe: ImageProbe | None = None,
    path: str | None = None,
    odom_mapping: Mapping[str, str] | None = None,
) -> Selection:
    """Choose the color, depth, odometry, camera-info and command topics of a log.

    Raises ``TopicError`` for an override naming a topic that does not exist. A log
    without any color topic yields ``color=None``; the caller decides whether that is
    fatal (``run``) or just reported (``info``).
    """
    given: dict[str, str] = {k: v for k, v in (overrides or {}).items() if v}
    unknown = set(given) - set(ROLES)
    if unknown:
        raise ValueError(f"unknown roles {sorted(unknown)}")
    chosen: dict[str, str | None] = {}
    reasons: dict[str, str] = {}
    names = {t.name for t in topics}
    platform = _Platform(topics, given.get("odom"), given.get("cmd"), path, odom_mapping)
    for role in ROLES:
        taken = {v for v in chosen.values() if v}
        if role in ("odom", "cmd") and platform.decides(role):
            chosen[role], reasons[role] = platform.pick(role)
            continue
        if role in given:
            topic = _existing(topics, given[role], path)
            if base_type(topic.msgtype) not in TYPES[role]:
                raise TopicError(
                    f"topic {topic.name!r} has type {topic.msgtype}, not usable as {role} "
                    f"(expected {' or '.join(sorted(TYPES[role]))})",
                    path=path,
                )
            chosen[role], reasons[role] = topic.name, "named on the command line"
            continue
        pick: tuple[str, str] | None = None
        for name in REFERENCE_TOPICS[role]:
            if name in names and name not in taken:
                topic = _existing(topics, name, path)
                if base_type(topic.msgtype) in TYPES[role]:
                    pick = (name, "reference topic name")
                    break
        if pick is None and role in REALSENSE_PATTERNS:
            matches = sorted(
                (t for t in topics if REALSENSE_PATTERNS[role].match(t.name) and t.name not in taken),
                key=lambda t: (-t.count, t.name),
            )
            if matches:
                pick = (matches[0].name, "RealSense recording layout")
        if pick is None:
            if role in ("color", "depth"):
                pick = _pick_images(role, topics, probe, taken)
            else:
                pick = _pick_by_type(role, topics, chosen.get("color"))
        chosen[role] = pick[0] if pick else None
        reasons[role] = pick[1] if pick else _missing_reason(role)
    profile = platform.profile
    if not profile and chosen.get("odom"):
        profile = "bridge" if chosen["odom"] == "/dji_sdk/odometry" else "odometry"
    return Selection(
        **chosen, reasons=reasons, profile=profile, recognition=platform.recognition, command=platform.command
    )


class _Platform:
    """The odometry and command a platform profile decides, for ``select_topics``.

    Order (DESIGN "Field platforms"): a topic named on the command line; the authors'
    bridge ``/dji_sdk/odometry``; PX4's and DJI's native topics; any nav_msgs/Odometry
    (REP 105); MAVROS's local_position pose and velocities; a PoseStamped beside a
    TwistStamped. A profile with setpoint topics takes its command from them only (a
    telemetry topic is never a command); the others leave the command to the generic rules.
    """

    def __init__(
        self,
        topics: Sequence[TopicInfo],
        odom: str | None,
        cmd: str | None,
        path: str | None,
        mapping: Mapping[str, str] | None = None,
    ) -> None:
        self.topics = topics
        self.path = path
        self.recognition: Recognition | None = None
        self.profile = ""
        self.command: CommandSpec | None = None
        self._odom: tuple[str | None, str] | None = None
        self._cmd: tuple[str | None, str] | None = None
        by_name = {t.name: t for t in topics}
        if mapping is not None and odom is None:
            from pvreplay.io.messages.platforms.mapping import recognise_mapping

            mapped = recognise_mapping(mapping, topics, path)
            self._use(mapped, mapped.describe_odom())
        elif odom is not None:
            topic = _existing(topics, odom, path)
            if base_type(topic.msgtype) not in TYPES["odom"]:
                found = recognise_with(topics, odom)
                if found is None:
                    raise TopicError(
                        f"topic {topic.name!r} has type {topic.msgtype}, not usable as odometry: pvreplay "
                        "reads nav_msgs/Odometry, or a platform profile's parts ("
                        + "; ".join(
                            f"{p.title}: {', '.join(s.what for s in p.parts)}" for p in PROFILES.values()
                        )
                        + ") when the log has all of them",
                        path=path,
                    )
                self._use(found, "named on the command line; " + found.describe_odom())
        else:
            reference = by_name.get("/dji_sdk/odometry")
            if reference is None or base_type(reference.msgtype) not in TYPES["odom"]:
                found = recognise(topics, BEFORE_ODOMETRY)
                if found is None and not any(base_type(t.msgtype) in TYPES["odom"] for t in topics):
                    found = recognise(topics, AFTER_ODOMETRY)
                if found is not None:
                    self._use(found, found.describe_odom())
        if cmd is not None:
            self._named_cmd(_existing(topics, cmd, path))
        elif self.recognition is None and any(_MAVROS.search(t.name) for t in topics):
            spec_topic = _first_command(topics, PROFILES["mavros"].commands)
            self.profile = self.profile or "mavros"
            if spec_topic is None:
                self._cmd = (
                    None,
                    "MAVROS: no setpoint topic (setpoint_raw/local, setpoint_velocity/cmd_vel)",
                )
            else:
                self.command = spec_topic[0]
                self._cmd = (spec_topic[1], f"MAVROS setpoint {spec_topic[1]} ({spec_topic[0].note})")

    def _use(self, found: Recognition, why: str) -> None:
        self.recognition = found
        self.profile = found.profile.key
        self._odom = (found.topics[0], why)
        if found.profile.commands and self._cmd is None:
            self.command = None if found.command is None else found.command[0]
            self._cmd = (None if found.command is None else found.command[1], found.describe_cmd())

    def _named_cmd(self, topic: TopicInfo) -> None:
        kind = base_type(topic.msgtype)
        self.command = None  # a plain Twist named over a profile's setpoint is read as a body Twist
        profiles = [self.recognition.profile] if self.recognition is not None else []
        profiles += list(PROFILES.values())
        for profile in profiles:
            for spec in profile.commands:
                if kind in spec.types and (
                    kind in SETPOINT_TYPES or find_topic([topic], spec.names, spec.types)
                ):
                    self.command = spec
                    self._cmd = (topic.name, f"named on the command line; {profile.title} {spec.note}")
                    return
        if kind not in TYPES["cmd"]:
            raise TopicError(
                f"topic {topic.name!r} has type {topic.msgtype}, not usable as cmd (expected "
                f"{' or '.join(sorted(TYPES['cmd'] | SETPOINT_TYPES))})",
                path=self.path,
            )
        self._cmd = (topic.name, "named on the command line")

    def decides(self, role: str) -> bool:
        return (self._odom if role == "odom" else self._cmd) is not None

    def pick(self, role: str) -> tuple[str | None, str]:
        got = self._odom if role == "odom" else self._cmd
        assert got is not None
        return got


def _first_command(
    topics: Sequence[TopicInfo], specs: Sequence[CommandSpec]
) -> tuple[CommandSpec, str] | None:
    for spec in specs:
        name = find_topic(topics, spec.names, spec.types)
        if name is not None:
            return spec, name
    return None


def _pick_by_type(role: str, topics: Sequence[TopicInfo], color: str | None) -> tuple[str, str] | None:
    candidates = [t for t in topics if base_type(t.msgtype) in TYPES[role]]
    if role == "cmd":  # a telemetry topic (MAVROS velocity_body, a pose's twist) is never a command
        candidates = [t for t in candidates if not _TELEMETRY.search(t.name)]
    if not candidates:
        return None
    if role == "camera_info" and color:
        # the camera_info beside the chosen image (same namespace) describes that image
        namespace = color.rsplit("/", 2)[0] if color.endswith("/compressed") else color.rsplit("/", 1)[0]
        beside = [t for t in candidates if t.name.rsplit("/", 1)[0] == namespace]
        if beside:
            return beside[0].name, "CameraInfo in the namespace of the color topic"
    best = min(candidates, key=lambda t: (-t.count, t.name))
    return best.name, f"by type: {base_type(best.msgtype)} with the most messages"


#: How ``info`` names the single-topic profiles (the assembled ones carry their own title).
PROFILE_TITLES = {
    "bridge": "the authors' bridge (/dji_sdk/odometry with world-frame linear twist, /m100/velocityControl)",
    "odometry": "nav_msgs/Odometry (REP 105: twist in the body frame)",
    "mavros": "MAVROS",
}
_ODOM_WORDS = re.compile(r"(odom|attitude|local_position|pose|velocity|imu|height)", re.IGNORECASE)
_CMD_WORDS = re.compile(r"(cmd|setpoint|control|command)", re.IGNORECASE)
_CMD_LIKE_TYPES = SETPOINT_TYPES | TYPES["cmd"]


def profile_title(sel: Selection) -> str:
    """The recognised profile in words (empty when the log has no odometry pvreplay reads)."""
    if sel.recognition is not None:
        return sel.recognition.profile.title
    return PROFILE_TITLES.get(sel.profile, sel.profile)


def unusable_topics(topics: Sequence[TopicInfo], sel: Selection) -> list[str]:
    """One sentence per role left empty although the log has topics that look like it (for ``warning:``).

    A log with odometry-like topics but no odometry pvreplay can assemble would otherwise
    replay silently as ``no_odom``; with setpoint-like topics but no command, without its
    divergence.
    """
    out: list[str] = []
    if sel.odom is None:
        like = [
            t
            for t in topics
            if "/pvreplay/" not in t.name
            and not _CMD_WORDS.search(t.name)
            and (base_type(t.msgtype) in ODOM_LIKE_TYPES - _CMD_LIKE_TYPES or _ODOM_WORDS.search(t.name))
            and not base_type(t.msgtype).startswith(("sensor_msgs/Image", "sensor_msgs/CompressedImage"))
        ]
        if like:
            partial = []
            for profile in PROFILES.values():
                found, missing = partial_match(profile, topics)
                if found and profile.key != "pose_twist":
                    partial.append(
                        f"{profile.title} has {', '.join(found)} but nothing for {', '.join(missing)}"
                    )
            why = (
                "; ".join(partial) or "no platform profile covers position, yaw, velocity and rates with them"
            )
            listing = ", ".join(f"{t.name} ({base_type(t.msgtype)})" for t in like)
            out.append(
                f"odometry-like topics pvreplay cannot use: {listing} ({why}); every frame is no_odom "
                "(name one with --odom-topic, or map them in the configuration's [topics.odom])"
            )
    if sel.cmd is None:
        like = [
            t
            for t in topics
            if "/pvreplay/" not in t.name
            and not _TELEMETRY.search(t.name)
            and base_type(t.msgtype) in _CMD_LIKE_TYPES
            and (_CMD_WORDS.search(t.name) or base_type(t.msgtype) in SETPOINT_TYPES - {"sensor_msgs/Joy"})
        ]
        if like:
            listing = ", ".join(f"{t.name} ({base_type(t.msgtype)})" for t in like)
            out.append(
                f"command-like topics pvreplay does not take as the command: {listing}; no divergence "
                "from the flown commands is computed (name one with --cmd-topic)"
            )
    return out


def _missing_reason(role: str) -> str:
    return {
        "color": "no color image topic in the log",
        "depth": "no depth image topic: the depth branch is skipped (no_depth)",
        "odom": "no odometry topic: extractor and features only (no_odom)",
        "camera_info": "no CameraInfo topic: the intrinsics preset is used",
        "cmd": "no command topic: no logged commands to compare with",
    }[role]
