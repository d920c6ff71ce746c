"""The visual-servoing law (DESIGN step 6) against its defining properties, solved independently."""

from __future__ import annotations

import numpy as np
import pytest

from pvreplay.errors import ConfigError
from pvreplay.pipeline.camera import DEFAULT_EXTRINSICS, intrinsics_preset, project_world_points, rot_z
from pvreplay.pipeline.features import features_from_lines, height_over_array, task_jacobian
from pvreplay.pipeline.lines import Line
from pvreplay.pipeline.servo import ServoParams, desired_twist, servo_law, servo_preset

INTR = intrinsics_preset("d435i")
TABLE2 = ServoParams()
RNG = np.random.default_rng(5)


def realistic_jacobian(u_shift: float = 60.0, tilt: float = 0.2, z: float = 3.0) -> np.ndarray:
    d = np.array([np.sin(tilt), np.cos(tilt)])
    c = np.array([u_shift, 0.0])
    return task_jacobian(c - 100 * d, c + 100 * d, z, INTR)


def kkt_solution(J: np.ndarray, b: np.ndarray, nu_d: np.ndarray, W: np.ndarray) -> np.ndarray:
    """argmin (nu - nu_d)^T W (nu - nu_d) subject to J nu = b, by the KKT system (independent of the law)."""
    kkt = np.block([[2 * W, J.T], [J, np.zeros((2, 2))]])
    rhs = np.r_[2 * W @ nu_d, b]
    return np.linalg.solve(kkt, rhs)[:6]


def test_table2_defaults_and_presets() -> None:
    np.testing.assert_array_equal(TABLE2.K, np.diag([150.0, 0.5]))
    np.testing.assert_array_equal(TABLE2.W, np.diag([1, 1, 1, 50, 50, 1]))
    assert (TABLE2.k1, TABLE2.k2, TABLE2.vx_max, TABLE2.eta_zd, TABLE2.eta_zd_dot) == (10, 10, 1.0, 3.0, 0.0)
    assert servo_preset("sim").vx_max == 1.0 and servo_preset("real").vx_max == 0.5
    with pytest.raises(ConfigError, match="unknown name"):
        servo_preset("field")
    with pytest.raises(ConfigError, match=r"servo\.W"):
        ServoParams(W=np.diag([1, 1, 1, 50, -50, 1]))
    with pytest.raises(ConfigError, match=r"servo\.K"):
        ServoParams(K=np.eye(3))


@pytest.mark.parametrize("params", [TABLE2, ServoParams(W=np.eye(6)), servo_preset("real")])
def test_law_achieves_the_task_exactly(params: ServoParams) -> None:
    for _ in range(20):
        J = realistic_jacobian(RNG.uniform(-200, 200), RNG.uniform(-0.6, 0.6), RNG.uniform(1.5, 4.5))
        xi = RNG.normal(scale=[0.3, 0.2])
        xi_dot = RNG.normal(scale=0.05, size=2)
        out = servo_law(J, xi, RNG.uniform(1.0, 5.0), params, xi_dot)
        assert not out.singular
        np.testing.assert_allclose(J @ out.nu_c, xi_dot + params.K @ xi, rtol=0, atol=1e-9)
        np.testing.assert_allclose(J @ out.J_dag, np.eye(2), atol=1e-9)


def test_law_is_the_w_closest_twist_to_nu_d_that_does_the_task() -> None:
    """Eq. 6 = the twist nearest to nu_d in the W-norm among those achieving the task (null-space part)."""
    W_full = np.array(TABLE2.W) + 0.3 * (np.eye(6, k=1) + np.eye(6, k=-1))  # also the non-diagonal path
    for params in (TABLE2, ServoParams(W=W_full)):
        J = realistic_jacobian(-80.0, -0.3, 2.5)
        xi = np.array([0.1, -0.05])
        out = servo_law(J, xi, 2.2, params)
        np.testing.assert_allclose(out.nu_c, kkt_solution(J, params.K @ xi, out.nu_d, params.W), atol=1e-9)


