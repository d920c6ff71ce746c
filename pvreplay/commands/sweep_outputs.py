"""The outputs of ``pvreplay sweep``: one ``sweep.csv`` row per pair, ``sweep.json``, ``ranked.csv``,
the plots and ``sweep.html``, all built in the sweep's temporary folder (``sweep`` moves them into place).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pvreplay.commands.run_frames import ERROR_SIGNALS
from pvreplay.commands.sweep_grid import Combination, value_text
from pvreplay.commands.sweep_worker import PairResult
from pvreplay.version import __version__

SWEEP_CSV = "sweep.csv"
SWEEP_JSON = "sweep.json"
RANKED_CSV = "ranked.csv"
SWEEP_HTML = "sweep.html"
PLOTS_DIR = "plots"
RUNS_DIR = "runs"
_STAGES = ("decode", "extract", "kalman", "servo", "nmpc", "total")


def pair_row(combo: Combination, keys: Sequence[str], r: PairResult, log_name: str) -> dict[str, Any]:
    """One ``sweep.csv`` row: who, the swept values, then the numbers of the pair (NaN when failed)."""
    from pvreplay.pipeline.replay import STATUSES
    from pvreplay.report.divergence import flat

    row: dict[str, Any] = {"combination": combo.name, "log": log_name}
    row.update({k: value_text(combo.values[k]) if k in combo.values else "" for k in keys})
    row["status"] = "failed" if r.error else "ok"
    row["error"] = r.error or ""
    row["frames"] = r.frames
    for s in STATUSES:
        row[f"n_{s}"] = int(r.counts.get(s, 0))
    row["ok_share"] = r.counts.get("ok", 0) / r.frames if r.frames else math.nan
    for s in ERROR_SIGNALS:
        st = r.statistics.get(s, {})
        for k in ("mean", "std", "max", "n"):
            row[f"{s}_{k}"] = st.get(k, math.nan)
    for s in _STAGES:
        t = r.runtime_ms.get(s, {})
        row[f"t_{s}_ms_mean"] = t.get("mean", math.nan)
        row[f"t_{s}_ms_median"] = t.get("median", math.nan)
    row["unit_wall_s"] = r.unit_wall_s
    row["unit_pairs"] = r.unit_pairs
    row["extractions"] = r.extractions
    row.update(flat(r.divergence))
    return row


def write_outputs(
    tmp: Path,
    out_dir: Path,
    combos: Sequence[Combination],
    keys: Sequence[str],
    paths: Sequence[Path],
    rows: list[dict[str, Any]],
    interrupted: bool,
    wall_s: float,
    units: int,
    workers: int,
    scheduler: str | None,
) -> dict[str, Path]:
    from pvreplay.commands.run_summary import plain
    from pvreplay.report.batch import rows_to_csv
    from pvreplay.report.divergence import MAX_LAG_S
    from pvreplay.report.divergence import NOTE as DIVERGENCE_NOTE
    from pvreplay.report.sweep_html import sweep_page
    from pvreplay.report.sweep_plots import write_sweep_plots
    from pvreplay.report.sweep_table import METRICS, present_metrics, rankable, ranked

    columns = _columns(keys)
    rows_to_csv(rows, tmp / SWEEP_CSV, columns)
    metrics = present_metrics([r for r in rows if r["status"] == "ok"])
    tables = {m.column: ranked(rows, m, keys) for m in rankable(metrics)}  # not the log's errors
    rows_to_csv(
        [r for t in tables.values() for r in t],
        tmp / RANKED_CSV,
        ["metric", "rank", "combination", *keys, "mean", "std", "min", "max", "n_logs"],
    )
    plots = write_sweep_plots(rows, keys, metrics, tmp / PLOTS_DIR)
    failures = [
        {"combination": r["combination"], "log": r["log"], "error": r["error"]} for r in rows if r["error"]
    ]
    thresholds = sorted({c.config.divergence.threshold for c in combos})
    doc = {
        "pvreplay_version": __version__,
        "keys": list(keys),
        "logs": [str(p.resolve()) for p in paths],
        "combinations": [
            {
                "name": c.name,
                "values": {k: value_text(v) for k, v in c.values.items()},
                "config": c.config.to_dict(),
            }
            for c in combos
        ],
        "pairs": len(combos) * len(paths),
        "completed": len(rows),
        "failed": len(failures),
        "interrupted": interrupted,
        "units": units,
        "workers": 0 if scheduler else workers,
        "scheduler": scheduler,
        "wall_s": wall_s,
        "rows": rows,
        "ranked": tables,
        "failures": failures,
        "outputs": {
            "sweep_csv": str(out_dir / SWEEP_CSV),
            "ranked_csv": str(out_dir / RANKED_CSV),
            "sweep_html": str(out_dir / SWEEP_HTML),
            "plots": [str(out_dir / PLOTS_DIR / p.name) for p in plots],
        },
    }
    (tmp / SWEEP_JSON).write_text(json.dumps(plain(doc), indent=1, allow_nan=False) + "\n", encoding="utf-8")
    div_note = DIVERGENCE_NOTE.format(max_lag=MAX_LAG_S, threshold=" / ".join(f"{t:g}" for t in thresholds))
    shown = ["combination", "log", *keys, "status", "frames", "n_ok", "n_no_lines", "n_solver_fail"]
    shown += [f"{s}_mean" for s in ERROR_SIGNALS] + ["t_total_ms_mean"]
    shown += [f"div_nu_ref_{a}_{m}" for a in ("u", "r") for m in ("rms", "corr", "lag_ms", "over_share")]
    state = " (interrupted: completed pairs only)" if interrupted else ""
    page = sweep_page(
        title=f"pvreplay sweep: {len(combos)} combinations x {len(paths)} logs",
        subtitle=f"pvreplay {__version__}: {len(rows)} of {len(combos) * len(paths)} pairs, "
        f"{len(failures)} failed, {wall_s:.1f} s{state}",
        keys=keys,
        combos=[
            {"combination": c.name, **{k: value_text(c.values[k]) if k in c.values else "" for k in keys}}
            for c in combos
        ],
        rows=rows,
        ranked=tables,
        labels={m.column: m.label for m in METRICS},
        figures=[(k, p) for k, p in zip(keys, plots, strict=False)],
        failures=failures,
        columns=shown,
        divergence_note=div_note,
    )
    (tmp / SWEEP_HTML).write_text(page, encoding="utf-8")
    return {
        "sweep_csv": out_dir / SWEEP_CSV,
        "sweep_json": out_dir / SWEEP_JSON,
        "ranked_csv": out_dir / RANKED_CSV,
        "sweep_html": out_dir / SWEEP_HTML,
        "plots": out_dir / PLOTS_DIR,
    }


def _columns(keys: Sequence[str]) -> list[str]:
    from pvreplay.pipeline.replay import STATUSES
    from pvreplay.report.divergence import flat_columns

    cols = [
        "combination",
        "log",
        *keys,
        "status",
        "error",
        "frames",
        *(f"n_{s}" for s in STATUSES),
        "ok_share",
    ]
    cols += [f"{s}_{k}" for s in ERROR_SIGNALS for k in ("mean", "std", "max", "n")]
    cols += [f"t_{s}_ms_{k}" for s in _STAGES for k in ("mean", "median")]
    cols += ["unit_wall_s", "unit_pairs", "extractions", *flat_columns()]
    return cols
