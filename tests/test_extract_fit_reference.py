"""``extract_fit.huber_rounds`` against the implementation it replaced (kept here verbatim).

The rounds were rewritten to spend fewer numpy calls and less Python per round (issue 11:
the fit is most of the fast extractor's arithmetic); the algorithm is unchanged, so on the
same point sets the lines must agree to 1e-9 and the rounds exactly. The reference below is
the previous code, renamed only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest

from pvreplay.pipeline import extract_fit
from pvreplay.pipeline.extract_fit import (
    HUBER_K,
    MAD_TO_SIGMA,
    MAX_ROUNDS,
    SCALE_FLOOR_PX,
    TOL_PX,
    _finish,
    fit_huber_pair,
    huber_rounds,
)
from pvreplay.pipeline.lines import Line

RTOL = 1e-9
_Axis = tuple[float, float, float, float]


# --- the previous implementation ---------------------------------------------------------


def ref_axis(m: np.ndarray) -> _Axis | None:
    """Principal axis ``(dx, dy)`` and mean ``(mx, my)`` of moments ``[S, Sx, Sy, Sxx, Sxy, Syy]``."""
    sw, sx, sy, sxx, sxy, syy = m.tolist()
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


def ref_huber_rounds(point_sets: Sequence[np.ndarray]) -> list[tuple[Line | None, int]]:
    """The Huber fit of the module notes for each point set, and the rounds each took.

    The sets are fitted side by side in one block (set ``i``'s monomials in rows ``i``,
    ``m + i``, ... of a ``6m x N`` matrix, zero over the other sets' columns), so a round is
    the same few numpy calls for both edges of a frame. A set whose line has converged
    stops changing, so its line does not depend on the others' (up to rounding).
    """
    m = len(point_sets)
    counts = [int(s.shape[0]) for s in point_sets]
    stops = np.cumsum(counts).tolist()
    slices = [slice(stop - n, stop) for stop, n in zip(stops, counts, strict=True)]
    total = int(stops[-1]) if m else 0
    block = np.zeros((6 * m, total))  # rows [1 | x | y | x^2 | xy | y^2], m rows each
    for i, (pts, sl) in enumerate(zip(point_sets, slices, strict=True)):
        block[i, sl] = 1.0
        block[m + i : 3 * m : m, sl] = pts.T
    ones = np.ones(total)
    sums = (block[: 3 * m] @ ones).tolist()
    centres: list[tuple[float, float]] = []
    for i, (sl, n) in enumerate(zip(slices, counts, strict=True)):
        centre = (sums[m + i] / n, sums[2 * m + i] / n) if n else (0.0, 0.0)
        centres.append(centre)
        xy = block[m + i : 3 * m : m, sl]
        np.subtract(xy, np.array(centre)[:, None], out=xy)
    x, y = block[m : 2 * m], block[2 * m : 3 * m]
    np.multiply(x, x, out=block[3 * m : 4 * m])
    np.multiply(x, y, out=block[4 * m : 5 * m])
    np.multiply(y, y, out=block[5 * m :])
    start = (block @ ones).reshape(6, m).T
    lines: list[_Axis | None] = []
    reach: list[float] = []
    for i, col in enumerate(start):
        lines.append(ref_axis(col) if counts[i] >= 2 else None)
        # twice the RMS distance from the mean: beyond the ends of an evenly covered segment
        reach.append(max(2.0 * math.sqrt((col[3] + col[5]) / col[0]) if counts[i] else 0.0, 1.0))
    active = [line is not None for line in lines]
    rounds = [0] * m
    linear = block[: 3 * m]
    coef = np.zeros(3 * m)
    scales = np.zeros(m)
    resid = np.empty(total)
    w = np.empty(total)
    t = np.empty(total)
    while any(active) and max(rounds) < MAX_ROUNDS:
        for i, line in enumerate(lines):
            if active[i] and line is not None:
                dx, dy, mx, my = line
                coef[i], coef[m + i], coef[2 * m + i] = dy * mx - dx * my, -dy, dx
        np.matmul(coef, linear, out=resid)
        np.abs(resid, out=resid)
        if not any(rounds):  # the scale, from the residuals to the L2 start
            np.copyto(w, resid)
            for i, sl in enumerate(slices):
                if active[i]:
                    part = w[sl]
                    k = counts[i] // 2  # the upper median for even n: the scale need only be robust
                    part.partition(k)
                    scales[i] = HUBER_K * max(MAD_TO_SIGMA * float(part[k]), SCALE_FLOOR_PX)
            np.matmul(scales, block[:m], out=t)
        np.maximum(resid, t, out=w)
        np.divide(t, w, out=w)
        moments = (block @ w).reshape(6, m).T
        for i in range(m):
            old = lines[i]
            if not active[i] or old is None:
                continue
            new = ref_axis(moments[i])
            rounds[i] += 1
            if new is None:
                active[i] = False
                continue
            lines[i] = new
            if ref_movement(old, new, reach[i]) < TOL_PX:
                active[i] = False
    out: list[tuple[Line | None, int]] = []
    for line, (cu, cv), n_rounds in zip(lines, centres, rounds, strict=True):
        fit = None if line is None else _finish(line[0], line[1], line[2] + cu, line[3] + cv)
        out.append((fit, n_rounds))
    return out


def ref_movement(a: _Axis, b: _Axis, reach: float) -> float:
    """How far line ``b`` lies from line ``a`` (px) within ``reach`` of ``a``'s mean point.

    The larger perpendicular distance to ``b`` of the two points of ``a`` at ``+-reach``:
    it bounds both the shift of the anchor and the turn of the direction over the points.
    """
    dx, dy, mx, my = a
    nx, ny = -b[1], b[0]
    off = nx * (mx - b[2]) + ny * (my - b[3])
    turn = reach * (nx * dx + ny * dy)
    return abs(off) + abs(turn)


# --- the checks ---------------------------------------------------------------------------


def _edge(rng: np.random.Generator, n: int, u0: float, slope: float, noise: float) -> np.ndarray:
    v = np.sort(rng.choice(np.arange(100, 380), n))
    u = u0 + slope * (v - 240) + rng.normal(0.0, noise, n)
    return np.stack([np.rint(u), v], axis=1).astype(np.int32)


def _sets(rng: np.random.Generator) -> list[np.ndarray]:
    """A frame's worth of edges: some with outlier runs, some tiny, some empty or degenerate."""
    out = []
    for _ in range(int(rng.integers(1, 4))):
        kind = rng.random()
        if kind < 0.1:
            out.append(np.zeros((int(rng.integers(0, 2)), 2), np.int32))
        elif kind < 0.2:
            out.append(np.array([[5, 100], [5, 100], [5, 100]], np.int32))  # all points equal
        else:
            pts = _edge(rng, int(rng.integers(2, 500)), rng.uniform(50, 600), rng.uniform(-0.5, 0.5), 1.5)
            if rng.random() < 0.5 and len(pts) > 20:
                run = int(rng.integers(1, len(pts) // 4))
                pts[:run, 0] += int(rng.integers(5, 60))  # a broken run of rows
            out.append(pts)
    return out


def _same(a: Line | None, b: Line | None) -> None:
    assert (a is None) == (b is None)
    if a is not None and b is not None:
        for x, y in zip((a.vx, a.vy, a.x0, a.y0), (b.vx, b.vy, b.x0, b.y0), strict=True):
            assert x == pytest.approx(y, rel=RTOL, abs=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_huber_rounds_matches_the_previous_code(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """With plain rounds, each set as the previous code fitted it, alone and in the block.

    The over-relaxed rounds (tested against these plain ones in ``test_extract_fit``) are
    switched off here. The previous block fit gave a set without a line (one point) a zero
    scale, so its 0/0 weight made the other sets' moments NaN; the extractor never hit that
    because it fitted each edge alone, and the block is now what it calls. The sets are now
    centred on a middle point rather than the mean, so the block agrees to rounding.
    """
    monkeypatch.setattr(extract_fit, "OMEGA", 1.0)
    monkeypatch.setattr(extract_fit, "OMEGA_MAX", 1.0)
    rng = np.random.default_rng(seed)
    for _ in range(60):
        sets = _sets(rng)
        got = huber_rounds(sets)
        assert len(got) == len(sets)
        for (line, rounds), pts in zip(got, sets, strict=True):
            ((ref_line, ref_rounds),) = ref_huber_rounds([pts])
            _same(line, ref_line)
            assert rounds == ref_rounds
        if all(len(pts) != 1 for pts in sets):
            for (line, rounds), (ref_line, ref_rounds) in zip(got, ref_huber_rounds(sets), strict=True):
                _same(line, ref_line)
                assert rounds == ref_rounds


def test_pair_matches_the_previous_single_fits(monkeypatch: pytest.MonkeyPatch) -> None:
    """What the fast extractor calls now (one block for both edges) against what it called (one fit each)."""
    monkeypatch.setattr(extract_fit, "OMEGA", 1.0)
    monkeypatch.setattr(extract_fit, "OMEGA_MAX", 1.0)
    rng = np.random.default_rng(7)
    for _ in range(40):
        left, right = _edge(rng, 465, 150.0, 0.05, 1.5), _edge(rng, 300, 550.0, -0.05, 1.5)
        left[: int(rng.integers(0, 60)), 0] += 30
        right = right[: int(rng.choice([0, 1, 2, len(right)]))]  # an edge with no line beside a good one
        for got, pts in zip(fit_huber_pair(left, right), (left, right), strict=True):
            _same(got, ref_huber_rounds([pts])[0][0])


def test_no_sets() -> None:
    assert huber_rounds([]) == ref_huber_rounds([]) == []
