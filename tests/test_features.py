"""Features of DESIGN steps 3-5 against geometry and central finite differences of a synthetic 3D scene."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pvreplay.pipeline.camera import DEFAULT_EXTRINSICS, camera_pose_in_world, intrinsics_preset
from pvreplay.pipeline.features import (
    CentreLine,
    centre_line,
    depth_along_centre_line,
    feature_jacobian,
    feature_points,
    features_from_lines,
    height_over_array,
    jacobian_depth,
    line_features,
    line_jacobian,
    point_interaction_matrix,
    task_error,
    task_jacobian,
)
from pvreplay.pipeline.lines import Line

INTR = intrinsics_preset("d435i")
RNG = np.random.default_rng(11)


def ref_r_theta(z1: np.ndarray, z2: np.ndarray) -> tuple[float, float]:
    """Independent: signed distance of the origin to the line (cross product) and the angle from +v."""
    d = z2 - z1
    rho = math.hypot(d[0], d[1])
    r = (z1[0] * z2[1] - z1[1] * z2[0]) / rho
    theta = math.acos(d[1] / rho) * (1.0 if d[0] >= 0 else -1.0)
    return r, theta


def line_through(u_top: float, u_bottom: float) -> Line:
    """A Line from its crossings with rows 0 and 480."""
    d = np.array([u_bottom - u_top, 480.0])
    d /= np.linalg.norm(d)
    return Line(float(d[0]), float(d[1]), u_top, 0.0)


def test_centre_line_of_vertical_edges() -> None:
    c = centre_line(line_through(200.0, 200.0), line_through(400.0, 400.0), INTR.cy)
    assert (c.u_o, c.v_o, c.dx, c.dy, c.d_l1l2_px) == pytest.approx((300.0, INTR.cy, 0.0, 1.0, 200.0))


def test_centre_line_of_tilted_edges() -> None:
    left, right = line_through(150.0, 250.0), line_through(380.0, 420.0)
    c = centre_line(left, right, INTR.cy)
    ul = 150.0 + 100.0 * INTR.cy / 480.0
    ur = 380.0 + 40.0 * INTR.cy / 480.0
    assert c.u_o == pytest.approx((ul + ur) / 2)
    assert c.d_l1l2_px == pytest.approx(ur - ul)
    mean = np.array([left.vx + right.vx, left.vy + right.vy])
    np.testing.assert_allclose(c.direction, mean / np.linalg.norm(mean))
    # flipping one direction's sign does not change the result
    flipped = Line(-right.vx, -right.vy, right.x0, right.y0)
    assert centre_line(left, flipped, INTR.cy) == c


def test_feature_points_spacing_and_authors_constant() -> None:
    d_des = INTR.fx * 2.0 / 3.0
    c = CentreLine(u_o=INTR.cx + 40.0, v_o=INTR.cy, dx=0.6, dy=0.8, d_l1l2_px=d_des)
    z1, z2 = feature_points(c, INTR)
    np.testing.assert_allclose((z1 + z2) / 2, [40.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(z2 - z1, [2 * 100.0 * 0.6, 2 * 100.0 * 0.8])  # p_f = 100 at the desired height
    z1, z2 = feature_points(CentreLine(INTR.cx, INTR.cy, 0.0, 1.0, 260.0), INTR, d_desired_px=130.0)
    np.testing.assert_allclose(z2 - z1, [0.0, 400.0])
    z1, z2 = feature_points(CentreLine(INTR.cx, INTR.cy, 0.0, 1.0, 260.0), INTR, p_f_override=30.0)
    np.testing.assert_allclose(z2 - z1, [0.0, 60.0])


def test_r_theta_signs_follow_design() -> None:
    r, theta = line_features(np.array([50.0, -100.0]), np.array([50.0, 100.0]))
    assert theta == 0.0 and r == pytest.approx(50.0)  # along v, right of the principal point
    r, _ = line_features(np.array([-50.0, -100.0]), np.array([-50.0, 100.0]))
    assert r == pytest.approx(-50.0)
    _, theta = line_features(np.array([0.0, 0.0]), np.array([10.0, 10.0]))
    assert theta == pytest.approx(math.pi / 4)  # bottom end to the right -> theta > 0


def test_r_theta_against_independent_geometry() -> None:
    for _ in range(50):
        z1 = RNG.uniform(-300, 300, 2)
        z2 = z1 + np.array([RNG.uniform(-100, 100), RNG.uniform(5, 300)])
        np.testing.assert_allclose(line_features(z1, z2), ref_r_theta(z1, z2), rtol=1e-12, atol=1e-9)


def test_task_error_scaling() -> None:
    np.testing.assert_allclose(task_error(64.0, 0.1, r_max=320.0), [-0.2, -0.1])
    np.testing.assert_allclose(task_error(64.0, 0.1, r_max=320.0, r_d=32.0, theta_d=0.1), [-0.1, 0.0])


def test_features_from_lines_chain() -> None:
    left, right = line_through(150.0, 250.0), line_through(380.0, 420.0)
    f = features_from_lines(left, right, INTR)
    c = centre_line(left, right, INTR.cy)
    z1, z2 = feature_points(c, INTR)
    r, th = ref_r_theta(z1, z2)
    assert (f.r, f.theta) == pytest.approx((r, th))
    assert f.xi_tilde == pytest.approx((-r / 320.0, -th))
    assert f.theta == pytest.approx(math.atan2(c.dx, c.dy))


def central_diff(f, x: np.ndarray, h: float) -> np.ndarray:
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * h))
    return np.stack(cols, axis=-1)


def test_line_jacobian_against_finite_differences() -> None:
    for _ in range(20):
        z1 = RNG.uniform(-300, 300, 2)
        z2 = z1 + np.array([RNG.uniform(-150, 150), RNG.uniform(20, 300)])
        x = np.r_[z1, z2]
        fd = central_diff(lambda p: ref_r_theta(p[:2], p[2:]), x, 1e-4)
        J = line_jacobian(z1, z2)
        assert np.linalg.norm(J - fd) / np.linalg.norm(fd) < 1e-6


def camera_motion_pixels(P_c: np.ndarray, nu_c: np.ndarray, s: float) -> np.ndarray:
    """Centred pixels of camera-frame points after the camera moves with twist nu_c for time s (exactly)."""
    R = Rotation.from_rotvec(nu_c[3:] * s).as_matrix()
    q = (P_c - nu_c[:3] * s) @ R  # R^T (P - t)
    return np.c_[INTR.fx * q[:, 0] / q[:, 2], INTR.fy * q[:, 1] / q[:, 2]]


def test_point_interaction_matrix_against_finite_differences() -> None:
    P = np.array([[0.4, -0.3, 2.5], [-0.7, 0.5, 3.2]])
    zeta = np.c_[INTR.fx * P[:, 0] / P[:, 2], INTR.fy * P[:, 1] / P[:, 2]]
    fd = np.zeros((4, 6))
    h = 1e-5
    for i in range(6):
        e = np.zeros(6)
        e[i] = 1.0
        fd[:, i] = ((camera_motion_pixels(P, e, h) - camera_motion_pixels(P, e, -h)) / (2 * h)).ravel()
    L1 = point_interaction_matrix(zeta[0, 0], zeta[0, 1], P[0, 2], INTR.fx, INTR.fy)
    assert np.linalg.norm(L1 - fd[:2]) / np.linalg.norm(fd[:2]) < 1e-6
    Jf = feature_jacobian(zeta[0], zeta[1], (P[0, 2], P[1, 2]), INTR.fx, INTR.fy)
    assert np.linalg.norm(Jf - fd) / np.linalg.norm(fd) < 1e-6


def scene_features(
    R_wb: np.ndarray, p_wb: np.ndarray, P_w: np.ndarray, r_scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Independent chain: pinhole projection of two 3D points -> (r / r_scale, theta); also their depths."""
    R_wc, p_wc = camera_pose_in_world(R_wb, p_wb, DEFAULT_EXTRINSICS)
    q = (P_w - p_wc) @ R_wc
    z = np.c_[INTR.fx * q[:, 0] / q[:, 2], INTR.fy * q[:, 1] / q[:, 2]]
    r, th = ref_r_theta(z[0], z[1])
    return np.array([r / r_scale, th]), q[:, 2]


