"""The simulator's true edge lines (``/pvreplay/truth/features``) of a log, when it has them.

``pvreplay simulate`` writes one labelled ``std_msgs/Float64MultiArray`` per frame, stamped
with the frame's time, whose layout names each value (``left_vx left_vy left_x0 left_y0
right_...``, see ``pvreplay.sim.truth.LABELS``). Reading goes by those labels, so a log
written by another version with more or reordered values still reads.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pvreplay.errors import DecodeError
from pvreplay.io.messages import MessageDecoder
from pvreplay.io.open import open_log

TRUTH_FEATURES_TOPIC = "/pvreplay/truth/features"
_STATE = ("vx", "vy", "x0", "y0")


@dataclass(frozen=True, slots=True)
class TruthLines:
    """True left and right edge lines ``(n, 4)`` ``(vx, vy, x0, y0)`` at the stamps ``t_ns``."""

    t_ns: np.ndarray
    left: np.ndarray
    right: np.ndarray

    def aligned(self, t_ns: np.ndarray) -> dict[str, np.ndarray]:
        """The true lines at the given frame stamps (NaN rows where the log has no truth)."""
        t = np.asarray(t_ns, dtype=np.int64)
        out = {"left": np.full((t.size, 4), np.nan), "right": np.full((t.size, 4), np.nan)}
        if self.t_ns.size == 0:
            return out
        idx = np.clip(np.searchsorted(self.t_ns, t), 0, self.t_ns.size - 1)
        hit = self.t_ns[idx] == t
        for side, lines in (("left", self.left), ("right", self.right)):
            a = out[side]
            a[hit] = lines[idx[hit]]
            out[side] = a
        return out


def read_truth_lines(
    path: str | Path,
    topic: str = TRUTH_FEATURES_TOPIC,
    *,
    validate_crcs: bool = True,
    decoder: MessageDecoder | None = None,
) -> TruthLines | None:
    """The true edge lines of a simulated log; None when it has no such topic or no edge labels.

    A message that does not decode is skipped: truth is for scoring, never fatal.
    ``validate_crcs`` as for the replay's own reader (``sync.validate_crcs``); ``decoder``: a
    ``MessageDecoder`` built for this log already (building one registers every type of the
    log again).
    """
    stamps: list[int] = []
    left: list[list[float]] = []
    right: list[list[float]] = []
    # the replay's own reader ran the sqlite quick_check; truth is for scoring, read it as it is
    with open_log(path, validate_crcs=validate_crcs, check_db=False) as reader:
        reader.log_warnings = False  # the replay's own reader already reported the log's damage
        topics = reader.topics()
        if not any(t.name == topic for t in topics):
            return None
        if decoder is None:
            decoder = MessageDecoder(topics, path=path)
        for raw in reader.messages([topic]):
            try:
                msg = decoder.deserialize(raw)
                labels = [d.label for d in msg.layout.dim]
                values = dict(zip(labels, np.asarray(msg.data, dtype=np.float64).tolist(), strict=False))
                row_l = [values[f"left_{k}"] for k in _STATE]
                row_r = [values[f"right_{k}"] for k in _STATE]
                stamp = decoder.stamp_ns(raw)
            except (DecodeError, KeyError, AttributeError, TypeError, ValueError):
                continue
            stamps.append(stamp)
            left.append(row_l)
            right.append(row_r)
    if not stamps:
        return None
    t = np.asarray(stamps, dtype=np.int64)
    order = np.argsort(t, kind="stable")
    return TruthLines(
        t[order], np.asarray(left, dtype=np.float64)[order], np.asarray(right, dtype=np.float64)[order]
    )
