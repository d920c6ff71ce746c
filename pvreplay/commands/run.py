"""``pvreplay run`` as a library function: log -> frames -> pipeline -> frames.csv, summary.json, plots.

``run_log`` replays one log; ``run_logs`` several, in parallel worker processes when asked.
Each log gets its own folder ``OUT/<log stem>``, written under a temporary name and renamed
when complete, so an interrupted run never leaves a half-written folder that looks
finished; the folder is claimed by this process while it is written, and an existing one
is replaced only with ``force``, which removes only the files pvreplay listed in its
manifest (``commands._outputs``). SIGINT/SIGTERM stop the worker pool at once
(``commands._signals``). ``frames.csv`` is
streamed row by row (memory stays flat on long flights); the columns that the statistics
and the plots read are kept beside it as compact arrays (``report.frame_table``), so the
file is not parsed again.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pvreplay.commands._output_paths import check_mcap_out
from pvreplay.commands._outputs import OutputClaim, claim_all, claimed_token, run_name
from pvreplay.commands.run_frames import ERROR_SIGNALS, UNPROCESSED, frame_columns, replay_log, replay_rows
from pvreplay.commands.run_pool import _run_claimed, mcap_out_for
from pvreplay.errors import InputError, WorkFailedError
from pvreplay.io.stream.timerange import read_options, time_range_of

log = logging.getLogger(__name__)

#: What the CLI, the API, ``sweep`` and the tests call (the replay loop is ``run_frames``,
#: several logs ``run_pool``).
__all__ = [
    "ERROR_SIGNALS",
    "SAMPLE_RELATIVE",
    "UNPROCESSED",
    "RunResult",
    "default_sample",
    "format_result",
    "frame_columns",
    "mcap_out_for",
    "output_dir_for",
    "read_options",
    "replay_rows",
    "run_log",
    "run_logs",
    "time_range_of",
]

#: The bundled inspection sample ``pvreplay run`` uses without a LOG, relative to the package
#: (package data: ``pvreplay/data/samples/inspection.mcap`` links to the repository's
#: ``data/samples/inspection.mcap``, and the wheel carries the file itself).
SAMPLE_RELATIVE = Path("data") / "samples" / "inspection.mcap"


@dataclass(frozen=True, slots=True)
class RunResult:
    """What one replayed log produced (the summary is also in ``summary.json``)."""

    log: Path
    out_dir: Path
    frames: int
    counts: dict[str, int]
    statistics: dict[str, dict[str, float]]
    runtime_ms: dict[str, dict[str, float]]
    plots: list[Path] = field(default_factory=list)
    mcap_out: Path | None = None
    wall_s: float = 0.0

    @property
    def frames_csv(self) -> Path:
        return self.out_dir / "frames.csv"

    @property
    def summary_json(self) -> Path:
        return self.out_dir / "summary.json"


def default_sample() -> Path:
    """The bundled sample: package data in an install, the repository's file in a checkout."""
    here = Path(__file__).resolve().parents[1]  # the pvreplay package
    for root in (here, here.parent):
        candidate = root / SAMPLE_RELATIVE
        if candidate.is_file():
            return candidate
    raise InputError(
        f"no LOG given and the bundled sample is missing (looked for {here / SAMPLE_RELATIVE})",
        hint="pass a LOG, or create the sample with `make samples` or `pvreplay simulate`",
    )


def output_dir_for(log_path: Path, out_root: Path) -> Path:
    """``OUT/<stem>``: a ``.mcap``/``.bag``/``.db3`` suffix is dropped, a bag directory keeps its name."""
    return out_root / run_name(log_path)


