"""Camera geometry and sensor noise of the simulated D435i on the M100.

The intrinsics presets and extrinsics are DESIGN's ("Frames and conventions"). Noise is
drawn from one seeded generator per stream, so the same seed gives the same bytes; the
per-frame noise fields are windows into precomputed banks, because drawing 300k normals
per frame would cost more than rendering the frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pvreplay.pipeline.camera import (
    DEFAULT_R_BC,
    DEFAULT_T_BC,
    camera_pose_in_world,
    intrinsics_preset,
    rot_z,
)
from pvreplay.records import CameraIntrinsics
from pvreplay.settings.simulate import CameraConfig, NoiseConfig

#: Rotation of the camera optical frame in the body frame (DESIGN, from ``pipeline.camera``).
B_R_C = np.array(DEFAULT_R_BC)
#: Camera position in the body frame (m).
B_T_C = np.array(DEFAULT_T_BC)


def intrinsics(cfg: CameraConfig) -> CameraIntrinsics:
    """Resolve a preset (scaled to the image size) plus explicit overrides into ``CameraIntrinsics``."""
    base = intrinsics_preset(cfg.preset)
    fx, fy, cx, cy = base.fx, base.fy, base.cx, base.cy
    sx, sy = cfg.width / base.width, cfg.height / base.height
    return CameraIntrinsics(
        width=cfg.width,
        height=cfg.height,
        fx=cfg.fx if cfg.fx is not None else fx * sx,
        fy=cfg.fy if cfg.fy is not None else fy * sy,
        cx=cfg.cx if cfg.cx is not None else cx * sx,
        cy=cfg.cy if cfg.cy is not None else cy * sy,
        source=cfg.preset,
        distortion_model="plumb_bob",
        distortion=(0.0, 0.0, 0.0, 0.0, 0.0),
        frame_id=cfg.frame_id,
    )


def camera_pose(state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World pose ``(W_R_C, W_p_C)`` of the optical frame for a UAV state (roll = pitch = 0)."""
    return camera_pose_in_world(rot_z(float(state[3])), np.asarray(state[:3], dtype=np.float64))


