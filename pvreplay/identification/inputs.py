"""Reading identification inputs: line states and twists from logs (the extractor runs here) or from
the ``frames.csv`` of ``pvreplay run``, and odometry with the logged commands for the dynamics.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pvreplay.errors import InputError
from pvreplay.identification.options import (
    BAD_ISSUES,
    BAD_STATUSES,
    LINE_COLUMNS,
    TWIST_COLUMNS,
    ColumnsError,
    IdentifyOptions,
)
from pvreplay.identification.segments import Stream, twist_converter
from pvreplay.pipeline.filter_quality import measured_frames
from pvreplay.pipeline.identify import IllPosedError
from pvreplay.progress import ProgressBar


def is_csv(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() == ".csv"


def _csv_twist_frame(path: Path, options: IdentifyOptions) -> tuple[str, str]:
    """The frame of a CSV's ``tw_*`` and where that came from."""
    if options.csv_twist_frame is not None:
        return options.csv_twist_frame, "--csv-twist-frame"
    summary = path.with_name("summary.json")
    try:
        frame = json.loads(summary.read_text(encoding="utf-8"))["model"]["input_frame"]
        if frame in ("camera", "body"):
            return str(frame), f"{summary.name} (model.input_frame)"
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return "camera", "DESIGN default (no summary.json beside the CSV)"


def read_csv_streams(
    path: Path, source: int, options: IdentifyOptions, ext: Any
) -> tuple[list[Stream], dict[str, Any]]:
    """Snapshot streams of a ``frames.csv`` written by ``pvreplay run``."""
    import pandas as pd

    try:
        df = pd.read_csv(path)
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the CSV: {exc}", path=path) from None
    needed = ["t_ns", *LINE_COLUMNS["left"], *LINE_COLUMNS["right"], *TWIST_COLUMNS]
    missing = [c for c in needed if c not in df.columns]
    if missing:
        raise ColumnsError(
            f"frames.csv lacks the columns {', '.join(missing)} needed by identify",
            path=path,
            hint="give the frames.csv of `pvreplay run`, or a log",
        )
    try:
        t_ns = df["t_ns"].to_numpy(dtype=np.int64)
        tw = df[list(TWIST_COLUMNS)].to_numpy(dtype=np.float64)
        lines = {k: df[list(c)].to_numpy(dtype=np.float64) for k, c in LINE_COLUMNS.items()}
    except (TypeError, ValueError) as exc:
        raise ColumnsError(
            f"frames.csv has non-numeric values in the needed columns: {exc}", path=path
        ) from None
    frame, frame_from = _csv_twist_frame(path, options)
    tw = tw @ twist_converter(frame, options.input_frame, ext).T
    if "status" in df.columns:
        bad = df["status"].astype(str).isin(BAD_STATUSES).to_numpy()
        tw[bad] = np.nan
    flags = df["flags"].tolist() if "flags" in df.columns else [""] * len(df)
    both = measured_frames(flags, lines["left"][:, 2], lines["right"][:, 2])
    for s in lines.values():
        s[~both] = np.nan  # a one-sided or out-of-range fit never reached the filter
    streams = [Stream(source, k, t_ns, s, tw) for k, s in lines.items()]
    info = {
        "kind": "csv",
        "frames": len(df),
        "frames_with_both_lines": int(both.sum()),
        "csv_twist_frame": frame,
        "csv_twist_frame_from": frame_from,
    }
    return streams, info