def run_log(
    log_path: str | Path,
    out_dir: str | Path,
    config: Any,
    *,
    topics: Mapping[str, str | None] | None = None,
    mcap_out: str | Path | None = None,
    force: bool = False,
    progress: bool = False,
    mcap_options: Mapping[str, Any] | None = None,
    claimed: bool | str = False,
    time_range: Any = None,
    msg_paths: Sequence[str] = (),
) -> RunResult:
    """Replay one log through the whole pipeline and write its outputs into ``out_dir``.

    Args:
        log_path: any log ``pvreplay info`` reads.
        out_dir: the folder for ``frames.csv``, ``summary.json`` and ``plots/``.
        config: the run's ``pvreplay.settings.pipeline.Config``.
        topics: topic overrides per role (``color``, ``depth``, ``odom``, ``camera_info``, ``cmd``).
        mcap_out: also write the annotated MCAP there.
        force: replace an existing ``out_dir`` / ``mcap_out``.
        progress: show a progress bar (the CLI passes True on a terminal).
        mcap_options: keyword arguments of ``io.annotate.AnnotatedWriter`` (``full``,
            ``ros2_distro``) for ``mcap_out``.
        claimed: the caller holds the ``OutputClaim`` on ``out_dir`` (``run_logs`` does;
            a string is that claim's token, so its ``discard_temps`` finds this run's
            temporary folder); otherwise ``run_log`` takes it (see ``commands._outputs``).
        time_range: replay only part of the log: a ``io.timerange.TimeRange`` or a
            ``(start, end)`` pair of bounds (``--start``/``--end``); recorded in ``summary.json``.
        msg_paths: folders of ``<package>/msg/*.msg`` searched before this process's
            ``PVREPLAY_MSG_PATH`` (a Dask task brings the client's: ``_msg_path.forwarded``).

    Raises:
        InputError: unreadable log, missing topic, existing outputs without ``force``,
            another process writing ``out_dir``.
        WorkFailedError: the log was read but no frame could be processed (outputs are kept).
    """
    import dataclasses

    from pvreplay.io.stream.frames import FrameSource

    t_start = time.perf_counter()
    log_path, out_dir = Path(log_path), Path(out_dir)
    check_mcap_out(None if mcap_out is None else Path(mcap_out), [log_path], [out_dir])
    if mcap_out is not None and Path(mcap_out).exists() and not force:
        raise InputError("annotated MCAP exists", path=mcap_out, hint="use --force to replace it")
    camera = config.camera.intrinsics()
    options = dataclasses.replace(read_options(config, topics, time_range), msg_paths=tuple(msg_paths))
    log.info(
        "%s: preset %s, extractor %s, NMPC %s, model %s, into %s",
        log_path, config.preset, config.extract.impl, config.nmpc.solver, config.kalman.model, out_dir,
    )  # fmt: skip
    with (
        OutputClaim(out_dir, force=force, lock=not claimed, token=claimed_token(claimed)) as claim,
        FrameSource(log_path, options, camera) as source,
    ):
        from pvreplay.io.stream.timing import frame_interval_s
        from pvreplay.pipeline.replay import ReplayPipeline

        pipeline = ReplayPipeline(
            config,
            camera,
            frame_dt=frame_interval_s(source.reader, source.selection.color),
            log_name=str(log_path),
        )
        with claim.building() as tmp:
            annot = (mcap_out, dict(mcap_options or {}))
            result = replay_log(source, pipeline, log_path, tmp, out_dir, config, annot, force, progress)
    result = _finish(result, out_dir, time.perf_counter() - t_start)
    log.info("%s: %d frames in %.2f s", log_path, result.frames, time.perf_counter() - t_start)
    processed = result.frames - sum(result.counts.get(s, 0) for s in UNPROCESSED)
    if processed == 0:
        raise WorkFailedError(
            f"no frame could be processed ({result.frames} color frames: "
            + ", ".join(f"{k} {v}" for k, v in result.counts.items() if v)
            + ")",
            path=log_path,
            hint=f"see {result.frames_csv}",
        )
    return result


