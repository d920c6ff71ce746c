"""Algorithm 3 extractor: geometry on drawn frames, fast == reference point for point, bad input.

``fast`` fits its points with ``line_fit`` (default ``huber``); with ``line_fit = l1`` its lines
must be the reference's exactly, with ``huber`` its points and masks still are.

Frames are drawn here with cv2.fillPoly (sub-pixel, ``shift``): a dark ground, a dark-blue
panel strip whose long sides carry a bright white frame band, and a matching depth image
(panel 1800 mm, ground 3100 mm, zeros sprinkled). The truth is the drawn geometry.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
from dataclasses import dataclass

import cv2
import numpy as np
import pytest

from pvreplay.errors import ConfigError, InputError
from pvreplay.pipeline.extract import (
    EXTRACTORS,
    ExtractParams,
    FastExtractor,
    ReferenceExtractor,
    extract,
    ground_distance_mm,
    make_extractor,
)
from pvreplay.pipeline.extract_fast import dilated_scan, scan_rows, window_min
from pvreplay.pipeline.extract_reference import scan_rows_literal

H, W = 480, 640
SHIFT = 4  # fillPoly fractional bits
PANEL_MM, GROUND_MM = 1800, 3100


@dataclass
class Scene:
    """A drawn strip: tilt from the image v axis, centre column offset, width, white band width."""

    tilt_deg: float = 0.0
    offset: float = 0.0
    width: float = 300.0
    band: float = 4.0
    left_band: bool = True
    right_band: bool = True
    panel: bool = True
    h: int = H
    w: int = W

    def edge(self, side: int) -> tuple[np.ndarray, np.ndarray]:
        """A point and unit direction ``(du, dv)`` of the panel's left (-1) or right (+1) boundary."""
        a = math.radians(self.tilt_deg)
        d = np.array([math.sin(a), math.cos(a)])
        n = np.array([math.cos(a), -math.sin(a)])
        c = np.array([self.w / 2 + self.offset, self.h / 2])
        return c + side * self.width / 2 * n, d

    def u_at(self, side: int, v: float, inset: float = 0.0) -> float:
        """Column of a boundary (moved ``inset`` px towards the panel inside) at row ``v``."""
        p, d = self.edge(side)
        n = np.array([d[1], -d[0]])
        p = p - side * inset * n
        return float(p[0] + (v - p[1]) * d[0] / d[1])


def _quad(s: Scene, s0: float, s1: float) -> np.ndarray:
    """Polygon between normal offsets s0 < s1 from the strip centre, long enough to leave the image."""
    a = math.radians(s.tilt_deg)
    d = np.array([math.sin(a), math.cos(a)])
    n = np.array([math.cos(a), -math.sin(a)])
    c = np.array([s.w / 2 + s.offset, s.h / 2])
    pts = [c + s0 * n - 2000 * d, c + s1 * n - 2000 * d, c + s1 * n + 2000 * d, c + s0 * n + 2000 * d]
    return np.round(np.array(pts) * (1 << SHIFT)).astype(np.int32)


def draw(
    s: Scene, rng: np.random.Generator, *, noise: float = 0.0, zeros: float = 0.05
) -> tuple[np.ndarray, np.ndarray]:
    """Color (BGR uint8) and depth (uint16 mm) of one scene."""
    color = np.empty((s.h, s.w, 3), np.uint8)
    color[:] = (30, 38, 34)
    depth = np.full((s.h, s.w), GROUND_MM, np.uint16)
    if s.panel:
        half = s.width / 2
        cv2.fillPoly(color, [_quad(s, -half, half)], (120, 45, 15), cv2.LINE_8, SHIFT)
        cv2.fillPoly(depth, [_quad(s, -half, half)], PANEL_MM, cv2.LINE_8, SHIFT)
        if s.left_band:
            cv2.fillPoly(color, [_quad(s, -half, -half + s.band)], (255, 255, 255), cv2.LINE_8, SHIFT)
        if s.right_band:
            cv2.fillPoly(color, [_quad(s, half - s.band, half)], (255, 255, 255), cv2.LINE_8, SHIFT)
    if noise:
        color = np.clip(color + rng.normal(0, noise, color.shape), 0, 255).astype(np.uint8)
    depth[rng.random((s.h, s.w)) < zeros] = 0
    return color, depth


