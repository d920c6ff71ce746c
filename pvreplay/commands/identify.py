"""``pvreplay identify`` as a library function: inputs -> snapshots -> fit -> validation -> files.

What is identified (issue 5, DESIGN step 2 and 8):

- **Line model** ``s_k+1 = A s_k + B nu_k`` by DMD with control (``pipeline.identify.DMDc``).
  The snapshots are the raw fitted line states ``s = (vx, vy, x0, y0)`` per frame, both lines
  pooled as two snapshot streams (``per_line`` fits one model each); ``nu_k`` is the 6-D
  odometry twist in the chosen input frame. Inputs are logs (the extractor runs here) or the
  ``frames.csv`` of ``pvreplay run`` (columns ``l_* r_*``, ``tw_*``, ``status``, ``t_ns``,
  ``flags``). Only frames whose two lines were both valid enter, as the filter sees them:
  in a ``frames.csv`` a frame flagged ``no_lines`` (a one-sided fit, or a fit outside the
  angle range) splits the data like a missing line.
- **Kalman noise** ``Q``, ``R`` (``pipeline.kalman_noise``): ``R`` from a local polynomial
  smoother's residuals of the measured states, ``Q`` from the one-step prediction residual
  minus the measurement noise it contains; written into ``model.json``. The validation split
  is filtered with them: the innovations' lag-1 autocorrelation says whether the filter is
  consistent (white innovations), and on a log with truth topics (``pvreplay simulate``) the
  filtered lines are scored against the true edges (``report.filter_quality``).
- **UAV dynamics** X1..X19 (``dynamics``) by least squares on odometry and the logged
  velocity references (``pipeline.identify_dynamics``).

Snapshots pair only across consecutive valid frames: an invalid frame, or an interval longer
than ``gap_factor`` times the median frame interval (dropped frames), splits the data into
segments. No resampling happens unless ``dt`` is given: then each segment is linearly
interpolated (states and inputs) onto a uniform grid of step ``dt`` starting at its first frame,
so a model can be fitted at another rate than the camera's; without it the model's ``dt`` is
the median frame interval and the largest deviation from it is reported (``dt_jitter``).

Validation is time-ordered: per input file, the first ``train_fraction`` of its snapshot
pairs (in time) train and the rest validate; the line model is scored on one-step and
``horizon``-step predictions next to persistence (``s_k+h = s_k``), which it must beat.
"""

from __future__ import annotations

import datetime as dt_mod
import json
import logging
import math
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pvreplay import __version__
from pvreplay.commands._files import check_outputs, input_digest
from pvreplay.commands._filter import measured_frames
from pvreplay.errors import InputError
from pvreplay.pipeline.identify import IllPosedError
from pvreplay.progress import ProgressBar

log = logging.getLogger(__name__)

STATE_NAMES: tuple[str, ...] = ("vx", "vy", "x0", "y0")
TWIST_NAMES: tuple[str, ...] = ("vx", "vy", "vz", "wx", "wy", "wz")
LINE_COLUMNS: dict[str, tuple[str, ...]] = {
    "left": tuple(f"l_{n}" for n in STATE_NAMES),
    "right": tuple(f"r_{n}" for n in STATE_NAMES),
}
TWIST_COLUMNS: tuple[str, ...] = tuple(f"tw_{n}" for n in TWIST_NAMES)
#: Frame statuses whose twist or timing cannot be trusted (the frame splits the data).
BAD_STATUSES: frozenset[str] = frozenset({"decode_error", "time_backwards", "nan_odom", "no_odom"})
#: Frame issue tags (``Frame.issues``) with the same meaning, for logs.
BAD_ISSUES: tuple[str, ...] = ("decode_error", "time_backwards", "nan_odom")


class ColumnsError(InputError):
    """A ``frames.csv`` lacks the columns identification needs."""


