"""Renderer and truth: checked against an independent pinhole projection and DESIGN step 1 thresholds."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from pvreplay.settings.simulate import CameraConfig, NoiseConfig, SceneConfig, SimConfig
from pvreplay.sim.camera import SensorNoise, intrinsics
from pvreplay.sim.render import Renderer
from pvreplay.sim.scene import build_scene
from pvreplay.sim.truth import LABELS, features

B_R_C = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
B_T_C = np.array([0.11, 0.0325, -0.03])

STATES = [
    np.array([10.0, 0.0, 4.3, 0.0, 0, 0, 0, 0]),
    np.array([12.3, 0.35, 4.0, 0.2, 0, 0, 0, 0]),
    np.array([20.0, -0.4, 4.8, -0.3, 0, 0, 0, 0]),
]


def _project(points_w: np.ndarray, state: np.ndarray, k) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Independent pinhole projection (world -> pixels) from DESIGN's extrinsics."""
    c, s = math.cos(state[3]), math.sin(state[3])
    R_wb = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    R_wc = R_wb @ B_R_C
    C = state[:3] + R_wb @ B_T_C
    pc = (points_w - C) @ R_wc
    return np.stack([k.fx * pc[:, 0] / pc[:, 2] + k.cx, k.fy * pc[:, 1] / pc[:, 2] + k.cy], axis=1)


def _line_of(points_w: np.ndarray, state: np.ndarray, k):  # type: ignore[no-untyped-def]
    """(u(v) slope, intercept) of the projected points, fitted by least squares."""
    uv = _project(points_w, state, k)
    return np.polyfit(uv[:, 1], uv[:, 0], 1)


@pytest.fixture(scope="module", params=["d435i", "webots"])
def setup(request):  # type: ignore[no-untyped-def]
    cfg = SimConfig(camera=CameraConfig(preset=request.param))
    scene = build_scene(cfg.scene, 1)
    k = intrinsics(cfg.camera)
    return cfg, scene, k, Renderer(scene, k)


@pytest.mark.parametrize("state", STATES)
def test_truth_features_equal_independent_projection(setup, state) -> None:  # type: ignore[no-untyped-def]
    cfg, scene, k, _ = setup
    f = dict(zip(LABELS, features(scene, state, k), strict=True))
    sc = cfg.scene
    xs = np.linspace(state[0] - 1.0, state[0] + 1.0, 9)
    h = sc.surface_height_m
    slope, icpt = _line_of(np.stack([xs, np.zeros_like(xs), np.full_like(xs, h)], 1), state, k)
    # direction (du, dv) = (slope, 1) has dv > 0: theta = atan2(du, dv)
    theta = math.atan2(slope, 1.0)
    u_c = slope * k.cy + icpt
    r = (u_c - k.cx) * math.cos(theta) - 0.0 * math.sin(theta)
    assert f["theta_rad"] == pytest.approx(theta, abs=1e-9)
    assert f["r_px"] == pytest.approx(r, abs=1e-6)
    assert f["centre_u_px"] == pytest.approx(u_c, abs=1e-6)
    for side, y in (("left", sc.panel_width_m / 2), ("right", -sc.panel_width_m / 2)):
        # body y (left of the heading) maps to image -u: the array's +y edge is the image's left line
        sl, ic = _line_of(np.stack([xs, np.full_like(xs, y), np.full_like(xs, h)], 1), state, k)
        norm = math.hypot(sl, 1.0)
        assert f[f"{side}_vx"] == pytest.approx(sl / norm, abs=1e-9)
        assert f[f"{side}_vy"] == pytest.approx(1.0 / norm, abs=1e-9)
        assert f[f"{side}_x0"] == pytest.approx(sl * k.cy + ic, abs=1e-6)
        assert f[f"{side}_y0"] == pytest.approx(k.cy)
    assert f["height_over_array_m"] == pytest.approx(state[2] - h)
    assert f["in_view"] == 1.0


def _first_set(mask_row: np.ndarray, from_left: bool) -> int:
    idx = np.flatnonzero(mask_row)
    return int(idx[0] if from_left else idx[-1])


@pytest.mark.parametrize("thresholds", [(200, 30), (250, 100)])
@pytest.mark.parametrize("state", STATES)
def test_white_edges_pass_hsv_thresholds_at_the_true_lines(setup, state, thresholds) -> None:  # type: ignore[no-untyped-def]
    cfg, scene, k, renderer = setup
    noise = SensorNoise(cfg.noise, k.width, k.height, seed=3)
    bgr, _ = renderer.render(state)
    bgr = noise.color(bgr)
    v_min, s_max = thresholds
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    white = cv2.inRange(hsv, (0, 0, v_min), (180, s_max, 255)) > 0
    f = dict(zip(LABELS, features(scene, state, k), strict=True))
    frame_px = cfg.scene.frame_width_m * k.fx / f["depth_to_array_m"]
    tol = 1.5 + 2 * math.ceil(cfg.noise.color_sigma)
    checked = 0
    for v in range(100, k.height - 100, 7):
        row = white[v]
        if not row.any():
            continue  # a panel gap crosses this row
        u_left = f["left_x0"] + (v - f["left_y0"]) * f["left_vx"] / f["left_vy"]
        u_right = f["right_x0"] + (v - f["right_y0"]) * f["right_vx"] / f["right_vy"]
        # where the frame is present on this row (not cut by a 2 cm panel gap), the scan
        # from the image border finds it at the true line
        if 2 <= u_left < k.width - 3 and row[round(u_left + 1)]:
            assert abs(_first_set(row, True) - u_left) <= 1.5, v
        if 3 <= u_right < k.width - 2 and row[round(u_right - 1)]:
            assert abs(_first_set(row, False) - u_right) <= 1.5, v
        # nothing else is white: every white pixel lies within the frame width of an edge
        cols = np.flatnonzero(row)
        near = np.minimum(np.abs(cols - u_left), np.abs(cols - u_right))
        assert near.max() <= frame_px / min(1.0, abs(f["left_vy"])) + tol
        checked += 1
    assert checked > 20


