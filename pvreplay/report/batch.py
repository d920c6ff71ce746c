"""Statistics over many runs of ``pvreplay run`` (DESIGN "Statistics", paper Sec. III-C).

The paper's eight-experiment figure shows, per time step, the mean and the spread of
``|x|`` across flights. Flights start at different moments and last differently, so each
run is aligned at its first valid frame (status ``ok``) and resampled onto one common grid
by linear interpolation between *adjacent* valid frames: an invalid frame (lost lines, no
odometry, ...) is a gap, never a zero, and nothing is extrapolated past a run's first or
last valid sample. At each grid time only the runs present there enter the mean and std,
and their number is reported beside them, so a thin tail of one long flight cannot pass
for an average.

Time stays integer nanoseconds here (grid included); seconds appear only in the tables'
``t_s`` column and the plots. No file formats beyond ``frames.csv``/``summary.json`` and no
``pvreplay.io`` (layering rule): pandas reads the CSV the runner wrote.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pvreplay.errors import InputError
from pvreplay.report.divergence import flat as flat_divergence
from pvreplay.report.stats import abs_mean_std, runtime_table

log = logging.getLogger(__name__)

#: The paper's error signals (``r~``, ``theta~``, ``vx~``), the default ``--signals``.
DEFAULT_SIGNALS: tuple[str, ...] = ("err_r", "err_theta", "err_vx")
#: Statuses whose rows count as valid samples (DESIGN: "first valid frame (status ok)").
DEFAULT_VALID: tuple[str, ...] = ("ok",)
#: Columns every run must have, besides the signals.
REQUIRED: tuple[str, ...] = ("t_ns", "status")
#: Timing columns of ``frames.csv``, in pipeline order.
STAGES: tuple[str, ...] = ("decode", "extract", "kalman", "servo", "nmpc", "total")
#: Paper Table 3 (Jetson Orin NX, average ms). Its "feature extraction" is Alg. 3 with the
#: Kalman filter inside, hence compared with pvreplay's extract + kalman per frame.
PAPER_RUNTIME_MS: dict[str, float] = {
    "feature_extraction": 13.9,
    "servo": 1.2,
    "nmpc": 3.0,
    "total": 18.1,
}
#: Row order of the run-time table: pvreplay's stages plus the paper's grouping.
RUNTIME_ROWS: tuple[str, ...] = (
    "decode",
    "extract",
    "kalman",
    "feature_extraction",
    "servo",
    "nmpc",
    "total",
)


@dataclass(frozen=True, slots=True, eq=False)
class Run:
    """One run folder's frames (only the columns the report needs) and its summary.

    ``t_ns`` is int64 in record order, ``status`` the per-frame status, ``signals`` the
    requested columns as float64 (NaN where not computed), ``timings_ms`` the stage
    columns present.
    """

    name: str
    path: Path
    t_ns: np.ndarray
    status: np.ndarray
    signals: dict[str, np.ndarray]
    timings_ms: dict[str, np.ndarray]
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def frames(self) -> int:
        return int(self.t_ns.size)

    @property
    def log_name(self) -> str:
        """The replayed log's file name (from ``summary.json``), else the folder's."""
        path = (self.summary.get("input") or {}).get("path")
        return Path(path).name if path else self.path.name


# --- finding and loading runs ------------------------------------------------------------


def _is_run(folder: Path) -> bool:
    return (folder / "frames.csv").is_file()


def find_runs(paths: Iterable[str | Path]) -> list[Path]:
    """Run folders named directly, or found below a parent folder (hidden folders skipped).

    Hidden folders are skipped because ``pvreplay run`` builds each run in a hidden
    temporary folder first; an interrupted one must not be reported as a run.

    Raises:
        InputError: a path that does not exist, is not a folder, or holds no run.
    """
    found: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if not p.exists():
            raise InputError("no such folder", path=p)
        if not p.is_dir():
            raise InputError(
                "not a run folder (give a folder written by `pvreplay run`, or its parent)", path=p
            )
        if _is_run(p):
            found.append(p)
            continue
        below = sorted(
            f.parent
            for f in p.rglob("frames.csv")
            if f.is_file() and not any(part.startswith(".") for part in f.relative_to(p).parts[:-1])
        )
        if not below:
            raise InputError(
                "no runs found (no frames.csv in it or below it)",
                path=p,
                hint="point at a folder written by `pvreplay run`, or its parent",
            )
        found.extend(below)
    unique: dict[Path, Path] = {}
    for p in found:
        unique.setdefault(p.resolve(), p)
    return list(unique.values())


def _names(paths: Sequence[Path]) -> list[str]:
    """Folder names, lengthened with parent folders until they are unique."""
    depth = 1
    while True:
        names = ["/".join(p.resolve().parts[-depth:]) for p in paths]
        if len(set(names)) == len(names) or depth > 32:
            return names
        depth += 1


def load_run(
    folder: str | Path,
    signals: Sequence[str] = DEFAULT_SIGNALS,
    name: str | None = None,
) -> Run:
    """Read one run folder's ``frames.csv`` (needed columns only) and ``summary.json``.

    Raises:
        InputError: ``frames.csv`` unreadable, or without ``t_ns``, ``status`` or a signal.
    """
    import pandas as pd

    folder = Path(folder)
    csv_path = folder / "frames.csv"
    try:
        header = pd.read_csv(csv_path, nrows=0).columns.tolist()
    except (OSError, ValueError) as exc:  # pandas' EmptyDataError/ParserError are ValueErrors
        raise InputError(f"cannot read frames.csv: {exc}", path=csv_path) from exc
    missing = [c for c in (*REQUIRED, *signals) if c not in header]
    if missing:
        raise InputError(
            f"frames.csv lacks the column(s) {', '.join(missing)}",
            path=csv_path,
            hint="is it a frames.csv written by `pvreplay run`? check --signals",
        )
    stage_cols = [f"t_{s}_ms" for s in STAGES if f"t_{s}_ms" in header]
    wanted = list(dict.fromkeys([*REQUIRED, *signals, *stage_cols]))
    try:
        df = pd.read_csv(
            csv_path,
            usecols=wanted,
            keep_default_na=False,
            na_values=[""],
            dtype={"status": str},
        )
        t_ns = df["t_ns"].to_numpy(dtype=np.int64)
        values = {s: pd.to_numeric(df[s], errors="coerce").to_numpy(dtype=np.float64) for s in signals}
        timings = {c[2:-3]: pd.to_numeric(df[c], errors="coerce").to_numpy(np.float64) for c in stage_cols}
    except (OSError, ValueError, TypeError) as exc:
        raise InputError(f"cannot read frames.csv: {exc}", path=csv_path) from exc
    summary: dict[str, Any] = {}
    summary_path = folder / "summary.json"
    if summary_path.is_file():
        try:
            loaded = json.loads(summary_path.read_text(encoding="utf-8"))
            summary = loaded if isinstance(loaded, dict) else {}
        except (OSError, ValueError) as exc:
            log.warning("%s: summary.json unreadable (%s); using frames.csv only", summary_path, exc)
    else:
        log.warning("%s: no summary.json beside frames.csv; using frames.csv only", folder)
    return Run(
        name=name or folder.name,
        path=folder,
        t_ns=t_ns,
        status=df["status"].fillna("").to_numpy(dtype=str),
        signals=values,
        timings_ms=timings,
        summary=summary,
    )


def load_runs(paths: Iterable[str | Path], signals: Sequence[str] = DEFAULT_SIGNALS) -> list[Run]:
    """``find_runs`` then ``load_run`` each, with names unique across the batch."""
    folders = find_runs(paths)
    return [load_run(f, signals, n) for f, n in zip(folders, _names(folders), strict=True)]


# --- validity, alignment, resampling ---------------------------------------------------------


def valid_mask(run: Run, valid_statuses: Sequence[str] = DEFAULT_VALID) -> np.ndarray:
    """Frames that count as samples: a valid status and a stamp later than every earlier frame.

    A stamp at or before an earlier one (a clock jump back) cannot be placed on a time axis,
    so such a frame is invalid whatever its status.
    """
    t = run.t_ns
    ok = np.isin(run.status, np.asarray(valid_statuses, dtype=str))
    if t.size > 1:
        prior_max = np.maximum.accumulate(t)[:-1]
        ok[1:] &= t[1:] > prior_max
    return ok


def first_valid_ns(run: Run, valid_statuses: Sequence[str] = DEFAULT_VALID) -> int | None:
    """Stamp of the run's first valid frame (the alignment point), None when there is none."""
    idx = np.flatnonzero(valid_mask(run, valid_statuses))
    return int(run.t_ns[idx[0]]) if idx.size else None


