"""Command divergence: where the commands pvreplay computes depart from the ones the UAV flew.

A log with a command topic carries, per frame, the command that was actually sent
(``cmd_*`` in ``frames.csv``). Replaying the log computes the servo command ``nu_c`` and the
NMPC's first control ``nu_ref`` for the same frame; the difference says where the flown
controller departed from the method (other gains, another version, a pilot override).

Per source (``nu_ref``, ``nu_c``) and axis (``u``/``v``/``w`` in m/s, ``r`` in rad/s, body
frame) over the frames where both the computed and the flown value exist:

- ``rms`` and ``max``: root mean square and largest magnitude of ``computed - flown``;
- ``corr``: Pearson correlation of computed and flown (NaN when either is constant);
- ``lag_ms``: the shift that best aligns them, by cross-correlation over ``+-max_lag_s``
  on a uniform grid at the median frame period (positive: the flown command comes later);
  its resolution is one frame period;
- ``over_share``: the share of those frames where ``|computed - flown| > threshold``.

Pure functions on arrays: ``pvreplay run`` feeds them ``frames.csv`` columns, a sweep its rows.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from pvreplay.numeric import median

#: The pairs compared: axis name, NMPC column, servo column, logged-command column.
AXES: tuple[tuple[str, str, str, str], ...] = (
    ("u", "nu_ref_u", "nu_c_vx", "cmd_vx"),
    ("v", "nu_ref_v", "nu_c_vy", "cmd_vy"),
    ("w", "nu_ref_w", "nu_c_vz", "cmd_vz"),
    ("r", "nu_ref_r", "nu_c_wz", "cmd_wz"),
)
SOURCES: tuple[str, ...] = ("nu_ref", "nu_c")
METRICS: tuple[str, ...] = ("n", "rms", "max", "corr", "lag_ms", "over_share")
#: Lags searched for the best alignment, either way (a flown loop lags by a few frames).
MAX_LAG_S = 1.0
#: A grid point is interpolated only between samples at most this many frame periods apart.
_MAX_GAP_PERIODS = 2.0
#: Fewest overlapping samples a lag's correlation needs to be considered.
_MIN_OVERLAP = 4

NAN = math.nan

#: What the numbers mean, for pages and reports (``str.format`` with ``max_lag`` and ``threshold``).
NOTE = (
    "Command divergence (logs with a command topic): per axis u, v, w (m/s) and r (rad/s), over the "
    "frames where both exist, RMS and max of nu_ref - cmd (NMPC output against the flown command) and "
    "nu_c - cmd (servo command), their Pearson correlation, the lag that best aligns them by "
    "cross-correlation within +-{max_lag:g} s (positive: the flown command comes later; resolution one "
    "frame period), and the share of frames whose |difference| exceeds {threshold}."
)


def _empty() -> dict[str, float]:
    return {"n": 0, "rms": NAN, "max": NAN, "corr": NAN, "lag_ms": NAN, "over_share": NAN}


def _pearson(x: np.ndarray, y: np.ndarray) -> float:
    if x.size < 2 or np.ptp(x) == 0.0 or np.ptp(y) == 0.0:  # a constant has no correlation
        return NAN
    dx, dy = x - x.mean(), y - y.mean()
    den = math.sqrt(float(np.dot(dx, dx)) * float(np.dot(dy, dy)))
    return float(np.dot(dx, dy)) / den if den > 0.0 else NAN


def _on_grid(t: np.ndarray, x: np.ndarray, grid: np.ndarray, period: float) -> np.ndarray:
    """``x`` linearly interpolated at ``grid`` between adjacent finite samples, NaN across gaps."""
    ok = np.isfinite(x)
    tv, xv = t[ok], x[ok]
    out = np.full(grid.size, NAN)
    if tv.size < 2:
        return out
    out[:] = np.interp(grid, tv, xv)
    right = np.clip(np.searchsorted(tv, grid, side="left"), 1, tv.size - 1)
    gap = tv[right] - tv[right - 1]
    inside = (grid >= tv[0]) & (grid <= tv[-1]) & (gap <= _MAX_GAP_PERIODS * period)
    out[~inside] = NAN
    return out


def best_lag_ms(
    t_ns: np.ndarray, computed: np.ndarray, flown: np.ndarray, max_lag_s: float = MAX_LAG_S
) -> float:
    """The shift (ms) maximising the correlation of ``computed(t)`` with ``flown(t + lag)``.

    Frames whose stamp is not after every earlier one cannot be placed on a time axis and
    are left out. NaN when no shift has enough overlapping samples or a varying signal.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    if t.size < 2:
        return NAN
    keep = t > np.concatenate(([np.iinfo(np.int64).min], np.maximum.accumulate(t)[:-1]))
    t = (t[keep] - t[keep][0]).astype(np.float64)
    x, y = np.asarray(computed, float)[keep], np.asarray(flown, float)[keep]
    steps = np.diff(t)
    if steps.size == 0:
        return NAN
    period = median(steps)
    if period <= 0.0:
        return NAN
    grid = np.arange(0.0, t[-1] + 0.5 * period, period)
    xg, yg = _on_grid(t, x, grid, period), _on_grid(t, y, grid, period)
    size = grid.size
    k_max = min(math.floor(max_lag_s * 1e9 / period + 1e-9), size - 1)
    best_k, best_c = None, -math.inf
    for k in range(-k_max, k_max + 1):
        # computed at i against flown at i + k
        a = xg[: size - k] if k >= 0 else xg[-k:]
        b = yg[k:] if k >= 0 else yg[: size + k]
        both = np.isfinite(a) & np.isfinite(b)
        if int(both.sum()) < _MIN_OVERLAP:
            continue
        c = _pearson(a[both], b[both])
        if math.isfinite(c) and (c > best_c or (c == best_c and best_k is not None and abs(k) < abs(best_k))):
            best_k, best_c = k, c
    return NAN if best_k is None else best_k * period / 1e6


