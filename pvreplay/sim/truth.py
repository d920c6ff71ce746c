"""Ground-truth image features of the followed array, by exact projection of its 3-D lines.

The image of a 3-D line is the intersection of the image plane with the plane through
the camera centre and the line, so its homogeneous image line is ``K^-T (X1 x X2)`` for
any two points of the line in camera coordinates. This is exact (no sampling, no
rasterisation), valid even when the line runs behind the camera, and it is what the
extractor's fitted lines and the features of DESIGN steps 3-4 should converge to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pvreplay.records import CameraIntrinsics
from pvreplay.sim.camera import camera_pose
from pvreplay.sim.scene import Scene, Strip

LABELS: tuple[str, ...] = (
    "r_px",
    "theta_rad",
    "centre_u_px",
    "width_px",
    "left_vx",
    "left_vy",
    "left_x0",
    "left_y0",
    "right_vx",
    "right_vy",
    "right_x0",
    "right_y0",
    "height_over_array_m",
    "depth_to_array_m",
    "lateral_offset_m",
    "yaw_error_rad",
    "in_view",
    "strip",
)
"""Dimension labels of ``/pvreplay/truth/features``, in order."""


@dataclass(frozen=True, slots=True)
class ImageLine:
    """A homogeneous pixel line ``a u + b v + c = 0``."""

    a: float
    b: float
    c: float

    def direction(self) -> tuple[float, float]:
        """Unit direction normalised to ``dv > 0`` (``du > 0`` for a horizontal line)."""
        du, dv = -self.b, self.a
        if dv < 0 or (dv == 0 and du < 0):
            du, dv = -du, -dv
        n = math.hypot(du, dv)
        return du / n, dv / n

    def u_at(self, v: float) -> float:
        """Column where the line crosses row ``v`` (NaN when the line is horizontal)."""
        return -(self.b * v + self.c) / self.a if self.a != 0 else math.nan

    def fitline(self, cy: float) -> tuple[float, float, float, float]:
        """``(vx, vy, x0, y0)`` as ``cv2.fitLine`` would give, with the point on row ``cy``."""
        vx, vy = self.direction()
        return vx, vy, self.u_at(cy), cy

    def r_theta(self, cx: float, cy: float) -> tuple[float, float]:
        """DESIGN step 4: ``theta = atan2(du, dv)``, ``r`` = signed px distance from the principal point."""
        du, dv = self.direction()
        theta = math.atan2(du, dv)
        c_centred = self.a * cx + self.b * cy + self.c  # line in centred coordinates
        k = self.a * self.a + self.b * self.b
        pu, pv = -c_centred * self.a / k, -c_centred * self.b / k  # foot of the perpendicular
        return pu * math.cos(theta) - pv * math.sin(theta), theta


def project_line(p1: np.ndarray, p2: np.ndarray, state: np.ndarray, k: CameraIntrinsics) -> ImageLine:
    """Image of the world line through ``p1`` and ``p2`` seen from the UAV ``state``."""
    W_R_C, C = camera_pose(state)
    x1 = W_R_C.T @ (np.asarray(p1, dtype=np.float64) - C)
    x2 = W_R_C.T @ (np.asarray(p2, dtype=np.float64) - C)
    ln = np.cross(x1, x2)
    K_inv_T = np.array([[1 / k.fx, 0, 0], [0, 1 / k.fy, 0], [-k.cx / k.fx, -k.cy / k.fy, 1]])
    a, b, c = K_inv_T @ ln
    return ImageLine(float(a), float(b), float(c))


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def features(scene: Scene, state: np.ndarray, k: CameraIntrinsics) -> tuple[float, ...]:
    """Truth values in ``LABELS`` order for the primary-array strip under the camera."""
    _, C = camera_pose(state)
    strip: Strip
    strip, _, l_c = scene.nearest_primary(C)
    i = scene.strips.index(strip)
    half = strip.width / 2
    centre = project_line(strip.point(0, 0), strip.point(strip.length, 0), state, k)
    end = strip.length
    edges = [
        project_line(strip.point(0, c), strip.point(end, c), state, k).fitline(k.cy) for c in (-half, half)
    ]
    left, right = sorted(edges, key=lambda e: e[2] if math.isfinite(e[2]) else math.inf)
    r, theta = centre.r_theta(k.cx, k.cy)
    u_c = centre.u_at(k.cy)
    depth = float(C[2] - strip.height)  # flat strips; tilted ones: along the optical axis below
    nz = strip.normal
    if abs(nz[2]) > 1e-9:
        depth = float(nz @ (C - strip.p0)) / float(nz[2])
    in_view = 1.0 if math.isfinite(u_c) and 0 <= u_c < k.width and depth > 0 else 0.0
    return (
        r,
        theta,
        u_c,
        right[2] - left[2],
        *left,
        *right,
        float(state[2]) - strip.height,
        depth,
        l_c,
        _wrap(float(state[3]) - strip.heading),
        in_view,
        float(i),
    )
