"""Shared immutable records passed between the readers, the pipeline and the reports.

This module depends on numpy only, so every layer (``io``, ``pipeline``, ``sim``,
``report``) can import it without importing each other. Timestamps are integer
nanoseconds (int64) everywhere; seconds appear only when plotting or printing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True, slots=True)
class TopicInfo:
    """One topic (connection/channel) of a log.

    ``count`` is the number of messages the storage really holds (not what a metadata
    file declares). ``definition`` is the message definition the log carries, in
    ``definition_format`` (``msg`` for ROS 1 / ros2msg text, ``idl`` for ROS 2 IDL),
    or ``None`` when the log stores none.
    """

    name: str
    msgtype: str
    encoding: str
    count: int
    definition: str | None = None
    definition_format: str | None = None
    md5sum: str | None = None
    #: ROS 2's type hash (``RIHS01_<sha256>``) where the log records one (rosbag2 metadata
    #: since Iron): it tells which layout of a type was recorded when no definition is stored.
    type_hash: str | None = None


@dataclass(frozen=True, slots=True)
class RawMessage:
    """A serialized message as stored, before decoding.

    ``log_time_ns`` is the record (receive) time of the storage. ``data`` is the
    serialized payload (ROS 1 or CDR, as ``encoding`` says), possibly a view into a
    larger buffer.
    """

    topic: str
    msgtype: str
    encoding: str
    log_time_ns: int
    data: bytes | memoryview

    def __repr__(self) -> str:  # the payload's size, not its bytes (a frame's repr stays short)
        return (
            f"RawMessage(topic={self.topic!r}, msgtype={self.msgtype!r}, encoding={self.encoding!r}, "
            f"log_time_ns={self.log_time_ns}, data=<{len(self.data)} bytes>)"
        )


def _array(a: Any) -> str:
    shape = "x".join(str(n) for n in getattr(a, "shape", ()))
    return f"<{shape} {getattr(a, 'dtype', type(a).__name__)}>"


@dataclass(frozen=True, slots=True)
class ColorImage:
    """A color image as BGR uint8 HxWx3.

    ``t_ns`` is the header stamp when non-zero, else the record time ``record_ns``.
    ``source_encoding`` is the encoding found in the log (``rgb8``, ``jpeg``, ...).
    ``raw`` is the message it was decoded from, when the reader kept it: the annotated
    MCAP passes the input image through unchanged instead of re-encoding it.
    """

    t_ns: int
    record_ns: int
    frame_id: str
    image: np.ndarray
    source_encoding: str
    raw: RawMessage | None = None

    def __repr__(self) -> str:  # the image's shape, not its pixels
        return (
            f"ColorImage(t_ns={self.t_ns}, record_ns={self.record_ns}, frame_id={self.frame_id!r}, "
            f"image={_array(self.image)}, source_encoding={self.source_encoding!r})"
        )


@dataclass(frozen=True, slots=True)
class DepthImage:
    """Depth along the optical axis as uint16 millimetres HxW; 0 means no measurement."""

    t_ns: int
    record_ns: int
    frame_id: str
    depth_mm: np.ndarray
    source_encoding: str

    def __repr__(self) -> str:  # the image's shape, not its pixels
        return (
            f"DepthImage(t_ns={self.t_ns}, record_ns={self.record_ns}, frame_id={self.frame_id!r}, "
            f"depth_mm={_array(self.depth_mm)}, source_encoding={self.source_encoding!r})"
        )


@dataclass(frozen=True, slots=True)
class Odometry:
    """UAV odometry in the state convention of DESIGN: world position, yaw, body velocities.

    ``u, v, w`` are body-frame linear velocities (converted from a world-frame twist when
    ``twist_frame_in`` was ``world``, as the DJI SDK publishes), ``p, q, r`` the body
    angular rates. ``finite`` is False when any value in the message was NaN or inf.
    """

    t_ns: int
    record_ns: int
    x: float
    y: float
    z: float
    yaw: float
    u: float
    v: float
    w: float
    p: float
    q: float
    r: float
    twist_frame_in: str = "body"
    frame_id: str = ""
    child_frame_id: str = ""

    @property
    def finite(self) -> bool:
        """True when every number of the state is finite (else the frame is ``nan_odom``)."""
        values = (self.x, self.y, self.z, self.yaw, self.u, self.v, self.w, self.r, self.p, self.q)
        return all(map(math.isfinite, values))  # per frame: on floats, not two small arrays

    def state8(self) -> np.ndarray:
        """``[x, y, z, psi, u, v, w, r]`` as float64, the NMPC state order."""
        return np.array([self.x, self.y, self.z, self.yaw, self.u, self.v, self.w, self.r], dtype=np.float64)


@dataclass(frozen=True, slots=True)
class TwistCommand:
    """A logged velocity command (``geometry_msgs/Twist[Stamped]``)."""

    t_ns: int
    record_ns: int
    vx: float
    vy: float
    vz: float
    wx: float
    wy: float
    wz: float

    def as_array(self) -> np.ndarray:
        return np.array([self.vx, self.vy, self.vz, self.wx, self.wy, self.wz], dtype=np.float64)


@dataclass(frozen=True, slots=True)
class CameraIntrinsics:
    """Pinhole intrinsics; ``source`` says where they came from (``camera_info`` or a preset name)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    source: str = "preset"
    distortion_model: str = ""
    distortion: tuple[float, ...] = ()
    frame_id: str = ""