def test_null_space_realises_nu_d_where_compatible() -> None:
    """On the centre line (r = theta = 0), forward and vertical motion leave the features: nu_c = nu_d."""
    J = task_jacobian(np.array([0.0, -100.0]), np.array([0.0, 100.0]), 3.0, INTR)
    out = servo_law(J, np.zeros(2), 2.0, TABLE2)
    np.testing.assert_allclose(out.nu_d, [1.0, 0, 10 * np.tanh(1.0), 0, 0, 0])
    np.testing.assert_allclose(out.nu_c, out.nu_d, atol=1e-12)


def test_desired_twist_formula() -> None:
    xi = np.array([0.3, -0.4])  # norm 0.5
    nu_d = desired_twist(xi, 4.0, servo_preset("real"))
    np.testing.assert_allclose(nu_d, [0.5 / (1 + 10 * 0.5), 0, 10 * np.tanh(-1.0), 0, 0, 0])
    p = ServoParams(eta_zd_dot=0.2, k2=2.0)
    assert desired_twist(np.zeros(2), 3.0, p)[2] == pytest.approx(0.2)


def test_table2_weights_suppress_roll_and_pitch_rates() -> None:
    J = realistic_jacobian(120.0, 0.3, 3.0)
    xi = np.array([-0.375, -0.3])
    heavy = servo_law(J, xi, 3.0, TABLE2).nu_c
    plain = servo_law(J, xi, 3.0, ServoParams(W=np.eye(6))).nu_c
    assert np.abs(heavy[3:5]).max() < 0.25 * np.abs(plain[3:5]).max()
    assert np.abs(plain[3:5]).max() > 0.05  # rad/s: the comparison is not between two tiny numbers


def test_singular_task_is_flagged_not_raised() -> None:
    for J in (np.zeros((2, 6)), np.vstack([np.ones(6), 2 * np.ones(6)]), np.full((2, 6), np.nan)):
        out = servo_law(J, np.array([0.1, 0.1]), 3.0, TABLE2)
        assert out.singular
        np.testing.assert_array_equal(out.nu_c, np.zeros(6))
        assert out.nu_d[0] > 0.0
    assert servo_law(realistic_jacobian(), np.array([0.1, 0.0]), float("nan"), TABLE2).singular


def edge_line(y_w: float, R_wb: np.ndarray, p_wb: np.ndarray) -> Line:
    """Image of the straight array edge y = y_w on the surface z = 0, as the extractor would fit it."""
    pts = np.array([[p_wb[0] - 1.0, y_w, 0.0], [p_wb[0] + 1.0, y_w, 0.0]])
    uv, _ = project_world_points(pts, R_wb, p_wb, INTR)
    d = (uv[1] - uv[0]) / np.linalg.norm(uv[1] - uv[0])
    d = d if d[1] > 0 else -d
    return Line(float(d[0]), float(d[1]), float(uv[0, 0]), float(uv[0, 1]))


def test_closed_loop_centres_the_uav_over_the_array() -> None:
    """Kinematic loop (UAV flies nu_c's vx vy vz wz): the signs of features, J and law make it converge."""
    p, psi, dt = np.array([0.0, 0.5, 2.0]), 0.2, 0.02  # 0.5 m to the left, yawed, 1 m too low
    for _ in range(int(20.0 / dt)):
        R = rot_z(psi)
        f = features_from_lines(edge_line(1.0, R, p), edge_line(-1.0, R, p), INTR)
        eta_z = height_over_array("depth", depth_m=p[2] + DEFAULT_EXTRINSICS.t_bc[2])
        J = task_jacobian(np.array(f.zeta1), np.array(f.zeta2), eta_z + DEFAULT_EXTRINSICS.t_bc[2], INTR)
        nu = servo_law(J, np.array(f.xi_tilde), eta_z, TABLE2).nu_c
        p = p + dt * (R @ nu[:3])
        psi += dt * nu[5]
    assert abs(f.r) < 0.5 and abs(f.theta) < 1e-3
    assert eta_z == pytest.approx(TABLE2.eta_zd, abs=1e-3)
    assert nu[0] > 0.95 * TABLE2.vx_max
    cam_y = (R @ DEFAULT_EXTRINSICS.t_bc + p)[1]
    assert abs(cam_y) < 0.01  # the camera, not the body, ends up over the centre line
