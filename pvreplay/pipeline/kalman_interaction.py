"""The line filter whose prediction is the camera's motion (``kalman.prediction = interaction``).

An edge line is the image of a fixed 3-D line on the array, so where it goes when the camera
moves is geometry, not a fit: two points of the line (at the fixed image rows ``ROWS`` of the
image height) are back-projected at their depth, moved by the camera's own motion over the
frame interval and projected again; the line through them, anchored at the state's row
``y0``, is the prediction in the state ``s = (vx, vy, x0, y0)`` of DESIGN step 2 (unit
direction, ``vy > 0``). In the image this is the point interaction matrix of DESIGN step 5
integrated with the depth as a state (``zdot = -v_z - w_x Y + w_y X``), which is why the
yaw and height terms that multiply the state and the twist come out right.

The motion: a static point in the optical frame obeys ``P' = -v - w x P`` for the camera
twist ``(v, w)`` (in C, ``T^-1`` of the odometry's body twist). That ODE is linear in ``P``,
so its flow over an interval is an affine map ``P -> M P + c`` shared by every point of the
frame; it is computed once per frame in closed form (exact for a constant twist: the SE(3)
exponential) for the mean of the previous frame's twist and this frame's (a held twist when
only one is known). The covariance goes through the Jacobian of the whole map ``s -> s'``, written
out analytically (the tests check it against finite differences), so this is an extended
Kalman filter; the update is the linear one of ``H = I4``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pvreplay.errors import ConfigError
from pvreplay.pipeline.kalman import LinearModel, filter_noise
from pvreplay.pipeline.lines import Line
from pvreplay.records import CameraIntrinsics

#: ``kalman.prediction``: the paper's DMD model ``A s + B nu`` or the camera-motion EKF.
PREDICTIONS: tuple[str, ...] = ("dmd", "interaction")
#: Image rows (fractions of ``height - 1``) of the two points moved per line.
ROWS: tuple[float, float] = (0.25, 0.75)

_Vec3 = tuple[float, float, float]
_Mat3 = tuple[_Vec3, _Vec3, _Vec3]
_State = tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class Motion:
    """The flow ``P -> M P + c`` of static optical-frame points over one frame interval."""

    M: _Mat3
    c: _Vec3

    def apply(self, p: _Vec3) -> _Vec3:
        (a, b, d), (e, f, g), (h, i, j) = self.M
        x, y, z = p
        return (
            a * x + b * y + d * z + self.c[0],
            e * x + f * y + g * z + self.c[1],
            h * x + i * y + j * z + self.c[2],
        )


IDENTITY = Motion(((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)), (0.0, 0.0, 0.0))


def camera_motion(nu0: tuple[float, ...], nu1: tuple[float, ...] | None, dt: float) -> Motion:
    """The exact flow of static points over ``dt`` seconds for the mean of the camera twists ``nu0``, ``nu1``.

    ``nu0``/``nu1`` are camera twists ``(vx, vy, vz, wx, wy, wz)`` in C at the start and end of
    the interval (``nu1`` None: ``nu0`` held). For a constant twist ``P' = -[w]x P - v`` has the
    closed form ``P(dt) = e^K P0 - dt V v`` with ``K = [a]x``, ``a = -w dt`` (Rodrigues) and
    ``V = I + (1 - cos t)/t^2 K + (t - sin t)/t^3 K^2``, ``t = |a|``. The mean twist stands for
    the linear change between the two samples: what that neglects is of order
    ``dt^3 |w| |dv|`` (about 1e-3 px at 15 fps for a manual flight).
    """
    n1 = nu0 if nu1 is None else nu1
    vx, vy, vz = 0.5 * (nu0[0] + n1[0]), 0.5 * (nu0[1] + n1[1]), 0.5 * (nu0[2] + n1[2])
    a1, a2, a3 = -0.5 * dt * (nu0[3] + n1[3]), -0.5 * dt * (nu0[4] + n1[4]), -0.5 * dt * (nu0[5] + n1[5])
    t2 = a1 * a1 + a2 * a2 + a3 * a3
    if t2 < 1e-6:  # series: the closed forms lose digits as t -> 0
        s1 = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
        s2 = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
        s3 = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0
    else:
        t = math.sqrt(t2)
        s1 = math.sin(t) / t
        s2 = (1.0 - math.cos(t)) / t2
        s3 = (t - math.sin(t)) / (t2 * t)
    # K = [a]x, K^2 = a a^T - t^2 I
    k01, k02, k12 = -a3, a2, -a1
    q00, q11, q22 = a1 * a1 - t2, a2 * a2 - t2, a3 * a3 - t2
    q01, q02, q12 = a1 * a2, a1 * a3, a2 * a3
    M = (
        (1.0 + s2 * q00, s1 * k01 + s2 * q01, s1 * k02 + s2 * q02),
        (-s1 * k01 + s2 * q01, 1.0 + s2 * q11, s1 * k12 + s2 * q12),
        (-s1 * k02 + s2 * q02, -s1 * k12 + s2 * q12, 1.0 + s2 * q22),
    )
    V = (
        (1.0 + s3 * q00, s2 * k01 + s3 * q01, s2 * k02 + s3 * q02),
        (-s2 * k01 + s3 * q01, 1.0 + s3 * q11, s2 * k12 + s3 * q12),
        (-s2 * k02 + s3 * q02, -s2 * k12 + s3 * q12, 1.0 + s3 * q22),
    )
    c = (
        -dt * (V[0][0] * vx + V[0][1] * vy + V[0][2] * vz),
        -dt * (V[1][0] * vx + V[1][1] * vy + V[1][2] * vz),
        -dt * (V[2][0] * vx + V[2][1] * vy + V[2][2] * vz),
    )
    return Motion(M, c)


_F3 = tuple[float, float, float, float, float, float, float, float, float]
_Sym3 = tuple[float, float, float, float, float, float]  # (00, 01, 02, 11, 12, 22)


def predict_line(
    s: _State, motion: Motion, depth: float, intr: CameraIntrinsics
) -> tuple[_State, _F3] | None:
    """The predicted line and the Jacobian of ``(vx, vy, x0)`` on them (row-major 3x3); None if degenerate.

    ``depth`` (m, along the optical axis) is that of both points before the motion (a flat,
    level array under a camera looking down has one depth). ``y0`` is the anchor row and stays
    (it is the parametrisation, not a random state: see ``InteractionLineFilter``). None when a
    point lands at or behind the camera or the line turns horizontal.
    """
    vx, vy, x0, y0 = s
    if vy == 0.0 or not depth > 0.0:
        return None
    fx, fy, cx, cy = intr.fx, intr.fy, intr.cx, intr.cy
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = motion.M
    c0, c1, c2 = motion.c
    k = depth / fx
    g0, g1, g2 = m00 * k, m10 * k, m20 * k  # dP'/du at a fixed row
    ratio = vx / vy
    h = intr.height - 1
    ra, rb = ROWS[0] * h, ROWS[1] * h
    # the two points: back-project at the depth, move, project
    ya = depth * (ra - cy) / fy
    xa = k * (x0 + (ra - y0) * ratio - cx)
    pax = m00 * xa + m01 * ya + m02 * depth + c0
    pay = m10 * xa + m11 * ya + m12 * depth + c1
    paz = m20 * xa + m21 * ya + m22 * depth + c2
    yb = depth * (rb - cy) / fy
    xb = k * (x0 + (rb - y0) * ratio - cx)
    pbx = m00 * xb + m01 * yb + m02 * depth + c0
    pby = m10 * xb + m11 * yb + m12 * depth + c1
    pbz = m20 * xb + m21 * yb + m22 * depth + c2
    if not (paz > 1e-6 and pbz > 1e-6):
        return None
    ia, ib = 1.0 / paz, 1.0 / pbz
    ua, va = fx * pax * ia + cx, fy * pay * ia + cy
    ub, vb = fx * pbx * ib + cx, fy * pby * ib + cy
    dua, dva = fx * (g0 - pax * ia * g2) * ia, fy * (g1 - pay * ia * g2) * ia  # d(ua, va)/d u_a
    dub, dvb = fx * (g0 - pbx * ib * g2) * ib, fy * (g1 - pby * ib * g2) * ib
    dx, dy = ub - ua, vb - va
    n = math.hypot(dx, dy)
    if dy == 0.0 or n == 0.0:
        return None
    sign = 1.0 if dy > 0.0 else -1.0
    ex, ey = sign * dx / n, sign * dy / n
    r = dx / dy
    a = y0 - va
    # d(ex, ey)/d(dx, dy) and d x0'/d(ua, va, ub, vb) for x0' = ua + (y0 - va) dx / dy
    kn = sign / n
    exx, exy = kn * (1.0 - ex * ex), -kn * ex * ey
    eyx, eyy = exy, kn * (1.0 - ey * ey)
    qa_u, qa_v = 1.0 - a / dy, -r + a * r / dy  # d x0' / d ua, d va
    qb_u, qb_v = a / dy, -a * r / dy  # d x0' / d ub, d vb
    # the points move with the state through u_a = x0 + (ra - y0) vx / vy (and u_b)
    ta, tb = (ra - y0) / vy, (rb - y0) / vy
    sa = (ta, -ta * ratio, 1.0)  # d u_a / d(vx, vy, x0)
    sb = (tb, -tb * ratio, 1.0)
    # each output depends on the points through d/d u_a (wa) and d/d u_b (wb)
    wa0, wb0 = -(exx * dua + exy * dva), exx * dub + exy * dvb
    wa1, wb1 = -(eyx * dua + eyy * dva), eyx * dub + eyy * dvb
    wa2, wb2 = qa_u * dua + qa_v * dva, qb_u * dub + qb_v * dvb
    F = (
        wa0 * sa[0] + wb0 * sb[0], wa0 * sa[1] + wb0 * sb[1], wa0 + wb0,
        wa1 * sa[0] + wb1 * sb[0], wa1 * sa[1] + wb1 * sb[1], wa1 + wb1,
        wa2 * sa[0] + wb2 * sb[0], wa2 * sa[1] + wb2 * sb[1], wa2 + wb2,
    )  # fmt: skip
    return (ex, ey, ua + a * r, y0), F


def sym3(m: np.ndarray) -> _Sym3:
    """The upper triangle of the ``(vx, vy, x0)`` block of a 4x4 covariance, as the filter keeps it."""
    a = np.asarray(m, dtype=np.float64)
    return (float(a[0, 0]), float(a[0, 1]), float(a[0, 2]), float(a[1, 1]), float(a[1, 2]), float(a[2, 2]))


def ekf_step(
    x: tuple[float, float, float],
    P: _Sym3,
    F: _F3 | None,
    Q: _Sym3,
    R: _Sym3,
    z: tuple[float, float, float] | None,
) -> tuple[tuple[float, float, float], _Sym3]:
    """``P = F P F^T + Q``, then (with ``z``) ``K = P (P + R)^-1``, ``x += K (z - x)``, ``P -= K P``.

    ``x`` is the predicted state; symmetric 3x3 matrices are their upper triangles. Written
    out in floats: a numpy call costs more than this whole step's arithmetic.
    """
    p00, p01, p02, p11, p12, p22 = P
    if F is not None:
        f00, f01, f02, f10, f11, f12, f20, f21, f22 = F
        a00 = f00 * p00 + f01 * p01 + f02 * p02
        a01 = f00 * p01 + f01 * p11 + f02 * p12
        a02 = f00 * p02 + f01 * p12 + f02 * p22
        a10 = f10 * p00 + f11 * p01 + f12 * p02
        a11 = f10 * p01 + f11 * p11 + f12 * p12
        a12 = f10 * p02 + f11 * p12 + f12 * p22
        a20 = f20 * p00 + f21 * p01 + f22 * p02
        a21 = f20 * p01 + f21 * p11 + f22 * p12
        a22 = f20 * p02 + f21 * p12 + f22 * p22
        p00 = a00 * f00 + a01 * f01 + a02 * f02
        p01 = a00 * f10 + a01 * f11 + a02 * f12
        p02 = a00 * f20 + a01 * f21 + a02 * f22
        p11 = a10 * f10 + a11 * f11 + a12 * f12
        p12 = a10 * f20 + a11 * f21 + a12 * f22
        p22 = a20 * f20 + a21 * f21 + a22 * f22
    p00, p01, p02, p11, p12, p22 = p00 + Q[0], p01 + Q[1], p02 + Q[2], p11 + Q[3], p12 + Q[4], p22 + Q[5]
    if z is None:
        return x, (p00, p01, p02, p11, p12, p22)
    s00, s01, s02, s11, s12, s22 = p00 + R[0], p01 + R[1], p02 + R[2], p11 + R[3], p12 + R[4], p22 + R[5]
    c00, c01, c02 = s11 * s22 - s12 * s12, s02 * s12 - s01 * s22, s01 * s12 - s02 * s11
    c11, c12, c22 = s00 * s22 - s02 * s02, s01 * s02 - s00 * s12, s00 * s11 - s01 * s01
    inv = 1.0 / (s00 * c00 + s01 * c01 + s02 * c02)
    i00, i01, i02, i11, i12, i22 = c00 * inv, c01 * inv, c02 * inv, c11 * inv, c12 * inv, c22 * inv
    k00, k01, k02 = (
        p00 * i00 + p01 * i01 + p02 * i02,
        p00 * i01 + p01 * i11 + p02 * i12,
        p00 * i02 + p01 * i12 + p02 * i22,
    )
    k10, k11, k12 = (
        p01 * i00 + p11 * i01 + p12 * i02,
        p01 * i01 + p11 * i11 + p12 * i12,
        p01 * i02 + p11 * i12 + p12 * i22,
    )
    k20, k21, k22 = (
        p02 * i00 + p12 * i01 + p22 * i02,
        p02 * i01 + p12 * i11 + p22 * i12,
        p02 * i02 + p12 * i12 + p22 * i22,
    )
    r0, r1, r2 = z[0] - x[0], z[1] - x[1], z[2] - x[2]
    xn = (
        x[0] + k00 * r0 + k01 * r1 + k02 * r2,
        x[1] + k10 * r0 + k11 * r1 + k12 * r2,
        x[2] + k20 * r0 + k21 * r1 + k22 * r2,
    )
    Pn = (
        p00 - (k00 * p00 + k01 * p01 + k02 * p02),
        p01 - (k00 * p01 + k01 * p11 + k02 * p12),
        p02 - (k00 * p02 + k01 * p12 + k02 * p22),
        p11 - (k10 * p01 + k11 * p11 + k12 * p12),
        p12 - (k10 * p02 + k11 * p12 + k12 * p22),
        p22 - (k20 * p02 + k21 * p12 + k22 * p22),
    )
    return xn, Pn


class InteractionLineFilter:
    """EKF of one edge line: prediction by :func:`predict_line`, update with ``H = I``.

    The same life cycle as ``kalman.LineKalmanFilter``: initialised by the first measurement
    with ``P0``, coasting on the prediction for at most ``max_coast`` frames without one, then
    reset. Without a motion (no odometry) or a depth, the prediction is the state itself.

    The anchor row ``y0`` is the parametrisation of the line, not something measured with
    noise: the extractor anchors every fit at one row, and a measurement anchored elsewhere is
    the same line re-anchored at the state's row before the update. So the filter estimates
    ``(vx, vy, x0)`` with the corresponding 3x3 blocks of the 4x4 ``Q``, ``R``, ``P0``, and
    ``y0``'s innovation is zero by construction.
    """

    def __init__(self, Q: np.ndarray, R: np.ndarray, P0: np.ndarray, *, max_coast: int = 5) -> None:
        if max_coast < 0:
            raise ConfigError(f"kalman.max_coast: must be >= 0, got {max_coast}")
        self.Q, self.R, self.P0 = sym3(Q), sym3(R), sym3(P0)
        self.max_coast = int(max_coast)
        self._x: _State = (0.0, 0.0, 0.0, 0.0)
        self._P: _Sym3 = self.P0
        self._initialised = False
        self._coasted = 0

    @property
    def initialised(self) -> bool:
        return self._initialised

    @property
    def state(self) -> np.ndarray | None:
        return np.array(self._x) if self._initialised else None

    @property
    def covariance(self) -> np.ndarray | None:
        """The ``(vx, vy, x0)`` covariance (3x3)."""
        if not self._initialised:
            return None
        p00, p01, p02, p11, p12, p22 = self._P
        return np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]])

    def reset(self) -> None:
        self._initialised = False
        self._coasted = 0

    def step(
        self, measurement: Line | None, motion: Motion | None, depth: float | None, intr: CameraIntrinsics
    ) -> Line | None:
        """Predict from the last frame by ``motion`` at ``depth``, then update with ``measurement``."""
        z: tuple[float, float, float] | None = None
        if measurement is not None:
            m = measurement
            if math.isfinite(m.vx + m.vy + m.x0 + m.y0):
                if not self._initialised:
                    self._x, self._P, self._initialised, self._coasted = (
                        (m.vx, m.vy, m.x0, m.y0),
                        self.P0,
                        True,
                        0,
                    )
                    return measurement
                y0 = self._x[3]
                if m.y0 == y0:
                    z = (m.vx, m.vy, m.x0)
                elif m.vy != 0.0:
                    z = (m.vx, m.vy, m.x0 + (y0 - m.y0) * m.vx / m.vy)
        if not self._initialised:
            return None
        if z is None and self._coasted >= self.max_coast:
            self.reset()
            return None
        pred = None
        if motion is not None and depth is not None and math.isfinite(depth):
            pred = predict_line(self._x, motion, depth, intr)
        if pred is None:
            (vx, vy, x0, y0), F = self._x, None
        else:
            (vx, vy, x0, y0), F = pred
        (vx, vy, x0), self._P = ekf_step((vx, vy, x0), self._P, F, self.Q, self.R, z)
        self._coasted = 0 if z is not None else self._coasted + 1
        if not math.isfinite(vx + vy + x0):
            self.reset()
            return None
        self._x = (vx, vy, x0, y0)
        norm = math.hypot(vx, vy)  # Line.from_state on floats
        if norm > 0.0:
            vx, vy = vx / norm, vy / norm
        return Line(-vx, -vy, x0, y0) if vy < 0.0 else Line(vx, vy, x0, y0)


class InteractionTwinFilter:
    """Both edge filters with the frame's motion computed once (``TwinLineFilter``'s role).

    ``step`` takes this frame's camera twist (in C), its stamp and the depth of the previous
    frame (the depth at which the previous lines are back-projected); the motion goes from
    the previous frame's twist to this one's over the stamps' interval.
    """

    def __init__(self, Q: np.ndarray, R: np.ndarray, P0: np.ndarray, *, max_coast: int = 5) -> None:
        self.left = InteractionLineFilter(Q, R, P0, max_coast=max_coast)
        self.right = InteractionLineFilter(Q, R, P0, max_coast=max_coast)
        self._nu_prev: tuple[float, ...] | None = None
        self._t_prev: int | None = None

    def step(
        self,
        left: Line | None,
        right: Line | None,
        nu_camera: np.ndarray | None,
        t_ns: int,
        depth: float | None,
        intr: CameraIntrinsics,
    ) -> tuple[Line | None, Line | None]:
        nu = None
        if nu_camera is not None:
            values = tuple(np.asarray(nu_camera, dtype=np.float64).reshape(6).tolist())
            nu = values if math.isfinite(sum(values)) else None
        motion = None
        if self._nu_prev is not None and self._t_prev is not None and t_ns > self._t_prev:
            motion = camera_motion(self._nu_prev, nu, (t_ns - self._t_prev) / 1e9)
        self._nu_prev, self._t_prev = nu, t_ns
        return self.left.step(left, motion, depth, intr), self.right.step(right, motion, depth, intr)

    def reset(self) -> None:
        self.left.reset()
        self.right.reset()


def interaction_noise(
    model: LinearModel, noise: str = "model", Q: np.ndarray | None = None, R: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, str]:
    """The EKF's ``(Q, R)`` and where they come from (``kalman.noise``, as ``kalman.filter_noise``).

    ``R`` is the measurement's, whatever predicts, so it is ``filter_noise``'s. ``Q``: the
    model's ``Q_interaction`` under ``model`` when it has one; else the model's DMD ``Q`` (its
    one-step residual is larger than the camera motion's, so the filter trusts the
    prediction less than it could), else the authors'. ``kalman.Q`` replaces either.
    """
    q_dmd, r_model, _ = filter_noise(model, noise)
    use_model = noise == "model" and model.Q is not None and model.R is not None
    if use_model and model.Q_interaction is not None:
        q, source = model.Q_interaction, "model (Q_interaction)"
    elif use_model:
        q, source = q_dmd, "model (no Q_interaction: its DMD Q)"
    else:
        q, source = q_dmd, "authors"
    overrides = [k for k, v in (("Q", Q), ("R", R)) if v is not None]
    if overrides:
        source += " with kalman." + "/".join(overrides)
    q_out, r_out, _ = filter_noise(model, noise, q if Q is None else Q, r_model if R is None else R)
    return np.array(q_out), np.array(r_out), source
