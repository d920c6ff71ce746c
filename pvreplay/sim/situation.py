"""The situation of a recorded flight, from what its pipeline saw: where the array is, where the UAV started.

Each frame with both lines, depth and odometry puts the two feature points ``zeta1, zeta2``
(points of the array's centre line, centred pixels) into the world: back-projected at the
measured depth along the optical axis, through the camera's pose from the odometry. Over the
log those points lie on the array's centre line on its surface, so a total-least-squares line
through their x, y is the centre line (its heading pointing the way the UAV flew) and their
mean z the surface height; the RMS of their distances from the line and of their z about
the mean are the fit's residuals, small for a straight, flat array seen well, large for a
curve, a tilt or bad depth. The UAV's initial state follows as offsets from that line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pvreplay.pipeline.camera import camera_pose_in_world, rot_z


@dataclass(frozen=True, slots=True)
class Situation:
    """The array's centre line and surface in the log's world frame, the start, and the fit's residuals."""

    heading_rad: float
    origin_xy: tuple[float, float]
    surface_z_m: float
    lateral_offset_m: float
    yaw_offset_deg: float
    height_over_array_m: float
    line_rms_m: float
    surface_rms_m: float
    points: int
    frames: int


def world_points(zeta: np.ndarray, depth_m: np.ndarray, pose: np.ndarray, fx: float, fy: float) -> np.ndarray:
    """World points ``(n, 3)`` of centred pixels ``zeta (n, 2)`` at ``depth_m`` seen from ``pose (n, 4)``.

    ``pose`` rows are the odometry's ``x, y, z, psi`` (roll and pitch zero, as DESIGN's extrinsics).
    """
    out = np.empty((len(zeta), 3))
    for i, ((u, v), z, (x, y, h, psi)) in enumerate(zip(zeta, depth_m, pose, strict=True)):
        R, C = camera_pose_in_world(rot_z(float(psi)), np.array([x, y, h], dtype=np.float64))
        out[i] = C + R @ (float(z) * np.array([u / fx, v / fy, 1.0]))
    return out


def fit_situation(
    points: np.ndarray, start_pose: np.ndarray, velocity_xy: np.ndarray, frames: int
) -> Situation:
    """The centre line and surface through ``points``, and the UAV's ``start_pose`` (x, y, z, psi) on them.

    ``velocity_xy`` (the flight's mean ground velocity) orients the line the way the UAV flew.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.shape[0] < 2:
        raise ValueError("a centre line needs at least two points")
    centre = p[:, :2].mean(axis=0)
    d = p[:, :2] - centre
    _, _, vt = np.linalg.svd(d, full_matrices=False)
    e = vt[0]
    if float(np.dot(e, velocity_xy)) < 0:
        e = -e
    normal = np.array([-e[1], e[0]])  # to the left of the heading
    heading = math.atan2(e[1], e[0])
    surface = float(p[:, 2].mean())
    x, y, z, psi = (float(v) for v in start_pose)
    rel = np.array([x, y]) - centre
    yaw = math.degrees(math.remainder(psi - heading, 2 * math.pi))
    return Situation(
        heading_rad=heading,
        origin_xy=(float(centre[0]), float(centre[1])),
        surface_z_m=surface,
        lateral_offset_m=float(rel @ normal),
        yaw_offset_deg=yaw,
        height_over_array_m=z - surface,
        line_rms_m=float(np.sqrt(np.mean((d @ normal) ** 2))),
        surface_rms_m=float(np.std(p[:, 2])),
        points=int(p.shape[0]),
        frames=frames,
    )