def read_log_streams(
    path: Path, source: int, options: IdentifyOptions, config: Any, time_range: Any = None
) -> tuple[list[Stream], dict[str, Any]]:
    """Run the extractor over a log's frames (those in ``time_range``): line states and twists per frame."""
    from pvreplay.io.stream.frames import FrameSource
    from pvreplay.io.stream.timerange import read_options
    from pvreplay.pipeline.extract import make_extractor

    overrides = {"color": options.color_topic, "depth": options.depth_topic, "odom": options.odom_topic}
    extractor = make_extractor(config.extract.impl, config.extract.params())
    conv = twist_converter("body", options.input_frame, config.camera.extrinsics())
    t_list: list[int] = []
    rows: list[np.ndarray] = []
    nan4 = np.full(4, np.nan)
    read = read_options(config, overrides, time_range)
    with FrameSource(path, read, config.camera.intrinsics()) as source_:
        selection = source_.selection.as_dict()
        range_summary = source_.range_summary()
        color = source_.reader.topic(source_.selection.color or "")
        bar = ProgressBar(options.progress, None if color is None else color.count, path.name)
        for frame in source_:
            bar.advance()
            t_list.append(frame.t_ns)
            row = np.full(14, np.nan)
            bad = any(tag.startswith(BAD_ISSUES) for tag in frame.issues)
            if frame.color is not None and not bad:
                depth = None if frame.depth is None else frame.depth.depth_mm
                ex = extractor(frame.color.image, depth)
                row[0:4] = nan4 if ex.left is None else ex.left.state()
                row[4:8] = nan4 if ex.right is None else ex.right.state()
                odom = frame.odom
                if odom is not None and odom.finite:
                    row[8:14] = conv @ np.array([odom.u, odom.v, odom.w, odom.p, odom.q, odom.r])
            rows.append(row)
        bar.stop()
        truncated = bool(source_.reader.truncated)
    if not rows:
        raise IllPosedError("the log has no color frames", path=path)
    data = np.vstack(rows)
    t_ns = np.asarray(t_list, dtype=np.int64)
    from pvreplay.io.stream.truth import read_truth_lines

    truth = read_truth_lines(path, validate_crcs=config.sync.validate_crcs)
    aligned = None if truth is None else truth.aligned(t_ns)
    streams = [
        Stream(source, side, t_ns, data[:, cols], data[:, 8:14], None if aligned is None else aligned[side])
        for side, cols in (("left", slice(0, 4)), ("right", slice(4, 8)))
    ]
    info = {
        "kind": "log",
        "frames": len(rows),
        "topics": selection,
        "truncated": truncated,
        "frames_with_left": int(np.isfinite(data[:, 0]).sum()),
        "frames_with_right": int(np.isfinite(data[:, 4]).sum()),
        "frames_with_odometry": int(np.isfinite(data[:, 8]).sum()),
        "truth": truth is not None,
        "time_range": range_summary,
    }
    return streams, info


def read_dynamics_log(
    path: Path, source: int, options: IdentifyOptions, config: Any, time_range: Any = None
) -> dict[str, Any]:
    """Odometry velocities and the logged velocity references of a log (logged in ``time_range``).

    Read through the platform profiles (``io.stream.velocities``), as ``run`` reads them.

    Raises:
        TopicError: the log has no odometry or no command topic.
    """
    from pvreplay.io.stream.timerange import time_range_of
    from pvreplay.io.stream.velocities import read_velocities

    rng = time_range_of(time_range)
    got = read_velocities(
        path,
        {"cmd": options.cmd_topic, "odom": options.odom_topic},
        odom_twist_frame=config.sync.odom_twist_frame,
        odom_max_gap_ns=round(config.sync.odom_max_gap_ms * 1e6),
        validate_crcs=config.sync.validate_crcs,
        check_db=config.sync.check_db,
        bounds=None if rng is None else (lambda reader: rng.resolve(reader.time_range()[0])),
        odom_mapping=config.topics.odom_mapping(),
    )
    return {
        "source": source,
        "odom_t": got.odom_t,
        "odom": got.odom,
        "cmd_t": got.cmd_t,
        "cmd": got.cmd,
        "topics": {"odom": got.selection.odom, "cmd": got.selection.cmd},
    }


def logs_without_camera(paths: Sequence[Path], options: IdentifyOptions) -> dict[int, str]:
    """Inputs that are logs without any image topic, for ``--dynamics``: a note per input index.

    The dynamics need only odometry and commands (an autopilot log has no camera), so such a
    log is used for them alone and the line model (DMDc) skips it; a named ``--color-topic``
    is never skipped (its errors are the user's to see).
    """
    if not (options.fit_dynamics and options.fit_lines) or options.color_topic is not None:
        return {}
    from pvreplay.io.formats.open import open_log
    from pvreplay.io.stream.select import IMAGE_TYPES, base_type

    notes = {}
    for i, p in enumerate(paths):
        if is_csv(p):
            continue
        with open_log(p, check_db=False) as reader:  # topics only: the reads that follow check
            if not any(base_type(t.msgtype) in IMAGE_TYPES for t in reader.topics()):
                notes[i] = "no image topic: used for the dynamics only; the line model (DMDc) skips it"
    return notes
