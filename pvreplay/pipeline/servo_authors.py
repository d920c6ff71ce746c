"""The servo law of the authors' published node, beside the paper's (``servo.law``, ``servo.jacobian``).

Source: ``EPVelasco/vision_matrice100`` (commit 1c86bfe), ``src/visual_servo_space_null.cpp``;
line numbers below are that file's. docs/authors-code.md lists every difference.

* Null-space vector (l.597-602): ``[vx_lineal / (1 + |xi~|), 0, lambda(6) (d_panel_r - d_panel_d),
  0, 0, 0]``, where ``|xi~|`` is the norm of the ungained error ``[r_aux, err_theta]`` (l.576-578),
  ``d_panel_r`` the distance in pixels between the two edge lines (l.297-305) and ``d_panel_d``
  the desired one (l.74, the launch files' ``d_panel_d``). A wider image of the array means the
  UAV is too low: the positive term climbs, as eq. 7's ``tanh`` term does.
* The law (l.586-619): ``q = J# K xi~ + (I - J# J) v_null`` with ``J# = W^-1 J^T (J W^-1 J^T)^-1``
  and ``W = lambda(2) diag(1, 1, 1, lambda(3), lambda(4), 1)``: the paper's eq. 6 with that vector.
* Their ``J_sal`` (l.447-559, ``servo.jacobian = authors``): the point interaction matrix with a
  fixed depth ``zr`` and the focal lengths ``lx``/``ly`` as written (``u v / lx`` and ``v`` where the
  exact matrix has ``u v / fy`` and ``fx v / fy``), the body-to-camera twist map ``T_n`` with
  ``Rdc.cwiseProduct(ntc)`` (an element-wise product, l.479) in place of ``R [t]x``, and the
  derivative of their ``(r, ang_theta)`` by ``J_r J_theta`` (l.516-537). The error they feed it is
  computed from the same two points (l.501-569): ``r_aux = (0 - r) / (width / 2)``,
  ``err_theta = angle_desired - ang_theta`` with ``ang_theta = atan2(v2 - v1, -(u2 - u1))`` and
  ``angle_desired = 1.5708`` (the launch files): ``ang_theta`` is pvreplay's ``theta + pi/2``.
"""

from __future__ import annotations

import math

import numpy as np

from pvreplay.pipeline.servo import ServoOutput, ServoParams, weighted_pseudoinverse

#: ``angle_desired`` of both launch files (launch/visual_servo_space_null_{real,sim}.launch:7),
#: their ``pi / 2`` for a line along the image v axis (3.7e-6 rad short of it).
ANGLE_DESIRED = 1.5708


def authors_error(
    zeta1: tuple[float, float],
    zeta2: tuple[float, float],
    width: int,
    *,
    r_d: float = 0.0,
    theta_d: float = 0.0,
) -> tuple[float, float]:
    """``(r_aux, err_theta)`` of l.501-569 from the two feature points (centred px).

    ``r_d`` and ``theta_d`` (pvreplay's desired values, 0 in the paper) shift their 0 and
    ``angle_desired``.
    """
    u1, v1 = float(zeta1[0]), float(zeta1[1])
    u2, v2 = float(zeta2[0]), float(zeta2[1])
    m = (u2 - u1) / (v2 - v1)  # l.505
    ang_theta = math.atan2(v2 - v1, -(u2 - u1))  # l.511
    r = math.sin(ang_theta) * (u1 - m * v1)  # l.512
    err_r = r_d - r  # l.563
    return err_r / (width / 2.0), ANGLE_DESIRED + theta_d - ang_theta  # l.569, l.564