def resample_gapped(
    t_ns: np.ndarray, values: np.ndarray, valid: np.ndarray, grid_ns: np.ndarray
) -> np.ndarray:
    """Linear interpolation of ``values`` at ``grid_ns`` that never bridges a gap.

    A grid time between two frames gets the interpolated value only when both frames are
    valid and adjacent (no invalid frame between them); on a valid frame's own stamp it
    gets that frame's value; anywhere else (gaps, before the first or after the last valid
    sample) it is NaN. Within a gap-free stretch this equals ``numpy.interp``.

    Args:
        t_ns: frame stamps in record order (int64); valid frames must be strictly increasing.
        values: the signal per frame; non-finite values count as invalid.
        valid: per-frame validity (status), combined with finiteness.
        grid_ns: the times to evaluate at (int64, increasing).
    """
    t_ns = np.asarray(t_ns, dtype=np.int64)
    values = np.asarray(values, dtype=np.float64)
    ok = np.asarray(valid, dtype=bool) & np.isfinite(values)
    idx = np.flatnonzero(ok)
    out = np.full(np.shape(grid_ns), np.nan)
    if idx.size == 0:
        return out
    tv, xv = t_ns[idx], values[idx]
    if np.any(np.diff(tv) <= 0):
        raise ValueError("valid samples must have strictly increasing stamps")
    connected = np.diff(idx) == 1  # sample j and j+1 are adjacent frames: no gap between
    g = np.asarray(grid_ns, dtype=np.int64)
    j = np.searchsorted(tv, g, side="right") - 1
    inside = j >= 0
    jj = np.clip(j, 0, tv.size - 1)
    exact = inside & (tv[jj] == g)
    out[exact] = xv[jj[exact]]
    nxt = np.minimum(jj + 1, tv.size - 1)
    between = inside & ~exact & (jj + 1 < tv.size)
    between &= np.r_[connected, False][jj]
    if between.any():
        a, b = jj[between], nxt[between]
        # offsets from the left sample keep the float arithmetic exact for long flights
        frac = (g[between] - tv[a]).astype(np.float64) / (tv[b] - tv[a]).astype(np.float64)
        out[between] = xv[a] + frac * (xv[b] - xv[a])
    return out


