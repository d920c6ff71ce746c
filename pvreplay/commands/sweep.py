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

import logging
import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pvreplay.commands._pool import each_result
from pvreplay.commands.run_frames import ERROR_SIGNALS
from pvreplay.commands.sweep_grid import Combination, combinations, swept_keys
from pvreplay.commands.sweep_outputs import (
    RUNS_DIR,
    SWEEP_CSV,
    pair_row,
    write_outputs,
)
from pvreplay.commands.sweep_worker import PairResult, Unit, replay_unit, split_units
from pvreplay.errors import InputError, WorkFailedError

log = logging.getLogger(__name__)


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
    rows: list[dict[str, Any]] = []
    interrupted = False
    with OutputClaim(out_dir, force=force, command="sweep") as claim, claim.building() as tmp:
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
        files = write_outputs(
            tmp, out_dir, combos, keys, paths, rows, interrupted, wall, len(units), workers, scheduler
        )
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
    for results in each_result(replay_unit, units, workers, scheduler):
        yield from results


def format_row(row: Mapping[str, Any]) -> str:
    """The console line per completed pair."""
    if row["error"]:
        return f"{row['combination']} {row['log']}: failed: {row['error']}"
    parts = []
    for s, label in zip(ERROR_SIGNALS, ("r~", "theta~", "vx~"), strict=True):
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
