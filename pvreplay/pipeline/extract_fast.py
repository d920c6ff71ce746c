"""The ``fast`` extractor: the same edge points as ``reference``, without per-pixel Python loops.

With ``line_fit = l1`` its lines are the reference's too; the default ``huber`` fits the
same points with the faster robust fit of ``extract_fit``.

Where the time goes and what is saved (640x480, one core):

- The white HSV mask and its contours stay full-frame: a contour's area, which decides
  whether it is kept, depends on all of it, even the part outside the scanned rows.
- The white mask skips the HSV conversion (``white_min_table``): ``inRange(HSV, (0, 0,
  v_min), (180, s_max, 255))`` tests only V and S, cv2's uint8 V is ``max(B, G, R)`` and its
  S a function of V and ``min(B, G, R)`` alone, and for each V the white minima form a
  range ``[M[V], V]``. So the mask is ``min(B, G, R) >= M[max(B, G, R)]``: one split, four
  min/max, a LUT and a compare (half the cost of ``cvtColor`` + a 3-channel ``inRange``).
  ``M`` is tabulated at construction by running this cv2's own ``cvtColor`` + ``inRange`` on
  every ``(V, min)`` pair, so it is exact for the installed cv2; if the white set of some V
  were not such a range, the extractor keeps the HSV path.
- Only the rows that are scanned need the dilated / closed masks. A ``kw x kh`` dilation
  with anchor ``(ax, ay)`` makes row ``r`` from source rows ``[r - ay, r + kh - 1 - ay]``,
  so the dilation runs on that band of the drawn-contour image alone; the 7x7 closing
  (dilate then erode) needs twice the margins. Inside the image the band's artificial
  border never reaches a scanned row, and at the real image border the band's border is
  the image's, so the result is bit-identical to the whole-image operation.
- The RGB side needs no dilation at all. A ``kw x kh`` rectangle with anchor ``(ax, ay)``
  sets pixel ``(r, c)`` of the dilated mask when a drawn pixel lies in rows
  ``[r - ay, r + kh - 1 - ay]`` and columns ``[c - ax, c + kw - 1 - ax]``, so the first set
  column of dilated row ``r`` is ``max(0, F - (kw - 1 - ax))`` with ``F`` the least first set
  column of the drawn rows in that window (and the last, ``min(W - 1, L + ax)`` with ``L``
  the greatest last one). The scan takes each drawn row's first and last set column (two
  ``argmax``), their window minimum over rows (``window_min``, out-of-image rows ignored as
  the dilation ignores them), and applies the half bounds of the scan:
  the same points as dilating and scanning, bit for bit (``dilated_scan``). The dilated
  mask itself (``Extraction.rgb_mask``, for the annotated output) is made from the kept
  contours only when it is read.
- Row scans are ``argmax`` over each half of the band rows (as bool, which stops at the
  first set pixel) with a hit check, instead of a Python loop per pixel.
- Work buffers are allocated once per image size and written with ``dst=``; what goes into
  the returned ``Extraction`` is freshly allocated, so results never alias the buffers.

Line fits (``params.line_fit``, see ``extract_fit``): the default ``huber`` is a numpy fit
of a few reweighting rounds, both edges in one call (``fit_huber_pair``). ``l1``, the
authors' ``cv2.fitLine(DIST_L1)`` (20 random restarts of iteratively reweighted least
squares), costs about 3.7 us per point, ~1.7 ms per side for
the ~465 points of a 640x480 frame, and gives the ``reference`` extractor's lines exactly.
For the cv2 fits, ``parallel_fit`` runs the left fit on a helper thread while the main
thread fits the right one (cv2 releases the GIL): nearly halves that cost in a process
that has a spare core. The default (``None``) follows cv2's own threading setting, checked
per frame: parallel when ``cv2.getNumThreads() > 1`` and the process may use more than one
CPU, so a worker that calls ``cv2.setNumThreads(1)`` gets sequential fits too.

Threads: cv2 parallelises ``cvtColor``/``inRange`` over its own pool. On small images the
gain is small (the benchmark reports both settings), and under ``pvreplay run --workers N``
each process's pool competes for the same cores, so a worker process should call
``cv2.setNumThreads(1)``. The extractor never changes that process-global setting itself.
One ``FastExtractor`` is not thread-safe (shared buffers): use one per thread.
"""

from __future__ import annotations

