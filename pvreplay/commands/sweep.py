"""``pvreplay sweep`` as a library function: logs x grid of configurations -> one table, plots, one page.

Each combination of the grid file (``sweep_grid``) is replayed on each log. The work is
split into units (``sweep_worker``): a unit reads and decodes one log once and runs all its
combinations in lockstep, the extractor once per distinct ``extract.*`` setting; units run
here, in worker processes (``workers``) or on a Dask cluster (``scheduler``), and their
results stream back to this process, which alone writes the outputs:

- ``sweep.csv`` / ``sweep.json``: one row per combination and log (swept values, the
  paper's statistics of ``r~``, ``theta~``, ``vx~``, frame statuses, run time, command
  divergence, or the pair's error);
- ``ranked.csv``: per metric, the combinations best first (mean over logs, std over logs);
- ``plots/<key>.png``: each metric against each swept key;
- ``sweep.html``: all of it on one self-contained page;
- ``runs/<combination>/<log stem>/frames.csv`` (unless ``keep_frames`` is off): the rows a
  separate ``pvreplay run`` with that combination writes.

One failing pair is reported and does not stop the others. The outputs are built in a
hidden temporary folder and moved into place at the end; Ctrl-C writes the outputs of the
pairs completed so far (``sweep.json``: ``"interrupted": true``) and no partial pair.
"""

from __future__ import annotations

import json
import logging
import math
import shutil
import signal
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pvreplay import __version__
from pvreplay.commands.sweep_grid import Combination, combinations, swept_keys, value_text
from pvreplay.commands.sweep_worker import PairResult, Unit, replay_unit, split_units
from pvreplay.errors import InputError, WorkFailedError

log = logging.getLogger(__name__)

SWEEP_CSV = "sweep.csv"
SWEEP_JSON = "sweep.json"
RANKED_CSV = "ranked.csv"
SWEEP_HTML = "sweep.html"
PLOTS_DIR = "plots"
RUNS_DIR = "runs"
_SIGNALS = ("err_r", "err_theta", "err_vx")
_STAGES = ("decode", "extract", "kalman", "servo", "nmpc", "total")


@dataclass(frozen=True, slots=True)
class SweepResult:
    """What a sweep wrote and the rows of ``sweep.csv``."""

    out_dir: Path
    keys: tuple[str, ...]
    combinations: tuple[Combination, ...]
    logs: tuple[Path, ...]
    rows: list[dict[str, Any]]
    failures: list[dict[str, Any]]
    interrupted: bool = False
    wall_s: float = 0.0
    units: int = 0
    files: dict[str, Path] = field(default_factory=dict)


