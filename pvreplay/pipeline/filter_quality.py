"""How much the line Kalman filter improves on the raw fits, judged against the true edges.

Pure arithmetic on line states (no file), so the replay's summary (``commands._filter``) and
identification (``identification.lines``) score the filter the same way.

DESIGN step 2, "Kalman noise": per side, the error of a line is its column at row ``cy``
minus the true edge's there. ``jitter`` is the standard deviation of that error's first
difference over consecutive frames (what the filter should smooth), ``rms`` its root mean
square (what it must not make worse; the extractor's outward bias is in both). The ratios
filtered / raw are the targets: jitter <= 0.5, rms <= 1.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

SIDES: dict[str, tuple[str, str]] = {"left": ("l", "lf"), "right": ("r", "rf")}
STATE: tuple[str, ...] = ("vx", "vy", "x0", "y0")


def column_at_row(states: np.ndarray, row: float | np.ndarray) -> np.ndarray:
    """Column ``u`` where each line ``(vx, vy, x0, y0)`` crosses ``row`` (NaN for a horizontal one)."""
    s = np.atleast_2d(np.asarray(states, dtype=np.float64))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(s[:, 1] != 0.0, s[:, 2] + s[:, 0] / s[:, 1] * (row - s[:, 3]), np.nan)


def _stats(err: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    pairs = mask[1:] & mask[:-1]
    d = np.diff(err)[pairs]
    jitter = float(np.std(d)) if d.size >= 2 else math.nan
    rms = float(np.sqrt(np.mean(err[mask] ** 2))) if mask.any() else math.nan
    return jitter, rms


def _ratio(a: float, b: float) -> float:
    return a / b if math.isfinite(a) and math.isfinite(b) and b > 0.0 else math.nan


def side_quality(
    raw: np.ndarray,
    filtered: np.ndarray,
    truth: np.ndarray,
    row: float | np.ndarray,
    measured: np.ndarray | None = None,
) -> dict[str, Any]:
    """Jitter and RMS of the raw and filtered errors against ``truth`` (all ``(n, 4)``, frame order).

    Only frames where the filter had the raw line as its measurement (``measured``) and
    all three lines exist count; differences are taken between consecutive such frames.
    """
    e_raw = column_at_row(raw, row) - column_at_row(truth, row)
    e_f = column_at_row(filtered, row) - column_at_row(truth, row)
    mask = np.isfinite(e_raw) & np.isfinite(e_f)
    if measured is not None:
        mask &= np.asarray(measured, dtype=bool)
    j_raw, rms_raw = _stats(e_raw, mask)
    j_f, rms_f = _stats(e_f, mask)
    return {
        "frames": int(mask.sum()),
        "jitter_ratio": _ratio(j_f, j_raw),
        "rms_ratio": _ratio(rms_f, rms_raw),
        "raw_jitter_px": j_raw,
        "filtered_jitter_px": j_f,
        "raw_rms_px": rms_raw,
        "filtered_rms_px": rms_f,
        "raw_mean_px": float(np.mean(e_raw[mask])) if mask.any() else math.nan,
    }


def frames_quality(
    columns: Mapping[str, np.ndarray],
    truth: Mapping[str, np.ndarray],
    row: float,
    measured: np.ndarray,
) -> dict[str, Any]:
    """``side_quality`` for both sides from ``frames.csv`` columns (``l_* lf_* r_* rf_*``).

    ``truth`` maps ``left``/``right`` to ``(n, 4)`` true lines aligned with the rows (NaN
    where the log has none); ``measured`` marks the frames whose two lines were both valid.
    """
    out: dict[str, Any] = {}
    for side, (raw_p, filt_p) in SIDES.items():
        raw = np.column_stack([np.asarray(columns[f"{raw_p}_{k}"], dtype=np.float64) for k in STATE])
        filt = np.column_stack([np.asarray(columns[f"{filt_p}_{k}"], dtype=np.float64) for k in STATE])
        out[side] = side_quality(raw, filt, truth[side], row, measured)
    out["note"] = (
        "error = column at row cy minus the true edge's; jitter = std of its first difference over "
        "consecutive frames with both lines valid; ratios filtered / raw (targets: jitter <= 0.5, rms <= 1)"
    )
    return out


def measured_frames(flags: Any, left_x0: Any, right_x0: Any) -> np.ndarray:
    """Rows whose two lines were both valid (the filter's measurement): no ``no_lines`` flag, both fits."""
    tags = [{f.split(":", 1)[0] for f in str(v).split("|")} if isinstance(v, str) else set() for v in flags]
    no_lines = np.array(["no_lines" in t for t in tags], dtype=bool)
    both = np.isfinite(np.asarray(left_x0, dtype=float)) & np.isfinite(np.asarray(right_x0, dtype=float))
    return both & ~no_lines