import functools
import os
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import cv2
import numpy as np

from pvreplay.machine import usable_cpus
from pvreplay.pipeline.extract_common import (
    Extraction,
    ExtractParams,
    check_inputs,
    depth_rows,
    empty_points,
    finish,
    fit_line,
    ground_distance_mm,
    panel_upper_mm,
    rgb_rows,
)
from pvreplay.pipeline.extract_fit import fit_huber_pair
from pvreplay.pipeline.lines import Line


def scan_rows(band: np.ndarray, first_row: int) -> tuple[np.ndarray, np.ndarray]:
    """First set pixel of every band row from the left edge and from the right edge towards the centre.

    Args:
        band: uint8 mask rows to scan (any non-zero is set), full image width.
        first_row: image row of ``band[0]``.

    Returns:
        Left and right ``(n, 2)`` int32 ``(u, v)`` points, in increasing row order, rows
        without a set pixel in that half left out.
    """
    n, width = band.shape
    rows = np.arange(first_row, first_row + n, dtype=np.int32)
    index = np.arange(n)
    centre = width // 2
    if n == 0 or width == 0:
        return np.zeros((0, 2), dtype=np.int32), np.zeros((0, 2), dtype=np.int32)
    # 0/1 bytes are a valid bool array: argmax over bool stops at the first True (~3x
    # faster than over uint8), and one cv2 pass makes them for both halves.
    ones = cv2.threshold(band, 0, 1, cv2.THRESH_BINARY)[1]
    left = _first_hits(ones[:, :centre].view(np.bool_), rows, index)
    # Mirrored, so that the right half is scanned over contiguous rows too (a reversed
    # view makes argmax several times slower); columns width-1 down to centre.
    right = _first_hits(cv2.flip(ones[:, centre:], 1).view(np.bool_), rows, index)
    right[:, 0] = (width - 1) - right[:, 0]
    return left, right


