"""One unit of a sweep: one log, read and decoded once, replayed under several combinations in lockstep.

Each frame is decoded once and run through the extractor once per distinct ``extract.*``
setting (``ReplayPipeline.extract``); every combination then has its own pipeline for the
stages after it (Kalman filter, features, servo law, NMPC: they hold state across frames),
fed the shared extraction through ``ReplayPipeline.step_detailed``, the code path of
``pvreplay run``. Each combination's rows are written to a ``frames.csv`` in a local
temporary folder and its statistics are computed from that file exactly as ``run_log``
computes them, so a sweep row equals a separate ``run``.

The unit touches no output folder: it returns its results (with the ``frames.csv`` bytes,
compressed, when asked), so a Dask worker needs only read access to the logs and the
client writes every output.
"""

from __future__ import annotations

import csv
import tempfile
import time
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from pvreplay.csvsafe import csv_cell as cell
from pvreplay.errors import PvreplayError
from pvreplay.records import seconds_from_start


@dataclass(frozen=True, slots=True)
class Unit:
    """The work of one task: a log and the combinations (index, config) replayed on it."""

    log: Path
    combos: tuple[tuple[int, Any], ...]
    topics: Mapping[str, str | None] = field(default_factory=dict)
    keep_frames: bool = True
    #: the client's ``--msg-path`` folders (a Dask worker does not inherit its environment)
    msg_paths: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class PairResult:
    """One combination on one log: the ``summary.json`` numbers of a ``run``, or the error."""

    combination: int
    log: Path
    error: str | None = None
    frames: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    statistics: dict[str, dict[str, float]] = field(default_factory=dict)
    runtime_ms: dict[str, dict[str, float]] = field(default_factory=dict)
    divergence: dict[str, Any] | None = None
    frames_csv: bytes | None = None
    unit_wall_s: float = 0.0
    unit_pairs: int = 1
    extractions: int = 0

    def frames_text(self) -> bytes | None:
        """The ``frames.csv`` bytes (decompressed)."""
        return None if self.frames_csv is None else zlib.decompress(self.frames_csv)


class _Pair:
    """A combination's pipeline and its ``frames.csv`` being written."""

    def __init__(self, index: int, config: Any, pipeline: Any, path: Path, columns: list[str]) -> None:
        self.index, self.config, self.pipeline, self.path, self.columns = (
            index,
            config,
            pipeline,
            path,
            columns,
        )
        self.fh = path.open("w", newline="", encoding="utf-8")
        self.writer = csv.writer(self.fh)
        self.writer.writerow(columns)
        self.n = 0
        self.t0_ns: int | None = None

    def add(self, row: Any) -> None:
        self.t0_ns = row.t_ns if self.t0_ns is None else self.t0_ns
        values = [getattr(row, c) for c in self.columns[:-1]]
        values.append(seconds_from_start(row.t_ns, self.t0_ns))
        self.writer.writerow([cell(v) for v in values])
        self.n += 1


def replay_unit(unit: Unit) -> list[PairResult]:
    """Replay ``unit``; never raises a ``PvreplayError``: each failing pair carries its error line."""
    from pvreplay.commands.run_pool import _quiet_worker_logging

    _quiet_worker_logging()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="pvreplay-sweep-") as tmp:
        try:
            results = _replay(unit, Path(tmp))
        except PvreplayError as exc:  # the log cannot be read: every pair on it fails alike
            results = [PairResult(combination=i, log=unit.log, error=exc.line()) for i, _ in unit.combos]
    wall = time.perf_counter() - t0
    pairs = len(unit.combos)
    return [_with_wall(r, wall, pairs) for r in results]


def _with_wall(r: PairResult, wall: float, pairs: int) -> PairResult:
    import dataclasses

    return dataclasses.replace(r, unit_wall_s=wall, unit_pairs=pairs)