@dataclass(frozen=True, slots=True)
class IdentifyOptions:
    """Every setting of ``pvreplay identify`` (the CLI flags), checked in ``__post_init__``.

    Attributes:
        input_frame: frame of the twist inputs of the fitted model (``camera`` or ``body``).
        inputs: twist components to identify B for (None: all six); the others get zero
            columns in B and are reported as not identified.
        per_line: one model per edge line instead of one for both.
        rank, ridge: DMDc truncation rank and Tikhonov regularisation.
        dt: resample each segment to this uniform step (s); None: keep the frames.
        gap_factor: an interval longer than this many median intervals splits the data.
        train_fraction: time-ordered share of each input's pairs used for fitting.
        horizon: steps of the multi-step validation.
        estimate_noise: estimate the Kalman noise Q and R and write them into the model.
        dynamics: also fit X1..X19; dynamics_only: fit only those (no line model).
        cmd_topic, odom_topic, color_topic, depth_topic: topic overrides for logs.
        csv_twist_frame: frame of a CSV's ``tw_*`` (None: from ``summary.json`` beside it, else camera).
        savgol_window, savgol_order: the derivative filter of ``dynamics``.
        offset_a, offset_b: known body-frame offsets from the centre of mass (m).
        cmd_max_age_s: a held command older than this splits the dynamics data.
        plots: write the figures.
        progress: show a progress bar while the extractor runs (the CLI: on a terminal).
    """

    input_frame: str = "camera"
    inputs: tuple[str, ...] | None = None
    per_line: bool = False
    rank: int | None = None
    ridge: float = 0.0
    dt: float | None = None
    gap_factor: float = 1.5
    train_fraction: float = 0.8
    horizon: int = 30
    estimate_noise: bool = True
    dynamics: bool = False
    dynamics_only: bool = False
    cmd_topic: str | None = None
    odom_topic: str | None = None
    color_topic: str | None = None
    depth_topic: str | None = None
    csv_twist_frame: str | None = None
    savgol_window: int = 11
    savgol_order: int = 3
    offset_a: float = 0.0
    offset_b: float = 0.0
    cmd_max_age_s: float = 0.5
    plots: bool = True
    progress: bool = False

    def __post_init__(self) -> None:
        if self.input_frame not in ("camera", "body"):
            raise InputError(f"--input-frame must be camera or body, got {self.input_frame!r}")
        if self.csv_twist_frame not in (None, "camera", "body"):
            raise InputError(f"--csv-twist-frame must be camera or body, got {self.csv_twist_frame!r}")
        if self.inputs is not None:
            bad = [n for n in self.inputs if n not in TWIST_NAMES]
            if bad or not self.inputs or len(set(self.inputs)) != len(self.inputs):
                raise InputError(
                    f"--inputs: expected distinct names among {', '.join(TWIST_NAMES)}, "
                    f"got {','.join(self.inputs)}"
                )
        if not 0.0 < self.train_fraction < 1.0:
            raise InputError(f"--train-fraction must be in (0, 1), got {self.train_fraction}")
        if self.horizon < 1:
            raise InputError(f"--horizon must be >= 1, got {self.horizon}")
        if self.dt is not None and not (math.isfinite(self.dt) and self.dt > 0):
            raise InputError(f"--dt must be a positive number of seconds, got {self.dt}")
        if not self.gap_factor > 1.0:
            raise InputError(f"gap factor must be > 1, got {self.gap_factor}")
        if self.rank is not None and self.rank < 1:
            raise InputError(f"--rank must be >= 1, got {self.rank}")
        if not self.ridge >= 0:
            raise InputError(f"--ridge must be >= 0, got {self.ridge}")

    @property
    def input_indices(self) -> list[int]:
        names = TWIST_NAMES if self.inputs is None else self.inputs
        return sorted(TWIST_NAMES.index(n) for n in names)

    @property
    def fit_lines(self) -> bool:
        return not self.dynamics_only

    @property
    def fit_dynamics(self) -> bool:
        return self.dynamics or self.dynamics_only


@dataclass(frozen=True)
class IdentifyResult:
    """What ``identify`` wrote, and the report it wrote."""

    out_dir: Path
    models: dict[str, Path]
    report_path: Path
    report: dict[str, Any]
    plots: list[Path] = field(default_factory=list)
    model_copy: Path | None = None


# -- snapshot streams ----------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Stream:
    """One line's states and the twists of one input, frame by frame (NaN where invalid).

    ``inputs`` is the full 6-D twist already in the model's input frame; ``truth`` the true
    line per frame (simulated logs; NaN where missing), None without truth.
    """

    source: int
    line: str
    t_ns: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    truth: np.ndarray | None = None


@dataclass(frozen=True, slots=True)
class Seg:
    """A run of consecutive valid (possibly resampled) frames."""

    source: int
    line: str
    t_ns: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    truth: np.ndarray | None = None

    def part(self, sl: slice) -> Seg:
        """The frames ``sl`` of this run."""
        truth = None if self.truth is None else self.truth[sl]
        return Seg(self.source, self.line, self.t_ns[sl], self.states[sl], self.inputs[sl], truth)