def _first_hits(set_: np.ndarray, rows: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``(column in half, row)`` of the first True of each bool row that has one."""
    if set_.shape[0] == 0 or set_.shape[1] == 0:
        return np.zeros((0, 2), dtype=np.int32)
    first = set_.argmax(axis=1)  # 0 for a row without a set pixel
    hit = set_[index, first]
    out = np.empty((int(np.count_nonzero(hit)), 2), dtype=np.int32)
    out[:, 0] = first[hit]
    out[:, 1] = rows[hit]
    return out


#: Column of a row without a set pixel in ``dilated_scan`` (greater than any real column).
_NO_COLUMN = np.iinfo(np.int32).max


def window_min(values: np.ndarray, length: int, before: int) -> np.ndarray:
    """``out[..., i] = min(values[..., i - before : i - before + length])`` along the last axis.

    Out-of-range positions are ignored (as cv2's morphology ignores its border). The van
    Herk / Gil-Werman scheme: running minima forwards and backwards within blocks of
    ``length``, then one minimum of the two per position: a few numpy calls, whatever the
    window (a ``1 x length`` ``cv2.erode`` of a column costs several times more).
    """
    n = values.shape[-1]
    lead = values.shape[:-1]
    big = np.iinfo(values.dtype).max if values.dtype.kind in "iu" else np.inf
    blocks = -(-(n + length - 1) // length)
    padded = np.full((*lead, blocks * length), big, dtype=values.dtype)
    padded[..., before : before + n] = values
    grid = padded.reshape(*lead, blocks, length)
    forward = np.minimum.accumulate(grid, axis=-1).reshape(*lead, -1)
    backward = np.minimum.accumulate(grid[..., ::-1], axis=-1)[..., ::-1].reshape(*lead, -1)
    return np.minimum(backward[..., :n], forward[..., length - 1 : length - 1 + n])


def dilated_scan(
    drawn: np.ndarray, lo: int, hi: int, ksize: tuple[int, int], first_row: int
) -> tuple[np.ndarray, np.ndarray]:
    """``scan_rows`` of ``cv2.dilate(drawn, ones(kh, kw))[lo:hi]``, without dilating (module notes).

    Args:
        drawn: 0/1 uint8 rows (the drawn contours over the band), full image width.
        lo, hi: the band rows whose dilated scan is wanted.
        ksize: ``(kw, kh)`` of the rectangle, anchored at its centre as ``cv2.dilate`` does.
        first_row: image row of ``drawn[lo]``.
    """
    n, width = drawn.shape
    kw, kh = ksize
    ax, ay = kw // 2, kh // 2
    centre = width // 2
    if hi <= lo or width == 0:
        return np.zeros((0, 2), dtype=np.int32), np.zeros((0, 2), dtype=np.int32)
    index = np.arange(n)
    ends = np.empty((2, n), dtype=np.int32)  # first set column; last, counted from the right edge
    for side, rows in enumerate((drawn.view(np.bool_), cv2.flip(drawn, 1).view(np.bool_))):
        first = rows.argmax(axis=1)
        ends[side] = np.where(rows[index, first], first, _NO_COLUMN)
    first, last = window_min(ends, kh, ay)[:, lo:hi]  # over rows [r - ay, r + kh - 1 - ay]
    rows_v = np.arange(first_row, first_row + (hi - lo), dtype=np.int32)
    left_col = np.maximum(first - (kw - 1 - ax), 0)
    keep = (first != _NO_COLUMN) & (left_col < centre)
    left = np.empty((int(np.count_nonzero(keep)), 2), dtype=np.int32)
    left[:, 0], left[:, 1] = left_col[keep], rows_v[keep]
    from_right = np.maximum(last - ax, 0)  # columns counted from W - 1
    keep = (last != _NO_COLUMN) & (from_right < width - centre)
    right = np.empty((int(np.count_nonzero(keep)), 2), dtype=np.int32)
    right[:, 0], right[:, 1] = (width - 1) - from_right[keep], rows_v[keep]
    return left, right


class _RgbMaskMaker:
    """``Extraction.rgb_mask`` on demand: the kept contours drawn, dilated, over the scanned rows."""

    __slots__ = ("band", "contours", "params", "rows", "shape")

    def __init__(
        self,
        contours: list[np.ndarray],
        shape: tuple[int, int],
        rows: tuple[int, int],
        band: tuple[int, int],
        params: ExtractParams,
    ) -> None:
        self.contours, self.shape, self.rows, self.band, self.params = contours, shape, rows, band, params

    def __call__(self) -> np.ndarray:
        p = self.params
        (r0, r1), (b0, b1) = self.rows, self.band
        drawn = np.zeros(self.shape, dtype=np.uint8)
        cv2.drawContours(drawn, self.contours, -1, 255, p.contour_thickness)
        kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (p.dilate_width, p.dilate_height))
        mask = np.zeros(self.shape, dtype=np.uint8)
        mask[r0:r1] = cv2.dilate(drawn[b0:b1], kernel)[r0 - b0 : r1 - b0]
        return mask


class _DepthMaskMaker:
    """``Extraction.panel_mask`` / ``depth_mask`` on demand, from the frame's depth image.

    The image is the caller's (not copied): the masks describe it as it was when extracted,
    so a caller that reuses its depth buffer must read them before it does.
    """

    __slots__ = ("band", "depth", "params", "rows", "upper")

    def __init__(
        self,
        depth: np.ndarray,
        upper: int,
        rows: tuple[int, int],
        band: tuple[int, int],
        params: ExtractParams,
    ) -> None:
        self.depth, self.upper, self.rows, self.band, self.params = depth, upper, rows, band, params

    def panel(self) -> np.ndarray:
        if self.upper < 1:
            return np.zeros(self.depth.shape, dtype=np.uint8)
        return cv2.inRange(self.depth, 1, self.upper)

    def closed(self) -> np.ndarray:
        p = self.params
        (d0, d1), (b0, b1) = self.rows, self.band
        mask = np.zeros(self.depth.shape, dtype=np.uint8)
        if self.upper < 1 or d1 <= d0:
            return mask
        kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (p.close_size, p.close_size))
        band = cv2.inRange(self.depth[b0:b1], 1, self.upper)
        mask[d0:d1] = cv2.morphologyEx(band, cv2.MORPH_CLOSE, kernel)[d0 - b0 : d1 - b0]
        return mask


@functools.lru_cache(maxsize=32)
def white_min_table(v_min: int, s_max: int) -> np.ndarray | None:
    """``M[V]``: the least ``min(B, G, R)`` of a white pixel whose ``max(B, G, R)`` is ``V`` (uint8, 256).

    A V without white pixels gets ``V + 1`` (no minimum reaches it). Measured with cv2 on
    all ``(V, min)`` pairs (row V, column min; the middle channel equal to the minimum, which
    cv2's S does not depend on); read-only, cached per thresholds (~10 ms to build, and a
    sweep builds many extractors). None when the white minima of some V are not one range
    ending at V, or when V = 255 has none (``256`` does not fit): then only the HSV path is
    exact.
    """
    v = np.arange(256, dtype=np.uint8)[:, None]
    low = np.minimum(v, np.arange(256, dtype=np.uint8)[None, :])  # min <= V; columns past V repeat V
    pairs = np.dstack((np.broadcast_to(v, low.shape), low, low))
    hsv = cv2.cvtColor(np.ascontiguousarray(pairs), cv2.COLOR_BGR2HSV)
    white = cv2.inRange(hsv, np.array([0, 0, v_min], np.uint8), np.array([180, s_max, 255], np.uint8)) != 0
    table = np.empty(256, dtype=np.uint8)
    for value in range(256):
        row = white[value, : value + 1]
        first = int(row.argmax()) if row.any() else value + 1
        if first > 255 or row[:first].any() or not row[first:].all():
            return None
        table[value] = first
    table.setflags(write=False)
    return table


def _margins(ksize: int) -> tuple[int, int]:
    """Rows above / below an output row that a centred ``ksize``-tall kernel reads."""
    anchor = ksize // 2
    return anchor, ksize - 1 - anchor


class FastExtractor:
    """Algorithm 3 with band-limited morphology, vectorised scans and reused buffers."""

    def __init__(self, params: ExtractParams | None = None, *, parallel_fit: bool | None = None) -> None:
        self.params = p = params if params is not None else ExtractParams()
        self.parallel_fit = parallel_fit
        self._cpus = usable_cpus()
        self._pool: ThreadPoolExecutor | None = None
        self._pool_pid = 0
        self._lo = np.array([0, 0, p.v_min], dtype=np.uint8)
        self._hi = np.array([180, p.s_max, 255], dtype=np.uint8)
        self._white_min = white_min_table(p.v_min, p.s_max)
        # huber fits both edges in one block (the same few numpy calls per round for both)
        self._sequential_pair = fit_huber_pair if p.line_fit == "huber" else None
        self._close_kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (p.close_size, p.close_size))
        self._shape: tuple[int, int] | None = None

    def _allocate(self, height: int, width: int) -> None:
        """Work buffers and band limits for one image size; redone only when the size changes."""
        p = self.params
        self._planes = [np.empty((height, width), dtype=np.uint8) for _ in range(3)]
        self._high = np.empty((height, width), dtype=np.uint8)
        self._white = np.empty((height, width), dtype=np.uint8)
        self._drawn = np.empty((height, width), dtype=np.uint8)
        self._rgb_rows = rgb_rows(height, p)
        up, down = _margins(p.dilate_height)
        r0, r1 = self._rgb_rows
        self._rgb_band = (max(0, r0 - up), min(height, r1 + down)) if r1 > r0 else (r0, r0)
        self._depth_rows = depth_rows(height, p)
        up, down = _margins(p.close_size)
        d0, d1 = self._depth_rows
        self._depth_band = (max(0, d0 - 2 * up), min(height, d1 + 2 * down)) if d1 > d0 else (d0, d0)
        self._closed = np.empty((self._depth_band[1] - self._depth_band[0], width), dtype=np.uint8)
        self._panel_band = np.empty_like(self._closed)
        self._shape = (height, width)

    def _white_mask(self, color_bgr: np.ndarray) -> None:
        """The HSV white mask into ``self._white``, by ``min >= M[max]`` when exact (module notes)."""
        if self._white_min is None:
            hsv = cv2.cvtColor(color_bgr, cv2.COLOR_BGR2HSV)
            cv2.inRange(hsv, self._lo, self._hi, dst=self._white)
            return
        b, g, r = cv2.split(color_bgr, self._planes)
        high, low = self._high, self._white
        cv2.max(b, g, dst=high)
        cv2.max(high, r, dst=high)
        cv2.min(b, g, dst=low)
        cv2.min(low, r, dst=low)
        cv2.LUT(high, self._white_min, dst=b)  # the least white minimum for each pixel's V
        cv2.compare(low, b, cv2.CMP_GE, dst=self._white)

    def _rgb(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | _RgbMaskMaker]:
        """Edge points of the dilated white-contour mask, and that mask (or its maker)."""
        p = self.params
        height, width = self._white.shape
        r0, r1 = self._rgb_rows
        b0, b1 = self._rgb_band
        if r1 <= r0:
            return empty_points(), empty_points(), np.zeros((height, width), dtype=np.uint8)
        contours, _ = cv2.findContours(self._white, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        kept = [
            c for c, area in zip(contours, map(cv2.contourArea, contours), strict=True) if area > p.area_min
        ]
        if not kept:
            return empty_points(), empty_points(), np.zeros((height, width), dtype=np.uint8)
        maker = _RgbMaskMaker(kept, (height, width), (r0, r1), (b0, b1), p)
        band = self._drawn[b0:b1]
        band.fill(0)
        # Drawing touches only contour pixels; rows outside the band may hold stale
        # values from earlier frames, but nothing reads them.
        cv2.drawContours(self._drawn, kept, -1, 1, p.contour_thickness)
        left, right = dilated_scan(band, r0 - b0, r1 - b0, (p.dilate_width, p.dilate_height), r0)
        return left, right, maker

    def _depth(self, depth_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray, float | None, Any, Any, int]:
        """Edge points of the closed panel mask, the ground distance, the scanned and panel masks
        (as their makers), and the panel threshold."""
        p = self.params
        ground = ground_distance_mm(depth_mm, p)
        upper = 0 if ground is None else max(panel_upper_mm(ground, p), 0)
        d0, d1 = self._depth_rows
        b0, b1 = self._depth_band
        masks = _DepthMaskMaker(depth_mm, upper, (d0, d1), (b0, b1), p)
        if upper < 1 or d1 <= d0:
            return empty_points(), empty_points(), ground, masks.closed, masks.panel, upper
        # the panel threshold over the band the closing reads, not the whole image
        cv2.inRange(depth_mm[b0:b1], 1, upper, dst=self._panel_band)
        cv2.morphologyEx(self._panel_band, cv2.MORPH_CLOSE, self._close_kernel, dst=self._closed)
        left, right = scan_rows(self._closed[d0 - b0 : d1 - b0], d0)
        return left, right, ground, masks.closed, masks.panel, upper

    def _fit_pair(self, left: np.ndarray, right: np.ndarray) -> tuple[Line | None, Line | None]:
        """Both ``fit_line`` calls at once: the left on the helper thread, the right here."""
        if self._pool is None or self._pool_pid != os.getpid():  # a forked child has no helper thread
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pvreplay-fit")
            self._pool_pid = os.getpid()
        method = self.params.line_fit
        pending = self._pool.submit(fit_line, left, self.params, method)
        right_fit = fit_line(right, self.params, method)
        return pending.result(), right_fit

    def __getstate__(self) -> dict[str, object]:
        """Pickle the configuration only: buffers and the helper thread are rebuilt on use."""
        return {"params": self.params, "parallel_fit": self.parallel_fit}

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__init__(state["params"], parallel_fit=state["parallel_fit"])  # type: ignore[misc]

    def _fit_in_parallel(self) -> bool:
        if self.params.line_fit == "huber":  # numpy holds the GIL: a helper thread only adds cost
            return False
        if self.parallel_fit is None:
            return self._cpus > 1 and cv2.getNumThreads() > 1
        return self.parallel_fit

    def close(self) -> None:
        """Stop the helper thread of ``parallel_fit`` (also done at interpreter exit)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __call__(self, color_bgr: np.ndarray, depth_mm: np.ndarray | None) -> Extraction:
        check_inputs(color_bgr, depth_mm)
        if self._shape != color_bgr.shape[:2]:
            self._allocate(*color_bgr.shape[:2])
        self._white_mask(color_bgr)
        rgb_left, rgb_right, rgb_seen = self._rgb()
        upper: int | None = None
        if depth_mm is None:
            depth_left = depth_right = empty_points()
            ground = depth_seen = panel = None
        else:
            depth_left, depth_right, ground, depth_seen, panel, upper = self._depth(depth_mm)
        return finish(
            self.params,
            rgb_left,
            rgb_right,
            depth_left,
            depth_right,
            ground,
            rgb_seen,
            depth_seen,
            panel,
            fit_pair=self._fit_pair if self._fit_in_parallel() else self._sequential_pair,
            method=self.params.line_fit,
            image_height=color_bgr.shape[0],
            panel_upper=upper,
        )
