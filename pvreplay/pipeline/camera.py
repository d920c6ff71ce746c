"""Pinhole camera, camera-on-body extrinsics and the twist transform ``T`` of DESIGN.

One module owns every frame change between the body B, the optical frame C and the
pixels, so the simulator, the features and the tests all agree on the conventions of
DESIGN "Frames and conventions" (u right, v down, C looking down, ``T`` camera -> body).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pvreplay.errors import ConfigError
from pvreplay.records import CameraIntrinsics

PRESETS: dict[str, CameraIntrinsics] = {
    "d435i": CameraIntrinsics(
        width=640, height=480, fx=605.1937, fy=604.9555, cx=316.9394, cy=243.1880, source="d435i"
    ),
    "webots": CameraIntrinsics(
        width=640, height=480, fx=204.0, fy=204.0, cx=318.0, cy=238.69, source="webots"
    ),
}

#: DESIGN default ``B_R_C`` (D435i on the M100): u to the body's right, v backwards, optical axis down.
DEFAULT_R_BC: tuple[tuple[float, float, float], ...] = ((0.0, -1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.0, -1.0))
#: DESIGN default ``B_t_C`` in metres: camera 11 cm ahead, 3.25 cm left and 3 cm below the body origin.
DEFAULT_T_BC: tuple[float, float, float] = (0.11, 0.0325, -0.03)


def intrinsics_preset(name: str) -> CameraIntrinsics:
    """Return a named intrinsics preset; unknown names are a configuration error listing the valid ones."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(
            f"camera preset: unknown name {name!r}", hint=f"choose one of {', '.join(sorted(PRESETS))}"
        ) from None


def skew(t: np.ndarray) -> np.ndarray:
    """The cross-product matrix ``[t]x`` such that ``[t]x @ a == cross(t, a)``."""
    x, y, z = (float(v) for v in t)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Extrinsics:
    """Pose of the optical frame C in the body frame B: ``p_B = R_bc @ p_C + t_bc``.

    ``T`` and ``T_inv`` are computed once here because the pipeline needs ``T^-1`` every
    frame and the extrinsics never change within a run.
    """

    R_bc: np.ndarray = field(default_factory=lambda: np.array(DEFAULT_R_BC))
    t_bc: np.ndarray = field(default_factory=lambda: np.array(DEFAULT_T_BC))
    T: np.ndarray = field(init=False, repr=False)
    T_inv: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        R = np.array(self.R_bc, dtype=np.float64)
        t = np.array(self.t_bc, dtype=np.float64).reshape(-1)
        if R.shape != (3, 3) or t.shape != (3,):
            raise ConfigError(
                f"extrinsics: R_bc must be 3x3 and t_bc a 3-vector, got {R.shape} and {t.shape}"
            )
        if not (np.isfinite(R).all() and np.isfinite(t).all()):
            raise ConfigError("extrinsics: R_bc and t_bc must be finite")
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0.0:
            raise ConfigError("extrinsics: R_bc is not a rotation matrix (R^T R != I or det < 0)")
        tx = skew(t)
        T = np.zeros((6, 6))
        T[:3, :3] = R
        T[:3, 3:] = tx @ R
        T[3:, 3:] = R
        T_inv = np.zeros((6, 6))
        T_inv[:3, :3] = R.T
        T_inv[:3, 3:] = -R.T @ tx
        T_inv[3:, 3:] = R.T
        object.__setattr__(self, "R_bc", _readonly(R))
        object.__setattr__(self, "t_bc", _readonly(t))
        object.__setattr__(self, "T", _readonly(T))
        object.__setattr__(self, "T_inv", _readonly(T_inv))


DEFAULT_EXTRINSICS = Extrinsics()


def twist_transform(ext: Extrinsics = DEFAULT_EXTRINSICS) -> np.ndarray:
    """``T = [[R, [t]x R], [0, R]]`` (6x6): maps a camera twist (in C) to the body twist (in B).

    Rigid-body kinematics: ``w_B = R w_C`` and ``v_B = R v_C + t x w_B``.
    """
    return ext.T


def twist_transform_inv(ext: Extrinsics = DEFAULT_EXTRINSICS) -> np.ndarray:
    """The exact inverse ``T^-1 = [[R^T, -R^T [t]x], [0, R^T]]``: body twist -> camera twist."""
    return ext.T_inv


def body_twist_to_camera(nu_b: np.ndarray, ext: Extrinsics = DEFAULT_EXTRINSICS) -> np.ndarray:
    """Camera twist ``[v_C, w_C]`` (in C) of a body moving with twist ``nu_b`` (in B)."""
    return ext.T_inv @ np.asarray(nu_b, dtype=np.float64)


def camera_twist_to_body(nu_c: np.ndarray, ext: Extrinsics = DEFAULT_EXTRINSICS) -> np.ndarray:
    """Body twist (in B) that moves the camera with twist ``nu_c`` (in C)."""
    return ext.T @ np.asarray(nu_c, dtype=np.float64)


def rot_z(psi: float) -> np.ndarray:
    """World-from-body rotation for yaw ``psi`` with roll = pitch = 0 (DESIGN: the autopilot holds them)."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def camera_pose_in_world(
    R_wb: np.ndarray, p_wb: np.ndarray, ext: Extrinsics = DEFAULT_EXTRINSICS
) -> tuple[np.ndarray, np.ndarray]:
    """World pose ``(R_wc, p_wc)`` of the optical frame for a body at ``(R_wb, p_wb)``."""
    R_wb = np.asarray(R_wb, dtype=np.float64)
    p_wb = np.asarray(p_wb, dtype=np.float64)
    return R_wb @ ext.R_bc, p_wb + R_wb @ ext.t_bc


def world_to_camera(
    points_w: np.ndarray, R_wb: np.ndarray, p_wb: np.ndarray, ext: Extrinsics = DEFAULT_EXTRINSICS
) -> np.ndarray:
    """Express world points ``(..., 3)`` in the optical frame of a camera on a body at ``(R_wb, p_wb)``."""
    R_wc, p_wc = camera_pose_in_world(R_wb, p_wb, ext)
    return (np.asarray(points_w, dtype=np.float64) - p_wc) @ R_wc


def project_camera_points(points_c: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """Pinhole projection of optical-frame points ``(..., 3)`` to pixels ``(..., 2)`` (u right, v down).

    Points at or behind the camera (z <= 0) project to NaN rather than to a mirrored pixel.
    """
    p = np.asarray(points_c, dtype=np.float64)
    z = p[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_z = np.where(z > 0.0, 1.0 / z, np.nan)
    u = intr.fx * p[..., 0] * inv_z + intr.cx
    v = intr.fy * p[..., 1] * inv_z + intr.cy
    return np.stack([u, v], axis=-1)


def project_world_points(
    points_w: np.ndarray,
    R_wb: np.ndarray,
    p_wb: np.ndarray,
    intr: CameraIntrinsics,
    ext: Extrinsics = DEFAULT_EXTRINSICS,
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels ``(..., 2)`` and optical-axis depths ``(...)`` of world points seen from a body pose."""
    pc = world_to_camera(points_w, R_wb, p_wb, ext)
    return project_camera_points(pc, intr), pc[..., 2]


def backproject(u: np.ndarray, v: np.ndarray, z: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """Optical-frame points ``(..., 3)`` of pixels ``(u, v)`` at depth ``z`` (inverse projection)."""
    z = np.asarray(z, dtype=np.float64)
    x = (np.asarray(u, dtype=np.float64) - intr.cx) / intr.fx * z
    y = (np.asarray(v, dtype=np.float64) - intr.cy) / intr.fy * z
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1)
