"""The servo stage's fast code paths against the numpy code they replaced (kept here verbatim).

``features_from_lines``, ``depth_along_centre_line``, ``task_jacobian`` and ``servo_law`` were
rewritten to spend fewer numpy calls per frame (DESIGN "speed": the stage is ~0.1 ms); their
results must not move beyond 1e-9 relative. The references below are the previous
implementations, copied literally.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pvreplay.pipeline.camera import DEFAULT_EXTRINSICS, PRESETS
from pvreplay.pipeline.features import (
    CentreLine,
    centre_line,
    depth_along_centre_line,
    feature_points,
    features_from_lines,
    line_features,
    task_error,
    task_jacobian,
)
from pvreplay.pipeline.lines import Line
from pvreplay.pipeline.servo import SINGULAR_RCOND, ServoParams, servo_law

RTOL = 1e-9


# --- the previous implementations ------------------------------------------------------


def ref_depth_along_centre_line(depth_mm, centre, panel_mask=None):
    h, w = depth_mm.shape[:2]
    v = np.arange(h)
    u = np.rint(centre.u_at(v.astype(np.float64))).astype(np.intp)
    inside = (u >= 0) & (u < w)
    v, u = v[inside], u[inside]
    d = depth_mm[v, u].astype(np.float64)
    keep = np.isfinite(d) & (d > 0.0)
    if panel_mask is not None:
        keep &= panel_mask[v, u] != 0
    if not keep.any():
        return None
    return float(np.median(d[keep])) / 1000.0


def ref_point_interaction_matrix(ubar, vbar, z, fx, fy):
    iz = 1.0 / z
    return np.array(
        [
            [-fx * iz, 0.0, ubar * iz, ubar * vbar / fy, -(fx + ubar * ubar / fx), fx * vbar / fy],
            [0.0, -fy * iz, vbar * iz, fy + vbar * vbar / fy, -ubar * vbar / fx, -fy * ubar / fx],
        ]
    )


def ref_line_jacobian(zeta1, zeta2):
    u1, v1, u2, v2 = float(zeta1[0]), float(zeta1[1]), float(zeta2[0]), float(zeta2[1])
    du, dv = u2 - u1, v2 - v1
    rho2 = du * du + dv * dv
    theta = math.atan2(du, dv)
    c, s = math.cos(theta), math.sin(theta)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.array([-dv, du, dv, -du]) / np.float64(rho2)
    k = -(u1 * s + v1 * c)
    dr = k * g
    dr[0] += c
    dr[1] -= s
    return np.vstack([dr, g])


def ref_task_jacobian(zeta1, zeta2, z, intr, ext):
    Jf = np.vstack(
        [
            ref_point_interaction_matrix(float(zeta1[0]), float(zeta1[1]), float(z), intr.fx, intr.fy),
            ref_point_interaction_matrix(float(zeta2[0]), float(zeta2[1]), float(z), intr.fx, intr.fy),
        ]
    )
    return ref_line_jacobian(zeta1, zeta2) @ Jf @ ext.T_inv


def ref_servo_law(J, xi_tilde, eta_z, params, xi_d_dot):
    xi = np.asarray(xi_tilde, dtype=np.float64)
    e0, e1 = float(xi[0]), float(xi[1])
    vxd = params.vx_max / (1.0 + params.k1 * math.sqrt(e0 * e0 + e1 * e1))
    vzd = params.eta_zd_dot + params.k2 * math.tanh(params.eta_zd - eta_z)
    nu_d = np.array([vxd, 0.0, vzd, 0.0, 0.0, 0.0])
    JWi = J * params.w_inv if params.w_inv is not None else J @ params.W_inv
    a, b = JWi[0] @ J[0], JWi[0] @ J[1]
    c, d = JWi[1] @ J[0], JWi[1] @ J[1]
    det = a * d - b * c
    scale = abs(a * d) + abs(b * c)
    if not (math.isfinite(det) and scale > 0.0 and abs(det) > SINGULAR_RCOND * scale):
        return None, nu_d
    J_dag = JWi.T @ (np.array([[d, -b], [-c, a]]) / det)
    task = xi_d_dot + params.K @ xi
    return J_dag @ (task - J @ nu_d) + nu_d, nu_d


# --- comparisons -----------------------------------------------------------------------


def _close(a, b) -> None:
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    np.testing.assert_allclose(a, b, rtol=RTOL, atol=RTOL * float(np.abs(b).max(initial=0.0)))


def _random_lines(rng: np.random.Generator) -> tuple[Line, Line]:
    a = rng.uniform(-0.6, 0.6)
    c = rng.uniform(150, 490)
    half = rng.uniform(30, 250)
    da = rng.normal(0, 0.03)
    left = Line(math.sin(a - da), math.cos(a - da), c - half, rng.uniform(0, 480))
    right = Line(math.sin(a + da), math.cos(a + da), c + half, rng.uniform(0, 480))
    return left.anchored(239.5), right.anchored(239.5)


def test_features_and_jacobian_match_the_previous_code() -> None:
    rng = np.random.default_rng(1)
    intr = PRESETS["d435i"]
    for _ in range(300):
        left, right = _random_lines(rng)
        got = features_from_lines(left, right, intr, d_desired_px=rng.choice([None, 130.0]))
        centre = centre_line(left, right, intr.cy)
        z1, z2 = feature_points(centre, intr, p_f_override=got.p_f)
        r, theta = line_features(z1, z2)
        err = task_error(r, theta, r_max=intr.width / 2.0)
        _close(got.zeta1, z1)
        _close(got.zeta2, z2)
        _close([got.r, got.theta], [r, theta])
        _close(got.xi_tilde, err)
        z = float(rng.uniform(0.5, 6.0))
        _close(
            task_jacobian(got.zeta1, got.zeta2, z, intr, DEFAULT_EXTRINSICS),
            ref_task_jacobian(z1, z2, z, intr, DEFAULT_EXTRINSICS),
        )


def test_coincident_points_give_the_same_non_finite_jacobian() -> None:
    intr = PRESETS["d435i"]
    got = task_jacobian((3.0, 4.0), (3.0, 4.0), 2.0, intr)
    ref = ref_task_jacobian((3.0, 4.0), (3.0, 4.0), 2.0, intr, DEFAULT_EXTRINSICS)
    np.testing.assert_array_equal(np.isfinite(got), np.isfinite(ref))


@pytest.mark.parametrize("with_mask", [False, True])
def test_depth_along_centre_line_matches_the_previous_code(with_mask: bool) -> None:
    rng = np.random.default_rng(2)
    for _ in range(200):
        h, w = (480, 640) if rng.random() < 0.8 else (int(rng.integers(1, 60)), int(rng.integers(1, 80)))
        depth = rng.integers(800, 4000, (h, w)).astype(np.uint16)
        depth[rng.random((h, w)) < rng.uniform(0, 1)] = 0
        mask = ((rng.random((h, w)) < rng.uniform(0, 1)) * 255).astype(np.uint8) if with_mask else None
        a = rng.uniform(-1.2, 1.2)
        centre = CentreLine(rng.uniform(-100, w + 100), rng.uniform(0, h), math.sin(a), math.cos(a), 100.0)
        got = depth_along_centre_line(depth, centre, mask)
        ref = ref_depth_along_centre_line(depth, centre, mask)
        assert (got is None) == (ref is None)
        if ref is not None:
            assert got == pytest.approx(ref, rel=RTOL)


@pytest.mark.parametrize(
    "dx, dy",
    [
        (0.0, 1.0),
        (-0.0, 1.0),
        (0.6, -0.8),
        (-0.6, -0.8),
        (1.0, 0.0),
        (0.3, math.inf),
        (math.nan, 1.0),
        (2.0, 1e-300),
    ],
)
def test_depth_along_centre_line_any_direction(dx: float, dy: float) -> None:
    """Vertical, upward (dy < 0), horizontal and non-finite directions give the previous code's depth."""
    rng = np.random.default_rng(5)
    h, w = 120, 90
    depth = rng.integers(0, 4000, (h, w)).astype(np.uint16)
    mask = ((rng.random((h, w)) < 0.7) * 255).astype(np.uint8)
    for u_o in (-40.0, 0.0, 13.5, 44.5, 89.4, 89.6, 130.0):
        for v_o in (0.0, 59.5, 119.0):
            centre = CentreLine(u_o, v_o, dx, dy, 50.0)
            for m in (None, mask):
                with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                    got = depth_along_centre_line(depth, centre, m)
                    ref = ref_depth_along_centre_line(depth, centre, m)
                assert (got is None) == (ref is None)
                if ref is not None:
                    assert got == pytest.approx(ref, rel=RTOL)


def test_servo_law_matches_the_previous_code() -> None:
    rng = np.random.default_rng(3)
    intr = PRESETS["d435i"]
    params = ServoParams()
    full = ServoParams(W=np.array([[2.0, 0.3, 0, 0, 0, 0], [0.3, 1.0, 0, 0, 0, 0], *np.eye(6)[2:] * 10]))
    for _ in range(300):
        left, right = _random_lines(rng)
        feats = features_from_lines(left, right, intr)
        J = task_jacobian(feats.zeta1, feats.zeta2, float(rng.uniform(0.5, 6)), intr)
        xi_d_dot = rng.normal(0, 0.1, 2)
        eta_z = float(rng.uniform(1, 6))
        for p in (params, full):
            got = servo_law(J, feats.xi_tilde, eta_z, p, xi_d_dot)
            nu_c, nu_d = ref_servo_law(J, feats.xi_tilde, eta_z, p, xi_d_dot)
            _close(got.nu_d, nu_d)
            assert got.singular == (nu_c is None)
            if nu_c is not None:
                _close(got.nu_c, nu_c)