def l1(params: ExtractParams) -> ExtractParams:
    """The same thresholds with the reference's fit, for the fast == reference identity."""
    return dataclasses.replace(params, line_fit="l1")


def assert_same(a, b, *, lines: bool = True) -> None:
    """Two extractions agree exactly: every point array (order included), masks, ground and lines."""
    for name in ("rgb_left", "rgb_right", "depth_left", "depth_right", "left_points", "right_points"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype == np.int32, name
        np.testing.assert_array_equal(x, y, err_msg=name)
    for name in ("rgb_mask", "depth_mask", "panel_mask"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_array_equal(x, y, err_msg=name)
    assert a.ground_mm == b.ground_mm
    if lines:
        assert (a.left, a.right, a.left_fit, a.right_fit) == (b.left, b.right, b.left_fit, b.right_fit)
        assert a.reason == b.reason


# --- geometry against the drawn truth -------------------------------------------------
#
# Where the points of each branch must lie, from the algorithm's definition:
# - depth: the first panel pixel, whose centre is within 0.5 px of the drawn boundary;
# - RGB: the first white pixel (the white band's outer boundary, within 0.5 px) pushed
#   outward by the drawn contour (thickness 2: 1 px) and the 3-wide dilation (1 px), and,
#   for a tilted edge, by the 50-row dilation: row v takes the outermost pixel of rows
#   v-25..v+24, i.e. 25 or 24 rows times |tan(tilt)| further out.


def rgb_shift(side: int, tilt_deg: float) -> float:
    """Outward displacement (px, along u) of the RGB edge points predicted by the definition."""
    t = math.tan(math.radians(tilt_deg))
    rows = 25 if (t > 0) == (side < 0) else 24
    return 2.0 + rows * abs(t)


@pytest.mark.parametrize("impl", sorted(EXTRACTORS))
@pytest.mark.parametrize(("offset", "width"), [(0.0, 300.0), (-37.3, 260.5), (41.8, 340.2)])
def test_union_lines_match_drawn_edges(impl: str, offset: float, width: float) -> None:
    """Array along the v axis: the union's L1 fit lies between the two branches' edges.

    The RGB points are 2 px outside the boundary, the depth points on it, so the union
    line is within 2.5 px of the boundary (rasterisation adds up to 0.5 px), not 1.5 px.
    """
    rng = np.random.default_rng(1)
    s = Scene(tilt_deg=0.0, offset=offset, width=width)
    color, depth = draw(s, rng)
    e = extract(color, depth, ExtractParams.real(), impl=impl)
    assert e.ok, e.reason
    assert e.ground_mm == GROUND_MM
    for side, line in ((-1, e.left), (1, e.right)):
        assert abs(line.angle_deg() - 90.0) < 0.5
        outward = side * (line.u_at(H / 2) - s.u_at(side, H / 2))
        assert -0.5 <= outward <= 2.5


@pytest.mark.parametrize(
    ("tilt", "offset"), [(0.0, 0.0), (5.0, 0.25), (12.0, -25.0), (-10.0, 0.75), (-20.0, 30.0), (30.0, 10.0)]
)
def test_each_branch_matches_its_edge(tilt: float, offset: float) -> None:
    rng = np.random.default_rng(2)
    s = Scene(tilt_deg=tilt, offset=offset, width=280.0)
    color, depth = draw(s, rng)
    rgb_only = extract(color, None)
    depth_only = extract(np.full_like(color, 30), depth)  # no white at all: depth points only
    assert rgb_only.ok, rgb_only.reason
    assert depth_only.ok, depth_only.reason
    assert rgb_only.depth_left.size == 0
    assert depth_only.rgb_left.size == depth_only.rgb_right.size == 0
    expected_angle = 90.0 - tilt  # angle to the image horizontal (v points down)
    pairs = ((-1, rgb_only.left, depth_only.left), (1, rgb_only.right, depth_only.right))
    for side, rgb_line, depth_line in pairs:
        assert abs(rgb_line.angle_deg() - expected_angle) < 0.5
        assert abs(depth_line.angle_deg() - expected_angle) < 0.5
        boundary = s.u_at(side, H / 2)
        assert abs(depth_line.u_at(H / 2) - boundary) <= 1.0
        assert abs(rgb_line.u_at(H / 2) - (boundary + side * rgb_shift(side, tilt))) <= 1.0


# --- fast == reference, point for point ------------------------------------------------


def random_case(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray | None, ExtractParams]:
    """A random frame: geometry, missing edges, speckles, noise, missing or empty depth, size."""
    h, w = (
        (480, 640)
        if rng.random() < 0.7
        else [(240, 320), (481, 641), (150, 200), (360, 500)][rng.integers(4)]
    )
    tilt = rng.uniform(-40, 40) if rng.random() < 0.85 else rng.choice([-1, 1]) * rng.uniform(50, 85)
    s = Scene(
        tilt_deg=float(tilt),
        offset=float(rng.uniform(-0.4, 0.4) * w),
        width=float(rng.uniform(20, 0.8 * w)),
        band=float(rng.uniform(1, 8)),
        left_band=bool(rng.random() < 0.85),
        right_band=bool(rng.random() < 0.85),
        panel=bool(rng.random() < 0.9),
        h=h,
        w=w,
    )
    color, depth = draw(
        s, rng, noise=float(rng.choice([0.0, rng.uniform(0, 8)])), zeros=float(rng.uniform(0, 0.6))
    )
    for _ in range(int(rng.integers(0, 30))):  # white speckles and blobs around the area threshold
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        r = int(rng.integers(1, 25))
        cv2.ellipse(
            color,
            (x, y),
            (r, int(rng.integers(1, 25))),
            float(rng.uniform(0, 180)),
            0,
            360,
            (255, 255, 255),
            -1,
        )
    if rng.random() < 0.1:
        depth[:] = 0
    params = ExtractParams.real() if rng.random() < 0.5 else ExtractParams.sim()
    if rng.random() < 0.2:
        params = ExtractParams(robust_ground=False, area_min=float(rng.uniform(0, 2000)))
    if rng.random() < 0.25:  # other kernel sizes, even ones included: the band margins follow them
        params = ExtractParams.sim(
            dilate_width=int(rng.integers(1, 6)),
            dilate_height=int(rng.integers(1, 80)),
            close_size=int(rng.integers(1, 12)),
            contour_thickness=int(rng.integers(1, 4)),
        )
    return color, (None if rng.random() < 0.2 else depth), params


def test_fast_equals_reference_on_random_frames() -> None:
    rng = np.random.default_rng(20240612)
    fast = {}
    outcomes = set()
    for _ in range(80):
        color, depth, params = random_case(rng)
        ref = ReferenceExtractor(params)(color, depth)
        fx = fast.setdefault(params, FastExtractor(l1(params)))  # reused across sizes: buffers reallocate
        got = fx(color, depth)
        assert_same(ref, got)
        huber = FastExtractor(params)(color, depth)
        assert_same(ref, huber, lines=False)  # same points, its own fit
        for line in (huber.left_fit, huber.right_fit):
            if line is not None:
                assert line.vy >= 0.0 and math.isclose(math.hypot(line.vx, line.vy), 1.0, rel_tol=1e-12)
        outcomes.add((got.ok, depth is None, got.ground_mm is None, got.depth_left.size > 0))
    # the seeded cases cover lines found and not, RGB-only, and depth present with and without ground
    assert {o[0] for o in outcomes} == {True, False}
    assert {o[1] for o in outcomes} == {True, False}
    assert (False, True, False) in {o[1:] for o in outcomes}
    assert (False, False, True) in {o[1:] for o in outcomes}


def test_panel_threshold_is_the_panel_mask_along_any_centre_line() -> None:
    """``panel_upper_mm`` (what the replay tests per pixel) selects exactly ``panel_mask``'s pixels."""
    from pvreplay.pipeline.features import CentreLine, depth_along_centre_line

    rng = np.random.default_rng(21)
    for _ in range(40):
        color, depth, params = random_case(rng)
        if depth is None:
            continue
        depth = depth.copy()
        depth[rng.random(depth.shape) < 0.05] = 0  # holes
        for impl in (ReferenceExtractor(params), FastExtractor(params)):
            e = impl(color, depth)
            assert e.panel_upper_mm is not None and e.panel_mask is not None
            h, w = depth.shape
            for _ in range(5):
                angle = rng.uniform(-0.6, 0.6)
                centre = CentreLine(
                    u_o=float(rng.uniform(0, w)),
                    v_o=h / 2,
                    dx=math.sin(angle),
                    dy=math.cos(angle),
                    d_l1l2_px=50.0,
                )
                by_mask = depth_along_centre_line(depth, centre, e.panel_mask)
                by_threshold = depth_along_centre_line(depth, centre, panel_upper_mm=e.panel_upper_mm)
                assert by_mask == by_threshold


def test_parallel_fit_gives_the_same_lines() -> None:
    rng = np.random.default_rng(13)
    seq = FastExtractor(l1(ExtractParams.sim()), parallel_fit=False)
    par = FastExtractor(l1(ExtractParams.sim()), parallel_fit=True)
    try:
        for _ in range(6):
            color, depth, _ = random_case(rng)
            assert_same(seq(color, depth), par(color, depth))
    finally:
        par.close()


def test_read_only_inputs_and_pickled_extractor() -> None:
    """Decoded images may be read-only views of message buffers; workers may receive pickles."""
    rng = np.random.default_rng(14)
    color, depth = draw(Scene(tilt_deg=8.0), rng)
    expected = ReferenceExtractor()(color, depth)
    color.setflags(write=False)
    depth.setflags(write=False)
    fx = FastExtractor(l1(ExtractParams()), parallel_fit=True)
    fx(color, depth)  # buffers and helper thread exist before pickling
    clone = pickle.loads(pickle.dumps(fx))
    assert clone.params == fx.params and clone.parallel_fit is True
    assert_same(expected, clone(color, depth))
    assert_same(expected, ReferenceExtractor()(color, depth))
    fx.close()
    clone.close()


def test_scan_rows_matches_literal_scan() -> None:
    rng = np.random.default_rng(3)
    for w in (1, 2, 3, 7, 640, 641):
        mask = (rng.random((40, w)) < rng.uniform(0, 0.2)).astype(np.uint8) * 255
        mask[5] = 0  # a row with no hit
        if w > 1:
            mask[6, w // 2] = 255  # only the first right-half column
            mask[7, w // 2 - 1] = 255  # only the last left-half column
        full = np.zeros((60, w), np.uint8)
        full[10:50] = mask
        ref_l, ref_r = scan_rows_literal(full, range(10, 50))
        got_l, got_r = scan_rows(full[10:50], 10)
        np.testing.assert_array_equal(ref_l.reshape(-1, 2), got_l)
        np.testing.assert_array_equal(ref_r.reshape(-1, 2), got_r)


def test_dilated_scan_is_dilating_then_scanning() -> None:
    rng = np.random.default_rng(5)
    for _ in range(300):
        n, w = int(rng.integers(1, 90)), int(rng.integers(1, 200))
        kw, kh = int(rng.integers(1, 9)), int(rng.integers(1, 70))
        drawn = (rng.random((n, w)) < rng.uniform(0.0, 0.05)).astype(np.uint8)
        if rng.random() < 0.2:
            drawn[:] = 0
        lo = int(rng.integers(0, n))
        hi = int(rng.integers(lo, n + 1))
        kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (kw, kh))
        want_l, want_r = scan_rows(cv2.dilate(drawn * 255, kernel)[lo:hi], 7)
        got_l, got_r = dilated_scan(drawn, lo, hi, (kw, kh), 7)
        np.testing.assert_array_equal(
            got_l, want_l.reshape(-1, 2), err_msg=f"{n}x{w} k={kw}x{kh} [{lo},{hi})"
        )
        np.testing.assert_array_equal(
            got_r, want_r.reshape(-1, 2), err_msg=f"{n}x{w} k={kw}x{kh} [{lo},{hi})"
        )


def test_window_min_is_the_minimum_over_each_window() -> None:
    rng = np.random.default_rng(6)
    for _ in range(200):
        n, length = int(rng.integers(1, 60)), int(rng.integers(1, 30))
        before = int(rng.integers(0, length))
        values = rng.integers(0, 1000, size=(2, n)).astype(np.int32)
        want = np.array(
            [
                [row[max(0, i - before) : max(0, i - before + length)].min() for i in range(n)]
                for row in values
            ]
        )
        np.testing.assert_array_equal(window_min(values, length, before), want)


def test_results_do_not_alias_reused_buffers() -> None:
    rng = np.random.default_rng(4)
    fx = FastExtractor()
    c1, d1 = draw(Scene(offset=-30.0), rng)
    first = fx(c1, d1)
    kept = {
        k: getattr(first, k).copy()
        for k in ("rgb_left", "depth_right", "rgb_mask", "depth_mask", "panel_mask")
    }
    lazy = fx(c1, d1)  # its rgb_mask not read yet: made from the frame, not the buffers
    c2, d2 = draw(Scene(tilt_deg=20.0, offset=50.0, width=150.0), rng)
    fx(c2, d2)
    np.testing.assert_array_equal(lazy.rgb_mask, kept["rgb_mask"])
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(fx(c1, d1))).rgb_mask, kept["rgb_mask"])
    for k, v in kept.items():
        np.testing.assert_array_equal(getattr(first, k), v)
        assert not getattr(first, k).flags.writeable


# --- rules of Algorithm 3 --------------------------------------------------------------


@pytest.mark.parametrize("impl", sorted(EXTRACTORS))
def test_edge_outside_angle_bounds_gives_no_lines(impl: str) -> None:
    rng = np.random.default_rng(5)
    color, _ = draw(Scene(right_band=False, width=300.0, offset=-150.0), rng)  # left edge at u = 20
    # right half: a white band 30 deg from the horizontal, crossing rows 100..379
    pts = np.array([[330, 180], [630, 6], [630, 16], [330, 190]], np.int32)
    cv2.fillPoly(color, [pts], (255, 255, 255))
    e = extract(color, None, impl=impl)
    assert e.left_fit is not None and 45 <= e.left_fit.angle_deg() <= 135
    assert e.right_fit is not None
    assert not 45 <= e.right_fit.angle_deg() <= 135
    assert e.left is None and e.right is None
    assert not e.ok
    assert "right: angle" in e.reason


@pytest.mark.parametrize("impl", sorted(EXTRACTORS))
def test_one_edge_only_gives_no_lines(impl: str) -> None:
    rng = np.random.default_rng(6)
    color, depth = draw(Scene(right_band=False, width=900.0, offset=300.0), rng)  # right edge off the image
    e = extract(color, None, impl=impl)
    assert e.left_fit is not None
    assert e.right_fit is None
    assert e.left is None and e.right is None
    assert "right: fewer than 2 edge points" in e.reason
    # With depth, a panel running off the image gives a right "edge" on the last column:
    # the scan from the right edge hits at once (the authors' behaviour, kept).
    e = extract(color, depth, impl=impl)
    assert e.ok
    assert np.all(e.depth_right[:, 0] == W - 1)


@pytest.mark.parametrize("impl", sorted(EXTRACTORS))
def test_empty_frame(impl: str) -> None:
    rng = np.random.default_rng(7)
    color, depth = draw(Scene(panel=False), rng)
    e = extract(color, depth, impl=impl)
    assert not e.ok
    assert e.rgb_left.size == e.rgb_right.size == e.depth_left.size == e.depth_right.size == 0
    assert e.ground_mm == GROUND_MM
    assert not e.panel_mask.any() and not e.rgb_mask.any()


def strips_depth(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A frame whose panel covers the whole left ground strip (columns 15..69)."""
    s = Scene(offset=-100.0, width=420.0)  # left boundary at u = 10, right at u = 430
    color, depth = draw(s, rng, zeros=0.1)
    return color, depth


def panel_majority_depth(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The strips frame with every other right-strip column invalid: panel samples outnumber ground."""
    color, depth = strips_depth(rng)
    depth[15:200, W - 70 : W - 15 : 2] = 0
    return color, depth


def test_ground_rules_on_constructed_strips() -> None:
    rng = np.random.default_rng(8)
    _, depth = panel_majority_depth(rng)
    left, right = depth[15:200, 15:70], depth[15:200, W - 70 : W - 15]
    assert set(np.unique(left)) == {0, PANEL_MM} and set(np.unique(right)) == {0, GROUND_MM}
    assert np.count_nonzero(left) > 1.5 * np.count_nonzero(right)
    assert ground_distance_mm(depth, ExtractParams(robust_ground=False)) == PANEL_MM
    assert ground_distance_mm(depth, ExtractParams(robust_ground=True)) == GROUND_MM
    # one strip empty: the robust rule uses the other; both empty: no ground
    depth[15:200, W - 70 : W - 15] = 0
    assert ground_distance_mm(depth, ExtractParams()) == PANEL_MM
    depth[15:200, 15:70] = 0
    assert ground_distance_mm(depth, ExtractParams()) is None


def test_ground_strip_bounds_are_exact() -> None:
    """Rows 15..199, columns 15..69 and W-70..W-16, inclusive: nothing outside leaks in."""
    depth = np.full((H, W), 60000, np.uint16)
    depth[15:200, 15:70] = 0
    depth[15:200, W - 70 : W - 15] = 0
    for robust in (True, False):
        assert ground_distance_mm(depth, ExtractParams(robust_ground=robust)) is None
    depth[199, 69] = 2000  # last pixel of the left strip
    depth[15, W - 16] = 2500  # a corner of the right strip
    assert ground_distance_mm(depth, ExtractParams(robust_ground=True)) == 2500
    assert ground_distance_mm(depth, ExtractParams(robust_ground=False)) == 2250
    depth[15, W - 16] = 0
    depth[15, W - 70] = 2600  # the other side of the right strip
    assert ground_distance_mm(depth, ExtractParams(robust_ground=True)) == 2600


@pytest.mark.parametrize("impl", sorted(EXTRACTORS))
def test_robust_ground_keeps_the_depth_edges(impl: str) -> None:
    rng = np.random.default_rng(9)
    color, depth = panel_majority_depth(rng)
    dark = np.full_like(color, 30)
    pooled = extract(dark, depth, ExtractParams(robust_ground=False), impl=impl)
    robust = extract(dark, depth, ExtractParams(robust_ground=True), impl=impl)
    assert pooled.ground_mm == PANEL_MM  # the authors' rule mistakes the panel for the ground
    assert pooled.depth_right.size == 0 and not pooled.panel_mask.any()
    assert robust.ground_mm == GROUND_MM
    assert robust.depth_right.shape[0] == 185  # every depth row finds the right edge at u = 430
    assert np.all(np.abs(robust.depth_right[:, 0] - 430) <= 1)
    panel = robust.panel_mask > 0
    assert np.all(depth[panel] == PANEL_MM)
    assert np.array_equal(panel, depth == PANEL_MM)


@pytest.mark.parametrize("impl", sorted(EXTRACTORS))
def test_depth_none_uses_rgb_only(impl: str) -> None:
    rng = np.random.default_rng(10)
    color, depth = draw(Scene(offset=10.0), rng)
    e = extract(color, None, impl=impl)
    with_depth = extract(color, depth, impl=impl)
    assert e.ok
    assert e.ground_mm is None and e.depth_mask is None and e.panel_mask is None
    assert e.depth_left.size == e.depth_right.size == 0
    np.testing.assert_array_equal(e.left_points, with_depth.rgb_left)
    np.testing.assert_array_equal(e.rgb_mask, with_depth.rgb_mask)


@pytest.mark.parametrize("impl", sorted(EXTRACTORS))
def test_all_zero_depth(impl: str) -> None:
    rng = np.random.default_rng(11)
    color, _ = draw(Scene(offset=-10.0), rng)
    e = extract(color, np.zeros((H, W), np.uint16), impl=impl)
    assert e.ok
    assert e.ground_mm is None
    assert e.depth_left.size == e.depth_right.size == 0
    assert e.panel_mask is not None and not e.panel_mask.any()
    assert e.depth_mask is not None and not e.depth_mask.any()


def test_masks_cover_scanned_rows_only() -> None:
    rng = np.random.default_rng(12)
    color, depth = draw(Scene(), rng, zeros=0.0)
    e = extract(color, depth)
    assert e.rgb_mask[100:380].any() and not e.rgb_mask[:100].any() and not e.rgb_mask[380:].any()
    assert e.depth_mask[15:200].any() and not e.depth_mask[:15].any() and not e.depth_mask[200:].any()
    assert e.panel_mask[:15].any() and e.panel_mask[200:].any()  # whole image
    assert e.rgb_left[0, 1] == 100 and e.rgb_left[-1, 1] == 379
    assert e.depth_left[0, 1] == 15 and e.depth_left[-1, 1] == 199


# --- interface and bad input -----------------------------------------------------------


def test_presets_and_validation() -> None:
    real, sim = ExtractParams.real(), ExtractParams.sim()
    assert (real.v_min, real.s_max, real.area_min) == (250, 100, 800)
    assert (sim.v_min, sim.s_max, sim.area_min) == (200, 30, 40)
    assert ExtractParams.sim(robust_ground=False).robust_ground is False
    with pytest.raises(ConfigError, match="v_min"):
        ExtractParams(v_min=300)
    with pytest.raises(ConfigError, match="depth_row_stop"):
        ExtractParams(depth_row_start=20, depth_row_stop=10)
    with pytest.raises(ConfigError, match="line_fit"):
        ExtractParams(line_fit="l3")
    assert ExtractParams().line_fit == "huber"
    with pytest.raises(ConfigError, match="fast, reference"):
        make_extractor("quick")
    assert isinstance(make_extractor("reference"), ReferenceExtractor)
    assert isinstance(make_extractor(), FastExtractor)
    assert make_extractor("fast", parallel_fit=True).parallel_fit is True
    with pytest.raises(ConfigError, match="parallel_fit"):
        make_extractor("reference", parallel_fit=True)


@pytest.mark.parametrize("impl", sorted(EXTRACTORS))
def test_bad_images_are_input_errors(impl: str) -> None:
    color = np.zeros((H, W, 3), np.uint8)
    with pytest.raises(InputError, match="uint8"):
        extract(color.astype(np.float32), None, impl=impl)
    with pytest.raises(InputError, match="3 channels"):
        extract(np.zeros((H, W, 4), np.uint8), None, impl=impl)
    with pytest.raises(InputError, match="uint16"):
        extract(color, np.zeros((H, W), np.float32), impl=impl)
    with pytest.raises(InputError, match="aligned"):
        extract(color, np.zeros((H // 2, W // 2), np.uint16), impl=impl)


# --- frames from the simulator's renderer ----------------------------------------------


def test_rendered_frames_match_truth_and_agree() -> None:
    """Frames of the simulator (``pvreplay.sim``): fast == reference, centre line on the truth."""
    try:
        from pvreplay.settings.simulate import CameraConfig, NoiseConfig, SceneConfig
        from pvreplay.sim import truth
        from pvreplay.sim.camera import B_T_C, SensorNoise, intrinsics
        from pvreplay.sim.render import Renderer
        from pvreplay.sim.scene import build_scene
    except ImportError as exc:  # the renderer is developed in parallel
        pytest.skip(f"simulator not importable: {exc}")
    scene = build_scene(SceneConfig(), 1)
    k = intrinsics(CameraConfig())
    renderer = Renderer(scene, k)
    noise = SensorNoise(NoiseConfig(), k.width, k.height, 3)
    params = ExtractParams.sim()
    fast, huber, ref = FastExtractor(l1(params)), FastExtractor(params), ReferenceExtractor(params)
    height = scene.strips[0].height
    for x, y, yaw in ((5.0, 0.0, 0.0), (8.0, 0.25, 0.08), (12.0, -0.3, -0.1), (15.0, 0.1, 0.15)):
        state = np.array([x, y, height + 3.0, yaw, 0, 0, 0, 0])
        bgr, depth_m = renderer.render(state)
        color, depth = noise.color(bgr), noise.depth(depth_m)
        got = fast(color, depth)
        assert_same(ref(color, depth), got)
        robust = huber(color, depth)
        assert_same(got, robust, lines=False)
        f = dict(zip(truth.LABELS, truth.features(scene, state, k), strict=True))
        for ex in (got, robust):
            assert ex.ok, ex.reason
            centre_u = 0.5 * (ex.left.u_at(k.cy) + ex.right.u_at(k.cy))
            assert abs(centre_u - f["centre_u_px"]) <= 3.0
            # mean direction of the two edges against the truth theta (0 along the v axis)
            du, dv = ex.left.vx + ex.right.vx, ex.left.vy + ex.right.vy
            assert abs(math.atan2(du, dv) - f["theta_rad"]) <= 0.01
        camera_z = state[2] + B_T_C[2]  # looking straight down: depth of the ground = camera height
        assert abs(got.ground_mm - 1000 * (camera_z - scene.ground_z)) <= 40


@pytest.mark.parametrize("v_min, s_max", [(250, 100), (200, 30), (0, 0), (255, 255), (128, 7)])
def test_white_mask_is_the_hsv_threshold_on_every_colour(v_min: int, s_max: int) -> None:
    """The fast mask (``min >= M[max]``) against cv2's HSV conversion + ``inRange`` on all 2^24 colours."""
    codes = np.arange(1 << 24, dtype=np.uint32)
    bgr = np.stack([codes & 255, (codes >> 8) & 255, codes >> 16], axis=-1).astype(np.uint8)
    bgr = bgr.reshape(4096, 4096, 3)
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    truth = cv2.inRange(hsv, np.array([0, 0, v_min], np.uint8), np.array([180, s_max, 255], np.uint8))
    ex = FastExtractor(ExtractParams(v_min=v_min, s_max=s_max))
    assert ex._white_min is not None  # the exact shortcut applies to this cv2 (else: the HSV path)
    ex._allocate(*bgr.shape[:2])
    ex._white_mask(bgr)
    assert np.array_equal(ex._white, truth)
    hsv_path = FastExtractor(ExtractParams(v_min=v_min, s_max=s_max))
    hsv_path._white_min = None
    hsv_path._allocate(*bgr.shape[:2])
    hsv_path._white_mask(bgr)
    assert np.array_equal(hsv_path._white, truth)


def test_scan_rows_edge_shapes() -> None:
    """Empty bands and one-column bands give the literal scan's points (the 0/1 bool view path)."""
    rng = np.random.default_rng(4)
    for n, width in ((0, 10), (5, 0), (7, 1), (6, 2), (9, 3)):
        full = np.zeros((n + 4, width), np.uint8)
        full[2 : 2 + n] = (rng.random((n, width)) < 0.4) * np.uint8(rng.integers(1, 256))
        ref_l, ref_r = scan_rows_literal(full, range(2, 2 + n))
        got_l, got_r = scan_rows(full[2 : 2 + n], 2)
        np.testing.assert_array_equal(got_l, np.asarray(ref_l, np.int32).reshape(-1, 2))
        np.testing.assert_array_equal(got_r, np.asarray(ref_r, np.int32).reshape(-1, 2))


def test_nonzero_median_is_numpys_median_of_the_nonzero_depths() -> None:
    from pvreplay.pipeline.extract_common import _nonzero_median

    rng = np.random.default_rng(22)
    for _ in range(300):
        n = int(rng.integers(1, 400))
        values = rng.integers(1, 9000, size=n).astype(np.uint16)
        values[rng.random(n) < rng.uniform(0.0, 1.0)] = 0
        nonzero = values[values > 0]
        want = None if nonzero.size == 0 else float(np.median(nonzero))
        assert _nonzero_median(values.copy()) == want
