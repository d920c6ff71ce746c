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

from pvreplay.errors import DecodeError, MessageDefinitionError
from pvreplay.io.formats.open import open_log
from pvreplay.io.messages.decoder import MessageDecoder
from pvreplay.records import RawMessage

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


class TruthCollector:
    """Decodes the truth messages of a log as they stream past, into ``TruthLines``.

    ``FrameSource`` feeds it the truth topic's messages from the same pass that makes the
    frames, so scoring a simulated flight costs no second read of the log (which on a
    1.8 GB ROS 1 bag of raw images was a third of the run: every chunk decompressed again).
    A message that does not decode is skipped: truth is for scoring, never fatal.
    """

    def __init__(self, decoder: MessageDecoder, topic: str = TRUTH_FEATURES_TOPIC) -> None:
        self.topic = topic
        self._decoder = decoder
        self._stamps: list[int] = []
        self._left: list[list[float]] = []
        self._right: list[list[float]] = []

    def add(self, raw: RawMessage) -> None:
        """Decode one truth message (copied out of the reader's buffers, which are reused)."""
        try:
            labels, data = self._decoder.float64_array(raw)
            values = dict(zip(labels, data, strict=False))
            row_l = [values[f"left_{k}"] for k in _STATE]
            row_r = [values[f"right_{k}"] for k in _STATE]
            stamp = self._decoder.stamp_ns(raw)
        except (DecodeError, MessageDefinitionError, KeyError):  # not the simulator's labels
            return
        self._stamps.append(stamp)
        self._left.append(row_l)
        self._right.append(row_r)

    def result(self) -> TruthLines | None:
        """The lines collected so far in stamp order; None when none decoded."""
        if not self._stamps:
            return None
        t = np.asarray(self._stamps, dtype=np.int64)
        order = np.argsort(t, kind="stable")
        return TruthLines(
            t[order],
            np.asarray(self._left, dtype=np.float64)[order],
            np.asarray(self._right, dtype=np.float64)[order],
        )


def read_truth_lines(
    path: str | Path,
    topic: str = TRUTH_FEATURES_TOPIC,
    *,
    validate_crcs: bool = True,
    decoder: MessageDecoder | None = None,
) -> TruthLines | None:
    """The true edge lines of a simulated log; None when it has no such topic or no edge labels.

    Reads the log for this topic alone (``identify``); a replay gets them from its own pass
    (``FrameSource.truth``). ``validate_crcs`` as for the replay's own reader
    (``sync.validate_crcs``); ``decoder``: a ``MessageDecoder`` built for this log already
    (building one registers every type of the log again).
    """
    # the replay's own reader ran the sqlite quick_check; truth is for scoring, read it as it is
    with open_log(path, validate_crcs=validate_crcs, check_db=False) as reader:
        reader.log_warnings = False  # the replay's own reader already reported the log's damage
        topics = reader.topics()
        if not any(t.name == topic for t in topics):
            return None
        collector = TruthCollector(MessageDecoder(topics, path=path) if decoder is None else decoder, topic)
        for raw in reader.messages([topic]):
            collector.add(raw)
    return collector.result()
