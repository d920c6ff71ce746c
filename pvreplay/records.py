"""Shared immutable records passed between the readers, the pipeline and the reports.

This module depends on numpy only, so every layer (``io``, ``pipeline``, ``sim``,
``report``) can import it without importing each other. Timestamps are integer
nanoseconds (int64) everywhere; seconds appear only when plotting or printing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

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


@dataclass(frozen=True, slots=True)
class ColorImage:
    """A color image as BGR uint8 HxWx3.

    ``t_ns`` is the header stamp when non-zero, else the record time ``record_ns``.
    ``source_encoding`` is the encoding found in the log (``rgb8``, ``jpeg``, ...).
    """

    t_ns: int
    record_ns: int
    frame_id: str
    image: np.ndarray
    source_encoding: str


@dataclass(frozen=True, slots=True)
class DepthImage:
    """Depth along the optical axis as uint16 millimetres HxW; 0 means no measurement."""

    t_ns: int
    record_ns: int
    frame_id: str
    depth_mm: np.ndarray
    source_encoding: str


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
        return bool(np.isfinite(self.state8()).all() and np.isfinite([self.p, self.q]).all())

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
