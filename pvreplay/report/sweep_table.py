"""The sweep's tables from its flat rows (one per combination and log): aggregates over logs and rankings.

Pure functions on ``sweep.csv``-shaped rows (``dict`` per row), so the CSV, the JSON, the
plots and the HTML all show the same numbers. A combination's value of a metric is the
mean over the logs where it was computed (failed pairs and NaN left out), its spread the
sample standard deviation over those logs (NaN for one log), with their number beside.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True, slots=True)
class Metric:
    """A column ranked and plotted: its label and which way is better."""

    column: str
    label: str
    lower_is_better: bool = True


#: What a sweep ranks and plots by default (divergence ones only where the logs carry commands).
METRICS: tuple[Metric, ...] = (
    Metric("err_r_mean", "mean |r~| [-]"),
    Metric("err_theta_mean", "mean |theta~| [rad]"),
    Metric("err_vx_mean", "mean |vx~| [m/s]"),
    Metric("ok_share", "share of frames ok", lower_is_better=False),
    Metric("n_solver_fail", "frames solver_fail"),
    Metric("t_total_ms_mean", "mean run time per frame [ms]"),
    Metric("div_nu_ref_u_rms", "RMS nu_ref_u - cmd_vx [m/s]"),
    Metric("div_nu_ref_r_rms", "RMS nu_ref_r - cmd_wz [rad/s]"),
)

#: What an open-loop sweep ranks by: what its settings change in a replay. The UAV flew the
#: log's flight whatever they are, so the feature errors are the recorded flight's (``extract.*``
#: changes how they are measured, not the flight): they are shown and plotted, never ranked.
RANKED: tuple[str, ...] = ("div_nu_ref_u_rms", "div_nu_ref_r_rms", "n_solver_fail")
#: The page's explanation of ``RANKED``.
OPEN_LOOP_NOTE = (
    "In open loop the UAV flew the recorded flight whatever the settings: r~, theta~ and vx~ are the "
    "log's errors (as each extractor setting measures them), so a setting cannot make them smaller and "
    "they are not ranked. The ranking is by command divergence, how far the computed commands are "
    "from those flown, and the solver's failures: what the settings change. To rank by what a "
    "setting achieves in flight, fly it: pvreplay sweep --closed-loop SCENARIOS.toml."
)


def rankable(metrics: Sequence[Metric]) -> list[Metric]:
    """The metrics of ``metrics`` an open-loop sweep ranks by (``RANKED``), in ``RANKED``'s order."""
    by = {m.column: m for m in metrics}
    return [by[c] for c in RANKED if c in by]


def _number(v: Any) -> float:
    if isinstance(v, bool) or v is None:
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def present_metrics(rows: Sequence[Mapping[str, Any]], metrics: Sequence[Metric] = METRICS) -> list[Metric]:
    """The metrics with at least one finite value among ``rows``."""
    return [m for m in metrics if any(math.isfinite(_number(r.get(m.column))) for r in rows)]


def per_combination(
    rows: Sequence[Mapping[str, Any]], metric: str, keys: Sequence[str]
) -> list[dict[str, Any]]:
    """Per combination (first-seen order): its swept values, ``mean``/``std``/``n_logs`` of ``metric``."""
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault(str(r["combination"]), []).append(r)
    out = []
    for name, members in groups.items():
        values = np.array([_number(r.get(metric)) for r in members if r.get("status") == "ok"], dtype=float)
        values = values[np.isfinite(values)]
        out.append(
            {
                "combination": name,
                **{k: members[0].get(k, "") for k in keys},
                "mean": float(values.mean()) if values.size else math.nan,
                "std": float(values.std(ddof=1)) if values.size > 1 else math.nan,
                "min": float(values.min()) if values.size else math.nan,
                "max": float(values.max()) if values.size else math.nan,
                "n_logs": int(values.size),
            }
        )
    return out


def ranked(rows: Sequence[Mapping[str, Any]], metric: Metric, keys: Sequence[str]) -> list[dict[str, Any]]:
    """``per_combination`` ordered best first (combinations without a value last), with ``rank``."""
    table = per_combination(rows, metric.column, keys)
    sign = 1.0 if metric.lower_is_better else -1.0
    table.sort(
        key=lambda r: (not math.isfinite(r["mean"]), sign * r["mean"] if math.isfinite(r["mean"]) else 0.0)
    )
    return [{"metric": metric.column, "rank": i + 1, **r} for i, r in enumerate(table)]


def against_key(
    rows: Sequence[Mapping[str, Any]], metric: str, key: str, keys: Sequence[str]
) -> tuple[list[str], dict[str, tuple[np.ndarray, np.ndarray]]]:
    """``metric`` against the values of ``key``: one series per setting of the other swept keys.

    Returns the values of ``key`` (as cells, first-seen order) and, per setting of the others
    (a label), the mean over logs and its spread (std over logs) at each value, NaN where
    that combination does not exist.
    """
    table = per_combination(rows, metric, keys)
    xs = list(dict.fromkeys(str(r[key]) for r in table))
    others = [k for k in keys if k != key]
    series: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for r in table:
        label = ", ".join(f"{k}={r[k]}" for k in others) or "all"
        mean, std = series.setdefault(label, (np.full(len(xs), np.nan), np.full(len(xs), np.nan)))
        i = xs.index(str(r[key]))
        mean[i], std[i] = r["mean"], r["std"]
    return xs, series
