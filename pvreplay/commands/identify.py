"""``pvreplay identify`` as a library function: inputs -> snapshots -> fit -> validation -> files.

What is identified and how (segments, split, fits, noise, scores): ``pvreplay.identification``.
"""

from __future__ import annotations

import datetime as dt_mod
import json
import logging
import math
import shutil
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pvreplay.commands._files import check_outputs, input_digest, refuse_links
from pvreplay.errors import InputError
from pvreplay.identification.dynamics import fit_dynamics
from pvreplay.identification.inputs import (
    is_csv,
    logs_without_camera,
    read_csv_streams,
    read_dynamics_log,
    read_log_streams,
)
from pvreplay.identification.lines import add_interaction_noise, fit_line_model
from pvreplay.identification.options import STATE_NAMES, IdentifyOptions
from pvreplay.identification.segments import Stream, median_interval_ns, segment_stream, split_segments
from pvreplay.pipeline.identify import IllPosedError
from pvreplay.special_files import is_special_file
from pvreplay.version import __version__

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class IdentifyResult:
    """What ``identify`` wrote, and the report it wrote."""

    out_dir: Path
    models: dict[str, Path]
    report_path: Path
    report: dict[str, Any]
    plots: list[Path] = field(default_factory=list)
    model_copy: Path | None = None


# -- files ---------------------------------------------------------------------------------


def _digest(path: Path) -> dict[str, Any]:
    size, sha = input_digest(path)
    return {"path": str(path.resolve()), "size_bytes": size, "sha256": sha}


def _json(data: Any) -> str:
    def default(o: Any) -> Any:
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, Path):
            return str(o)
        raise TypeError(f"not JSON serializable: {type(o).__name__}")

    return json.dumps(data, indent=2, default=default, allow_nan=False) + "\n"