def _finish(result: RunResult, out_dir: Path, wall_s: float) -> RunResult:
    """Point the result at the committed folder (it was built in the temporary one)."""
    plots = [out_dir / p.relative_to(p.parents[1]) for p in result.plots]
    return RunResult(
        log=result.log,
        out_dir=out_dir,
        frames=result.frames,
        counts=result.counts,
        statistics=result.statistics,
        runtime_ms=result.runtime_ms,
        plots=plots,
        mcap_out=result.mcap_out,
        wall_s=wall_s,
    )


# --- several logs --------------------------------------------------------------------------


def run_logs(
    logs: Sequence[str | Path],
    out_root: str | Path,
    config: Any,
    *,
    topics: Mapping[str, str | None] | None = None,
    mcap_out: str | Path | None = None,
    force: bool = False,
    workers: int = 1,
    progress: bool = False,
    on_done: Callable[[RunResult], None] | None = None,
    scheduler: str | None = None,
    mcap_options: Mapping[str, Any] | None = None,
    time_range: Any = None,
) -> list[RunResult]:
    """Replay several logs into ``out_root/<stem>`` each; ``workers > 1`` runs them in processes.

    ``scheduler`` (a Dask ``tcp://host:port`` address) sends the logs to a Dask cluster
    instead; its workers must see the same paths (a shared file system). ``mcap_options``
    go to each log's ``AnnotatedWriter`` and ``time_range`` cuts every log (see ``run_log``).

    Every log is attempted; a log that fails is reported as a warning and, once all are
    done, the first failure is raised (so the exit code reflects it) unless none failed.

    Raises:
        InputError: two logs would write the same folder, an output exists without ``force``
            (or was not written by pvreplay), another process is writing one.
    """
    paths = [Path(p) for p in logs]
    out_root = Path(out_root)
    time_range = time_range_of(time_range)
    targets = [output_dir_for(p, out_root) for p in paths]
    seen: dict[Path, Path] = {}
    for p, t in zip(paths, targets, strict=True):
        if t in seen:
            raise InputError(f"{seen[t]} and {p} would both write {t}", hint="rename one, or run them apart")
        seen[t] = p
    if scheduler is not None:
        from pvreplay.commands._scheduler import checked_scheduler  # asyncio: only for a cluster

        scheduler = checked_scheduler(scheduler)
    annotated = None if mcap_out is None else Path(mcap_out)
    for p in paths:
        check_mcap_out(mcap_out_for(annotated, p, len(paths) > 1), paths, targets)
    with claim_all(targets, force) as claims:
        return _run_claimed(
            paths,
            out_root,
            targets,
            claims,
            config,
            topics,
            mcap_out,
            force,
            workers,
            progress,
            on_done,
            scheduler,
            mcap_options,
            time_range,
        )


# --- console text -----------------------------------------------------------------------------


def format_result(r: RunResult) -> str:
    """The short summary ``pvreplay run`` prints per log: outputs, statuses, errors, run time."""
    lines = [f"{r.log} -> {r.out_dir}  ({r.frames} frames, {r.wall_s:.1f} s)"]
    lines.append("  status: " + ", ".join(f"{k} {v}" for k, v in r.counts.items() if v))
    parts = []
    for name, label in (("err_r", "r~"), ("err_theta", "theta~"), ("err_vx", "vx~")):
        s = r.statistics.get(name, {})
        if s.get("n"):
            parts.append(f"{label} {s['mean']:.4g} +- {s['std']:.3g}")
    if parts:
        lines.append("  mean |error|: " + ", ".join(parts))
    lines.append("  run time ms   mean  median     p95")
    for stage, t in r.runtime_ms.items():
        if t.get("n"):
            lines.append(f"  {stage:<9} {t['mean']:7.3f} {t['median']:7.3f} {t['p95']:7.3f}")
    if r.mcap_out is not None:
        lines.append(f"  annotated MCAP: {r.mcap_out}")
    return "\n".join(lines)
