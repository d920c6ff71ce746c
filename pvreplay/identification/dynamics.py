"""The UAV dynamics X1..X19: odometry cut into runs with a fresh held command, fitted by least squares
(``pipeline.identify_dynamics``) on the first part of each log and free-run validated on the rest.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pvreplay.identification.lines import total_nrmse
from pvreplay.identification.options import IdentifyOptions
from pvreplay.identification.segments import median_interval_ns, true_runs

log = logging.getLogger(__name__)

#: Speeds (m/s) and rates (rad/s) beyond any UAV's: such odometry or commands are not data.
PLAUSIBLE_SPEED = 1e3


def dynamics_segments(data: Mapping[str, Any], options: IdentifyOptions) -> list[tuple[np.ndarray, Any]]:
    """Split odometry into gap-free runs with a fresh held command; ``(t_ns, DynamicsSegment)`` each."""
    from pvreplay.pipeline.identify_dynamics import DynamicsSegment, zoh_interval_means

    t, nu, ct, cv = data["odom_t"], data["odom"], data["cmd_t"], data["cmd"]
    # Finite but absurd (1e308 m/s) overflows the regression's products: treated as missing.
    with np.errstate(invalid="ignore"):
        wild = ~(np.abs(nu) <= PLAUSIBLE_SPEED).all(axis=1) & np.isfinite(nu).all(axis=1)
        wild_cmd = ~(np.abs(cv) <= PLAUSIBLE_SPEED).all(axis=1)
    if wild.any() or wild_cmd.any():
        log.warning(
            "%s, %s: %d odometry and %d command samples exceed %g m/s (or rad/s); left out of the dynamics",
            data["topics"]["odom"], data["topics"]["cmd"],
            int(wild.sum()), int(wild_cmd.sum()), PLAUSIBLE_SPEED,
        )  # fmt: skip
        cv = np.where(wild_cmd[:, None], np.nan, cv)
    keep = np.r_[True, np.diff(t) > 0] & np.isfinite(nu).all(axis=1) & ~wild
    t, nu = t[keep], nu[keep]
    if t.size < 2:
        return []
    ref = zoh_interval_means(ct, cv, t)
    j = np.searchsorted(ct, t, side="right") - 1
    age = np.where(j >= 0, (t - ct[np.clip(j, 0, None)]) / 1e9, np.inf)
    gap = np.diff(t) > options.gap_factor * median_interval_ns(t)
    ok = np.isfinite(ref).all(axis=1) & ~gap & (age[:-1] <= options.cmd_max_age_s)
    out = []
    for lo, hi in true_runs(ok):  # intervals lo..hi-1 use samples lo..hi
        ts = t[lo : hi + 1]
        seg = DynamicsSegment((ts - ts[0]) / 1e9, nu[lo : hi + 1], ref[lo:hi])
        out.append((ts, seg))
    return out


def fit_dynamics(datas: Sequence[Mapping[str, Any]], options: IdentifyOptions) -> tuple[dict, dict, dict]:
    """Fit X1..X19 on the first ``train_fraction`` of each log; free-run validation on the rest.

    Returns:
        ``(dynamics_block, report_section, plot_data)``.
    """
    from pvreplay.pipeline.dynamics import DynamicsParams
    from pvreplay.pipeline.identify_dynamics import (
        VELOCITY_NAMES,
        DynamicsLSQ,
        DynamicsSegment,
        free_run_nrmse,
    )

    train, val, val_t = [], [], []
    for data in datas:
        segs = dynamics_segments(data, options)
        if not segs:
            continue
        all_t = np.sort(np.concatenate([ts for ts, _ in segs]))
        cut = int(all_t[min(int(options.train_fraction * all_t.size), all_t.size - 1)])
        for ts, seg in segs:
            k = int(np.searchsorted(ts, cut, side="left"))
            if k >= 2:
                train.append(DynamicsSegment(seg.t_s[:k], seg.nu[:k], seg.ref[: k - 1]))
            if ts.size - k >= 2:
                kk = max(k, 0)
                val.append(DynamicsSegment(seg.t_s[kk:] - seg.t_s[kk], seg.nu[kk:], seg.ref[kk:]))
                val_t.append(ts[kk:])
    est = DynamicsLSQ(
        a=options.offset_a, b=options.offset_b, window=options.savgol_window, order=options.savgol_order
    ).fit(train)
    fitted = est.params
    authors = DynamicsParams(a=options.offset_a, b=options.offset_b)
    validation = free_run_nrmse(val, {"fitted": fitted, "authors": authors}, substeps=2)
    series = validation.pop("series")
    f_tot = total_nrmse(np.array(list(validation["models"]["fitted"]["nrmse"].values())))
    a_tot = total_nrmse(np.array(list(validation["models"]["authors"]["nrmse"].values())))
    validation["beats_authors"] = bool(f_tot < a_tot)
    validation["nrmse_total"] = {"fitted": f_tot, "authors": a_tot}
    block = est.to_dict()
    section = {
        **block,
        "train_segments": len(train),
        "validation_segments": len(val),
        "validation": validation,
        "topics": [d["topics"] for d in datas],
    }
    plot = {
        "t": np.concatenate(val_t) if val_t else np.zeros(0, dtype=np.int64),
        "measured": np.concatenate([s.nu for s in val]) if val else np.zeros((0, 4)),
        "series": series,
        "names": VELOCITY_NAMES,
    }
    return block, section, plot
