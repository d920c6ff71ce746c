"""From the two filtered edge lines to the task features and their Jacobian (DESIGN steps 3-5).

Conventions fixed by DESIGN (the paper leaves them open): centred pixel coordinates
``ubar = u - cx``, ``vbar = v - cy``; ``theta = atan2(du, dv)`` is 0 when the array runs
along the image v axis; ``r`` is the signed distance from the principal point to the
centre line, > 0 when the line is right of it.

Units of the task: DESIGN step 5 defines ``J = J_l J_f T^-1`` with ``J_l`` the derivative of
``(r [px], theta [rad])``, while the servo error is ``xi_tilde = alpha(xi_d) - alpha(xi)`` with
``alpha = (r / r_max, theta)``. :func:`task_jacobian` follows DESIGN (and the paper) literally,
so ``J nu_c = K xi_tilde`` gives ``d(r / r_max)/dt = -(K_r / r_max) (r / r_max)``: with Table 2's
``K = diag(150, 0.5)`` and ``r_max = 320`` both features decay at about 0.5 1/s, which is the
paper's ~7 s settling time. The Jacobian of ``alpha`` itself (``alpha_units=True``) would make
the r loop 320 times faster and command tens of m/s with the same gains.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from pvreplay.pipeline.camera import DEFAULT_EXTRINSICS, Extrinsics
from pvreplay.pipeline.lines import Line
from pvreplay.records import CameraIntrinsics

DepthMode = Literal["measured", "constant"]
HeightSource = Literal["depth", "odometry"]

Point = np.ndarray | tuple[float, float]
"""A centred image point ``(ubar, vbar)``."""

#: Feature-point half distance (px) when flying at the desired height (DESIGN step 3).
P_F_NOMINAL_PX = 100.0


@dataclass(frozen=True, slots=True)
class CentreLine:
    """The array's centre line (absolute pixels) through ``(u_o, v_o)``, unit direction ``(dx, dy)``, dy > 0.

    ``d_l1l2_px`` is the distance between the two edge lines along row ``v_o = cy``.
    """

    u_o: float
    v_o: float
    dx: float
    dy: float
    d_l1l2_px: float

    @property
    def direction(self) -> tuple[float, float]:
        return (self.dx, self.dy)

    def u_at(self, v: float | np.ndarray) -> float | np.ndarray:
        """Column where the centre line crosses row ``v`` (absolute pixels)."""
        return self.u_o + (v - self.v_o) * self.dx / self.dy


@dataclass(frozen=True, slots=True)
class LineFeatures:
    """Everything steps 3-4 produce for one frame; ``zeta1``/``zeta2`` are centred pixels."""

    centre: CentreLine
    zeta1: tuple[float, float]
    zeta2: tuple[float, float]
    p_f: float
    r: float
    theta: float
    xi_tilde: tuple[float, float]


def centre_line(left: Line, right: Line, cy: float) -> CentreLine:
    """Mean direction of the two edge lines, through the midpoint of their crossings with row ``cy``.

    The directions are first brought to ``vy > 0`` so that averaging never cancels them.
    """
    lx, ly = (left.vx, left.vy) if left.vy >= 0.0 else (-left.vx, -left.vy)
    rx, ry = (right.vx, right.vy) if right.vy >= 0.0 else (-right.vx, -right.vy)
    dx, dy = lx + rx, ly + ry
    norm = math.hypot(dx, dy)
    if norm == 0.0 or dy <= 0.0:
        raise ValueError("centre_line: the edge lines are horizontal or degenerate")
    ul, ur = left.u_at(cy), right.u_at(cy)
    return CentreLine(u_o=0.5 * (ul + ur), v_o=float(cy), dx=dx / norm, dy=dy / norm, d_l1l2_px=abs(ur - ul))


def feature_point_distance(
    d_l1l2_px: float,
    fx: float,
    *,
    array_width_m: float = 2.0,
    eta_zd: float = 3.0,
    d_desired_px: float | None = None,
) -> float:
    """``p_f = 100 * d_L1L2 / d_desired`` with ``d_desired = fx * array_width_m / eta_zd`` unless given.

    ``d_desired_px = 130`` reproduces the authors' fixed value. Scaling ``p_f`` with the
    apparent array width keeps the two feature points on the same 3D spots of the array
    as the height changes.
    """
    d_des = fx * array_width_m / eta_zd if d_desired_px is None else d_desired_px
    if not d_des > 0.0:
        raise ValueError(f"feature_point_distance: d_desired must be > 0, got {d_des}")
    return P_F_NOMINAL_PX * d_l1l2_px / d_des


def feature_points(
    centre: CentreLine,
    intr: CameraIntrinsics,
    *,
    array_width_m: float = 2.0,
    eta_zd: float = 3.0,
    d_desired_px: float | None = None,
    p_f_override: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Feature points ``zeta1``, ``zeta2`` (centred px): ``p_f`` either side of ``u_o`` on the centre line.

    ``zeta1 = (u_o - p_f sin theta, v_o - p_f cos theta)``, ``zeta2`` with ``+``; since
    ``(sin theta, cos theta)`` is the unit direction, ``zeta1`` is the upper point. ``p_f_override``
    fixes ``p_f`` directly (bypassing the width rule).
    """
    p_f = (
        p_f_override
        if p_f_override is not None
        else feature_point_distance(
            centre.d_l1l2_px, intr.fx, array_width_m=array_width_m, eta_zd=eta_zd, d_desired_px=d_desired_px
        )
    )
    uo, vo = centre.u_o - intr.cx, centre.v_o - intr.cy
    zeta1 = np.array([uo - p_f * centre.dx, vo - p_f * centre.dy])
    zeta2 = np.array([uo + p_f * centre.dx, vo + p_f * centre.dy])
    return zeta1, zeta2


