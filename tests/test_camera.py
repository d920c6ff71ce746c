"""Camera model, extrinsics and the twist transform T, checked against rigid-body kinematics."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pvreplay.errors import ConfigError
from pvreplay.pipeline.camera import (
    DEFAULT_EXTRINSICS,
    PRESETS,
    Extrinsics,
    backproject,
    body_twist_to_camera,
    camera_pose_in_world,
    camera_twist_to_body,
    intrinsics_preset,
    project_camera_points,
    project_world_points,
    rot_z,
    skew,
    twist_transform,
    twist_transform_inv,
)

RNG = np.random.default_rng(7)


def random_extrinsics() -> Extrinsics:
    return Extrinsics(Rotation.random(random_state=3).as_matrix(), np.array([0.2, -0.1, 0.05]))


def test_presets_match_design() -> None:
    d = intrinsics_preset("d435i")
    assert (d.width, d.height, d.fx, d.fy, d.cx, d.cy) == (640, 480, 605.1937, 604.9555, 316.9394, 243.1880)
    w = PRESETS["webots"]
    assert (w.fx, w.fy, w.cx, w.cy, w.width, w.height) == (204.0, 204.0, 318.0, 238.69, 640, 480)
    with pytest.raises(ConfigError, match="unknown name 'gopro'"):
        intrinsics_preset("gopro")


def test_default_extrinsics_match_design() -> None:
    np.testing.assert_array_equal(DEFAULT_EXTRINSICS.R_bc, [[0, -1, 0], [-1, 0, 0], [0, 0, -1]])
    np.testing.assert_array_equal(DEFAULT_EXTRINSICS.t_bc, [0.11, 0.0325, -0.03])


def test_extrinsics_reject_non_rotation() -> None:
    with pytest.raises(ConfigError, match="not a rotation"):
        Extrinsics(np.diag([1.0, 1.0, 2.0]), np.zeros(3))
    with pytest.raises(ConfigError, match="3x3"):
        Extrinsics(np.eye(2), np.zeros(3))


def test_skew_is_cross_product() -> None:
    a, b = RNG.normal(size=3), RNG.normal(size=3)
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=1e-15)


@pytest.mark.parametrize("ext", [DEFAULT_EXTRINSICS, random_extrinsics()])
def test_t_inverse_is_exact(ext: Extrinsics) -> None:
    T, Ti = twist_transform(ext), twist_transform_inv(ext)
    np.testing.assert_allclose(Ti @ T, np.eye(6), atol=1e-14)
    np.testing.assert_allclose(T @ Ti, np.eye(6), atol=1e-14)
    np.testing.assert_allclose(Ti, np.linalg.inv(T), atol=1e-12)


@pytest.mark.parametrize("ext", [DEFAULT_EXTRINSICS, random_extrinsics()])
def test_t_maps_camera_twist_to_body_twist(ext: Extrinsics) -> None:
    """Any point of the rig has the same velocity whether computed from the camera or the body twist."""
    nu_c = RNG.normal(size=6)
    nu_b = camera_twist_to_body(nu_c, ext)
    for _ in range(5):
        p_c = RNG.normal(size=3)
        vel_from_camera = ext.R_bc @ (nu_c[:3] + np.cross(nu_c[3:], p_c))  # expressed in B
        p_b = ext.R_bc @ p_c + ext.t_bc
        vel_from_body = nu_b[:3] + np.cross(nu_b[3:], p_b)
        np.testing.assert_allclose(vel_from_camera, vel_from_body, atol=1e-12)
    np.testing.assert_allclose(body_twist_to_camera(nu_b, ext), nu_c, atol=1e-12)


def test_body_twist_to_camera_against_finite_differences() -> None:
    """Move the body along a twist; the camera's own velocity (in C) from its pose change is T^-1 nu_b."""
    ext = DEFAULT_EXTRINSICS
    R_wb = Rotation.from_euler("zyx", [0.4, 0.05, -0.03]).as_matrix()
    p_wb = np.array([1.0, -2.0, 3.0])
    nu_b = np.array([0.7, -0.3, 0.2, 0.1, -0.05, 0.3])
    h = 1e-6

    def pose(s: float) -> tuple[np.ndarray, np.ndarray]:
        R = R_wb @ Rotation.from_rotvec(nu_b[3:] * s).as_matrix()
        return camera_pose_in_world(R, p_wb + R_wb @ nu_b[:3] * s, ext)

    (Rp, pp), (Rm, pm) = pose(h), pose(-h)
    R0, _ = pose(0.0)
    v_c = R0.T @ (pp - pm) / (2 * h)
    W = R0.T @ (Rp - Rm) / (2 * h)
    w_c = np.array([W[2, 1], W[0, 2], W[1, 0]])
    np.testing.assert_allclose(np.r_[v_c, w_c], body_twist_to_camera(nu_b, ext), rtol=1e-7, atol=1e-8)


def test_projection_directions_follow_design() -> None:
    """u points to the body's right, v backwards; a point straight below the camera is the principal point."""
    intr = intrinsics_preset("d435i")
    R_wb, p_wb = rot_z(0.0), np.array([0.0, 0.0, 3.0])
    _, cam = camera_pose_in_world(R_wb, p_wb)
    below = np.array([cam[0], cam[1], 0.0])
    (uv, z) = project_world_points(
        below + np.array([[0, 0, 0], [0, -0.5, 0], [-0.5, 0, 0]]), R_wb, p_wb, intr
    )
    np.testing.assert_allclose(uv[0], [intr.cx, intr.cy], atol=1e-9)
    np.testing.assert_allclose(z, cam[2], atol=1e-12)
    assert uv[1, 0] > intr.cx and abs(uv[1, 1] - intr.cy) < 1e-9  # body right -> +u
    assert uv[2, 1] > intr.cy and abs(uv[2, 0] - intr.cx) < 1e-9  # behind -> +v


def test_projection_and_backprojection_are_inverse() -> None:
    intr = intrinsics_preset("webots")
    pts = np.c_[RNG.normal(size=(20, 2)), RNG.uniform(0.5, 5.0, size=20)]
    uv = project_camera_points(pts, intr)
    np.testing.assert_allclose(uv[:, 0], intr.fx * pts[:, 0] / pts[:, 2] + intr.cx)
    np.testing.assert_allclose(backproject(uv[:, 0], uv[:, 1], pts[:, 2], intr), pts, atol=1e-12)
    assert np.isnan(project_camera_points(np.array([0.1, 0.2, -1.0]), intr)).all()


def test_pipeline_modules_import_no_io_cli_or_heavy_libraries() -> None:
    code = (
        "import sys\n"
        "import pvreplay.pipeline.camera, pvreplay.pipeline.features, pvreplay.pipeline.servo, "
        "pvreplay.pipeline.kalman\n"
        "heavy = ('pvreplay.io', 'pvreplay.cli', 'casadi', 'matplotlib')\n"
        "bad = [m for m in sys.modules if m.startswith(heavy)]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