def _replay(unit: Unit, tmp: Path) -> list[PairResult]:
    from pvreplay.commands.run_frames import timed
    from pvreplay.commands.sweep_grid import stage_keys
    from pvreplay.io.stream.frames import FrameSource
    from pvreplay.pipeline.replay import CMD_COLUMNS, COLUMNS, ReplayPipeline

    first = unit.combos[0][1]
    camera = first.camera.intrinsics()
    failed: list[PairResult] = []
    options = replace(first.read_options(unit.topics), msg_paths=unit.msg_paths)
    with FrameSource(unit.log, options, camera) as source:
        columns = [c for c in COLUMNS if source.selection.cmd is not None or c not in CMD_COLUMNS]
        columns.append("t_s")
        groups: dict[Any, list[_Pair]] = {}
        for index, cfg in unit.combos:
            try:
                pipeline = ReplayPipeline(cfg, cfg.camera.intrinsics())
            except PvreplayError as exc:  # e.g. a kalman.model file that cannot be read
                failed.append(PairResult(combination=index, log=unit.log, error=exc.line()))
                continue
            pair = _Pair(index, cfg, pipeline, tmp / f"{index}.csv", columns)
            groups.setdefault(stage_keys(cfg)[1], []).append(pair)
        try:
            for frame, decode_ns in timed(iter(source)):
                for pairs in groups.values():
                    pre = pairs[0].pipeline.extract(frame)
                    for pair in pairs:
                        pair.add(pair.pipeline.step_detailed(frame, decode_ns, pre)[0])
        finally:
            for pairs in groups.values():
                for pair in pairs:
                    pair.fh.close()
    done = [_finish(p, unit, len(groups)) for pairs in groups.values() for p in pairs]
    return sorted(failed + done, key=lambda r: r.combination)


def _finish(pair: _Pair, unit: Unit, extractions: int) -> PairResult:
    """The statistics of one pair, from its ``frames.csv`` exactly as ``run_log`` computes them."""
    import pandas as pd

    from pvreplay.commands.run import ERROR_SIGNALS, UNPROCESSED
    from pvreplay.pipeline.replay import STAGES, STATUSES
    from pvreplay.report.divergence import divergence
    from pvreplay.report.stats import error_statistics, runtime_table, status_counts

    df = pd.read_csv(pair.path, keep_default_na=False, na_values=[""])
    counts = status_counts(df["status"].astype(str), STATUSES[:-1])
    stats = error_statistics({s: df[s].to_numpy(dtype=float) for s in ERROR_SIGNALS})
    timing = runtime_table({s: df[f"t_{s}_ms"].to_numpy(dtype=float) for s in STAGES})
    div = divergence(df, pair.config.divergence.threshold)
    processed = pair.n - sum(counts.get(s, 0) for s in UNPROCESSED)
    error = None
    if processed == 0:
        error = f"{unit.log}: no frame could be processed ({pair.n} color frames)"
    data = zlib.compress(pair.path.read_bytes(), 1) if unit.keep_frames else None
    return PairResult(
        combination=pair.index,
        log=unit.log,
        error=error,
        frames=pair.n,
        counts=counts,
        statistics=stats,
        runtime_ms=timing,
        divergence=div,
        frames_csv=data,
        extractions=extractions,
    )


def split_units(
    logs: Sequence[Path],
    combos: Sequence[tuple[int, Any]],
    workers: int,
    topics: Mapping[str, str | None],
    keep_frames: bool,
) -> list[Unit]:
    """Units of work: per log and reader setting one unit, split further only to give every worker one.

    A unit reads its log once, so fewer units is less decoding; combinations that share an
    extractor setting stay in one unit where the split allows.
    """
    from pvreplay.commands._msg_path import forwarded
    from pvreplay.commands.sweep_grid import stage_keys

    paths = forwarded()
    by_reader: dict[Any, list[tuple[int, Any]]] = {}
    for index, cfg in combos:
        by_reader.setdefault(stage_keys(cfg)[0], []).append((index, cfg))
    base = len(logs) * len(by_reader)
    chunks = max(1, -(-workers // base)) if base else 1
    units = []
    for log in logs:
        for members in by_reader.values():
            members = sorted(members, key=lambda m: (repr(stage_keys(m[1])[1]), m[0]))
            n = min(chunks, len(members))
            size = -(-len(members) // n)
            for k in range(0, len(members), size):
                units.append(Unit(log, tuple(members[k : k + size]), dict(topics), keep_frames, paths))
    return units
