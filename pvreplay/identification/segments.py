"""Snapshot streams cut into runs of consecutive valid frames, and the time-ordered train/validation split.

Snapshots pair only across consecutive valid frames: an invalid frame or a gap splits a stream
(see ``pvreplay.identification``); ``dt`` resamples each run onto a uniform grid.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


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


def twist_converter(src: str, dst: str, ext: Any) -> np.ndarray:
    """6x6 matrix mapping a twist in ``src`` to ``dst`` (T^-1 body->camera, T camera->body)."""
    if src == dst:
        return np.eye(6)
    return np.array(ext.T_inv) if dst == "camera" else np.array(ext.T)


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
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
    for lo, hi in true_runs(valid):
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