def line_features(zeta1: Point, zeta2: Point) -> tuple[float, float]:
    """``(r, theta)`` of the line through two centred points (DESIGN step 4).

    ``theta = atan2(du, dv)`` with ``(du, dv) = zeta2 - zeta1`` and
    ``r = ubar1 cos theta - vbar1 sin theta`` (the same for any point on the line).
    """
    u1, v1 = float(zeta1[0]), float(zeta1[1])
    theta = math.atan2(float(zeta2[0]) - u1, float(zeta2[1]) - v1)
    return u1 * math.cos(theta) - v1 * math.sin(theta), theta


def task_error(r: float, theta: float, *, r_max: float, r_d: float = 0.0, theta_d: float = 0.0) -> np.ndarray:
    """``xi_tilde = alpha(xi_d) - alpha(xi)``, ``alpha = (r / r_max, theta)``; r_max: half the width.

    The paper writes ``xi_d - alpha(xi)`` with ``xi_d`` already in ``alpha`` units; with the
    paper's ``r_d = 0`` both readings agree.
    """
    return np.array([(r_d - r) / r_max, theta_d - theta])


def features_from_lines(
    left: Line,
    right: Line,
    intr: CameraIntrinsics,
    *,
    array_width_m: float = 2.0,
    eta_zd: float = 3.0,
    d_desired_px: float | None = None,
    p_f_override: float | None = None,
    r_d: float = 0.0,
    theta_d: float = 0.0,
) -> LineFeatures:
    """Steps 3-4 in one call: centre line, feature points, ``(r, theta)`` and the task error."""
    centre = centre_line(left, right, intr.cy)
    p_f = (
        p_f_override
        if p_f_override is not None
        else feature_point_distance(
            centre.d_l1l2_px, intr.fx, array_width_m=array_width_m, eta_zd=eta_zd, d_desired_px=d_desired_px
        )
    )
    # feature_points, line_features and task_error on plain floats (the same operations)
    uo, vo = centre.u_o - intr.cx, centre.v_o - intr.cy
    z1 = (uo - p_f * centre.dx, vo - p_f * centre.dy)
    z2 = (uo + p_f * centre.dx, vo + p_f * centre.dy)
    r, theta = line_features(z1, z2)
    return LineFeatures(
        centre=centre,
        zeta1=z1,
        zeta2=z2,
        p_f=float(p_f),
        r=r,
        theta=theta,
        xi_tilde=((r_d - r) / (intr.width / 2.0), theta_d - theta),
    )


