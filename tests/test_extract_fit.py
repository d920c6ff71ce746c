"""The line fits of ``extract_fit``: the Huber fit is the minimum of its loss, exact on exact points.

Independent checks: the Huber loss (fixed MAD scale of the L2 start, as the module defines it)
evaluated directly at perturbed lines is never below its value at the fit (a local minimum
found by brute force, not by the fit's own weights); points on an exact line give that line;
the L2 fit is the principal axis computed here with ``numpy.linalg.eigh``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pvreplay.pipeline.extract_fit import (
    FITS,
    HUBER_K,
    MAD_TO_SIGMA,
    SCALE_FLOOR_PX,
    TOL_PX,
    fit_huber,
    fit_huber_pair,
    fit_l1,
    fit_l2,
    huber_rounds,
)
from pvreplay.pipeline.lines import Line


def _edge(rng: np.random.Generator, n: int, u0: float, slope: float, noise: float) -> np.ndarray:
    v = np.sort(rng.choice(np.arange(100, 380), n))
    u = u0 + slope * (v - 240) + rng.normal(0.0, noise, n)
    return np.stack([np.rint(u), v], axis=1).astype(np.int32)


def _residuals(points: np.ndarray, line: Line) -> np.ndarray:
    p = points.astype(np.float64)
    return np.abs(-line.vy * (p[:, 0] - line.x0) + line.vx * (p[:, 1] - line.y0))


def _huber_loss(r: np.ndarray, t: float) -> float:
    return float(np.where(r <= t, 0.5 * r * r, t * r - 0.5 * t * t).sum())


def _l2_axis(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = points.astype(np.float64)
    mean = p.mean(axis=0)
    vals, vecs = np.linalg.eigh(np.cov((p - mean).T))
    return vecs[:, np.argmax(vals)], mean


def test_exact_points_give_their_line() -> None:
    v = np.arange(100, 380)
    u = 3 * (v - 100) // 7 + 150  # integer points on u = 150 + 3 (v - 100) / 7 where 7 | (v - 100)
    keep = (v - 100) % 7 == 0
    pts = np.stack([u[keep], v[keep]], axis=1).astype(np.int32)
    ((line, rounds),) = huber_rounds([pts])
    assert line is not None and rounds <= 2
    assert math.isclose(line.vx / line.vy, 3 / 7, rel_tol=1e-12)
    assert abs(line.u_at(100.0) - 150.0) <= 1e-9


@pytest.mark.parametrize("seed", range(4))
def test_huber_fit_is_a_minimum_of_its_loss(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pts = _edge(rng, 400, 200.0, 0.2 * rng.uniform(-1, 1), 1.0)
    bad = rng.choice(len(pts), 40, replace=False)
    pts[bad, 0] += rng.integers(8, 30, 40)  # one-sided outliers
    line = fit_huber(pts)
    assert line is not None and line.vy > 0 and math.isclose(math.hypot(line.vx, line.vy), 1.0)
    d, mean = _l2_axis(pts)
    start = Line(float(d[0]), float(d[1]), float(mean[0]), float(mean[1]))
    t = HUBER_K * max(MAD_TO_SIGMA * float(np.median(_residuals(pts, start))), SCALE_FLOOR_PX)
    best = _huber_loss(_residuals(pts, line), t)
    assert best < _huber_loss(_residuals(pts, start), t)
    # brute force around the fit: shifts of the anchor and turns of the direction
    angle = math.atan2(line.vy, line.vx)
    for du in (-0.05, -0.01, 0.0, 0.01, 0.05):
        for da in (-1e-3, -1e-4, 0.0, 1e-4, 1e-3):
            if du == da == 0.0:
                continue
            other = Line(math.cos(angle + da), math.sin(angle + da), line.x0 + du, line.y0)
            # within the stopping tolerance the fit may sit above the exact minimum
            assert _huber_loss(_residuals(pts, other), t) >= best - TOL_PX * t * len(pts)


def test_huber_ignores_gross_outliers_that_move_l2() -> None:
    rng = np.random.default_rng(11)
    pts = _edge(rng, 450, 300.0, 0.1, 0.7)
    pts[:60, 0] += 40  # a broken run of rows at one end
    truth_u, truth_slope = 300.0, 0.1
    for fit, worst in ((fit_huber, 1.0), (fit_l1, 1.0)):
        line = fit(pts)
        assert line is not None
        assert abs(line.u_at(240.0) - truth_u) <= worst
        assert abs(line.vx / line.vy - truth_slope) <= 0.01
    l2 = fit_l2(pts)
    assert l2 is not None and abs(l2.u_at(240.0) - truth_u) > 3.0  # the case is not a trivial one


def test_l2_is_the_principal_axis() -> None:
    rng = np.random.default_rng(5)
    pts = _edge(rng, 300, 250.0, -0.3, 2.0)
    line = fit_l2(pts)
    d, mean = _l2_axis(pts)
    assert line is not None
    assert abs(abs(line.vx * d[0] + line.vy * d[1]) - 1.0) <= 1e-6  # cv2 works in float32
    assert abs(-line.vy * (mean[0] - line.x0) + line.vx * (mean[1] - line.y0)) <= 1e-3


def test_pair_equals_single_fits_and_is_deterministic() -> None:
    rng = np.random.default_rng(9)
    left, right = _edge(rng, 465, 150.0, 0.05, 1.5), _edge(rng, 300, 550.0, -0.05, 1.5)
    pair = fit_huber_pair(left, right)
    assert pair == fit_huber_pair(left.copy(), right.copy())
    for got, pts in zip(pair, (left, right), strict=True):
        alone = fit_huber(pts)
        assert got is not None and alone is not None
        for a, b in ((got.vx, alone.vx), (got.vy, alone.vy), (got.u_at(240.0), alone.u_at(240.0))):
            assert abs(a - b) <= 1e-9 * max(1.0, abs(b))


@pytest.mark.parametrize("name", sorted(FITS))
def test_too_few_points_and_sign(name: str) -> None:
    fit = FITS[name]
    assert fit(np.zeros((0, 2), np.int32), 0.01, 0.01) is None
    assert fit(np.array([[5, 5]], np.int32), 0.01, 0.01) is None
    line = fit(np.array([[10, 300], [20, 100], [15, 200]], np.int32), 0.01, 0.01)
    assert line is not None and line.vy > 0 and line.vx < 0
    assert fit_huber_pair(np.zeros((0, 2), np.int32), np.array([[1, 1], [2, 5]], np.int32))[0] is None


@pytest.mark.parametrize("seed", range(6))
def test_relaxed_rounds_reach_the_plain_rounds_line(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Over-relaxation changes how fast the rounds get there, not where (within the tolerance)."""
    from pvreplay.pipeline import extract_fit

    rng = np.random.default_rng(100 + seed)
    sets = []
    for _ in range(20):
        pts = _edge(rng, int(rng.integers(20, 500)), rng.uniform(50, 600), rng.uniform(-0.4, 0.4), 1.5)
        bad = rng.random(len(pts)) < rng.uniform(0.0, 0.3)  # one-sided runs of outliers
        pts[bad, 0] += rng.integers(5, 60)
        sets.append(pts)
    relaxed = [huber_rounds([p])[0] for p in sets]
    monkeypatch.setattr(extract_fit, "OMEGA", 1.0)
    monkeypatch.setattr(extract_fit, "OMEGA_MAX", 1.0)
    plain = [huber_rounds([p])[0] for p in sets]
    for (a, _), (b, _), pts in zip(relaxed, plain, sets, strict=True):
        assert a is not None and b is not None
        for v in (pts[:, 1].min(), pts[:, 1].max()):
            assert abs(a.u_at(float(v)) - b.u_at(float(v))) <= 10 * TOL_PX
    assert sum(r for _, r in relaxed) <= sum(r for _, r in plain)  # never slower (sample: 10 -> 5)
