"""Vectorised ray casting of the scene into color BGR and depth images.

Every pixel's ray is intersected with the ground plane and with each strip plane in a
few whole-image numpy operations; the colour is then one gather from a texture atlas
(ground tile + every strip texture, flattened), so the cost per frame does not depend on
texture detail. Because the camera looks straight down (roll = pitch = 0, DESIGN
extrinsics), rays are scaled to advance 1 m along the optical axis and the ray
parameter of a hit is directly the depth along the optical axis that D435i reports.
"""

from __future__ import annotations

import math

import numpy as np

from pvreplay.records import CameraIntrinsics
from pvreplay.sim.camera import PixelRays, camera_pose
from pvreplay.sim.scene import GROUND_TILE, Scene, Strip


class Renderer:
    """Renders one scene for one camera; build once, call ``render`` per frame."""

    def __init__(self, scene: Scene, k: CameraIntrinsics) -> None:
        self.scene = scene
        self.k = k
        self.rays = PixelRays.of(k)
        parts = [scene.ground.reshape(-1, 3)]
        self._offsets: list[int] = []
        offset = parts[0].shape[0]
        for strip in scene.strips:
            self._offsets.append(offset)
            parts.append(strip.texture.reshape(-1, 3))
            offset += parts[-1].shape[0]
        self.atlas = np.ascontiguousarray(np.concatenate(parts))
        self._holes = [s.hole.reshape(-1) for s in scene.strips]
        # image corners, for culling strips outside the view
        w, h = k.width - 1, k.height - 1
        self._corner_idx = (np.array([0, 0, h, h]), np.array([0, w, 0, w]))

    def _visible(self, strip: Strip, cx: float, cy: float, cz: float, dx: np.ndarray, dy: np.ndarray) -> bool:
        """Cheap bounding-box test of the strip against the view footprint at its height range."""
        half = 0.5 * strip.width * abs(math.sin(strip.tilt))
        xs, ys = [], []
        for zh in (strip.height - half, strip.height + half):
            t = cz - zh
            if t <= 0:
                return True  # camera at or below the panels: do not cull
            xs.append(cx + t * dx)
            ys.append(cy + t * dy)
        fx, fy = np.concatenate(xs), np.concatenate(ys)
        c = strip.corners_xy()
        outside_x = fx.max() < c[:, 0].min() or fx.min() > c[:, 0].max()
        return not (outside_x or fy.max() < c[:, 1].min() or fy.min() > c[:, 1].max())

    def render(self, state: np.ndarray, *, brightness: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Render the clean (noise-free) view from a UAV state.

        Args:
            state: ``[x, y, z, psi, u, v, w, r]``; only the pose is used.
            brightness: global illumination gain (1 = as textured).

        Returns:
            ``(bgr, depth_m)``: HxWx3 uint8 and HxW float32 depth along the optical axis
            in metres (0 where a ray hits nothing in front of the camera).
        """
        _, C = camera_pose(state)
        cxw, cyw, czw = (float(v) for v in C)
        psi = float(state[3])
        c, s = np.float32(math.cos(psi)), np.float32(math.sin(psi))
        bx, by = self.rays.bx, self.rays.by
        Dx = c * bx - s * by  # world x, y of each ray per metre of depth (world z is -1)
        Dy = s * bx + c * by
        # ground plane
        tg = czw - self.scene.ground_z
        inv = np.float32(1.0 / self.scene.ground_texel)
        n = GROUND_TILE
        if tg > 0:
            # shift by a whole number of tiles so truncation is floor (coordinates > 0)
            base = np.float32(n * (1 + math.ceil(max(abs(cxw), abs(cyw)) * float(inv) / n)))
            index = ((cyw * inv + base) + (tg * inv) * Dy).astype(np.int32) & (n - 1)
            index *= n
            index += ((cxw * inv + base) + (tg * inv) * Dx).astype(np.int32) & (n - 1)
            depth = np.full(Dx.shape, tg, dtype=np.float32)
        else:
            index = np.zeros(Dx.shape, dtype=np.int32)
            depth = np.full(Dx.shape, np.inf, dtype=np.float32)
        ci, cj = self._corner_idx
        dcx, dcy = Dx[ci, cj], Dy[ci, cj]
        for strip, offset, hole in zip(self.scene.strips, self._offsets, self._holes, strict=True):
            if not self._visible(strip, cxw, cyw, czw, dcx, dcy):
                continue
            self._cast_strip(strip, offset, hole, C, Dx, Dy, index, depth)
        bgr = np.take(self.atlas, index, axis=0)
        if brightness != 1.0:
            import cv2

            bgr = cv2.convertScaleAbs(bgr, alpha=brightness)
        depth[~np.isfinite(depth)] = 0.0
        return bgr, depth

    @staticmethod
    def _cast_strip(
        strip: Strip,
        offset: int,
        hole: np.ndarray,
        C: np.ndarray,
        Dx: np.ndarray,
        Dy: np.ndarray,
        index: np.ndarray,
        depth: np.ndarray,
    ) -> None:
        """Intersect every ray with one strip plane; update ``index``/``depth`` where it is nearer."""
        e_s, e_l, nrm = strip.e_s, strip.e_l, strip.normal
        rel = C - strip.p0
        # ray d = (Dx, Dy, -1): n.d, d.e_s, d.e_l as whole-image linear maps
        nd = np.float32(nrm[0]) * Dx + np.float32(nrm[1]) * Dy - np.float32(nrm[2])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.float32(-(rel @ nrm)) / nd
        s_im = np.float32(rel @ e_s) + t * (np.float32(e_s[0]) * Dx + np.float32(e_s[1]) * Dy)
        l_im = np.float32(rel @ e_l + strip.width / 2) + t * (
            np.float32(e_l[0]) * Dx + np.float32(e_l[1]) * Dy - np.float32(e_l[2])
        )
        hit = (t > 0) & (t < depth) & (s_im >= 0) & (s_im < strip.length) & (l_im >= 0) & (l_im < strip.width)
        if not hit.any():
            return
        # Whole-image texel indices (clipped, so misses index safely), then masked writes:
        # cheaper than boolean gathers at these sizes.
        n_ac, n_al = strip.hole.shape
        inv = np.float32(1.0 / strip.texel)
        s_im *= inv
        l_im *= inv
        np.clip(s_im, 0, n_al - 1, out=s_im)
        np.clip(l_im, 0, n_ac - 1, out=l_im)
        tidx = l_im.astype(np.int32)
        tidx *= n_al
        tidx += s_im.astype(np.int32)
        hit &= ~np.take(hole, tidx)
        tidx += offset
        np.copyto(index, tidx, where=hit)
        np.copyto(depth, t, where=hit)
