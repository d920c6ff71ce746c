"""What a closed-loop flight achieved, as the numbers a tuning is judged by.

Per flight (``sim.engine.LoopFlight``, frames in the order they reached the pipeline):
settling times of ``r~``, ``theta~`` and ``vx~ = vx_max - u`` with ``reproduce``'s bands and
definition (``report.settling``), the largest ``|r~|``, ``|theta~|``, ``|vx~|`` over the final
window, the highest true height over the array against the NMPC's bound ``x_max[2]``, the
share of frames without lines, the RMS and largest applied input and input rate, and the
frames the NMPC's solver failed on. ``settling_*`` is NaN for a flight that did not settle
(``settling_time`` None), so a table of flights stays numeric.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from pvreplay.report.settling import BANDS, FINAL_WINDOW_S, final_window, max_abs, settling_time

#: The columns of ``outcomes``, in order.
COLUMNS: tuple[str, ...] = (
    "frames",
    "duration_s",
    "settling_r_s",
    "settling_theta_s",
    "settling_vx_s",
    "final_abs_r_max",
    "final_abs_theta_max",
    "final_abs_vx_max",
    "max_height_m",
    "z_max_m",
    "height_over_bound_m",
    "no_lines_share",
    "rms_input",
    "max_abs_input",
    "rms_input_rate",
    "max_abs_input_rate",
    "solver_failures",
)


def _column(rows: Any, name: str) -> np.ndarray:
    return np.array([getattr(r, name) for r in rows], dtype=np.float64)


def _time(value: float | None) -> float:
    return math.nan if value is None else value


def outcomes(flight: Any, vx_max: float, z_max: float) -> dict[str, float]:
    """The ``COLUMNS`` of one flight.

    Args:
        flight: a ``LoopFlight`` (``rows``, ``t_s``, ``height_m``, ``commands``).
        vx_max: the desired forward speed (``servo.vx_max``) of ``vx~`` for settling.
        z_max: the NMPC's height bound (``nmpc.x_max[2]``).
    """
    rows = flight.rows
    n = len(rows)
    if n == 0:
        return {c: (0.0 if c == "frames" else math.nan) for c in COLUMNS}
    t = np.asarray(flight.t_s, dtype=np.float64) - float(flight.t_s[0])
    err_r, err_theta, err_vx = (_column(rows, c) for c in ("err_r", "err_theta", "err_vx"))
    u = _column(rows, "u")
    final = final_window(t, FINAL_WINDOW_S)
    cmd = np.asarray(flight.commands, dtype=np.float64).reshape(n, 4)
    rate = np.diff(cmd, axis=0) / np.diff(t)[:, None] if n > 1 else np.zeros((0, 4))
    status = [r.status for r in rows]
    max_h = float(np.max(flight.height_m))
    return {
        "frames": float(n),
        "duration_s": float(t[-1]),
        "settling_r_s": _time(settling_time(t, err_r, BANDS["r"])),
        "settling_theta_s": _time(settling_time(t, err_theta, BANDS["theta"])),
        "settling_vx_s": _time(settling_time(t, vx_max - u, BANDS["vx"])),
        "final_abs_r_max": max_abs(err_r[final]),
        "final_abs_theta_max": max_abs(err_theta[final]),
        "final_abs_vx_max": max_abs(err_vx[final]),
        "max_height_m": max_h,
        "z_max_m": float(z_max),
        "height_over_bound_m": max_h - float(z_max),
        "no_lines_share": status.count("no_lines") / n,
        "rms_input": float(np.sqrt(np.mean(np.sum(cmd * cmd, axis=1)))),
        "max_abs_input": max_abs(cmd),
        "rms_input_rate": float(np.sqrt(np.mean(np.sum(rate * rate, axis=1)))) if rate.size else math.nan,
        "max_abs_input_rate": max_abs(rate),
        "solver_failures": float(status.count("solver_fail")),
    }