def grid_for(spans_ns: Iterable[int], step_s: float) -> np.ndarray:
    """``0, step, 2 step, ...`` in int ns up to the longest span (inclusive)."""
    if not (math.isfinite(step_s) and step_s > 0):
        raise InputError(f"the grid step must be a positive number of seconds, not {step_s}")
    step_ns = round(step_s * 1e9)
    if step_ns <= 0:
        raise InputError(f"the grid step {step_s} s is below one nanosecond")
    spans = [int(s) for s in spans_ns]
    longest = max(spans, default=-1)
    if longest < 0:
        return np.zeros(0, dtype=np.int64)
    return np.arange(0, longest + 1, step_ns, dtype=np.int64)


@dataclass(frozen=True, slots=True, eq=False)
class AcrossRuns:
    """Across-run statistics on the common grid; ``values[s]`` is (runs x grid), NaN where absent."""

    grid_ns: np.ndarray
    runs: tuple[str, ...]
    values: dict[str, np.ndarray]
    mean: dict[str, np.ndarray]
    std: dict[str, np.ndarray]
    n_runs: dict[str, np.ndarray]
    skipped: tuple[str, ...] = ()

    @property
    def t_s(self) -> np.ndarray:
        return self.grid_ns / 1e9

    def rows(self) -> list[dict[str, float]]:
        """One flat row per grid time: ``t_s``, then ``<signal>_mean/_std/_n_runs``."""
        out: list[dict[str, float]] = []
        for k, t in enumerate(self.t_s):
            row: dict[str, float] = {"t_s": float(t)}
            for s in self.mean:
                row[f"{s}_mean"] = float(self.mean[s][k])
                row[f"{s}_std"] = float(self.std[s][k])
                row[f"{s}_n_runs"] = int(self.n_runs[s][k])
            out.append(row)
        return out