@pytest.mark.parametrize("state", STATES)
def test_panels_pass_the_depth_threshold_and_ground_does_not(setup, state) -> None:  # type: ignore[no-untyped-def]
    cfg, scene, k, renderer = setup
    noise = SensorNoise(cfg.noise, k.width, k.height, seed=5)
    _, depth_m = renderer.render(state)
    mm = noise.depth(depth_m)
    # DESIGN's robust rule: the larger of the two side-strip medians
    sides = [mm[15:200, 15:70], mm[15:200, k.width - 70 : k.width - 15]]
    ground = max(np.median(side[side > 0]) for side in sides)
    z_cam = state[2] + B_T_C[2]
    step = z_cam**2 / (cfg.noise.depth_focal_px * cfg.noise.depth_baseline_m) * cfg.noise.depth_subpixel
    assert ground == pytest.approx(z_cam * 1000, abs=1000 * step + 10)
    f = dict(zip(LABELS, features(scene, state, k), strict=True))
    v = np.arange(k.height)[:, None]
    u = np.arange(k.width)[None, :]
    u_left = f["left_x0"] + (v - k.cy) * f["left_vx"] / f["left_vy"]
    u_right = f["right_x0"] + (v - k.cy) * f["right_vx"] / f["right_vy"]
    inside = (u > u_left + 3) & (u < u_right - 3)
    outside = (u < u_left - 3) | (u > u_right + 3)
    panel = (mm > 0) & (mm < ground - 1000)
    valid = mm > 0
    # panels: all valid pixels inside the edges except the ground seen through the 2 cm gaps
    assert panel[inside & valid].mean() > 0.97
    assert not panel[outside & valid].any()
    assert (mm == 0).mean() < 0.01


def test_depth_noise_grows_with_z_squared() -> None:
    cfg = NoiseConfig(depth_noise_block_px=1, depth_dropout=0.0, depth_edge_dropout=0.0, depth_subpixel=0.0)
    noise = SensorNoise(cfg, 640, 480, seed=0)
    for z, sigma in ((1.5, 0.0025), (3.0, 0.01)):
        mm = noise.depth(np.full((480, 640), z, np.float32)).astype(float)
        assert mm.mean() == pytest.approx(z * 1000, abs=0.5)
        assert mm.std() == pytest.approx(sigma * 1000, rel=0.1, abs=0.3)


def test_tilted_panels_depth_matches_plane_geometry() -> None:
    sc = SceneConfig(tilt_deg=20.0)
    cfg = SimConfig(scene=sc, noise=dataclasses.replace(NoiseConfig(), color_sigma=0.0))
    scene = build_scene(sc, 0)
    k = intrinsics(cfg.camera)
    state = STATES[0]
    _, depth = Renderer(scene, k).render(state)
    # independent: plane through the centre line, rotated 20 deg about world x (left side up)
    c, s = math.cos(state[3]), math.sin(state[3])
    R_wb = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    C = state[:3] + R_wb @ B_T_C
    R_wc = R_wb @ B_R_C
    n = np.array([0.0, -math.sin(math.radians(20)), math.cos(math.radians(20))])
    for u, v in ((320, 240), (250, 100), (400, 380)):
        d_c = np.array([(u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0])
        d_w = R_wc @ d_c
        t = n @ (np.array([0, 0, sc.surface_height_m]) - C) / (n @ d_w)
        assert depth[v, u] == pytest.approx(t, abs=1e-4)


def test_scene_is_deterministic_and_options_change_it() -> None:
    a = build_scene(SceneConfig(glare=True, curve_deg=15.0, gap_at_panel=10, gap_panels=2), 4)
    b = build_scene(SceneConfig(glare=True, curve_deg=15.0, gap_at_panel=10, gap_panels=2), 4)
    assert len(a.strips) == len(b.strips) > 1
    for sa, sb in zip(a.strips, b.strips, strict=True):
        assert np.array_equal(sa.texture, sb.texture) and np.array_equal(sa.hole, sb.hole)
    assert np.array_equal(a.ground, b.ground)
    second = build_scene(SceneConfig(second_array=True), 4)
    assert {s.array_index for s in second.strips} == {0, 1}
    # the curve turns the last strip by the full angle
    assert math.degrees(a.strips[-1].heading) == pytest.approx(15.0)
