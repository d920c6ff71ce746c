"""``huber`` against ``l1`` on simulated frames with truth, clean and with outlier edge points.

DESIGN step 1 ("Line fit"): the ``huber`` fit must be no less accurate against truth than the
authors' ``l1``. Frames are rendered by the simulator (``pvreplay.sim``) along a flight with
lateral and yaw excursions; the truth is its exact projection of the array centre line
(``sim.truth``). Both fits see the same points of the same extraction, and ``(r, theta)`` come
from DESIGN steps 3-4 on the unfiltered lines. The margin is the issue's: the median and the
95th percentile of each error with ``huber`` at most 5 % above ``l1``'s.

Outliers are made in the frames before extraction, as real footage has them: white blobs
stuck to the outside of the white frame over a few rows (a broken RGB mask: those rows' first
hit jumps outwards by up to the blob's width), and holes punched in the depth image across a
panel edge (those rows' first panel pixel jumps inwards).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from pvreplay.pipeline.extract import ExtractParams, FastExtractor
from pvreplay.pipeline.extract_fit import FITS
from pvreplay.pipeline.features import features_from_lines

MARGIN = 1.05
FRAMES = 48


def _corrupt(
    color: np.ndarray, depth: np.ndarray, left_u: float, right_u: float, rng: np.random.Generator
) -> None:
    """Blobs outside both white frames and depth holes across both edges, at random rows."""
    h = color.shape[0]
    for u, out in ((left_u, -1), (right_u, 1)):
        for _ in range(int(rng.integers(0, 2)) + 1):
            v = int(rng.integers(110, h - 130))
            width = int(rng.integers(8, 30))
            x0 = round(u + out * 3)
            x1 = x0 + out * width
            cv2.rectangle(
                color, (min(x0, x1), v), (max(x0, x1), v + int(rng.integers(4, 10))), (255, 255, 255), -1
            )
        for _ in range(2):
            v = int(rng.integers(20, 180))
            x = round(u - out * int(rng.integers(0, 12)))
            depth[v : v + int(rng.integers(3, 12)), max(0, x - 15) : x + 15] = 0


def _errors(corrupt: bool) -> dict[str, np.ndarray]:
    try:
        from pvreplay.settings.simulate import CameraConfig, NoiseConfig, SceneConfig
        from pvreplay.sim import truth
        from pvreplay.sim.camera import SensorNoise, intrinsics
        from pvreplay.sim.render import Renderer
        from pvreplay.sim.scene import build_scene
    except ImportError as exc:  # the renderer is developed in parallel
        pytest.skip(f"simulator not importable: {exc}")
    rng = np.random.default_rng(7 if corrupt else 8)
    scene = build_scene(SceneConfig(), 1)
    k = intrinsics(CameraConfig())
    renderer = Renderer(scene, k)
    noise = SensorNoise(NoiseConfig(), k.width, k.height, 5)
    extractor = FastExtractor(ExtractParams.sim())
    height = scene.strips[0].height
    errs: dict[str, list[tuple[float, float]]] = {name: [] for name in ("huber", "l1")}
    anchor = (k.height - 1) / 2.0
    for i in range(FRAMES):
        x = 4.0 + 0.5 * i
        state = np.array(
            [
                x,
                0.35 * math.sin(0.7 * i),
                height + 3.0 + 0.3 * math.sin(0.3 * i),
                0.15 * math.sin(0.45 * i),
                0,
                0,
                0,
                0,
            ]
        )
        bgr, depth_m = renderer.render(state)
        color, depth = noise.color(bgr), noise.depth(depth_m)
        f = dict(zip(truth.LABELS, truth.features(scene, state, k), strict=True))
        if corrupt:
            lu = f["left_x0"] + (k.cy - f["left_y0"]) * f["left_vx"] / f["left_vy"]
            ru = f["right_x0"] + (k.cy - f["right_y0"]) * f["right_vx"] / f["right_vy"]
            _corrupt(color, depth, lu, ru, rng)
        ex = extractor(color, depth)
        assert ex.left_fit is not None and ex.right_fit is not None, ex.reason
        for name, rows in errs.items():
            left = FITS[name](ex.left_points, 0.01, 0.01)
            right = FITS[name](ex.right_points, 0.01, 0.01)
            assert left is not None and right is not None
            feats = features_from_lines(left.anchored(anchor), right.anchored(anchor), k, d_desired_px=None)
            rows.append((abs(feats.r - f["r_px"]), abs(feats.theta - f["theta_rad"])))
    return {name: np.array(v) for name, v in errs.items()}


@pytest.mark.parametrize("corrupt", [False, True], ids=["clean", "outliers"])
def test_huber_is_no_less_accurate_than_l1(corrupt: bool) -> None:
    errs = _errors(corrupt)
    for col, label in ((0, "r"), (1, "theta")):
        for stat, q in (("median", 50), ("p95", 95)):
            huber = float(np.percentile(errs["huber"][:, col], q))
            l1 = float(np.percentile(errs["l1"][:, col], q))
            assert huber <= MARGIN * l1, f"{label} {stat}: huber {huber:.4g} > {MARGIN} x l1 {l1:.4g}"