def axis_divergence(
    t_ns: np.ndarray,
    computed: np.ndarray,
    flown: np.ndarray,
    threshold: float,
    max_lag_s: float = MAX_LAG_S,
) -> dict[str, float]:
    """The metrics of one computed series against the flown one (see the module docstring)."""
    x, y = np.asarray(computed, float), np.asarray(flown, float)
    both = np.isfinite(x) & np.isfinite(y)
    n = int(both.sum())
    if n == 0:
        return _empty()
    d = x[both] - y[both]
    return {
        "n": n,
        "rms": float(np.sqrt(np.mean(d * d))),
        "max": float(np.max(np.abs(d))),
        "corr": _pearson(x[both], y[both]),
        "lag_ms": best_lag_ms(t_ns, x, y, max_lag_s),
        "over_share": float(np.count_nonzero(np.abs(d) > threshold)) / n,
    }


def divergence(columns: Any, threshold: float, max_lag_s: float = MAX_LAG_S) -> dict[str, Any] | None:
    """Per source and axis the metrics, from ``frames.csv``-named columns; None without flown commands.

    ``columns`` maps column names to arrays (a DataFrame works); a log without a command
    topic has no ``cmd_*`` columns (or only NaN) and gets None.
    """
    flown = {c: np.asarray(columns[c], float) for *_, c in AXES if c in columns}
    if not flown or not any(np.isfinite(v).any() for v in flown.values()):
        return None
    t = np.asarray(columns["t_ns"], dtype=np.int64)
    size = t.size
    result: dict[str, Any] = {"threshold": threshold, "max_lag_s": max_lag_s}
    for source_index, source in enumerate(SOURCES):
        per_axis = {}
        for axis, *cols in AXES:
            comp_col, cmd_col = cols[source_index], cols[2]
            comp = np.asarray(columns[comp_col], float) if comp_col in columns else np.full(size, NAN)
            per_axis[axis] = axis_divergence(
                t, comp, flown.get(cmd_col, np.full(size, NAN)), threshold, max_lag_s
            )
        result[source] = per_axis
    return result


def flat(div: Mapping[str, Any] | None) -> dict[str, float]:
    """``div_<source>_<axis>_<metric>`` columns of a ``divergence`` result (NaN without commands).

    Also reads the result back from ``summary.json``, where NaN was written as null.
    """
    out: dict[str, float] = {}
    for source in SOURCES:
        for axis, *_ in AXES:
            m = (div or {}).get(source, {}).get(axis, _empty())
            for metric in METRICS:
                value = m.get(metric)
                out[f"div_{source}_{axis}_{metric}"] = NAN if value is None else value
    return out


def flat_columns() -> list[str]:
    """The column names ``flat`` returns, in order."""
    return list(flat(None))