def point_interaction_matrix(ubar: float, vbar: float, z: float, fx: float, fy: float) -> np.ndarray:
    """Interaction matrix (2x6) of a static point in centred pixels for the camera twist ``[v_C, w_C]``.

    Chaumette & Hutchinson (2006), eq. 11: for normalised ``x = ubar/fx``, ``y = vbar/fy``
    ``L = [[-1/z, 0, x/z, x y, -(1 + x^2), y], [0, -1/z, y/z, 1 + y^2, -x y, -x]]``; rows scaled
    by ``fx`` and ``fy`` for pixel units. This is the convention of the paper's eq. (3) (a
    fixed feature point, ``zeta_dot = J_f T^-1 nu_b``): the twist is the camera's own velocity
    in C, the scene is still, and ``z`` is the depth along the optical axis.
    """
    return np.array(_point_rows(ubar, vbar, z, fx, fy))


def _point_rows(ubar: float, vbar: float, z: float, fx: float, fy: float) -> list[list[float]]:
    iz = 1.0 / z
    return [
        [-fx * iz, 0.0, ubar * iz, ubar * vbar / fy, -(fx + ubar * ubar / fx), fx * vbar / fy],
        [0.0, -fy * iz, vbar * iz, fy + vbar * vbar / fy, -ubar * vbar / fx, -fy * ubar / fx],
    ]


def feature_jacobian(
    zeta1: Point, zeta2: Point, z: float | tuple[float, float], fx: float, fy: float
) -> np.ndarray:
    """``J_f`` (4x6): the two point interaction matrices stacked, rows ``(u1, v1, u2, v2)``.

    ``z`` is one depth for both points (the pipeline's median depth) or one per point.
    """
    # a Python float first: np.ndim costs more than the rest of the 4x6 rows
    one = isinstance(z, (float, int, np.generic)) or np.ndim(z) == 0
    z1, z2 = (float(z), float(z)) if one else (float(z[0]), float(z[1]))  # type: ignore[arg-type,index]
    return np.array(
        _point_rows(float(zeta1[0]), float(zeta1[1]), z1, fx, fy)
        + _point_rows(float(zeta2[0]), float(zeta2[1]), z2, fx, fy)
    )


def line_jacobian(zeta1: Point, zeta2: Point) -> np.ndarray:
    """``J_l`` (2x4): exact derivative of ``(r, theta)`` (pixels, radians) w.r.t. ``(u1, v1, u2, v2)``.

    ``d theta = (dv d(du) - du d(dv)) / rho^2`` and ``d r = d ubar1 cos - d vbar1 sin
    - (ubar1 sin + vbar1 cos) d theta``. Infinite/NaN when the points coincide.
    """
    u1, v1, u2, v2 = float(zeta1[0]), float(zeta1[1]), float(zeta2[0]), float(zeta2[1])
    du, dv = u2 - u1, v2 - v1
    rho2 = du * du + dv * dv
    theta = math.atan2(du, dv)
    c, s = math.cos(theta), math.sin(theta)
    k = -(u1 * s + v1 * c)  # d r / d theta at fixed (u1, v1)
    if rho2 == 0.0 or not math.isfinite(rho2):  # numpy gives the inf / NaN entries
        with np.errstate(divide="ignore", invalid="ignore"):
            g = np.array([-dv, du, dv, -du]) / np.float64(rho2)  # d theta / d(u1, v1, u2, v2)
        dr = k * g
        dr[0] += c
        dr[1] -= s
        return np.vstack([dr, g])
    g0, g1, g2, g3 = -dv / rho2, du / rho2, dv / rho2, -du / rho2
    return np.array([[k * g0 + c, k * g1 - s, k * g2, k * g3], [g0, g1, g2, g3]])


