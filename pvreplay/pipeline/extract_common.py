"""Parameters, result and the steps shared by both extractor implementations (paper Alg. 3).

The ``reference`` and ``fast`` extractors must give the same edge points, so everything
that is not the costly part (mask building and row scans) lives here once: input checks,
the ground-distance rule, the union of point sets, the line fit (``extract_fit``) and the
validity rule.

Scan bounds, all in pixels of a ``W x H`` image (half-open ranges ``[start, stop)``):

- RGB rows: ``[RGB_ROW_MARGIN, H - RGB_ROW_MARGIN)`` = rows 100..H-101 inclusive.
- Depth rows (ground strips and scan): ``[DEPTH_ROW_START, DEPTH_ROW_STOP)`` = rows 15..199.
- Ground strips: columns ``[STRIP_COL_START, STRIP_COL_STOP)`` = 15..69 on the left and
  the mirror image ``[W - STRIP_COL_STOP, W - STRIP_COL_START)`` = W-70..W-16 on the right.
- Row scan halves: left columns ``[0, W // 2)`` scanned from column 0 upwards, right columns
  ``[W // 2, W)`` scanned from column W-1 downwards; the first set pixel is the edge point.

Where the points lie (a property of the authors' rule, kept as is): depth points sit on the
panel boundary; RGB points sit 2 px outside the white frame (thick contour + 3-wide
dilation) and, on an edge tilted by ``a`` from the image v axis, a further ``~25 |tan a|``
px out (the 50-row dilation). The union therefore mixes two parallel point sets over
different rows, and its L1 fit is tilted by ~0.4 deg per edge even for an untilted array and
~1-2 deg at 10-20 deg of tilt, in opposite senses on the two edges, so the centre line
between them stays accurate.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, Protocol

import numpy as np

from pvreplay.errors import ConfigError, InputError
from pvreplay.pipeline.extract_fit import FITS, LINE_FITS
from pvreplay.pipeline.lines import Line

RGB_ROW_MARGIN = 100
DEPTH_ROW_START = 15
DEPTH_ROW_STOP = 200
STRIP_COL_START = 15
STRIP_COL_STOP = 70

FitPair = Callable[[np.ndarray, np.ndarray], tuple[Line | None, Line | None]]
"""Fits the left and right point sets; ``finish`` calls ``fit_line`` twice unless given one."""

_EMPTY_POINTS = np.zeros((0, 2), dtype=np.int32)
_EMPTY_POINTS.setflags(write=False)


@dataclass(frozen=True, slots=True)
class ExtractParams:
    """Every threshold of DESIGN step 1; defaults are the authors' values for real footage.

    Attributes:
        v_min: lowest HSV value (V) of a white pixel.
        s_max: highest HSV saturation (S) of a white pixel.
        area_min: a white contour is kept only if its area is strictly larger (px^2).
        contour_thickness: line thickness the kept contours are drawn with.
        dilate_width: width of the rectangle the contour mask is dilated with.
        dilate_height: height of that rectangle (tall, to bridge gaps along the edges).
        rgb_row_margin: RGB rows ``[margin, H - margin)`` are scanned.
        depth_row_start: first depth row of the ground strips and of the scan.
        depth_row_stop: one past the last such row.
        strip_col_start: first column of the left ground strip (mirrored on the right).
        strip_col_stop: one past its last column.
        ground_offset_mm: pixels deeper than ``ground - offset`` are not panel.
        close_size: side of the square the depth mask is closed with.
        robust_ground: take the larger per-strip median rather than the pooled median.
        angle_min_deg: smallest accepted angle to the image horizontal (inclusive).
        angle_max_deg: largest accepted angle (inclusive).
        fit_reps: ``cv2.fitLine`` radius accuracy.
        fit_aeps: ``cv2.fitLine`` angle accuracy.
        line_fit: the fit of the ``fast`` extractor (``extract_fit.LINE_FITS``); the
            ``reference`` extractor always fits ``l1``, the authors' call.
    """

    v_min: int = 250
    s_max: int = 100
    area_min: float = 800.0
    contour_thickness: int = 2
    dilate_width: int = 3
    dilate_height: int = 50
    rgb_row_margin: int = RGB_ROW_MARGIN
    depth_row_start: int = DEPTH_ROW_START
    depth_row_stop: int = DEPTH_ROW_STOP
    strip_col_start: int = STRIP_COL_START
    strip_col_stop: int = STRIP_COL_STOP
    ground_offset_mm: float = 1000.0
    close_size: int = 7
    robust_ground: bool = True
    angle_min_deg: float = 45.0
    angle_max_deg: float = 135.0
    fit_reps: float = 0.01
    fit_aeps: float = 0.01
    line_fit: str = "huber"

    def __post_init__(self) -> None:
        checks = {
            "v_min": 0 <= self.v_min <= 255,
            "s_max": 0 <= self.s_max <= 255,
            "area_min": self.area_min >= 0,
            "contour_thickness": self.contour_thickness >= 1,
            "dilate_width": self.dilate_width >= 1,
            "dilate_height": self.dilate_height >= 1,
            "rgb_row_margin": self.rgb_row_margin >= 0,
            "depth_row_start": self.depth_row_start >= 0,
            "depth_row_stop": self.depth_row_stop > self.depth_row_start,
            "strip_col_start": self.strip_col_start >= 0,
            "strip_col_stop": self.strip_col_stop > self.strip_col_start,
            "ground_offset_mm": self.ground_offset_mm >= 0,
            "close_size": self.close_size >= 1,
            "angle_min_deg": 0 <= self.angle_min_deg <= 90,
            "angle_max_deg": 90 <= self.angle_max_deg <= 180,
            "fit_reps": self.fit_reps > 0,
            "fit_aeps": self.fit_aeps > 0,
            "line_fit": self.line_fit in LINE_FITS,
        }
        for name, ok in checks.items():
            if not ok:
                raise ConfigError(f"extract.{name} = {getattr(self, name)!r} is out of range")

    @classmethod
    def real(cls, **overrides: object) -> ExtractParams:
        """The authors' thresholds for real D435i footage (V >= 250, S <= 100, area > 800)."""
        return cls(**{"v_min": 250, "s_max": 100, "area_min": 800.0, **overrides})  # type: ignore[arg-type]

    @classmethod
    def sim(cls, **overrides: object) -> ExtractParams:
        """The authors' thresholds for their simulator (V >= 200, S <= 30, area > 40)."""
        return cls(**{"v_min": 200, "s_max": 30, "area_min": 40.0, **overrides})  # type: ignore[arg-type]

    def as_dict(self) -> dict[str, object]:
        """Flat mapping for ``summary.json``."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True, slots=True, eq=False)
class Extraction:
    """What Algorithm 3 found in one frame; all arrays are read-only.

    Point arrays are ``(n, 2)`` int32 ``(u, v)``, in increasing row order. Masks are uint8
    0/255 of the full image size. ``rgb_mask`` / ``depth_mask`` hold the dilated / closed
    masks over the rows that were scanned and zeros elsewhere (what the scan saw, for the
    annotated output); an extractor may give any mask as a function that makes it, from what
    it kept of the frame (the input images, not its reused buffers), run on first access
    only: the replay itself never reads them (``panel_upper_mm`` is ``panel_mask`` as a
    threshold). ``panel_mask`` is the thresholded depth (``0 < d <= ground - offset``)
    over the whole image before closing, so it marks only pixels with a real panel depth:
    index the depth image with ``panel_mask > 0`` to take the median along the centre line.

    ``left`` and ``right`` are both set or both ``None`` (fewer than two valid lines give
    none); ``left_fit`` / ``right_fit`` keep each side's fit before that rule, and
    ``reason`` says why there are no lines ("" when there are).
    """

    left: Line | None
    right: Line | None
    left_fit: Line | None
    right_fit: Line | None
    rgb_left: np.ndarray
    rgb_right: np.ndarray
    depth_left: np.ndarray
    depth_right: np.ndarray
    ground_mm: float | None
    _rgb_mask: np.ndarray | Callable[[], np.ndarray]
    _depth_mask: np.ndarray | Callable[[], np.ndarray] | None
    _panel_mask: np.ndarray | Callable[[], np.ndarray] | None
    reason: str
    #: ``panel_mask`` as a threshold: a pixel is panel when ``1 <= depth <= panel_upper_mm``
    #: (0: none is; None: no depth image), so a caller can test the few pixels it needs.
    panel_upper_mm: int | None = None

    def _mask(self, name: str) -> np.ndarray | None:
        mask = getattr(self, name)
        if mask is not None and not isinstance(mask, np.ndarray):
            mask = _freeze(mask())
            object.__setattr__(self, name, mask)
        return mask

    @property
    def rgb_mask(self) -> np.ndarray:
        """The dilated white-contour mask over the scanned rows (read-only, made once)."""
        mask = self._mask("_rgb_mask")
        assert mask is not None
        return mask

    @property
    def depth_mask(self) -> np.ndarray | None:
        """The closed panel mask over the scanned depth rows; None without depth."""
        return self._mask("_depth_mask")

    @property
    def panel_mask(self) -> np.ndarray | None:
        """The thresholded depth over the whole image (before closing); None without depth."""
        return self._mask("_panel_mask")

    @property
    def ok(self) -> bool:
        """True when both edge lines were found and are valid."""
        return self.left is not None and self.right is not None

    @property
    def left_points(self) -> np.ndarray:
        """The union fed to ``fitLine`` for the left edge: RGB points, then depth points."""
        return union_points(self.rgb_left, self.depth_left)

    @property
    def right_points(self) -> np.ndarray:
        """The union fed to ``fitLine`` for the right edge: RGB points, then depth points."""
        return union_points(self.rgb_right, self.depth_right)


class Extractor(Protocol):
    """One implementation of Algorithm 3, built once per parameter set and reused per frame."""

    params: ExtractParams

    def __call__(self, color_bgr: np.ndarray, depth_mm: np.ndarray | None) -> Extraction: ...


def check_inputs(color_bgr: np.ndarray, depth_mm: np.ndarray | None) -> None:
    """Reject images the extractor cannot interpret, naming what is wrong.

    Raises:
        InputError: color is not ``HxWx3`` uint8, or depth is not uint16 of the same ``HxW``.
    """
    if not isinstance(color_bgr, np.ndarray) or color_bgr.dtype != np.uint8 or color_bgr.ndim != 3:
        raise InputError(f"color image must be an HxWx3 uint8 BGR array, got {_describe(color_bgr)}")
    if color_bgr.shape[2] != 3:
        raise InputError(f"color image must have 3 channels (BGR), got {color_bgr.shape[2]}")
    if depth_mm is None:
        return
    if not isinstance(depth_mm, np.ndarray) or depth_mm.dtype != np.uint16 or depth_mm.ndim != 2:
        raise InputError(f"depth image must be an HxW uint16 array in mm, got {_describe(depth_mm)}")
    if depth_mm.shape != color_bgr.shape[:2]:
        raise InputError(
            f"depth image is {depth_mm.shape[1]}x{depth_mm.shape[0]} but color is "
            f"{color_bgr.shape[1]}x{color_bgr.shape[0]}",
            hint="use the depth topic aligned to the color camera",
        )


def _describe(a: object) -> str:
    if isinstance(a, np.ndarray):
        return f"{a.dtype} array of shape {a.shape}"
    return type(a).__name__


def rgb_rows(height: int, params: ExtractParams) -> tuple[int, int]:
    """Half-open row range the RGB mask is scanned over, clipped to the image."""
    start = min(params.rgb_row_margin, height)
    return start, max(start, height - params.rgb_row_margin)


def depth_rows(height: int, params: ExtractParams) -> tuple[int, int]:
    """Half-open row range of the ground strips and the depth scan, clipped to the image."""
    start = min(params.depth_row_start, height)
    return start, max(start, min(params.depth_row_stop, height))


def strip_cols(width: int, params: ExtractParams) -> tuple[tuple[int, int], tuple[int, int]]:
    """Half-open column ranges of the left and right ground strips, clipped to the image."""
    a = min(params.strip_col_start, width)
    b = min(params.strip_col_stop, width)
    return (a, b), (max(0, width - params.strip_col_stop), max(0, width - params.strip_col_start))


def ground_distance_mm(depth_mm: np.ndarray, params: ExtractParams) -> float | None:
    """Camera-to-ground distance from the non-zero depths of the two side strips.

    Pooled median is the authors' rule; with ``robust_ground`` the larger of the two
    per-strip medians is used, because a panel entering one strip drags the pooled median
    towards the panel depth while the other strip still sees the ground. ``None`` when
    both strips hold no valid depth.
    """
    r0, r1 = depth_rows(depth_mm.shape[0], params)
    (la, lb), (ra, rb) = strip_cols(depth_mm.shape[1], params)
    left = depth_mm[r0:r1, la:lb].flatten()  # copies: the medians partition in place
    right = depth_mm[r0:r1, ra:rb].flatten()
    if params.robust_ground:
        medians = [m for m in (_nonzero_median(left), _nonzero_median(right)) if m is not None]
        return max(medians) if medians else None
    return _nonzero_median(np.concatenate((left, right)))


def _nonzero_median(values: np.ndarray) -> float | None:
    """``np.median(values[values > 0])`` of a 1-D unsigned integer array, which it reorders; None if all zero.

    The zeros are the smallest values, so the median of the rest is the order statistic
    ``zeros + nonzero // 2`` of the whole array: one in-place ``partition``, without building
    the non-zero subset or ``np.median``'s generic machinery (they cost as much again on the
    ~10 k depths of a strip). The mean of the middle two for an even count.
    """
    nonzero = int(np.count_nonzero(values))
    if nonzero == 0:
        return None
    mid = values.shape[0] - nonzero + nonzero // 2
    if nonzero % 2:
        values.partition(mid)
        return float(values[mid])
    values.partition((mid - 1, mid))
    return (float(values[mid - 1]) + float(values[mid])) / 2.0


def panel_upper_mm(ground_mm: float, params: ExtractParams) -> int:
    """Deepest integer depth still counted as panel: ``d <= ground - offset`` for integer ``d``."""
    return math.floor(ground_mm - params.ground_offset_mm)


def union_points(rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """RGB points then depth points, duplicates kept (the authors appended the two lists)."""
    if not depth.size:
        return rgb
    if not rgb.size:
        return depth
    return np.concatenate((rgb, depth))


def fit_line(points: np.ndarray, params: ExtractParams, method: str = "l1") -> Line | None:
    """One side's line by the named fit of ``extract_fit``, direction ``vy > 0``; None under 2 points."""
    return FITS[method](points, params.fit_reps, params.fit_aeps)


