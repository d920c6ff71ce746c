"""Command divergence against closed forms: shifted sinusoids with a known lag, RMS and correlation.

For ``x = A sin(w t)`` and ``y = A sin(w (t - tau))`` sampled over whole periods,
``x - y = 2 A sin(w tau / 2) cos(w t - w tau / 2)``, so ``rms = sqrt(2) A |sin(w tau / 2)|``,
``max -> 2 A |sin(w tau / 2)|``, the correlation is ``cos(w tau)`` and the share of samples
with ``|x - y| > c`` tends to ``(2 / pi) arccos(c / (2 A |sin(w tau / 2)|))``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pvreplay.report.divergence import axis_divergence, best_lag_ms, divergence, flat, flat_columns

PERIOD_NS = 20_000_000  # 50 Hz
F_HZ = 0.5
N = 1000  # 20 s: ten whole periods
A = 0.8


def _series(tau_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t_ns = 1_700_000_000_000_000_000 + np.arange(N, dtype=np.int64) * PERIOD_NS
    t = np.arange(N) * PERIOD_NS / 1e9
    w = 2 * math.pi * F_HZ
    return t_ns, A * np.sin(w * t), A * np.sin(w * (t - tau_s))


@pytest.mark.parametrize("tau_s", [0.2, -0.14, 0.0])
def test_shifted_sinusoids(tau_s: float) -> None:
    t_ns, x, y = _series(tau_s)
    w = 2 * math.pi * F_HZ
    amp = 2 * A * abs(math.sin(w * tau_s / 2))
    m = axis_divergence(t_ns, x, y, threshold=0.1)
    assert m["n"] == N
    assert m["rms"] == pytest.approx(amp / math.sqrt(2), abs=1e-12)
    # sampling the peak 0.02 s apart misses it by at most 1 - cos(w * 0.01) of the amplitude
    assert amp * math.cos(w * 0.01) - 1e-12 <= m["max"] <= amp + 1e-12
    assert m["corr"] == pytest.approx(math.cos(w * tau_s), abs=1e-9)
    assert m["lag_ms"] == pytest.approx(tau_s * 1e3, abs=1e-6)
    share = (2 / math.pi) * math.acos(min(1.0, 0.1 / amp)) if amp > 0 else 0.0
    assert m["over_share"] == pytest.approx(share, abs=2.0 / (N / 10))  # a sample per crossing


def test_lag_ignores_gaps_and_non_uniform_frames() -> None:
    t_ns, x, y = _series(0.3)
    jitter = np.random.default_rng(0).integers(-2_000_000, 2_000_000, N)  # +-2 ms stamps
    y = y.copy()
    y[200:240] = np.nan  # a dropped command stream for 0.8 s
    lag = best_lag_ms(t_ns + jitter, x, y)
    assert lag == pytest.approx(300.0, abs=PERIOD_NS / 1e6)  # one frame period of resolution


def test_lag_window_bounds_the_search() -> None:
    t_ns, x, y = _series(0.3)
    assert abs(best_lag_ms(t_ns, x, y, max_lag_s=0.1)) <= 100.0


def test_constant_signals_have_no_correlation_or_lag() -> None:
    t_ns = np.arange(50, dtype=np.int64) * PERIOD_NS
    m = axis_divergence(t_ns, np.full(50, 0.3), np.full(50, 0.1), threshold=0.1)
    assert m["rms"] == pytest.approx(0.2)
    assert m["over_share"] == 1.0
    assert math.isnan(m["corr"]) and math.isnan(m["lag_ms"])


def test_divergence_of_frames_columns() -> None:
    t_ns, x, y = _series(0.1)
    cols = {"t_ns": t_ns, "nu_ref_u": x, "nu_c_vx": x + 0.05, "cmd_vx": y}
    for c in ("nu_ref_v", "nu_ref_w", "nu_ref_r", "nu_c_vy", "nu_c_vz", "nu_c_wz"):
        cols[c] = np.zeros(N)
    for c in ("cmd_vy", "cmd_vz", "cmd_wz"):
        cols[c] = np.zeros(N)
    cols["nu_ref_u"][:10] = np.nan  # frames without a controller
    div = divergence(cols, threshold=0.2)
    assert div is not None
    assert div["nu_ref"]["u"]["n"] == N - 10
    assert div["nu_ref"]["v"]["rms"] == 0.0
    d = cols["nu_c_vx"] - y
    assert div["nu_c"]["u"]["rms"] == pytest.approx(math.sqrt(np.mean(d * d)), rel=1e-12)
    assert div["nu_c"]["u"]["over_share"] == pytest.approx(np.mean(np.abs(d) > 0.2))
    row = flat(div)
    assert list(row) == flat_columns()
    assert row["div_nu_c_u_rms"] == div["nu_c"]["u"]["rms"]


def test_no_flown_commands_is_none() -> None:
    cols = {"t_ns": np.arange(5), "nu_ref_u": np.zeros(5)}
    assert divergence(cols, 0.1) is None
    assert divergence({**cols, "cmd_vx": np.full(5, np.nan)}, 0.1) is None
    assert all(math.isnan(v) or v == 0 for v in flat(None).values())


def test_series_shorter_than_the_lag_window() -> None:
    t_ns, x, y = _series(0.04)
    m = axis_divergence(t_ns[:12], x[:12], y[:12], threshold=0.1)  # 0.24 s of a +-1 s window
    assert m["n"] == 12
    assert m["lag_ms"] == pytest.approx(40.0, abs=1e-6)
