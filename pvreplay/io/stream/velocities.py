"""A log's odometry body velocities and its flown commands as arrays, through the platform profiles.

``identify --dynamics`` fits the UAV model on (u, v, w, r) against the velocity references;
it needs every odometry sample, not one per colour frame, so it reads here instead of
through ``sync``. The same selection and profiles as ``run`` decide the topics: a
nav_msgs/Odometry topic is decoded as ``run`` decodes it; an assembled odometry is sampled
at each message of its first part once every part has reached that stamp (each part within
``odom_max_gap_ns``, as for frames); a platform setpoint becomes a body command by the yaw
of its time.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pvreplay.errors import DecodeError, TopicError
from pvreplay.io.formats.inspect import make_probe
from pvreplay.io.formats.open import open_log
from pvreplay.io.messages.decoder import MessageDecoder
from pvreplay.io.messages.platforms.base import Clock, Setpoint
from pvreplay.io.stream.assemble import OdomAssembler, measure_clock_offset, setpoint_reader
from pvreplay.io.stream.select import Selection, select_topics


@dataclass(frozen=True)
class Velocities:
    """Odometry (t_ns, [u, v, w, r]) and commands (t_ns, [u, v, w, r]) sorted by time, and the topics."""

    odom_t: np.ndarray
    odom: np.ndarray
    cmd_t: np.ndarray
    cmd: np.ndarray
    selection: Selection


def read_velocities(
    path: str | Path,
    overrides: Mapping[str, str | None],
    *,
    odom_twist_frame: str = "auto",
    odom_max_gap_ns: int = 200_000_000,
    validate_crcs: bool = True,
    check_db: bool = True,
    bounds: Any = None,
    odom_mapping: Mapping[str, str] | None = None,
) -> Velocities:
    """Read the body velocities and flown commands of ``path`` (``bounds(reader) -> (lo, hi)`` or None).

    ``odom_mapping``: the configuration's ``[topics.odom]`` message paths, chosen as ``run`` chooses them.

    Raises:
        TopicError: the log has no odometry or no command topic pvreplay can use.
    """
    with open_log(path, validate_crcs=validate_crcs, check_db=check_db) as reader:
        topics = reader.topics()
        sel = select_topics(
            topics,
            overrides=dict(overrides),
            probe=make_probe(reader),
            path=str(path),
            odom_mapping=odom_mapping,
        )
        listing = ", ".join(f"{t.name} ({t.msgtype})" for t in topics) or "none"
        if sel.cmd is None:
            raise TopicError(
                "--dynamics needs the logged velocity references (a Twist/TwistStamped topic or a "
                f"platform setpoint), but the log has none pvreplay takes as the command; topics: {listing}",
                path=path,
                hint="name one with --cmd-topic",
            )
        if sel.odom is None:
            raise TopicError(
                f"--dynamics needs odometry, but the log has none pvreplay can read; topics: {listing}",
                path=path,
                hint="name one with --odom-topic",
            )
        decoder = MessageDecoder(topics, path=path, odom_twist_frame=odom_twist_frame)
        by_name = {t.name: t for t in topics}
        for name in sel.odom_topics if sel.recognition is not None else ():
            decoder.types.require(by_name[name], path=str(path))
        if sel.recognition is None:
            decoder.check(by_name[sel.odom], "odom")
        if sel.command is None:
            decoder.check(by_name[sel.cmd], "cmd")
        else:
            decoder.types.require(by_name[sel.cmd], path=str(path))
        lo, hi = (None, None) if bounds is None else bounds(reader)
        wanted = [*sel.odom_topics, sel.cmd]
        odom_t: list[int] = []
        odom_v: list[tuple[float, float, float, float]] = []
        cmd_t: list[int] = []
        cmd_v: list[tuple[float, float, float, float]] = []
        clock = Clock(
            None if sel.recognition is None else measure_clock_offset(reader, decoder, sel.recognition)
        )
        source = None if sel.recognition is None else OdomAssembler(sel.recognition, decoder, clock)
        convert = None if sel.command is None else setpoint_reader(sel.command, decoder, clock)
        pending: deque[int] = deque()
        setpoints: deque[Setpoint] = deque()
        yaws: deque[tuple[int, float]] = deque(maxlen=4096)
        for raw in _messages(reader, wanted, lo, hi):
            if raw.topic == sel.cmd:
                if convert is None:
                    c = decoder.twist(raw)
                    cmd_t.append(c.t_ns)
                    cmd_v.append((c.vx, c.vy, c.vz, c.wz))
                else:
                    try:
                        setpoints.append(convert(raw))
                    except DecodeError:
                        continue
            if source is None:
                if raw.topic == sel.odom:
                    o = decoder.odometry(raw)
                    odom_t.append(o.t_ns)
                    odom_v.append((o.u, o.v, o.w, o.r))
                    yaws.append((o.t_ns, o.yaw))
            elif raw.topic in source.topics:
                try:
                    t = source.add(raw)
                except DecodeError:
                    continue
                if raw.topic == source.topics[0]:
                    pending.append(t)
                latest = source.latest_ns()
                while pending and latest is not None and pending[0] <= latest:
                    at = pending.popleft()
                    odom, _, _ = source.match(at, odom_max_gap_ns, True)
                    if odom is not None:
                        odom_t.append(at)
                        odom_v.append((odom.u, odom.v, odom.w, odom.r))
                        yaws.append((at, odom.yaw))
                if pending:
                    source.prune(pending[0] - odom_max_gap_ns, 1 << 16)
            while setpoints and yaws and yaws[-1][0] >= setpoints[0].t_ns:
                point = setpoints.popleft()
                cmd_t.append(point.t_ns)
                cmd_v.append(_body(point, _yaw_near(yaws, point.t_ns, odom_max_gap_ns)))
    if len(cmd_t) == 0:
        raise TopicError(f"the command topic {sel.cmd} has no messages pvreplay can use", path=path)
    ot, ov = np.asarray(odom_t, dtype=np.int64), np.asarray(odom_v, dtype=np.float64).reshape(-1, 4)
    ct, cv = np.asarray(cmd_t, dtype=np.int64), np.asarray(cmd_v, dtype=np.float64).reshape(-1, 4)
    oi, ci = np.argsort(ot, kind="stable"), np.argsort(ct, kind="stable")
    return Velocities(ot[oi], ov[oi], ct[ci], cv[ci], sel)


def _messages(reader: Any, wanted: list[str], lo: int | None, hi: int | None) -> Iterator[Any]:
    if lo is None and hi is None:
        return iter(reader.messages(wanted))
    return iter(reader.messages_between(wanted, lo, hi))


def _yaw_near(yaws: deque[tuple[int, float]], t_ns: int, gap_ns: int) -> float:
    """The yaw at ``t_ns`` from the recent odometry (interpolated, unwrapped), NaN beyond the gap."""
    stamps = np.fromiter((t for t, _ in yaws), dtype=np.int64, count=len(yaws))
    i = int(np.searchsorted(stamps, t_ns))
    if 0 < i < len(stamps):
        (ta, ya), (tb, yb) = yaws[i - 1], yaws[i]
        if t_ns - ta <= gap_ns and tb - t_ns <= gap_ns:
            alpha = (t_ns - ta) / (tb - ta) if tb != ta else 0.0
            return ya + alpha * math.remainder(yb - ya, 2 * math.pi)
    j = min(i, len(stamps) - 1)
    return yaws[j][1] if abs(int(stamps[j]) - t_ns) <= gap_ns else math.nan


def _body(point: Setpoint, yaw: float) -> tuple[float, float, float, float]:
    vx, vy = point.vx, point.vy
    if point.world:
        c, s = math.cos(yaw), math.sin(yaw)
        vx, vy = c * point.vx + s * point.vy, -s * point.vx + c * point.vy
    return vx, vy, point.vz, point.wz
