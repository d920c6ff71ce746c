"""The last step of one replayed log: statistics, plots and ``summary.json`` from its frame table.

The replay loop (``run_frames``) keeps the columns the statistics and the plots read as compact
arrays (``report.frame_table``), so ``frames.csv`` is not parsed again here.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pvreplay.version import __version__

if TYPE_CHECKING:
    from pvreplay.commands.run import RunResult

log = logging.getLogger(__name__)


def summarise(
    source: Any,
    pipeline: Any,
    log_path: Path,
    tmp: Path,
    out_dir: Path,
    config: Any,
    mcap_out: str | Path | None,
    table: Any,
    plotter: Any,
    digest: Any,
    n: int,
    camera_used: Any,
    replay_s: float,
) -> RunResult:
    """After the last frame: statistics, the plots (drawn meanwhile in a helper), ``summary.json``."""
    from pvreplay.commands.run import RunResult
    from pvreplay.commands.run_frames import ERROR_SIGNALS
    from pvreplay.pipeline.replay import STAGES, STATUSES
    from pvreplay.report.stats import error_statistics, runtime_table, status_counts

    with plotter:  # stopped if anything below fails
        df = table.arrays()
        plotter.submit(df, tmp / "plots", log_path.name, config.divergence.threshold)  # drawn meanwhile
        counts = status_counts(df["status"].tolist(), STATUSES[:-1])
        stats = error_statistics({s: df[s] for s in ERROR_SIGNALS})
        timing = runtime_table({s: df[f"t_{s}_ms"] for s in STAGES})
        size, sha = digest.result()
        sync_stats = source.stats
        if sync_stats is not None:
            for sentence in sync_stats.explain():  # e.g. depth recorded on another clock
                log.warning("%s: %s", log_path, sentence)
        summary = _summary(
            source,
            pipeline,
            log_path,
            out_dir,
            config,
            mcap_out,
            df,
            (size, sha),
            camera_used,
            n,
            counts,
            stats,
            timing,
            replay_s,
        )
        plots = plotter.result()
        summary["outputs"]["plots"] = [str(out_dir / "plots" / p.name) for p in plots]
    (tmp / "summary.json").write_text(json.dumps(plain(summary), indent=1, allow_nan=False) + "\n")
    return RunResult(
        log=log_path,
        out_dir=tmp,
        frames=n,
        counts=counts,
        statistics=stats,
        runtime_ms=timing,
        plots=plots,
        mcap_out=None if mcap_out is None else Path(mcap_out),
    )


def _summary(
    source: Any,
    pipeline: Any,
    log_path: Path,
    out_dir: Path,
    config: Any,
    mcap_out: str | Path | None,
    df: Any,
    digest: tuple[int, str],
    camera_used: Any,
    n: int,
    counts: Any,
    stats: Any,
    timing: Any,
    replay_s: float,
) -> dict[str, Any]:
    """The ``summary.json`` of one replayed log (its plots are filled in once drawn)."""
    from pvreplay.commands._filter import filter_summary
    from pvreplay.pipeline.replay import model_source
    from pvreplay.report.divergence import divergence as command_divergence

    size, sha = digest
    reader, sel, sync_stats = source.reader, source.selection, source.stats
    return {
        "pvreplay_version": __version__,
        "input": {
            "path": str(log_path.resolve()),
            "size_bytes": size,
            "sha256": sha,
            "format": reader.format,
            "truncated": bool(reader.truncated),
            "damaged_chunks": int(reader.damaged_chunks),
            "warnings": list(reader.warnings),
        },
        "topics": {
            role: {"topic": getattr(sel, role), "reason": sel.reasons.get(role, "")}
            for role in ("color", "depth", "odom", "camera_info", "cmd")
        },
        "camera": None if camera_used is None else _camera_dict(camera_used),
        "model": {
            "source": model_source(config.kalman.model),
            "input_frame": pipeline.model.input_frame,
            "dt": pipeline.model.dt,
            "noise": pipeline.noise_source,
            "prediction": pipeline.prediction,
        },
        "filter": _with_prediction(
            filter_summary(
                log_path,
                df,
                None if camera_used is None else camera_used.cy,
                validate_crcs=config.sync.validate_crcs,
                decoder=source.decoder,
                truth=None if source.truth is None else source.truth.result(),
            ),
            pipeline.prediction,
        ),
        "nmpc": {
            "solver": config.nmpc.solver,
            "compiled": bool(getattr(pipeline.nmpc, "is_compiled", False)),
        },
        "config": config.to_dict(),
        "frames": n,
        "counts": counts,
        "statistics": stats,
        "statistics_note": "mean and std of |x| over frames where x was computed (paper Sec. III-C)",
        "runtime_ms": timing,
        "runtime_note": "per frame; total = extract..nmpc without decode (decode = read, decode, sync)",
        "divergence": command_divergence(df, config.divergence.threshold),
        "sync": None if sync_stats is None else plain(sync_stats),
        "time_range": source.range_summary(),
        "outputs": {
            "frames_csv": str(out_dir / "frames.csv"),
            "plots": [],  # below, once drawn
            "mcap_out": None if mcap_out is None else str(Path(mcap_out)),
        },
        "replay_s": replay_s,
    }


def _camera_dict(c: Any) -> dict[str, Any]:
    return {
        "width": c.width,
        "height": c.height,
        "fx": c.fx,
        "fy": c.fy,
        "cx": c.cx,
        "cy": c.cy,
        "source": c.source,
    }


def plain(value: Any) -> Any:
    """JSON-safe copy: dataclasses to dicts, tuples to lists, NaN/inf to null or strings."""
    import dataclasses

    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return plain(dataclasses.asdict(value))
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, float):
        if math.isnan(value):
            return None
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return value
    if hasattr(value, "item") and callable(value.item):  # numpy scalars
        return plain(value.item())
    return value


def _with_prediction(block: dict[str, Any] | None, prediction: str) -> dict[str, Any] | None:
    """The ``filter`` block (None without truth) naming the Kalman prediction that ran first."""
    return None if block is None else {"prediction": prediction, **block}