def line_is_valid(line: Line | None, params: ExtractParams) -> bool:
    """An edge line must be steep: its angle to the image horizontal within the inclusive bounds."""
    return line is not None and params.angle_min_deg <= line.angle_deg() <= params.angle_max_deg


def _freeze(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _frozen_or_maker(a: np.ndarray | Callable[[], np.ndarray] | None) -> Any:
    return _freeze(a) if isinstance(a, np.ndarray) else a


def finish(
    params: ExtractParams,
    rgb_left: np.ndarray,
    rgb_right: np.ndarray,
    depth_left: np.ndarray,
    depth_right: np.ndarray,
    ground_mm: float | None,
    rgb_mask: np.ndarray | Callable[[], np.ndarray],
    depth_mask: np.ndarray | Callable[[], np.ndarray] | None,
    panel_mask: np.ndarray | Callable[[], np.ndarray] | None,
    *,
    fit_pair: FitPair | None = None,
    method: str = "l1",
    image_height: int | None = None,
    panel_upper: int | None = None,
) -> Extraction:
    """Fit both sides on the union of their points and apply the two-valid-lines rule.

    ``fit_pair`` replaces the two sequential ``fit_line(..., method)`` calls (e.g. by a
    concurrent pair); it must return what ``fit_line`` returns for each side.
    ``image_height`` is needed when ``rgb_mask`` is given as a function (``Extraction``);
    ``panel_upper`` is ``Extraction.panel_upper_mm`` (with depth: 0 when there is no ground).
    """
    left_points = union_points(rgb_left, depth_left)
    right_points = union_points(rgb_right, depth_right)
    if fit_pair is None:
        left_fit = fit_line(left_points, params, method)
        right_fit = fit_line(right_points, params, method)
    else:
        left_fit, right_fit = fit_pair(left_points, right_points)
    height = rgb_mask.shape[0] if isinstance(rgb_mask, np.ndarray) else image_height
    if height is None:
        raise TypeError("finish: image_height is required with an rgb_mask function")
    anchor_row = (height - 1) / 2.0  # a fixed point on each line: see Line.anchored
    left_fit = None if left_fit is None else left_fit.anchored(anchor_row)
    right_fit = None if right_fit is None else right_fit.anchored(anchor_row)
    problems = []
    for side, fit in (("left", left_fit), ("right", right_fit)):
        if fit is None:
            problems.append(f"{side}: fewer than 2 edge points")
        elif not line_is_valid(fit, params):
            problems.append(
                f"{side}: angle {fit.angle_deg():.1f} deg outside "
                f"[{params.angle_min_deg:g}, {params.angle_max_deg:g}]"
            )
    ok = not problems
    for a in (rgb_left, rgb_right, depth_left, depth_right):
        _freeze(a)
    return Extraction(
        left=left_fit if ok else None,
        right=right_fit if ok else None,
        left_fit=left_fit,
        right_fit=right_fit,
        rgb_left=rgb_left,
        rgb_right=rgb_right,
        depth_left=depth_left,
        depth_right=depth_right,
        ground_mm=ground_mm,
        _rgb_mask=_frozen_or_maker(rgb_mask),
        _depth_mask=_frozen_or_maker(depth_mask),
        _panel_mask=_frozen_or_maker(panel_mask),
        reason="; ".join(problems),
        panel_upper_mm=panel_upper,
    )


def empty_points() -> np.ndarray:
    """A read-only ``(0, 2)`` int32 point array."""
    return _EMPTY_POINTS