def task_jacobian(
    zeta1: Point,
    zeta2: Point,
    z: float | tuple[float, float],
    intr: CameraIntrinsics,
    ext: Extrinsics = DEFAULT_EXTRINSICS,
    *,
    alpha_units: bool = False,
    r_max: float | None = None,
) -> np.ndarray:
    """``J = J_l J_f T^-1`` (2x6, DESIGN step 5): body twist (in B) -> rates of ``(r [px/s], theta [rad/s])``.

    ``z`` is the depth used in ``J_f`` (one value, or one per point). With
    ``alpha_units=True`` the first row is divided by ``r_max`` (default half the image
    width), giving the rate of ``alpha = (r / r_max, theta)`` instead; see the module notes
    for why the pipeline uses the DESIGN form.
    """
    # np.dot, not @: the same products of these small arrays without matmul's per-call cost
    J = np.dot(
        np.dot(line_jacobian(zeta1, zeta2), feature_jacobian(zeta1, zeta2, z, intr.fx, intr.fy)), ext.T_inv
    )
    if alpha_units:
        J[0] /= intr.width / 2.0 if r_max is None else r_max
    return J


def depth_along_centre_line(
    depth_mm: np.ndarray,
    centre: CentreLine,
    panel_mask: np.ndarray | None = None,
    *,
    panel_upper_mm: int | None = None,
) -> float | None:
    """Median depth (m) of the panel pixels the centre line crosses, one pixel per image row.

    Zeros (no measurement) are ignored; with ``panel_mask`` only its non-zero pixels count,
    so ground seen between or beside the panels does not bias the depth. ``panel_upper_mm``
    is that mask as the extractor's threshold (``Extraction.panel_upper_mm``: panel where
    ``1 <= d <= panel_upper_mm``), tested on the crossed pixels alone. ``None`` when no
    pixel qualifies (the caller falls back to the last value).

    Per frame this is a handful of numpy calls on one value per row: the line's columns
    (rounded half to even, like ``np.rint``), one flat gather each from the depth and the
    mask, and the median of the kept values by a sort (the mean of the two middle values for
    an even count, as ``np.median`` gives). The rounded columns are monotone in the row (a
    linear function of it, each float step monotone), so the rows inside the image are one
    run, found by two ``searchsorted`` instead of masks and boolean gathers.
    """
    h, w = depth_mm.shape[:2]
    # u_at's arithmetic, (v - v_o) * dx / dy + u_o, with v - v_o cached: v_o is the camera's cy
    u = np.divide(np.multiply(_rows_from(h, centre.v_o), centre.dx), centre.dy)
    np.add(u, centre.u_o, out=u)
    np.rint(u, out=u)
    lo_hi = _inside_run(u, w, centre)
    if lo_hi is None:  # a slope that is not finite: test every row
        rows = _rows(h)
        inside = (u >= 0.0) & (u < w)
        flat = rows[inside] * w + u[inside]
        index = flat.astype(np.intp)
    else:
        lo, hi = lo_hi
        # the columns are whole numbers already: the cast in the add is exact
        index = np.add(_row_starts(h, w)[lo:hi], u[lo:hi], dtype=np.intp, casting="unsafe")
    d = np.take(depth_mm.ravel(), index)  # a view for the usual contiguous image
    keep = d > 0
    if d.dtype.kind == "f":
        keep &= np.isfinite(d)
    if panel_mask is not None:
        keep &= np.take(panel_mask.ravel(), index) != 0
    if panel_upper_mm is not None:
        keep &= d <= panel_upper_mm
        if d.dtype.kind == "f":  # integer depths kept above are >= 1 already
            keep &= d >= 1
    kept = d[keep]
    n = kept.shape[0]
    if n == 0:
        return None
    kept.sort()
    mid = n // 2
    median = float(kept[mid]) if n % 2 else (float(kept[mid - 1]) + float(kept[mid])) / 2.0
    return median / 1000.0