@pytest.mark.parametrize("alpha_units", [False, True])
@pytest.mark.parametrize(
    ("euler", "p_wb"),
    [
        ((0.3, 0.0, 0.0), (0.4, 0.6, 3.2)),
        ((-0.2, 0.06, -0.04), (0.1, -0.5, 2.4)),
        ((0.0, 0.0, 0.0), (0, 0.3, 3.0)),
    ],
)
def test_task_jacobian_against_moving_the_body(
    euler: tuple[float, float, float], p_wb: tuple, alpha_units: bool
) -> None:
    """J = J_l J_f T^-1 vs central differences of (r, theta) (or alpha) as the body moves along each axis."""
    R_wb = Rotation.from_euler("zyx", euler).as_matrix()
    p = np.array(p_wb, dtype=float)
    R_wc, p_wc = camera_pose_in_world(R_wb, p)
    # two points on the array centre line (world x axis, array surface z = 0) seen near the image centre
    P_w = np.array([[p_wc[0] + 0.6, 0.0, 0.0], [p_wc[0] - 0.5, 0.0, 0.0]])
    r_scale = INTR.width / 2 if alpha_units else 1.0
    depths = scene_features(R_wb, p, P_w)[1]
    q = (P_w - p_wc) @ R_wc
    zeta = np.c_[INTR.fx * q[:, 0] / q[:, 2], INTR.fy * q[:, 1] / q[:, 2]]
    if zeta[1, 1] < zeta[0, 1]:
        zeta, depths = zeta[::-1], depths[::-1]
    J = task_jacobian(zeta[0], zeta[1], (depths[0], depths[1]), INTR, alpha_units=alpha_units)

    h = 1e-5
    fd = np.zeros((2, 6))
    for i in range(6):
        nu = np.zeros(6)
        nu[i] = 1.0

        def moved(s: float, nu: np.ndarray = nu) -> np.ndarray:
            R = R_wb @ Rotation.from_rotvec(nu[3:] * s).as_matrix()
            return scene_features(R, p + R_wb @ nu[:3] * s, P_w, r_scale)[0]

        fd[:, i] = (moved(h) - moved(-h)) / (2 * h)
    assert np.linalg.norm(J - fd) / np.linalg.norm(fd) < 1e-6
    # row-wise as well, so the small theta row is checked on its own scale
    for k in range(2):
        assert np.linalg.norm(J[k] - fd[k]) / np.linalg.norm(fd[k]) < 1e-6


