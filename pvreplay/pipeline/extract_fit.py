"""The line fits of DESIGN step 1 ("Line fit", ``extract.line_fit``): ``huber``, ``l1``, ``l2``.

``l1`` is ``cv2.fitLine(DIST_L1)``, the authors' call. cv2 fits every robust distance with 20
restarts from random 10-point subsets, 30 reweighting rounds each, so it costs ~3.7 us per
point (~3.5 ms per 640x480 frame), which was most of the frame's time. ``huber`` reaches the
same accuracy against truth in about ten cheap reweighting rounds from one deterministic start:

- start: the L2 (total least squares) line, the principal axis of the points;
- scale: ``s = max(1.4826 median |r_i|, SCALE_FLOOR_PX)`` of the perpendicular residuals
  ``r_i`` to that start (the MAD about the fitted line, as in statsmodels' RLM; the floor lets
  a perfect line converge instead of dividing by zero), then held fixed, so every round
  minimises one fixed Huber loss;
- each round: Huber weights ``w_i = min(1, k s / |r_i|)`` of the residuals to the current
  line and the weighted principal axis as the next line. Weighted TLS minimises the
  reweighted objective exactly and the weights are the Huber loss's quadratic majoriser, so
  a round never increases the loss (majorise-minimise): the rounds converge;
- over-relaxed: the next round starts from ``old + omega (new - old)`` (angle and point)
  instead of ``new``. The rounds converge linearly, the line's error shrinking by a factor
  ``rho`` (about 0.5) per plain round, by ``1 - omega + omega rho`` per relaxed one. The
  first relaxed round uses ``OMEGA = 1.5``; from then on ``rho`` is estimated from the
  ratio of successive moves and ``omega = 1 / (1 - rho)`` (at most ``OMEGA_MAX``), the
  step that would land on the fixed point of a one-dimensional linear iteration. On the
  sample's frames the median frame takes 5 rounds (6 with a fixed 1.5, 10 plain). A set
  whose move grows instead of shrinking goes on with plain rounds, whose monotone descent
  is the guarantee;
- stop when a round moves the line less than ``TOL_PX`` anywhere over the points (the shift
  of its point at the points' mean plus its turn times twice the points' RMS distance from
  that mean) and return that round's line, or after ``MAX_ROUNDS`` rounds. Relaxed or not,
  the answer is within about ``TOL_PX`` of the loss's minimiser (0.0012 px at most from the
  plain rounds' answer on the sample's frames).

``k = 0.2`` rather than the textbook 1.345 (95 % efficiency under Gaussian noise): the edge
scans' outliers are one-sided runs of rows (a white blob beside the frame, spread over 50 rows
by the dilation; a depth hole), not Gaussian tails, and with 1.345 they tilt the line: on the
simulated frames of ``tests/test_line_fit_accuracy.py`` the 95th percentile of the theta error
was 2.4x ``l1``'s. As ``k -> 0`` the Huber loss tends to L1; 0.2 keeps a quadratic core of
``0.2 s`` that makes each round a well-posed weighted PCA, and matches ``l1`` there.

The weighted moments of a round are one product ``w @ M`` with the per-point monomials
``M = [1, x, y, x^2, xy, y^2]`` built once, and the 2x2 principal axis is closed form, so a
round is a handful of numpy calls on ~500 points. Coordinates are centred on each set's
middle point before squaring, so the moments keep their precision at any image size.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import cv2
import numpy as np

from pvreplay.pipeline.lines import Line

#: Names accepted by ``extract.line_fit``; the ``reference`` extractor always uses ``l1``.
LINE_FITS: tuple[str, ...] = ("huber", "l1", "l2")
HUBER_K = 0.2
MAD_TO_SIGMA = 1.4826
SCALE_FLOOR_PX = 0.1
TOL_PX = 1e-3
MAX_ROUNDS = 100
#: Over-relaxation of the first relaxed round (module notes): 1 is plain majorise-minimise.
OMEGA = 1.5
#: The largest over-relaxation the rate estimate may choose.
OMEGA_MAX = 3.0

LineFit = Callable[[np.ndarray, float, float], Line | None]
"""``fit(points, reps, aeps)``: ``(n, 2)`` int32 ``(u, v)`` points -> line with ``vy > 0``, or None."""


def _finish(vx: float, vy: float, x0: float, y0: float) -> Line | None:
    if not math.isfinite(vx + vy + x0 + y0):  # a sum is finite only when every term is
        return None
    if vy < 0.0:
        vx, vy = -vx, -vy
    return Line(vx, vy, x0, y0)


def _cv2_fit(points: np.ndarray, dist: int, reps: float, aeps: float) -> Line | None:
    if points.shape[0] < 2:
        return None
    vx, vy, x0, y0 = (
        float(v)
        for v in cv2.fitLine(points.reshape(-1, 1, 2).astype(np.float32), dist, 0, reps, aeps).ravel()
    )
    return _finish(vx, vy, x0, y0)


def fit_l1(points: np.ndarray, reps: float = 0.01, aeps: float = 0.01) -> Line | None:
    """``cv2.fitLine`` with ``DIST_L1`` (the authors' fit); None under 2 points."""
    return _cv2_fit(points, cv2.DIST_L1, reps, aeps)


def fit_l2(points: np.ndarray, reps: float = 0.01, aeps: float = 0.01) -> Line | None:
    """``cv2.fitLine`` with ``DIST_L2`` (total least squares, not robust); None under 2 points."""
    return _cv2_fit(points, cv2.DIST_L2, reps, aeps)


_Axis = tuple[float, float, float, float]
"""``(dx, dy, mx, my)``: unit direction and a point of a line in the centred frame."""


def _axis(m: Sequence[float]) -> _Axis | None:
    """Principal axis ``(dx, dy)`` and mean ``(mx, my)`` of moments ``[S, Sx, Sy, Sxx, Sxy, Syy]``."""
    sw, sx, sy, sxx, sxy, syy = m
    if not sw > 0.0:
        return None
    mx, my = sx / sw, sy / sw
    cxx = sxx / sw - mx * mx
    cxy = sxy / sw - mx * my
    cyy = syy / sw - my * my
    # major eigenvector of [[cxx, cxy], [cxy, cyy]]: angle 0.5 atan2(2 cxy, cxx - cyy)
    phi = 0.5 * math.atan2(2.0 * cxy, cxx - cyy)
    dx, dy = math.cos(phi), math.sin(phi)
    if dy < 0.0 or (dy == 0.0 and dx < 0.0):
        dx, dy = -dx, -dy
    return dx, dy, mx, my


def huber_rounds(point_sets: Sequence[np.ndarray]) -> list[tuple[Line | None, int]]:
    """The Huber fit of the module notes for each point set, and the rounds each took.

    The sets are fitted side by side in one block (set ``i``'s monomials in rows ``i``,
    ``m + i``, ... of a ``6m x N`` matrix, zero over the other sets' columns), so a round is
    the same few numpy calls for both edges of a frame. A set whose line has converged
    stops changing, so its line does not depend on the others' (up to rounding).

    A round is five numpy calls (residuals, ``|r|``, the two of the weight, the moments)
    and plain-float arithmetic per set: on ~900 points of a frame the calls' fixed cost,
    not the points, sets the time, so nothing else is done per round with arrays.
    """
    m = len(point_sets)
    counts = [int(s.shape[0]) for s in point_sets]
    total = sum(counts)
    block = np.zeros((6 * m, total))  # rows [1 | x | y | x^2 | xy | y^2], m rows each
    slices: list[slice] = []
    centres: list[tuple[float, float]] = []
    # each set centred on its middle point (exact in integers): its points lie within the
    # set's extent of it, so the squares keep their precision at any image size
    shift = [[0.0] * m for _ in range(2 * m)]
    lo = 0
    for i, (pts, n) in enumerate(zip(point_sets, counts, strict=True)):
        sl = slice(lo, lo + n)
        slices.append(sl)
        lo += n
        centre = (0, 0)
        if n:
            block[i, sl] = 1.0
            block[m + i : 3 * m : m, sl] = pts.T
            centre = pts[n // 2].tolist()
            shift[i][i], shift[m + i][i] = centre
        centres.append((float(centre[0]), float(centre[1])))
    xy = block[m : 3 * m]
    xy -= np.dot(shift, block[:m])  # each set's centre over its own columns
    x, y = block[m : 2 * m], block[2 * m : 3 * m]
    np.multiply(x, x, out=block[3 * m : 4 * m])
    np.multiply(x, y, out=block[4 * m : 5 * m])
    np.multiply(y, y, out=block[5 * m :])
    ones = np.ones(total)
    start = np.dot(block, ones).tolist()
    lines: list[_Axis | None] = [None] * m
    reach = [1.0] * m
    for i in range(m):
        if counts[i] >= 2:
            lines[i] = _axis(start[i::m])
        if counts[i]:
            # twice the RMS distance from the mean: beyond the ends of an evenly covered segment
            sw, sx, sy, sxx, _, syy = start[i::m]
            spread = max((sxx + syy) / sw - ((sx / sw) ** 2 + (sy / sw) ** 2), 0.0)
            reach[i] = max(2.0 * math.sqrt(spread), 1.0)
    active = [i for i in range(m) if lines[i] is not None]
    rounds = [0] * m
    linear = block[: 3 * m]
    coef = np.zeros(3 * m)
    resid = np.empty(total)
    w = np.empty(total)
    t: np.ndarray | None = None
    # np.dot, not np.matmul: the same BLAS product without the gufunc's per-call cost
    dot, absolute, maximum, divide = np.dot, np.abs, np.maximum, np.divide
    atan2, cos, sin = math.atan2, math.cos, math.sin
    omega = [OMEGA] * m
    plain = [False] * m
    last_move = [math.inf] * m
    final: list[_Axis | None] = list(lines)
    while active:
        for i in active:
            dx, dy, mx, my = lines[i]  # type: ignore[misc]
            coef[i], coef[m + i], coef[2 * m + i] = dy * mx - dx * my, -dy, dx
        dot(coef, linear, out=resid)
        absolute(resid, out=resid)
        if t is None:  # the scale, from the residuals to the L2 start
            # Sets without a line get any positive scale: their weights are never used, but a
            # zero would make 0/0 there, and 0 * NaN would spoil the other sets' moments.
            scales = [1.0] * m
            for i in active:
                part = resid[slices[i]].copy()
                k = counts[i] // 2  # the upper median for even n: the scale need only be robust
                part.partition(k)
                scales[i] = HUBER_K * max(MAD_TO_SIGMA * float(part[k]), SCALE_FLOOR_PX)
            t = dot(scales, block[:m])
        maximum(resid, t, out=w)
        divide(t, w, out=w)
        moments = dot(block, w).tolist()
        still = []
        for i in active:
            rounds[i] += 1
            # _axis and _movement written out (the same arithmetic): a round's Python is
            # most of its time on a frame's few hundred points
            sw, sx, sy, sxx, sxy, syy = moments[i::m]
            if not sw > 0.0:
                continue
            mx, my = sx / sw, sy / sw
            cxx = sxx / sw - mx * mx
            cxy = sxy / sw - mx * my
            cyy = syy / sw - my * my
            phi = 0.5 * atan2(2.0 * cxy, cxx - cyy)
            dx, dy = cos(phi), sin(phi)
            if dy < 0.0 or (dy == 0.0 and dx < 0.0):
                dx, dy = -dx, -dy
            odx, ody, omx, omy = lines[i]  # type: ignore[misc]
            moved = abs(-dy * (omx - mx) + dx * (omy - my)) + abs(reach[i] * (-dy * odx + dx * ody))
            final[i] = (dx, dy, mx, my)
            if moved < TOL_PX:
                continue
            still.append(i)
            last = last_move[i]
            last_move[i] = moved
            if moved >= last:  # not contracting: plain rounds from here on
                omega[i] = 1.0
                plain[i] = True
            elif not plain[i] and last < math.inf:
                # a linear iteration's error shrinks by rho per plain round, by
                # q = 1 - w + w rho per relaxed one: rho from the moves, then w = 1 / (1 - rho)
                w_used = omega[i]
                rho = (moved / last - 1.0 + w_used) / w_used
                omega[i] = OMEGA_MAX if rho >= 1.0 - 1.0 / OMEGA_MAX else max(1.0 / (1.0 - rho), 1.0)
            step = omega[i]
            if step == 1.0:
                lines[i] = (dx, dy, mx, my)
                continue
            # the angle difference of the two directions, within (-pi/2, pi/2] (lines, not vectors)
            turn = atan2(odx * dy - ody * dx, odx * dx + ody * dy)
            if turn > 0.5 * math.pi:
                turn -= math.pi
            elif turn <= -0.5 * math.pi:
                turn += math.pi
            ang = atan2(ody, odx) + step * turn
            rdx, rdy = cos(ang), sin(ang)
            if rdy < 0.0 or (rdy == 0.0 and rdx < 0.0):
                rdx, rdy = -rdx, -rdy
            lines[i] = (rdx, rdy, omx + step * (mx - omx), omy + step * (my - omy))
        active = still if max(rounds) < MAX_ROUNDS else []
    lines = final
    out: list[tuple[Line | None, int]] = []
    for line, (cu, cv), n_rounds in zip(lines, centres, rounds, strict=True):
        fit = None if line is None else _finish(line[0], line[1], line[2] + cu, line[3] + cv)
        out.append((fit, n_rounds))
    return out


def _movement(a: _Axis, b: _Axis, reach: float) -> float:
    """How far line ``b`` lies from line ``a`` (px) within ``reach`` of ``a``'s mean point.

    The larger perpendicular distance to ``b`` of the two points of ``a`` at ``+-reach``:
    it bounds both the shift of the anchor and the turn of the direction over the points.
    """
    dx, dy, mx, my = a
    nx, ny = -b[1], b[0]
    off = nx * (mx - b[2]) + ny * (my - b[3])
    turn = reach * (nx * dx + ny * dy)
    return abs(off) + abs(turn)


def fit_huber(points: np.ndarray, reps: float = 0.01, aeps: float = 0.01) -> Line | None:
    """Robust TLS line with Huber weights (module notes); None under 2 points.

    ``reps``/``aeps`` are cv2's accuracies, unused: the stopping rule is ``TOL_PX``.
    """
    return huber_rounds([points])[0][0]


def fit_huber_pair(left: np.ndarray, right: np.ndarray) -> tuple[Line | None, Line | None]:
    """Both edges of a frame in one block (the ``FitPair`` of the extractors)."""
    (a, _), (b, _) = huber_rounds([left, right])
    return a, b


FITS: dict[str, LineFit] = {"huber": fit_huber, "l1": fit_l1, "l2": fit_l2}