def _inside_run(u: np.ndarray, width: int, centre: CentreLine) -> tuple[int, int] | None:
    """Rows ``[lo, hi)`` whose column ``u`` lies in ``[0, width)``; None when ``u`` need not be monotone."""
    dx, dy = centre.dx, centre.dy
    if not (math.isfinite(dx + dy + centre.u_o + centre.v_o) and dy != 0.0):
        return None
    if (dx >= 0.0) == (dy > 0.0) or dx == 0.0:  # non-decreasing
        return int(u.searchsorted(0.0)), int(u.searchsorted(float(width)))
    flipped = u[::-1]
    a, b = int(flipped.searchsorted(0.0)), int(flipped.searchsorted(float(width)))
    return u.shape[0] - b, u.shape[0] - a


_ROWS: dict[int, np.ndarray] = {}
_ROW_STARTS: dict[tuple[int, int], np.ndarray] = {}


def _rows(height: int) -> np.ndarray:
    """``0 .. height-1`` as float64, built once per image height (read-only)."""
    rows = _ROWS.get(height)
    if rows is None:
        rows = np.arange(height, dtype=np.float64)
        rows.setflags(write=False)
        _ROWS[height] = rows
    return rows


_ROWS_FROM: dict[tuple[int, float], np.ndarray] = {}


def _rows_from(height: int, v_o: float) -> np.ndarray:
    """``rows - v_o`` (float64, read-only), built once per image height and centre row."""
    key = (height, v_o)
    out = _ROWS_FROM.get(key)
    if out is None:
        if len(_ROWS_FROM) > 64:  # a log changing its camera often: keep the cache small
            _ROWS_FROM.clear()
        out = _rows(height) - v_o
        out.setflags(write=False)
        _ROWS_FROM[key] = out
    return out


def _row_starts(height: int, width: int) -> np.ndarray:
    """Flat index of each row's first pixel (intp), built once per image size (read-only)."""
    starts = _ROW_STARTS.get((height, width))
    if starts is None:
        starts = np.arange(height, dtype=np.intp) * width
        starts.setflags(write=False)
        _ROW_STARTS[(height, width)] = starts
    return starts


def jacobian_depth(
    mode: DepthMode,
    depth_mm: np.ndarray | None = None,
    centre: CentreLine | None = None,
    panel_mask: np.ndarray | None = None,
    *,
    constant_m: float = 1.0,
) -> float | None:
    """Depth ``z`` (m) for ``J_f``: ``measured`` (the paper) or ``constant`` (1.0 m, the authors' code)."""
    if mode == "constant":
        return constant_m
    if mode != "measured":
        raise ValueError(f"depth_mode must be 'measured' or 'constant', got {mode!r}")
    if depth_mm is None or centre is None:
        return None
    return depth_along_centre_line(depth_mm, centre, panel_mask)


def height_over_array(
    source: HeightSource,
    *,
    depth_m: float | None = None,
    odom_z: float | None = None,
    array_z_m: float = 0.0,
    ext: Extrinsics = DEFAULT_EXTRINSICS,
) -> float | None:
    """Height ``eta_z`` of the body frame over the array surface (DESIGN "Height over the array").

    ``depth``: the median panel depth along the centre line plus the camera's offset below
    the body (``-t_bc[2]``, roll = pitch = 0); ``odometry``: odometry z minus ``array_z_m``.
    ``None`` when the input is missing or not finite (the caller keeps the last value).
    """
    if source == "depth":
        if depth_m is None or not math.isfinite(depth_m):
            return None
        return depth_m - float(ext.t_bc[2])
    if source == "odometry":
        if odom_z is None or not math.isfinite(odom_z):
            return None
        return odom_z - array_z_m
    raise ValueError(f"height_source must be 'depth' or 'odometry', got {source!r}")
