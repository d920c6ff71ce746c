"""The configuration's ``[topics.odom]``: odometry of a robot no profile knows, from message paths.

A path is ``/topic.field.sub[0]``: the topic name up to the first dot, then attribute names
and ``[i]`` indices into the decoded message. Each part (position, orientation, linear and
angular velocity) may come from its own topic; parts on one topic are read from the same
message. Frames: position ``enu``/``ned``; orientation ``flu_enu`` (FLU body -> ENU, as REP 103)
or ``frd_ned`` (FRD body -> NED, PX4's; a 4-array is then w first), or a scalar yaw
(ENU, or a NED heading); linear velocity ``body`` (FLU), ``world`` (ENU), ``frd`` or ``ned``;
rates ``flu`` or ``frd``. The stamp is the message's header stamp, else its log time.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

from pvreplay.errors import ConfigError, TopicError
from pvreplay.io.messages.platforms.base import (
    Clock,
    PartSpec,
    Profile,
    Recognition,
    Values,
    base_type,
    header_stamp,
    recognise_profile,
)
from pvreplay.io.messages.platforms.frames import frd_to_flu, ned_to_enu, yaw_ned_to_enu, yaw_of
from pvreplay.records import RawMessage, TopicInfo

_STEP = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)")


def split_path(path: str) -> tuple[str, list[str | int]]:
    """``/robot/state.pose.position`` -> (``/robot/state``, [``pose``, ``position``])."""
    topic, _, rest = path.partition(".")
    steps: list[str | int] = []
    for part in rest.split("."):
        m = _STEP.fullmatch(part)
        if m is None:
            raise ConfigError(f"topics.odom: {path!r}: {part!r} is not a field name (with [i] indices)")
        steps.append(m.group(1))
        steps += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return topic, steps


def _resolve(msg: Any, steps: list[str | int]) -> Any:
    value = msg
    for step in steps:
        value = value[step] if isinstance(step, int) else getattr(value, step)
    return value


def _vector(value: Any) -> tuple[float, float, float]:
    if hasattr(value, "x"):
        return float(value.x), float(value.y), float(value.z)
    x, y, z = (float(v) for v in list(value)[:3])
    return x, y, z


def _stamp(msg: Any, raw: RawMessage) -> int:
    return header_stamp(msg, raw) if hasattr(msg, "header") else raw.log_time_ns


def _part(kind: str, steps: list[str | int], frame: str) -> Any:
    def convert(msg: Any, raw: RawMessage, clock: Clock) -> tuple[int, Values]:
        value = _resolve(msg, steps)
        if kind == "position":
            x, y, z = _vector(value)
            if frame == "ned":
                x, y, z = ned_to_enu(x, y, z)
            return _stamp(msg, raw), {"xy": (x, y), "z": (z,)}
        if kind == "orientation":
            if isinstance(value, int | float):
                yaw = float(value)
                yaw = yaw_ned_to_enu(yaw) if frame == "frd_ned" else yaw
            else:
                if hasattr(value, "w"):
                    q = (float(value.x), float(value.y), float(value.z), float(value.w))
                else:
                    a = [float(v) for v in list(value)[:4]]
                    q = (a[1], a[2], a[3], a[0]) if frame == "frd_ned" else (a[0], a[1], a[2], a[3])
                yaw = yaw_of(*q)
                yaw = yaw_ned_to_enu(yaw) if frame == "frd_ned" else yaw
            return _stamp(msg, raw), {"yaw": (yaw,)}
        if kind == "linear":
            x, y, z = _vector(value)
            if frame == "ned":
                return _stamp(msg, raw), {"lin_world": ned_to_enu(x, y, z)}
            if frame == "frd":
                return _stamp(msg, raw), {"lin_body": frd_to_flu(x, y, z)}
            return _stamp(msg, raw), {"lin_world" if frame == "world" else "lin_body": (x, y, z)}
        x, y, z = _vector(value)
        return _stamp(msg, raw), {"ang_body": frd_to_flu(x, y, z) if frame == "frd" else (x, y, z)}

    return convert


_GROUPS = {
    "position": ("xy", "z"),
    "orientation": ("yaw",),
    "angular": ("ang_body",),
}


def recognise_mapping(
    mapping: Mapping[str, str], topics: Sequence[TopicInfo], path: str | None
) -> Recognition:
    """The configured mapping as a recognised profile of this log (``TopicError`` for a missing topic)."""
    by_name = {t.name: t for t in topics}
    parts: list[PartSpec] = []
    for kind in ("position", "orientation", "linear", "angular"):
        topic, steps = split_path(mapping[kind])
        info = by_name.get(topic)
        if info is None:
            raise TopicError(
                f"[topics.odom] {kind} = {mapping[kind]!r}: the log has no topic {topic!r}; "
                f"topics: {', '.join(sorted(by_name)) or 'none'}",
                path=path,
            )
        frame = mapping[f"{kind}_frame"]
        if kind == "linear":
            provides: tuple[str, ...] = ("lin_world",) if frame in ("world", "ned") else ("lin_body",)
        else:
            provides = _GROUPS[kind]
        note = f"{kind} {mapping[kind]} ({frame})"
        parts.append(
            PartSpec(
                kind,
                ("^" + re.escape(topic) + "$",),
                frozenset({base_type(info.msgtype)}),
                provides,
                _part(kind, steps, frame),
                note,
            )
        )
    merged = _merge(parts)
    profile = Profile("mapping", "the configuration's [topics.odom]", tuple(merged), (), "configuration")
    found = recognise_profile(profile, topics)
    assert found is not None  # every group has its topic
    return found


def _merge(parts: list[PartSpec]) -> list[PartSpec]:
    """Parts on one topic become one part reading the same message (a topic has one window)."""
    by_topic: dict[str, list[PartSpec]] = {}
    for p in parts:
        by_topic.setdefault(p.names[0], []).append(p)
    out = []
    for specs in by_topic.values():
        if len(specs) == 1:
            out.append(specs[0])
            continue
        converts = [s.convert for s in specs]

        def convert(
            msg: Any, raw: RawMessage, clock: Clock, converts: list[Any] = converts
        ) -> tuple[int, Values]:
            values: Values = {}
            t_ns = raw.log_time_ns
            for c in converts:
                t_ns, v = c(msg, raw, clock)
                values.update(v)
            return t_ns, values

        provides = tuple(g for s in specs for g in s.provides)
        out.append(
            PartSpec(
                "+".join(s.what for s in specs),
                specs[0].names,
                specs[0].types,
                provides,
                convert,
                ", ".join(s.note for s in specs),
            )
        )
    return out