def abs_stats_across(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per column of a (runs x times) matrix: mean |x|, std of |x| (n-1), runs present.

    The same definitions as ``stats.abs_mean_std``, taken down each column over its finite
    entries; std is NaN where fewer than two runs are present, mean where none is.
    """
    a = np.abs(np.asarray(matrix, dtype=np.float64))
    present = np.isfinite(a)
    n = present.sum(axis=0)
    total = np.where(present, a, 0.0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, total / np.maximum(n, 1), np.nan)
        dev2 = np.where(present, (a - mean) ** 2, 0.0).sum(axis=0)
        std = np.where(n > 1, np.sqrt(dev2 / np.maximum(n - 1, 1)), np.nan)
    return mean, std, n.astype(np.int64)


def across_runs(
    runs: Sequence[Run],
    signals: Sequence[str] = DEFAULT_SIGNALS,
    step_s: float = 0.05,
    valid_statuses: Sequence[str] = DEFAULT_VALID,
) -> AcrossRuns:
    """Align each run at its first valid frame, resample onto one grid, take stats across runs.

    Runs without any valid frame cannot be aligned; they are left out (``skipped``) with a
    warning. The grid reaches the last valid sample of the longest run.
    """
    kept: list[tuple[Run, np.ndarray, np.ndarray]] = []
    skipped: list[str] = []
    for run in runs:
        ok = valid_mask(run, valid_statuses)
        t0 = first_valid_ns(run, valid_statuses)
        if t0 is None:
            skipped.append(run.name)
            log.warning(
                "%s: no frame with status %s; left out of the across-run statistics",
                run.path,
                "/".join(valid_statuses),
            )
            continue
        kept.append((run, run.t_ns - t0, ok))
    spans = [int(t[ok].max()) for _, t, ok in kept]
    grid = grid_for(spans, step_s)
    values: dict[str, np.ndarray] = {}
    mean: dict[str, np.ndarray] = {}
    std: dict[str, np.ndarray] = {}
    n_runs: dict[str, np.ndarray] = {}
    for s in signals:
        m = np.full((len(kept), grid.size), np.nan)
        for i, (run, t_rel, ok) in enumerate(kept):
            m[i] = resample_gapped(t_rel, run.signals[s], ok, grid)
        values[s] = m
        mean[s], std[s], n_runs[s] = abs_stats_across(m)
    return AcrossRuns(
        grid_ns=grid,
        runs=tuple(r.name for r, _, _ in kept),
        values=values,
        mean=mean,
        std=std,
        n_runs=n_runs,
        skipped=tuple(skipped),
    )


# --- per-run table and run time --------------------------------------------------------------


def per_run_row(
    run: Run,
    signals: Sequence[str] = DEFAULT_SIGNALS,
    final_window_s: float = 5.0,
    valid_statuses: Sequence[str] = DEFAULT_VALID,
    known_statuses: Sequence[str] = (),
) -> dict[str, Any]:
    """One flat row: names, frames, frames per status, then per signal over the valid frames
    ``mean``/``std``/``n`` of ``|x|`` and, over the last ``final_window_s`` seconds before the
    run's last valid frame, ``final_mean`` and ``final_max`` of ``|x|`` (the paper quotes the
    final errors as bounds, hence the max).
    """
    ok = valid_mask(run, valid_statuses)
    counts = dict.fromkeys(known_statuses, 0)
    for s, c in zip(*np.unique(run.status, return_counts=True), strict=True):
        counts[str(s)] = int(c)
    t0 = first_valid_ns(run, valid_statuses)
    row: dict[str, Any] = {
        "run": run.name,
        "log": run.log_name,
        "frames": run.frames,
        "valid": int(ok.sum()),
        "duration_s": float(run.t_ns.max() - run.t_ns.min()) / 1e9 if run.frames else math.nan,
        "first_valid_s": (t0 - int(run.t_ns.min())) / 1e9 if t0 is not None else math.nan,
    }
    row.update({f"n_{k}": v for k, v in counts.items()})
    t_end = int(run.t_ns[ok].max()) if ok.any() else None
    window_ns = round(final_window_s * 1e9)
    for s in signals:
        x = run.signals[s]
        st = abs_mean_std(x[ok])
        row[f"{s}_mean"], row[f"{s}_std"], row[f"{s}_n"] = st["mean"], st["std"], st["n"]
        if t_end is not None:
            fin = abs_mean_std(x[ok & (run.t_ns >= t_end - window_ns)])
        else:
            fin = abs_mean_std(np.zeros(0))
        row[f"{s}_final_mean"], row[f"{s}_final_max"] = fin["mean"], fin["max"]
    if run.summary.get("divergence"):  # the log carried the flown commands
        row.update(flat_divergence(run.summary["divergence"]))
    return row


def runtime_rows(runs: Sequence[Run]) -> list[dict[str, Any]]:
    """Per stage mean/median/p95/max/n in ms over all frames of all runs, with the paper's value.

    ``feature_extraction`` is extract + kalman of the same frame (paper Alg. 3 holds both);
    frames where a stage did not run have no time and are not counted as zeros.
    """
    pooled: dict[str, list[np.ndarray]] = {s: [] for s in RUNTIME_ROWS}
    for run in runs:
        t = run.timings_ms
        for s in STAGES:
            if s in t:
                pooled[s].append(t[s])
        if "extract" in t and "kalman" in t:
            pooled["feature_extraction"].append(t["extract"] + t["kalman"])
    table = runtime_table({s: np.concatenate(v) if v else np.zeros(0) for s, v in pooled.items()})
    rows = []
    for stage in RUNTIME_ROWS:
        r: dict[str, Any] = {"stage": stage, **table[stage]}
        r["paper_jetson_ms"] = PAPER_RUNTIME_MS.get(stage, math.nan)
        rows.append(r)
    return rows


def rows_to_csv(rows: Sequence[Mapping[str, Any]], path: Path, columns: Sequence[str] | None = None) -> Path:
    """Write flat rows as CSV: full float precision (``repr``), NaN as an empty cell, as frames.csv."""
    import csv

    cols = list(columns) if columns is not None else list(dict.fromkeys(k for r in rows for k in r))
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow([_cell(r.get(c, math.nan)) for c in cols])
    return path


def _cell(v: Any) -> Any:
    if isinstance(v, float | np.floating):
        f = float(v)
        return "" if math.isnan(f) else repr(f)
    if isinstance(v, np.integer):
        return int(v)
    return v
