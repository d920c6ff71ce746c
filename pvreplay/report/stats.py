"""The paper's statistics (Sec. III-C, DESIGN "Statistics") and the run-time table.

For a signal ``x`` of ``n`` samples the paper reports ``mean = (1/n) sum |x_i|`` and the
spread of ``|x|`` around it, ``std^2 = 1/(n-1) sum (|x_i| - mean)^2`` (DESIGN restores the
inner absolute value the printed formula drops). Non-finite samples are frames where the
signal was not computed (no lines, no odometry) and are left out, with ``n`` saying how
many samples remain. Everything returns flat ``dict[str, float]`` rows so the same numbers
feed ``summary.json``, the console and the plots.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np

from pvreplay.numeric import median

#: The percentile the run-time table reports beside the mean and median.
P_TAIL = 95.0


def percentile(values: np.ndarray, q: float) -> float:
    """``np.percentile(values, q)`` (its default, linear method), to the bit, for a non-empty 1-D array.

    Why not call it: ``np.percentile`` imports ``numpy.ma`` (a tenth of a second of every
    ``pvreplay run`` on a slow machine) for this one number per stage.
    """
    s = np.sort(np.asarray(values, dtype=np.float64))
    n, f = s.size, q / 100.0
    index = (n - 1) * f  # numpy's virtual index of the linear method
    lo = min(max(math.floor(index), 0), n - 1)
    hi = min(lo + 1, n - 1)
    t = index - math.floor(index)
    a, b = float(s[lo]), float(s[hi])
    diff = b - a
    return b - diff * (1.0 - t) if t >= 0.5 else a + diff * t  # numpy's _lerp


def _finite(values: Iterable[float] | np.ndarray) -> np.ndarray:
    a = np.asarray(values, dtype=np.float64).ravel()
    return a[np.isfinite(a)]


def abs_mean_std(values: Iterable[float] | np.ndarray) -> dict[str, float]:
    """``{"mean": mean |x|, "std": std of |x| (n-1), "max": max |x|, "n": samples}`` over finite samples.

    ``std`` is NaN for fewer than two samples and everything but ``n`` is NaN for none.
    """
    a = np.abs(_finite(values))
    n = int(a.size)
    if n == 0:
        return {"mean": math.nan, "std": math.nan, "max": math.nan, "n": 0}
    mean = float(a.mean())
    std = float(np.sqrt(np.sum((a - mean) ** 2) / (n - 1))) if n > 1 else math.nan
    return {"mean": mean, "std": std, "max": float(a.max()), "n": n}


def error_statistics(columns: Mapping[str, Iterable[float] | np.ndarray]) -> dict[str, dict[str, float]]:
    """``abs_mean_std`` of each named signal (e.g. ``err_r``, ``err_theta``, ``err_vx``)."""
    return {name: abs_mean_std(values) for name, values in columns.items()}


def timing_row(values_ms: Iterable[float] | np.ndarray) -> dict[str, float]:
    """``{"mean", "median", "p95", "max", "n"}`` in milliseconds over the frames that ran the stage."""
    a = _finite(values_ms)
    if a.size == 0:
        return {"mean": math.nan, "median": math.nan, "p95": math.nan, "max": math.nan, "n": 0}
    return {
        "mean": float(a.mean()),
        "median": median(a),
        "p95": percentile(a, P_TAIL),
        "max": float(a.max()),
        "n": int(a.size),
    }


def runtime_table(stage_ms: Mapping[str, Iterable[float] | np.ndarray]) -> dict[str, dict[str, float]]:
    """The run-time table (paper Table 3, with median and p95 added): one ``timing_row`` per stage."""
    return {stage: timing_row(values) for stage, values in stage_ms.items()}


def status_counts(statuses: Iterable[str], known: Iterable[str] = ()) -> dict[str, int]:
    """Frames per status; every ``known`` status appears (0 when absent), then any other seen."""
    counts = dict.fromkeys(known, 0)
    for s in statuses:
        counts[s] = counts.get(s, 0) + 1
    return counts