def authors_jacobian(
    zeta1: tuple[float, float],
    zeta2: tuple[float, float],
    zr: float,
    fx: float,
    fy: float,
    R_bc: np.ndarray,
    t_bc: np.ndarray,
) -> np.ndarray:
    """``J_sal`` (2x6) of l.447-559: body twist -> rates of their ``(r [px], ang_theta [rad])``."""
    u1, v1 = float(zeta1[0]), float(zeta1[1])
    u2, v2 = float(zeta2[0]), float(zeta2[1])
    rows = []
    for u, v in ((u1, v1), (u2, v2)):  # l.448-452
        rows.append([-fx / zr, 0.0, u / zr, u * v / fx, -(fx * fx + u * u) / fx, v])
        rows.append([0.0, -fy / zr, v / zr, (fy * fy + v * v) / fy, -u * v / fy, -u])
    J_img = np.array(rows)
    R = np.asarray(R_bc, dtype=np.float64).reshape(3, 3)
    tx, ty, tz = (float(c) for c in np.asarray(t_bc, dtype=np.float64).reshape(3))
    ntc = np.array([[0.0, -tz, ty], [tz, 0.0, -tx], [-ty, tx, 0.0]])  # l.474-476
    T_n = np.zeros((6, 6))  # l.482-487
    T_n[:3, :3] = R
    T_n[:3, 3:] = R * ntc  # l.479: cwiseProduct
    T_n[3:, 3:] = R
    J_cam = J_img @ T_n  # l.490
    ang = math.atan2(v2 - v1, -(u2 - u1))
    s, c = math.sin(ang), math.cos(ang)
    dv, du = v1 - v2, u1 - u2
    J_r = np.array(  # l.516-525
        [
            [-s * (v1 / dv - 1.0), -s * (du / dv - v1 * du / dv**2), v1 * s / dv, -v1 * s * du / dv**2,
             c * (u1 - v1 * du / dv)],
            [0.0, 0.0, 0.0, 0.0, 1.0],
        ]
    )  # fmt: skip
    J_theta = np.vstack([np.eye(4), np.array([[dv, -du, -dv, du]]) / (dv * dv + du * du)])  # l.530-537
    return J_r @ J_theta @ J_cam  # l.559


def null_space_vector(
    xi_tilde: tuple[float, float], d_panel_px: float, d_desired_px: float, params: ServoParams
) -> np.ndarray:
    """l.597-602: ``[vx_max / (1 + |xi~|), 0, lambda7 (d_panel - d_desired), 0, 0, 0]``."""
    e0, e1 = float(xi_tilde[0]), float(xi_tilde[1])
    vx = params.vx_max / (1.0 + math.sqrt(e0 * e0 + e1 * e1))
    return np.array([vx, 0.0, params.lambda7 * (d_panel_px - d_desired_px), 0.0, 0.0, 0.0])


def authors_servo_law(
    J: np.ndarray,
    xi_tilde: tuple[float, float],
    d_panel_px: float,
    d_desired_px: float,
    params: ServoParams,
    xi_d_dot: np.ndarray | None = None,
) -> ServoOutput:
    """l.619: ``q = J# (xi_d_dot + K xi~) + (I - J# J) v_null``; singular tasks as ``servo_law``.

    ``xi_d_dot`` is pvreplay's feed-forward (zero in their code, and by default).
    """
    nu_d = null_space_vector(xi_tilde, d_panel_px, d_desired_px, params)
    if not math.isfinite(float(nu_d[0] + nu_d[2])):
        return ServoOutput(np.zeros(6), nu_d, np.zeros((6, 2)), singular=True)
    J_dag = weighted_pseudoinverse(J, params)
    if J_dag is None:
        return ServoOutput(np.zeros(6), nu_d, np.zeros((6, 2)), singular=True)
    task = np.dot(params.K, np.array([float(xi_tilde[0]), float(xi_tilde[1])]))
    if xi_d_dot is not None:
        task = task + xi_d_dot
    nu_c = np.dot(J_dag, task - np.dot(J, nu_d)) + nu_d
    return ServoOutput(nu_c, nu_d, J_dag)


__all__ = ["ANGLE_DESIRED", "authors_error", "authors_jacobian", "authors_servo_law", "null_space_vector"]