def quaternion_xyzw(R: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method, w >= 0)."""
    m = np.asarray(R, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = (0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s)
    sign = -1.0 if q[3] < 0 else 1.0
    return (sign * q[0], sign * q[1], sign * q[2], sign * q[3])


@dataclass(frozen=True)
class PixelRays:
    """Per-pixel ray directions, precomputed once per camera.

    ``bx, by`` are the body-frame x, y components of the ray through each pixel centre,
    scaled so that the ray advances 1 m along the optical axis; with roll = pitch = 0 the
    body z component is always -1, so the ray parameter of any hit *is* its depth.
    """

    bx: np.ndarray
    by: np.ndarray

    @classmethod
    def of(cls, k: CameraIntrinsics) -> PixelRays:
        u = (np.arange(k.width, dtype=np.float64) - k.cx) / k.fx
        v = (np.arange(k.height, dtype=np.float64) - k.cy) / k.fy
        xc, yc = np.meshgrid(u, v)
        d_b = np.einsum("ij,jhw->ihw", B_R_C, np.stack((xc, yc, np.ones_like(xc))))
        if not np.allclose(d_b[2], -1.0):
            raise ValueError("extrinsics must keep the optical axis vertical (camera looking down)")
        return cls(np.ascontiguousarray(d_b[0], np.float32), np.ascontiguousarray(d_b[1], np.float32))


class SensorNoise:
    """Seeded noise for color, depth and odometry.

    Depth: Gaussian with sigma = ``k z^2`` (``k`` set so sigma is ``depth_sigma_at_3m_m``
    at 3 m, the D435i's RMS error figure), correlated over square blocks, quantised to
    the stereo matcher's subpixel disparity steps, plus random
    dropout and extra dropout on the stereo shadow beside depth edges (zeros, as the
    D435i reports no measurement). Color: additive, saturating per-channel noise.
    """

    _BANK = 6
    _PAD = 64

    def __init__(self, cfg: NoiseConfig, width: int, height: int, seed: int) -> None:
        self.cfg = cfg
        self.width, self.height = width, height
        self._rng = np.random.default_rng([seed, 0x5E75])
        self._odom_rng = np.random.default_rng([seed, 0x0D0])
        bh, bw = height + self._PAD, width + self._PAD
        self._k = cfg.depth_sigma_at_3m_m / 9.0  # sigma = k z^2 (m)
        blk = cfg.depth_noise_block_px
        coarse = self._rng.standard_normal((self._BANK, -(-bh // blk), -(-bw // blk)), dtype=np.float32)
        self._depth_bank = np.repeat(np.repeat(coarse, blk, axis=1), blk, axis=2)[:, :bh, :bw]
        self._drop_bank = self._rng.random((self._BANK, bh, bw), dtype=np.float32)
        sigma = cfg.color_sigma
        if sigma > 0:
            c = np.rint(self._rng.standard_normal((self._BANK, bh, bw, 3), dtype=np.float32) * sigma)
            self._color_pos = np.clip(c, 0, 255).astype(np.uint8)
            self._color_neg = np.clip(-c, 0, 255).astype(np.uint8)
        else:
            self._color_pos = self._color_neg = None

    def _window(self) -> tuple[int, int, int]:
        i, dy, dx = self._rng.integers(0, (self._BANK, self._PAD, self._PAD))
        return int(i), int(dy), int(dx)

    def depth(self, depth_m: np.ndarray) -> np.ndarray:
        """Noisy depth in uint16 millimetres (0 = no measurement) from the true depth in metres."""
        h, w = self.height, self.width
        i, dy, dx = self._window()
        z = depth_m
        if self._k > 0:
            z = z + (self._k * z * z) * self._depth_bank[i, dy : dy + h, dx : dx + w]
        q = self.cfg.depth_subpixel
        if q > 0:
            # The D4xx matches in disparity with 1/32 px steps: depth comes in levels
            # fB/d, ~15 mm apart at 3 m (and the levels keep compressedDepth PNGs small).
            fb = np.float32(self.cfg.depth_focal_px * self.cfg.depth_baseline_m)
            with np.errstate(divide="ignore", invalid="ignore"):
                disp = np.rint(fb / z / np.float32(q)) * np.float32(q)
                z = np.where(disp > 0, fb / disp, 0.0)
        mm = np.clip(np.rint(z * 1000.0), 0, 65535).astype(np.uint16)
        drop = self._drop_bank[i, dy : dy + h, dx : dx + w]
        if self.cfg.depth_dropout > 0:
            mm[drop < self.cfg.depth_dropout] = 0
        if self.cfg.depth_edge_dropout > 0:
            # Stereo shadow: the left imager sees past a near edge, so pixels just left of
            # a step towards the near side lose their match.
            step = np.zeros((h, w), dtype=bool)
            step[:, :-3] = (depth_m[:, 3:] - depth_m[:, :-3]) < -0.3
            mm[step & (drop > 1.0 - self.cfg.depth_edge_dropout)] = 0
        return mm

    def color(self, bgr: np.ndarray) -> np.ndarray:
        """Add saturating sensor noise to a BGR uint8 image (in place when possible)."""
        if self._color_pos is None:
            return bgr
        import cv2

        h, w = self.height, self.width
        i, dy, dx = self._window()
        out = cv2.add(bgr, self._color_pos[i, dy : dy + h, dx : dx + w])
        return cv2.subtract(out, self._color_neg[i, dy : dy + h, dx : dx + w])

    def odometry(self, state: np.ndarray) -> np.ndarray:
        """Measured state: position and yaw noise (sigma 5 mm / 5 mrad), velocity noise (1 mm/s)."""
        c = self.cfg
        sig = np.array(
            [c.odom_position_sigma_m] * 3 + [c.odom_yaw_sigma_rad] + [c.odom_velocity_sigma_mps] * 4
        )
        return np.asarray(state, dtype=np.float64) + sig * self._odom_rng.standard_normal(8)