def test_task_jacobian_at_the_desired_pose_ignores_forward_and_vertical_motion() -> None:
    """Line along v through the principal point: flying along it or climbing does not change (r, theta)."""
    z1, z2 = np.array([0.0, -100.0]), np.array([0.0, 100.0])
    ext = DEFAULT_EXTRINSICS
    J = task_jacobian(z1, z2, 3.0, INTR, ext)
    assert np.abs(J[:, 0]).max() < 1e-15 and np.abs(J[:, 2]).max() < 1e-15
    assert J[0, 1] > 0.0  # flying left moves the scene right in the image -> r grows


def test_depth_along_centre_line() -> None:
    depth = np.full((480, 640), 4300, dtype=np.uint16)
    mask = np.zeros((480, 640), dtype=np.uint8)
    depth[:, 250:350] = 3000
    depth[::7, 250:350] = 2950
    depth[100:120] = 0
    mask[:, 250:350] = 255
    centre = CentreLine(u_o=300.0, v_o=INTR.cy, dx=0.1, dy=math.sqrt(1 - 0.01), d_l1l2_px=100.0)
    assert depth_along_centre_line(depth, centre, mask) == pytest.approx(3.0)
    off_panel = CentreLine(u_o=10.0, v_o=INTR.cy, dx=0.0, dy=1.0, d_l1l2_px=100.0)
    assert depth_along_centre_line(depth, off_panel, mask) is None
    assert depth_along_centre_line(depth, off_panel) == pytest.approx(4.3)
    assert jacobian_depth("constant") == 1.0
    assert jacobian_depth("measured", depth, centre, mask) == pytest.approx(3.0)
    assert jacobian_depth("measured") is None
    with pytest.raises(ValueError, match="depth_mode"):
        jacobian_depth("median")  # type: ignore[arg-type]


def test_height_over_array() -> None:
    assert height_over_array("depth", depth_m=2.97) == pytest.approx(3.0)  # camera 3 cm below the body
    assert height_over_array("odometry", odom_z=4.3, array_z_m=1.3) == pytest.approx(3.0)
    assert height_over_array("depth", depth_m=None) is None
    assert height_over_array("odometry", odom_z=float("nan")) is None
