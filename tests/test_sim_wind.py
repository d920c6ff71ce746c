"""Dryden turbulence (``sim.wind``) against MIL-HDBK-1797's formulas and its own spectra.

The scales are checked against the handbook's low-altitude formulas written out here; the
generated gusts' variances against the model's within the sample variance's own standard
error (computed from the exact autocovariance of the sampled process), and their Welch PSD
against the Dryden PSD (aliased to the sample rate, as a sampled continuous process is)
within the Welch estimate's error, in frequency bands. Seeds are fixed, so the test is
deterministic; the tolerances are 4 standard errors.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from pvreplay.sim.wind import (
    FT,
    KT,
    DrydenGusts,
    DrydenScales,
    _discretise,
    _state_space,
    _stationary,
    low_altitude_scales,
    psd,
)

DT = 0.05
N = 80_000  # 4000 s: about 170 times the longest correlation time (L_u / V = 2.3 s)


def test_scales_are_the_handbooks_low_altitude_form() -> None:
    h_ft = 50.0
    s = low_altitude_scales(h_ft * FT, intensity="moderate", airspeed_mps=5.0)
    w20 = 30.0 * KT
    sigma_w = 0.1 * w20
    sigma_u = sigma_w / (0.177 + 0.000823 * h_ft) ** 0.4
    l_u = h_ft / (0.177 + 0.000823 * h_ft) ** 1.2 * FT
    assert s.sigma == pytest.approx((sigma_u, sigma_u, sigma_w))
    assert s.length == pytest.approx((l_u, l_u / 2, h_ft / 2 * FT))
    # below 10 ft the handbook's lower end is used
    assert low_altitude_scales(1.0, intensity="light", airspeed_mps=1).length == pytest.approx(
        low_altitude_scales(10 * FT, intensity="light", airspeed_mps=1).length
    )


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_psd_integrates_to_the_variance(axis: int) -> None:
    from scipy.integrate import quad

    s = low_altitude_scales(3.0, intensity="light", airspeed_mps=10.0)
    total, _ = quad(lambda w: float(psd(axis, np.array([w]), s)[0]), 0, np.inf, limit=400)
    assert total == pytest.approx(s.sigma[axis] ** 2, rel=1e-6)


def _gusts(seed: int) -> tuple[np.ndarray, DrydenScales]:
    s = low_altitude_scales(3.0, intensity="light", airspeed_mps=10.0)
    return DrydenGusts(s, DT, np.random.default_rng(seed)).series(N), s


def _variance_std(axis: int, s: DrydenScales) -> float:
    """Standard error of mean(x^2) over N samples, from the sampled process's exact autocovariance."""
    A, B, C = _state_space(axis, s)
    Ad, _ = _discretise(A, B, DT)
    P = _stationary(A, B)
    lags = []
    M = P.copy()
    for _ in range(2000):  # 100 s: R has decayed by e^-40 on the slowest axis
        lags.append(float((C @ M @ C.T)[0, 0]))
        M = Ad @ M
    r = np.array(lags)
    k = np.arange(r.size)
    var = (2.0 / N) * (r[0] ** 2 + 2.0 * np.sum((1 - k[1:] / N) * r[1:] ** 2))
    return math.sqrt(var)


def test_variances_match_the_model() -> None:
    x, s = _gusts(7)
    for axis in range(3):
        expected = s.sigma[axis] ** 2
        err = _variance_std(axis, s)
        got = float(np.mean(x[:, axis] ** 2))
        assert abs(got - expected) < 4 * err, (axis, got, expected, err)
        assert err < 0.1 * expected  # the test can tell a wrong variance


def test_welch_psd_matches_the_dryden_psd() -> None:
    from scipy.signal import welch

    x, s = _gusts(11)
    fs, nper = 1.0 / DT, 2048
    f, _ = welch(x[:, 0], fs=fs, nperseg=nper)
    segments = 2 * N // nper - 1  # Hann, 50 % overlap
    for axis in range(3):
        f, p = welch(x[:, axis], fs=fs, nperseg=nper)
        # the sampled process's spectrum: the continuous one folded at the sample rate
        m = np.arange(-400, 401)
        fa = np.abs(f[:, None] + m[None, :] * fs)
        model = (2 * math.pi * psd(axis, 2 * math.pi * fa, s)).sum(axis=1)  # per Hz, one-sided
        edges = np.geomspace(0.1, 8.0, 9)
        for lo, hi in itertools.pairwise(edges):
            band = (f >= lo) & (f < hi)
            ratio = float(np.mean(p[band] / model[band]))
            # one Welch bin has a relative error ~1/sqrt(0.95 segments); a band averages its bins
            err = 1.0 / math.sqrt(0.95 * segments * band.sum())
            assert abs(ratio - 1.0) < 4 * err + 0.01, (axis, lo, ratio, err)
    # and a wrong spectrum is caught: the v spectrum is not the u one
    f, p = welch(x[:, 1], fs=fs, nperseg=nper)
    band = (f >= 0.5) & (f < 2.0)
    wrong = 2 * math.pi * psd(0, 2 * math.pi * f[band], s)
    assert abs(float(np.mean(p[band] / wrong)) - 1.0) > 0.2


def test_same_seed_same_gusts() -> None:
    a, _ = (
        DrydenGusts(
            low_altitude_scales(3, intensity="severe", airspeed_mps=2), DT, np.random.default_rng(3)
        ).series(50),
        0,
    )
    b = DrydenGusts(
        low_altitude_scales(3, intensity="severe", airspeed_mps=2), DT, np.random.default_rng(3)
    ).series(50)
    assert np.array_equal(a, b)