def _finite_json(value: Any) -> Any:
    """Replace NaN/inf by None so the files are strict JSON."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_json(v) for v in value]
    return value


def identify(
    inputs: Sequence[str | Path],
    out_dir: str | Path,
    options: IdentifyOptions | None = None,
    config: Any = None,
    *,
    force: bool = False,
    model_out: str | Path | None = None,
    time_range: Any = None,
) -> IdentifyResult:
    """Identify the line model (and optionally the UAV dynamics) from logs or ``frames.csv`` files.

    The library function behind ``pvreplay identify``.

    Args:
        inputs: logs and/or ``frames.csv`` files.
        out_dir: folder for ``model.json`` (``model_left.json``/``model_right.json`` with
            ``per_line``, ``dynamics.json`` with ``dynamics_only``), ``identify_report.json``
            and ``plots/``.
        options: the settings; defaults when None.
        config: the ``pvreplay.settings.pipeline.Config`` for the extractor, camera and sync
            (preset ``real`` when None).
        force: overwrite existing outputs.
        model_out: also copy the pooled ``model.json`` here (``--model-out``, e.g. the
            model shipped with pvreplay).
        time_range: use only the frames of each log inside this range (``--start``/``--end``:
            a ``io.timerange.TimeRange`` or a ``(start, end)`` pair), the dynamics data too; CSVs
            are used whole.

    Raises:
        InputError: bad input (too few samples, unexcited inputs, missing topics or columns).
    """
    from pvreplay.pipeline.kalman import model_from_dict, save_model
    from pvreplay.settings.pipeline import load_config

    options = options or IdentifyOptions()
    config = config if config is not None else load_config()
    if model_out is not None:
        model_out = Path(model_out)
        if options.per_line or options.dynamics_only:
            raise InputError("--model-out needs one pooled line model (not --per-line or --dynamics-only)")
        if model_out.exists() and not force:
            raise InputError("the --model-out file exists", path=model_out, hint="use --force")
    paths = [Path(p) for p in inputs]
    if not paths:
        raise InputError("identify needs at least one log or frames.csv")
    for p in paths:
        if not p.exists():
            raise InputError("no such file or directory", path=p)
        if is_special_file(p):  # its digest would wait on a FIFO for ever
            raise InputError("is not a regular file (a FIFO, socket or device)", path=p)
    out = Path(out_dir)
    camera_less = logs_without_camera(paths, options)
    fit_lines = options.fit_lines and len(camera_less) < len(paths)
    dynamics_file = options.fit_dynamics and not fit_lines  # no line model to carry the dynamics
    if model_out is not None and not fit_lines:
        raise InputError("--model-out needs a line model, but no input has a camera topic")
    model_names = (
        []
        if not fit_lines
        else (["model_left.json", "model_right.json"] if options.per_line else ["model.json"])
    )
    file_names = [*model_names, "identify_report.json"] + (["dynamics.json"] if dynamics_file else [])
    check_outputs(out, file_names, force, "identify")
    refuse_links(out, ["plots"])  # its files are written by name: a linked folder would get them

    report: dict[str, Any] = {
        "pvreplay_version": __version__,
        "created": dt_mod.datetime.now(dt_mod.UTC).isoformat(timespec="seconds"),
        "options": asdict(options),
        "config_preset": getattr(config, "preset", None),
        "inputs": [],
        "notes": {
            "nrmse": "RMSE over the standard deviation of each state over all validation frames",
            "nrmse_total": "root mean square of the per-state NRMSE; decides beats_persistence",
            "split": f"time-ordered per input: first {options.train_fraction:.0%} of the pairs train",
            "persistence": "s_k+h = s_k",
            "resampling": "none (model dt = median frame interval)"
            if options.dt is None
            else f"linear interpolation of each segment onto a {options.dt} s grid",
        },
    }
    streams: list[Stream] = []
    dyn_data: list[dict[str, Any]] = []
    ext = config.camera.extrinsics()
    for i, p in enumerate(paths):
        entry = _digest(p)
        if i in camera_less:
            entry["lines"] = camera_less[i]
            log.warning("%s: %s", p, camera_less[i])
        elif fit_lines:
            if is_csv(p):
                s, info = read_csv_streams(p, i, options, ext)
            else:
                s, info = read_log_streams(p, i, options, config, time_range)
            streams += s
            entry.update(info)
        if options.fit_dynamics:
            if is_csv(p):
                raise InputError("--dynamics needs logs with odometry and commands, not a CSV", path=p)
            d = read_dynamics_log(p, i, options, config, time_range)
            entry["dynamics"] = {"odometry_samples": int(d["odom_t"].size), "commands": int(d["cmd_t"].size)}
            entry["dynamics_topics"] = d["topics"]
            dyn_data.append(d)
        report["inputs"].append(entry)

    provenance = {
        "tool": "pvreplay identify",
        "pvreplay_version": __version__,
        "created": report["created"],
        "inputs": [{k: e[k] for k in ("path", "size_bytes", "sha256")} for e in report["inputs"]],
    }
    dyn_block = None
    plots_data: dict[str, Any] = {}
    if options.fit_dynamics:
        dyn_block, report["dynamics"], plots_data["dynamics"] = fit_dynamics(dyn_data, options)

    models: dict[str, Path] = {}
    model_dicts: dict[str, dict[str, Any]] = {}
    if fit_lines:
        dt_ref = {
            src: median_interval_ns(next(s.t_ns for s in streams if s.source == src))
            for src in {s.source for s in streams}
        }
        segs = [
            seg
            for s in streams
            for seg in segment_stream(s, options.gap_factor, options.dt, dt_ref[s.source])
        ]
        if not segs:
            raise IllPosedError(
                "too few valid samples: no two consecutive frames have a fitted line and a finite twist"
            )
        train, val, cuts = split_segments(segs, options.train_fraction)
        for src, cut in cuts.items():
            report["inputs"][src]["validation_starts_ns"] = cut
        groups = {"left": ["left"], "right": ["right"]} if options.per_line else {"pooled": ["left", "right"]}
        report["lines"] = {}
        for name, lines in groups.items():
            tr = [s for s in train if s.line in lines]
            va = [s for s in val if s.line in lines]
            model, section, plot = fit_line_model(name, tr, va, options)
            add_interaction_noise(model, section, tr, va, options, config, segs)
            model["dynamics"] = dyn_block
            model["provenance"] = {**provenance, "lines": "+".join(lines), "options": asdict(options)}
            report["lines"][name] = section
            plots_data[name] = plot
            model_dicts[name] = model
    out.mkdir(parents=True, exist_ok=True)  # only now: a failed identify leaves no empty folder
    for (name, model), fname in zip(model_dicts.items(), model_names if model_dicts else [], strict=True):
        models[name] = save_model(model_from_dict(_finite_json(model)), out / fname)
    if dynamics_file and dyn_block is not None:
        path = out / "dynamics.json"
        path.write_text(_json(_finite_json({**dyn_block, "provenance": provenance})), encoding="utf-8")
        models["dynamics"] = path

    plots: list[Path] = []
    if options.plots:
        from pvreplay.report.identify_plots import write_identify_plots

        plots = write_identify_plots(plots_data, out / "plots", STATE_NAMES)
    report["plots"] = [str(p.relative_to(out)) for p in plots]
    report["outputs"] = {k: str(v.relative_to(out)) for k, v in models.items()}
    report_path = out / "identify_report.json"
    report_path.write_text(_json(_finite_json(report)), encoding="utf-8")
    for name, section in report.get("lines", {}).items():
        v = section["validation"]
        lost = [k for k in ("one_step", f"h{options.horizon}") if not v[k]["beats_persistence"]]
        if lost:
            log.warning(
                "the %s line model does not beat persistence on the validation data (%s)",
                name,
                ", ".join(k.replace("_", "-") for k in lost),
            )
    if model_out is not None:
        model_out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(models["pooled"], model_out)
    return IdentifyResult(out, models, report_path, report, plots, model_copy=model_out)
