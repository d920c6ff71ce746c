"""The ``filter`` block of ``summary.json``: the Kalman filter against the log's true edges.

Only simulated logs carry truth (``/pvreplay/truth/features``); for any other log there is no
block. The arithmetic is ``pipeline.filter_quality``; this module joins it to ``frames.csv``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

if TYPE_CHECKING:
    from pvreplay.io.stream.truth import TruthLines

log = logging.getLogger(__name__)


def filter_summary(
    log_path: Path,
    frames: Any,
    cy: float | None,
    *,
    validate_crcs: bool = True,
    decoder: Any = None,
    truth: TruthLines | Literal[True] | None = True,
) -> dict[str, Any] | None:
    """``filter.{left,right}.{jitter_ratio, rms_ratio, ...}`` for a log with truth; else None.

    ``frames`` maps ``frames.csv`` column names to arrays (a DataFrame works too), ``cy`` is
    the principal point row used; ``validate_crcs`` is the run's ``sync.validate_crcs``;
    ``decoder`` the replay's ``MessageDecoder`` of the log, if at hand (its type store is not
    built again); ``truth``: the true lines the replay collected (``FrameSource.truth``: None
    when the log has none), or True to read them from ``log_path``.
    """
    from pvreplay.pipeline.filter_quality import frames_quality, measured_frames

    if cy is None:
        return None
    if truth is True:
        from pvreplay.io.stream.truth import read_truth_lines

        truth = read_truth_lines(log_path, validate_crcs=validate_crcs, decoder=decoder)
    if truth is None:
        return None
    names = [f"{p}_{k}" for p in ("l", "r", "lf", "rf") for k in ("vx", "vy", "x0", "y0")]
    columns = {c: np.asarray(frames[c], dtype=float) for c in names}
    measured = measured_frames(list(frames["flags"]), frames["l_x0"], frames["r_x0"])
    aligned = truth.aligned(np.asarray(frames["t_ns"], dtype=np.int64))
    return frames_quality(columns, aligned, float(cy), measured)