def _twist_converter(src: str, dst: str, ext: Any) -> np.ndarray:
    """6x6 matrix mapping a twist in ``src`` to ``dst`` (T^-1 body->camera, T camera->body)."""
    if src == dst:
        return np.eye(6)
    return np.array(ext.T_inv) if dst == "camera" else np.array(ext.T)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open index ranges of the True runs of ``mask``."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(np.int8), 0]))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def median_interval_ns(t_ns: np.ndarray) -> float:
    d = np.diff(np.asarray(t_ns, dtype=np.int64))
    d = d[d > 0]
    return float(np.median(d)) if d.size else math.nan


def segment_stream(stream: Stream, gap_factor: float, dt: float | None, dt_ref_ns: float) -> list[Seg]:
    """Split a stream at invalid frames and gaps; resample to ``dt`` when given (module doc)."""
    valid = np.isfinite(stream.states).all(axis=1) & np.isfinite(stream.inputs).all(axis=1)
    segs: list[Seg] = []
    for lo, hi in _runs(valid):
        t = stream.t_ns[lo:hi]
        cuts = np.flatnonzero((np.diff(t) > gap_factor * dt_ref_ns) | (np.diff(t) <= 0)) + 1
        for a, b in zip(np.r_[0, cuts], np.r_[cuts, t.size], strict=True):
            if b - a < 2:
                continue
            ts, s, u = t[a:b], stream.states[lo + a : lo + b], stream.inputs[lo + a : lo + b]
            tr = None if stream.truth is None else stream.truth[lo + a : lo + b]
            if dt is not None:
                step = round(dt * 1e9)
                grid = ts[0] + step * np.arange((ts[-1] - ts[0]) // step + 1, dtype=np.int64)
                if grid.size < 2:
                    continue
                rel, rel_g = (ts - ts[0]).astype(np.float64), (grid - ts[0]).astype(np.float64)
                s = np.column_stack([np.interp(rel_g, rel, c) for c in s.T])
                u = np.column_stack([np.interp(rel_g, rel, c) for c in u.T])
                if tr is not None:
                    tr = np.column_stack([np.interp(rel_g, rel, c) for c in tr.T])
                ts = grid
            segs.append(Seg(stream.source, stream.line, ts, s, u, tr))
    return segs


def split_segments(segs: Sequence[Seg], fraction: float) -> tuple[list[Seg], list[Seg], dict[int, int]]:
    """Time-ordered split per input: the first ``fraction`` of each input's pairs train.

    Both lines of an input share the cut time, so no validation frame was seen in training.
    Returns the training and validation segments and the cut time of each input.
    """
    cut_of: dict[int, int] = {}
    for src in sorted({s.source for s in segs}):
        t_pairs = np.sort(np.concatenate([s.t_ns[1:] for s in segs if s.source == src]))
        cut_of[src] = int(t_pairs[min(int(fraction * t_pairs.size), t_pairs.size - 1)])
    train, val = [], []
    for s in segs:
        k = int(np.searchsorted(s.t_ns, cut_of[s.source], side="left"))
        if k >= 2:
            train.append(s.part(slice(None, k)))
        if s.t_ns.size - k >= 2:
            val.append(s.part(slice(k, None)))
    return train, val, cut_of


# -- reading inputs ------------------------------------------------------------------------


def _is_csv(path: Path) -> bool:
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
    tw = tw @ _twist_converter(frame, options.input_frame, ext).T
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
    from pvreplay.commands.run import read_options
    from pvreplay.io.stream.frames import FrameSource
    from pvreplay.pipeline.extract import make_extractor

    overrides = {"color": options.color_topic, "depth": options.depth_topic, "odom": options.odom_topic}
    extractor = make_extractor(config.extract.impl, config.extract.params())
    conv = _twist_converter("body", options.input_frame, config.camera.extrinsics())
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


# -- line model ----------------------------------------------------------------------------


def _named(values: np.ndarray, names: Sequence[str]) -> dict[str, float | None]:
    """Per-state values as a JSON object (None where not finite)."""
    return {n: (float(v) if np.isfinite(v) else None) for n, v in zip(names, values, strict=True)}


def _total(nrmse_values: np.ndarray) -> float:
    """One number per predictor: the root of the mean squared NRMSE over the states."""
    finite = nrmse_values[np.isfinite(nrmse_values)]
    return float(np.sqrt(np.mean(finite**2))) if finite.size else math.nan


def _score(pred: np.ndarray, meas: np.ndarray, start: np.ndarray, scale: np.ndarray) -> dict[str, Any]:
    from pvreplay.pipeline.identify import nrmse

    model, pers = nrmse(pred, meas, scale), nrmse(start, meas, scale)
    total_m, total_p = _total(model), _total(pers)
    return {
        "n": int(meas.shape[0]),
        "nrmse": _named(model, STATE_NAMES),
        "persistence_nrmse": _named(pers, STATE_NAMES),
        "beats_persistence_per_state": {
            n: bool(m < p) for n, m, p in zip(STATE_NAMES, model, pers, strict=True) if np.isfinite(m + p)
        },
        "nrmse_total": total_m,
        "persistence_nrmse_total": total_p,
        "beats_persistence": bool(total_m < total_p),
    }


def fit_line_model(
    name: str, train: Sequence[Seg], val: Sequence[Seg], options: IdentifyOptions
) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """Fit and validate one line model.

    Returns:
        ``(model_dict, report_section, plot_data)``; ``model_dict`` has the ``model.json`` keys.
    """
    from pvreplay.pipeline.identify import DMDc, horizon_pairs, residual_covariance

    cols = options.input_indices
    names = [f"{TWIST_NAMES[i]} ({options.input_frame} frame)" for i in cols]
    states = [s.states for s in train]
    inputs = [s.inputs[:, cols] for s in train]
    if not val:
        raise IllPosedError(
            f"{name} model: no validation data (fewer than two consecutive valid frames after the "
            f"{options.train_fraction:.0%} training cut)"
        )
    try:
        est = DMDc(rank=options.rank, ridge=options.ridge).fit(states, inputs, names)
    except IllPosedError as exc:
        hint = ""
        if "not excited" in exc.message:
            hint = " (--inputs selects the excited components; the others get zero columns in B)"
        raise IllPosedError(f"{name} model: {exc.message}{hint}", path=exc.path) from None
    A = est.A
    B = np.zeros((4, 6))
    B[:, cols] = est.B
    v_states = [s.states for s in val]
    v_inputs = [s.inputs for s in val]
    one = horizon_pairs(A, B, v_states, v_inputs, 1)
    multi = horizon_pairs(A, B, v_states, v_inputs, options.horizon)
    if multi[0].shape[0] < 2:
        raise IllPosedError(
            f"{name} model: too few valid samples for validation: no run of {options.horizon + 1} "
            "consecutive valid frames after the training cut (use a longer log, or a smaller --horizon)"
        )
    scale = np.std(np.vstack(v_states), axis=0)  # one scale for every horizon
    cov = residual_covariance(A, B, states, [s.inputs for s in train])
    eig = np.linalg.eigvals(A)
    intervals = np.concatenate([np.diff(s.t_ns) for s in train]).astype(np.float64)
    dt_s = options.dt if options.dt is not None else float(np.median(intervals)) / 1e9
    jitter = float(np.max(np.abs(intervals / 1e9 - dt_s)) / dt_s)
    section: dict[str, Any] = {
        "dt": dt_s,
        "dt_jitter": jitter,
        "resampled": options.dt is not None,
        "train": {"segments": len(train), "pairs": int(est.n_snapshots_)},
        "validation": {
            "segments": len(val),
            "one_step": _score(*one, scale),
            f"h{options.horizon}": _score(*multi, scale),
            "horizon": options.horizon,
        },
        "A": A.tolist(),
        "B": B.tolist(),
        "inputs_identified": [TWIST_NAMES[i] for i in cols],
        "inputs_fixed_zero": [n for i, n in enumerate(TWIST_NAMES) if i not in cols],
        "singular_values": est.singular_values.tolist(),
        "eigenvalues": [[float(e.real), float(e.imag)] for e in eig],
        "eigenvalue_abs": np.abs(eig).tolist(),
        "stable": bool(np.all(np.abs(eig) < 1.0)),
        "residual_covariance": cov.tolist(),
        "residual_std": np.sqrt(np.diag(cov)).tolist(),
    }
    noise: tuple[np.ndarray, np.ndarray] | None = None
    try:
        Q, R, section["noise"] = kalman_noise(A, B, train, val)
        noise = (Q, R)
    except InputError as exc:  # e.g. no run of frames as long as the smoother window
        log.warning(
            "%s model: no Kalman noise estimated (%s); the filter will use the authors'", name, exc.message
        )
        section["noise"] = {"error": exc.message}
    model = {
        "A": A.tolist(),
        "B": B.tolist(),
        "input_frame": options.input_frame,
        "dt": dt_s,
        "Q": noise[0].tolist() if options.estimate_noise and noise is not None else None,
        "R": noise[1].tolist() if options.estimate_noise and noise is not None else None,
        "rank": options.rank,
        "dynamics": None,
    }
    t_val = np.concatenate([s.t_ns[1:] for s in val])
    t_multi = np.concatenate([s.t_ns[options.horizon :] for s in val if s.t_ns.size > options.horizon])
    plot = {
        "t_one": t_val,
        "one": one,
        "t_multi": t_multi,
        "multi": multi,
        "eig": eig,
        "horizon": options.horizon,
    }
    return model, section, plot


def kalman_noise(
    A: np.ndarray, B: np.ndarray, train: Sequence[Seg], val: Sequence[Seg]
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Q and R from the training runs, and the filter with them on the validation runs.

    Returns ``(Q, R, report_section)``; the section has the estimates, the steady-state gain,
    the innovations' whiteness and, for runs with truth, ``filter_quality`` per side.
    """
    from pvreplay.pipeline.kalman_noise import (
        ORDER,
        WINDOW,
        filter_segment,
        lag1_autocorrelation,
        measurement_noise,
        process_noise,
        steady_gain,
    )
    from pvreplay.report.filter_quality import side_quality

    R, n_res = measurement_noise([s.states for s in train])
    Q, resid_cov = process_noise(A, B, [s.states for s in train], [s.inputs for s in train], R)
    K = steady_gain(A, Q, R)
    innovations: list[np.ndarray] = []
    quality_runs: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    for s in val:
        filtered, innov = filter_segment(A, B, Q, R, s.states, s.inputs)
        innovations.append(innov)
        if s.truth is not None:
            quality_runs.setdefault(s.line, []).append((s.states, filtered, s.truth))
    white = lag1_autocorrelation(innovations)
    quality: dict[str, Any] = {}
    for line, runs in sorted(quality_runs.items()):
        gap = np.full((1, 4), np.nan)  # keeps differences from spanning two runs
        raw = np.vstack([np.vstack([r, gap]) for r, _, _ in runs])
        filt = np.vstack([np.vstack([f, gap]) for _, f, _ in runs])
        truth = np.vstack([np.vstack([tr, gap]) for _, _, tr in runs])
        quality[line] = side_quality(raw, filt, truth, truth[:, 3])
    section = {
        "method": (
            f"R: Savitzky-Golay (window {WINDOW}, order {ORDER}) residuals of the measured states "
            "over (1 - central weight); Q: one-step residual covariance - R - A R A^T"
        ),
        "Q": Q.tolist(),
        "R": R.tolist(),
        "Q_std": _named(np.sqrt(np.diag(Q)), STATE_NAMES),
        "R_std": _named(np.sqrt(np.diag(R)), STATE_NAMES),
        "one_step_residual_std": _named(np.sqrt(np.diag(resid_cov)), STATE_NAMES),
        "smoother_residuals": n_res,
        "steady_gain_diag": _named(np.diag(K), STATE_NAMES),
        "innovation_lag1_autocorrelation": _named(white, STATE_NAMES) if white.size else None,
        "filter_quality": quality or None,
    }
    return Q, R, section


# -- dynamics ------------------------------------------------------------------------------


def read_dynamics_log(
    path: Path, source: int, options: IdentifyOptions, config: Any, time_range: Any = None
) -> dict[str, Any]:
    """Odometry velocities and the logged velocity references of a log (logged in ``time_range``).

    Read through the platform profiles (``io.stream.velocities``), as ``run`` reads them.

    Raises:
        TopicError: the log has no odometry or no command topic.
    """
    from pvreplay.commands.run import time_range_of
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
    )
    return {
        "source": source,
        "odom_t": got.odom_t,
        "odom": got.odom,
        "cmd_t": got.cmd_t,
        "cmd": got.cmd,
        "topics": {"odom": got.selection.odom, "cmd": got.selection.cmd},
    }


def dynamics_segments(data: Mapping[str, Any], options: IdentifyOptions) -> list[tuple[np.ndarray, Any]]:
    """Split odometry into gap-free runs with a fresh held command; ``(t_ns, DynamicsSegment)`` each."""
    from pvreplay.pipeline.identify_dynamics import DynamicsSegment, zoh_interval_means

    t, nu, ct, cv = data["odom_t"], data["odom"], data["cmd_t"], data["cmd"]
    keep = np.r_[True, np.diff(t) > 0] & np.isfinite(nu).all(axis=1)
    t, nu = t[keep], nu[keep]
    if t.size < 2:
        return []
    ref = zoh_interval_means(ct, cv, t)
    j = np.searchsorted(ct, t, side="right") - 1
    age = np.where(j >= 0, (t - ct[np.clip(j, 0, None)]) / 1e9, np.inf)
    gap = np.diff(t) > options.gap_factor * median_interval_ns(t)
    ok = np.isfinite(ref).all(axis=1) & ~gap & (age[:-1] <= options.cmd_max_age_s)
    out = []
    for lo, hi in _runs(ok):  # intervals lo..hi-1 use samples lo..hi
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
    f_tot = _total(np.array(list(validation["models"]["fitted"]["nrmse"].values())))
    a_tot = _total(np.array(list(validation["models"]["authors"]["nrmse"].values())))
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


def _without_camera(paths: Sequence[Path], options: IdentifyOptions) -> dict[int, str]:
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
        if _is_csv(p):
            continue
        with open_log(p, check_db=False) as reader:  # topics only: the reads that follow check
            if not any(base_type(t.msgtype) in IMAGE_TYPES for t in reader.topics()):
                notes[i] = "no image topic: used for the dynamics only; the line model (DMDc) skips it"
    return notes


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
    out = Path(out_dir)
    camera_less = _without_camera(paths, options)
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
            if _is_csv(p):
                s, info = read_csv_streams(p, i, options, ext)
            else:
                s, info = read_log_streams(p, i, options, config, time_range)
            streams += s
            entry.update(info)
        if options.fit_dynamics:
            if _is_csv(p):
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


def format_result(result: IdentifyResult) -> str:
    """The short summary ``pvreplay identify`` prints."""
    r = result.report
    lines = [f"wrote {result.report_path}"]
    lines += [f"wrote {p}" for p in result.models.values()]
    if result.plots:
        lines.append(f"plots in {result.out_dir / 'plots'} ({len(result.plots)})")
    for name, s in r.get("lines", {}).items():
        h = s["validation"]["horizon"]
        one, multi = s["validation"]["one_step"], s["validation"][f"h{h}"]
        lines.append(
            f"{name}: dt {s['dt'] * 1e3:.1f} ms, {s['train']['pairs']} training pairs, "
            f"max |eig(A)| {max(s['eigenvalue_abs']):.4f}"
        )
        for label, sc in (("1-step", one), (f"{h}-step", multi)):
            verdict = "beats" if sc["beats_persistence"] else "does NOT beat"
            lines.append(
                f"  {label} NRMSE {sc['nrmse_total']:.3f} vs persistence "
                f"{sc['persistence_nrmse_total']:.3f}: {verdict} persistence"
            )
        noise = s.get("noise")
        if noise and "error" not in noise:
            q, r, k = noise["Q_std"], noise["R_std"], noise["steady_gain_diag"]
            lines.append(
                f"  Kalman noise x0: Q std {q['x0']:.3g} px, R std {r['x0']:.3g} px, "
                f"steady gain {k['x0']:.3f}"
            )
            for side, fq in (noise.get("filter_quality") or {}).items():
                lines.append(
                    f"  filter vs truth ({side}, validation): jitter ratio {fq['jitter_ratio']:.3f}, "
                    f"rms ratio {fq['rms_ratio']:.3f}"
                )
    d = r.get("dynamics")
    if d:
        v = d["validation"]["nrmse_total"]
        lines.append(
            f"dynamics: identified {', '.join(d['identified'])}; fixed {len(d['fixed'])}; "
            f"free-run NRMSE {v['fitted']:.3f} (authors' parameters {v['authors']:.3f})"
        )
    if result.model_copy is not None:
        lines.append(f"copied the model to {result.model_copy}")
    return "\n".join(lines)