@dataclass(frozen=True, slots=True)
class Frame:
    """One color image with its synchronised partners; one per color message, none dropped.

    ``color`` is None only when the color message could not be decoded; ``issues`` then
    holds the reason. Other issues are tags the pipeline turns into statuses:
    ``decode_error:<why>``, ``depth_decode_error:<why>``, ``time_backwards``, ``nan_odom``.
    ``depth_dt_ns`` / ``odom_dt_ns`` give how far the matched partner was from ``t_ns``.
    """

    t_ns: int
    index: int
    color: ColorImage | None
    depth: DepthImage | None
    odom: Odometry | None
    cmd: TwistCommand | None
    camera: CameraIntrinsics | None
    record_ns: int = 0
    depth_dt_ns: int | None = None
    odom_dt_ns: int | None = None
    issues: tuple[str, ...] = field(default_factory=tuple)


# -- the columns of frames.csv -----------------------------------------------------------------

#: The six twist axes of the ``tw_*``, ``nu_c_*`` and ``cmd_*`` columns: name, unit, meaning.
_TWIST_AXES: tuple[tuple[str, str, str], ...] = (
    ("vx", "m/s", "linear x"),
    ("vy", "m/s", "linear y"),
    ("vz", "m/s", "linear z"),
    ("wx", "rad/s", "angular x"),
    ("wy", "rad/s", "angular y"),
    ("wz", "rad/s", "angular z"),
)


def _twist_columns(prefix: str, description: str) -> dict[str, tuple[str, str]]:
    """``prefix + axis`` -> (unit, ``description`` with the axis's meaning in its ``{}``)."""
    return {f"{prefix}{k}": (unit, description.format(part)) for k, unit, part in _TWIST_AXES}


