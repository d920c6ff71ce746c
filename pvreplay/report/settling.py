"""Time-domain figures of a closed-loop flight: settling time, final-window bounds, command peaks.

The paper quotes "stabilization times" (30 s against 7 s) without defining them; pvreplay
uses the usual control definition with a fixed band: the settling time of a signal ``e(t)``
is the first time after which ``|e|`` stays within ``band`` up to the end of the flight. A
sample that was not computed (NaN: lines lost, no odometry) counts as outside the band, so a
flight that loses the array is not settled. A flight still outside the band at its end has
no settling time (None): it did not settle within the flight, whatever its length.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

#: Settling bands (DESIGN has none; the paper quotes times only): ``r~`` is normalised by
#: ``r_max`` = 320 px, so 0.02 is 6.4 px; ``theta~`` 0.02 rad (1.1 deg); ``vx~`` 5 % of 1 m/s.
#: Shared by ``reproduce`` and the closed-loop sweep, so both time a flight alike.
BANDS: dict[str, float] = {"r": 0.02, "theta": 0.02, "vx": 0.05}
#: The "final" window of the paper's bounds, as ``pvreplay report``'s default.
FINAL_WINDOW_S = 5.0


def settling_time(
    t_s: Sequence[float] | np.ndarray, e: Sequence[float] | np.ndarray, band: float
) -> float | None:
    """First time after which ``|e| <= band`` to the end; None if the last sample is outside.

    Args:
        t_s: sample times (s), increasing; the result is relative to ``t_s[0]``.
        e: the signal at those times (NaN: not computed, counts as outside).
        band: half-width of the band (> 0), in the signal's unit.
    """
    t = np.asarray(t_s, dtype=np.float64)
    a = np.asarray(e, dtype=np.float64)
    if t.shape != a.shape or t.size == 0:
        raise ValueError("settling_time needs as many times as samples, at least one")
    if not band > 0:
        raise ValueError(f"band must be > 0, got {band}")
    inside = np.isfinite(a) & (np.abs(a) <= band)
    if not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    first = 0 if outside.size == 0 else int(outside[-1]) + 1
    return float(t[first] - t[0])


def final_window(t_s: Sequence[float] | np.ndarray, window_s: float) -> np.ndarray:
    """Mask of the samples in the last ``window_s`` seconds of the flight (the paper's "final" error)."""
    t = np.asarray(t_s, dtype=np.float64)
    if t.size == 0:
        return np.zeros(0, dtype=bool)
    return t >= t[-1] - window_s


def max_abs(values: Sequence[float] | np.ndarray) -> float:
    """Largest finite ``|x|`` (NaN when there is none)."""
    a = np.asarray(values, dtype=np.float64)
    a = np.abs(a[np.isfinite(a)])
    return float(a.max()) if a.size else math.nan


def max_abs_step(commands: np.ndarray) -> float:
    """Largest ``|u_k - u_{k-1}|`` over consecutive rows and every component of a command sequence."""
    c = np.asarray(commands, dtype=np.float64)
    if c.ndim == 1:
        c = c[:, None]
    if c.shape[0] < 2:
        return math.nan
    return max_abs(np.diff(c, axis=0))