def sweep(
    logs: Sequence[str | Path],
    grid: str | Path,
    out_dir: str | Path,
    *,
    config: str | Path | None = None,
    preset: str | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    topics: Mapping[str, str | None] | None = None,
    keep_frames: bool = True,
    force: bool = False,
    on_pair: Callable[[dict[str, Any]], None] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> SweepResult:
    """Replay every combination of ``grid`` on every log and write the sweep's outputs into ``out_dir``.

    Args:
        logs: logs ``pvreplay run`` reads (their file stems must differ).
        grid: the grid TOML (``sweep_grid``).
        out_dir: the output folder (replaced as a whole only with ``force``).
        config, preset: the base configuration the grid varies (as ``run --config/--preset``).
        workers: local worker processes; ``scheduler``: a Dask scheduler address instead.
        keep_frames: also write each pair's ``frames.csv`` under ``runs/``.
        on_pair: called with each ``sweep.csv`` row as its pair completes.
        overrides: dotted keys set on the base configuration, as CLI flags (``--no-crc``:
            ``{"sync.validate_crcs": False}``); the grid's values win over them.

    Raises:
        ConfigError: a bad grid or base configuration (naming the key and the file), before any work.
        InputError: no log, a missing log, two logs with one stem, existing outputs without ``force``.
        WorkFailedError: a pair failed (after all were attempted and the outputs written).
        KeyboardInterrupt: after writing the outputs of the pairs completed so far.
    """
    from pvreplay import config as mechanism
    from pvreplay.commands._outputs import OutputClaim
    from pvreplay.commands.run import output_dir_for

    t_start = time.perf_counter()
    base = mechanism.read_toml(config) if config is not None else {}
    for key, value in (overrides or {}).items():
        mechanism.set_dotted(base, key, value)
    combos = combinations(grid, base, preset=preset, base_where=None if config is None else str(config))
    paths = _check_logs(logs)
    out_dir = Path(out_dir)
    keys = swept_keys(combos)
    stems = {p: output_dir_for(p, Path()).name for p in paths}
    units = split_units(paths, [(c.index, c.config) for c in combos], workers, topics or {}, keep_frames)
    claim = OutputClaim(out_dir, force=force, command="sweep").acquire()
    tmp = claim.temp_dir()
    rows: list[dict[str, Any]] = []
    interrupted = False
    try:
        try:
            for pair in _execute(units, workers, scheduler):
                combo = combos[pair.combination]
                row = pair_row(combo, keys, pair, stems[pair.log])
                if keep_frames and pair.frames_csv is not None:
                    target = tmp / RUNS_DIR / combo.name / stems[pair.log] / "frames.csv"
                    target.parent.mkdir(parents=True, exist_ok=True)
                    target.write_bytes(pair.frames_text() or b"")
                rows.append(row)
                if row["error"]:
                    log.warning("%s on %s failed: %s", combo.name, pair.log, row["error"])
                if on_pair is not None:
                    on_pair(row)
        except KeyboardInterrupt:
            interrupted = True
        order = {(c.name, stems[p]): (c.index, i) for c in combos for i, p in enumerate(paths)}
        rows.sort(key=lambda r: order[(r["combination"], r["log"])])
        wall = time.perf_counter() - t_start
        files = _write_outputs(
            tmp, out_dir, combos, keys, paths, rows, interrupted, wall, len(units), workers, scheduler
        )
        claim.commit(tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        claim.release()
    failures = [
        {"combination": r["combination"], "log": r["log"], "error": r["error"]} for r in rows if r["error"]
    ]
    result = SweepResult(
        out_dir=out_dir,
        keys=tuple(keys),
        combinations=tuple(combos),
        logs=tuple(paths),
        rows=rows,
        failures=failures,
        interrupted=interrupted,
        wall_s=wall,
        units=len(units),
        files=files,
    )
    if interrupted:
        raise KeyboardInterrupt
    if failures:  # after every pair was attempted and the outputs written, so the exit code says it
        raise WorkFailedError(
            f"{len(failures)} of {len(rows)} pairs failed (first: {failures[0]['error']})",
            path=out_dir,
            hint=f"see {out_dir / SWEEP_CSV}",
        )
    return result


def _check_logs(logs: Sequence[str | Path]) -> list[Path]:
    from pvreplay.commands.run import output_dir_for

    paths = [Path(p) for p in logs]
    if not paths:
        raise InputError("no LOG given")
    seen: dict[str, Path] = {}
    for p in paths:
        if not p.exists():
            raise InputError("no such file or folder", path=p)
        stem = output_dir_for(p, Path()).name
        if stem in seen:
            raise InputError(f"{seen[stem]} and {p} have the same name {stem!r}", hint="rename one")
        seen[stem] = p
    return paths


# --- running the units ----------------------------------------------------------------------


def _execute(units: list[Unit], workers: int, scheduler: str | None) -> Iterator[PairResult]:
    if scheduler is not None:
        yield from _on_dask(units, scheduler)
    elif workers <= 1 or len(units) == 1:
        for unit in units:
            yield from replay_unit(unit)
    else:
        yield from _in_processes(units, workers)


def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the client, which stops them and keeps the completed pairs."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _in_processes(units: list[Unit], workers: int) -> Iterator[PairResult]:
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")  # no fork of a process holding CasADi/OpenCV threads
    pool = ctx.Pool(min(workers, len(units)), initializer=_ignore_sigint)
    try:
        for results in pool.imap_unordered(replay_unit, units):
            yield from results
        pool.close()
    finally:
        pool.terminate()
        pool.join()


def _on_dask(units: list[Unit], scheduler: str) -> Iterator[PairResult]:
    """One task per unit on the cluster at ``scheduler``; results are yielded as they finish."""
    try:
        from dask.distributed import Client, as_completed
    except ImportError as exc:
        raise InputError(
            "--scheduler needs dask.distributed", hint="pip install 'pvreplay[cluster]'"
        ) from exc
    try:
        client = Client(scheduler, timeout=5)
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from exc
    try:
        futures = [client.submit(replay_unit, unit, pure=False) for unit in units]
        try:
            for fut in as_completed(futures):
                yield from fut.result()
        finally:
            client.cancel(futures)
    finally:
        client.close()


# --- rows and outputs --------------------------------------------------------------------------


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
    for s in _SIGNALS:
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


def _write_outputs(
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
    from pvreplay.commands.run import _plain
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
    (tmp / SWEEP_JSON).write_text(json.dumps(_plain(doc), indent=1, allow_nan=False) + "\n", encoding="utf-8")
    div_note = DIVERGENCE_NOTE.format(max_lag=MAX_LAG_S, threshold=" / ".join(f"{t:g}" for t in thresholds))
    shown = ["combination", "log", *keys, "status", "frames", "n_ok", "n_no_lines", "n_solver_fail"]
    shown += [f"{s}_mean" for s in _SIGNALS] + ["t_total_ms_mean"]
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
    cols += [f"{s}_{k}" for s in _SIGNALS for k in ("mean", "std", "max", "n")]
    cols += [f"t_{s}_ms_{k}" for s in _STAGES for k in ("mean", "median")]
    cols += ["unit_wall_s", "unit_pairs", "extractions", *flat_columns()]
    return cols


def format_row(row: Mapping[str, Any]) -> str:
    """The console line per completed pair."""
    if row["error"]:
        return f"{row['combination']} {row['log']}: failed: {row['error']}"
    parts = []
    for s, label in zip(_SIGNALS, ("r~", "theta~", "vx~"), strict=True):
        v = row[f"{s}_mean"]
        if isinstance(v, float) and math.isfinite(v):
            parts.append(f"{label} {v:.4g}")
    return f"{row['combination']} {row['log']}: {row['frames']} frames, ok {row['n_ok']}" + (
        ", mean |error| " + ", ".join(parts) if parts else ""
    )


def format_result(result: SweepResult) -> str:
    """The closing console lines: size, failures, where the outputs went."""
    n = len(result.combinations) * len(result.logs)
    lines = [
        f"{len(result.combinations)} combinations x {len(result.logs)} logs: "
        f"{len(result.rows)} of {n} pairs, "
        f"{len(result.failures)} failed, {result.wall_s:.1f} s ({result.units} units)"
    ]
    lines += [f"wrote {p}" for p in result.files.values()]
    return "\n".join(lines)