#: Unit and meaning of every ``frames.csv`` column, in file order. ``FrameResult``
#: (``pipeline/replay.py``) defines the pipeline's columns; the runner adds ``t_s``.
#: ``docs/outputs.md`` is generated from this table, and a test checks that its keys are
#: exactly the written columns, so a new field cannot go undocumented.
FRAME_COLUMNS: dict[str, tuple[str, str]] = {
    "t_ns": ("ns", "color header stamp (the record time when the stamp is zero)"),
    "frame": ("", "index of the color message in the log, from 0; every color message has a row"),
    "status": (
        "",
        "first that applies of decode_error, time_backwards, nan_odom, no_odom, "
        "no_lines, solver_fail, no_depth, ok (error: a pvreplay bug on this frame)",
    ),
    **{
        f"{p}_{k}": (unit, f"{what} line (absolute pixels), {part}")
        for p, what in (
            ("l", "left fitted"),
            ("r", "right fitted"),
            ("lf", "left filtered"),
            ("rf", "right filtered"),
        )
        for k, unit, part in (
            ("vx", "", "unit direction, x"),
            ("vy", "", "unit direction, y"),
            ("x0", "px", "a point on it, x"),
            ("y0", "px", "a point on it, y"),
        )
    },
    "u1": ("px", "feature point zeta1, u, centred (u - cx)"),
    "v1": ("px", "feature point zeta1, v, centred (v - cy)"),
    "u2": ("px", "feature point zeta2, u, centred"),
    "v2": ("px", "feature point zeta2, v, centred"),
    "r_px": ("px", "image feature r: distance of the centre line from the image centre"),
    "theta_rad": ("rad", "image feature theta: angle of the centre line"),
    "err_r": ("px", "r - r_d (paper's r~)"),
    "err_theta": ("rad", "theta - theta_d (paper's theta~)"),
    "depth_m": ("m", "depth z of the feature points used in J_f (source in depth_src)"),
    "eta_z": ("m", "height over the array used by the servo law and as the NMPC's z (source in height_src)"),
    "x": ("m", "odometry position x (world), at the color stamp"),
    "y": ("m", "odometry position y (world)"),
    "z": ("m", "odometry position z (world)"),
    "psi": ("rad", "odometry yaw"),
    "u": ("m/s", "odometry body velocity, forward"),
    "v": ("m/s", "odometry body velocity, lateral"),
    "w": ("m/s", "odometry body velocity, vertical"),
    "wz": ("rad/s", "odometry yaw rate"),
    **_twist_columns("tw_", "twist fed to the Kalman model, {}, in the model's input frame"),
    **_twist_columns("nu_c_", "servo command nu_c (body frame), {}"),
    "nu_d_vx": ("m/s", "desired forward speed of the servo law (nu_d, x)"),
    "nu_d_vz": ("m/s", "desired vertical speed of the servo law (nu_d, z: height keeping)"),
    "nu_ref_u": ("m/s", "NMPC first control, forward velocity reference"),
    "nu_ref_v": ("m/s", "NMPC first control, lateral velocity reference"),
    "nu_ref_w": ("m/s", "NMPC first control, vertical velocity reference"),
    "nu_ref_r": ("rad/s", "NMPC first control, yaw rate reference"),
    "nmpc_status": ("", "solver outcome (ok, or why it failed); empty when the NMPC did not run"),
    "nmpc_iters": ("", "solver iterations"),
    "t_decode_ms": ("ms", "reading, decoding and synchronising the frame"),
    "t_extract_ms": ("ms", "line extractor"),
    "t_kalman_ms": ("ms", "Kalman filter step"),
    "t_servo_ms": ("ms", "features, depth, Jacobian and servo law"),
    "t_nmpc_ms": ("ms", "NMPC solve"),
    "t_total_ms": ("ms", "whole pipeline step, without decoding"),
    "err_vx": ("m/s", "nu_c_vx - u: forward velocity error (paper's vx~)"),
    "flags": ("", "every status tag that applied, '|'-separated, with details after ':'"),
    "depth_src": ("", "where depth_m came from: measured, last, height or constant"),
    "height_src": ("", "where eta_z came from: depth, odometry, last or desired"),
    "ground_mm": ("mm", "ground (array) depth the depth mask was cut at"),
    "p_f": ("px", "distance of each feature point from the centre point along the centre line"),
    "nmpc_cost": ("", "NMPC objective at the solution"),
    "nmpc_z_max": ("m", "largest predicted z over the horizon"),
    "nmpc_max_violation": ("", "largest violation of the state bounds by the prediction"),
    **_twist_columns("cmd_", "logged command, {} (only when the log has a command topic)"),
    "t_s": ("s", "t_ns - t_ns of the first row, in seconds (for plotting)"),
}
#: The column the runner derives (not a ``FrameResult`` field).
DERIVED_COLUMNS: tuple[str, ...] = ("t_s",)


def seconds_from_start(t_ns: int, t0_ns: int) -> float:
    """The ``t_s`` column: seconds since the first frame (integer ns subtracted before scaling)."""
    return (t_ns - t0_ns) / 1e9


def columns_markdown() -> str:
    """``docs/outputs.md``: the ``frames.csv`` column reference, generated from ``FRAME_COLUMNS``."""
    lines = [
        "# `frames.csv` columns",
        "",
        "<!-- Generated by `python -m pvreplay.records --markdown > docs/outputs.md`; edit",
        "     `FRAME_COLUMNS` in `pvreplay/records.py`, not this file (a test compares them). -->",
        "",
        "`pvreplay run` writes one row per color message of the log, in this column order. An",
        "empty cell is a value not computed on that frame (NaN); floats are written at full",
        "precision. The `cmd_*` columns are present only when the log has a command topic.",
        "",
        "| column | unit | meaning |",
        "| --- | --- | --- |",
    ]
    for name, (unit, text) in FRAME_COLUMNS.items():
        lines.append(f"| `{name}` | {unit or '-'} | {text} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    import sys

    if sys.argv[1:] != ["--markdown"]:
        sys.exit("usage: python -m pvreplay.records --markdown > docs/outputs.md")
    sys.stdout.write(columns_markdown())
