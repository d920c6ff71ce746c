"""Extractor benchmark: ``fast`` against ``reference`` (paper Alg. 3) on the same 640x480 frames.

Frames are rendered by the simulator (``pvreplay.sim``, with sensor noise) along a short
pass over the array with lateral and yaw excursions, or drawn with cv2 when the simulator
is not importable. Every repeat times, frame by frame and in turn, ``reference``, ``fast``
(its defaults: the ``huber`` line fit), ``fast`` with ``line_fit = l1`` (``fast_l1``: fits in
parallel when cv2 uses more than one thread) and with ``parallel_fit=False`` as well, and
each line fit of ``extract.line_fit`` on that frame's two point sets (``fit_ms``), so all of
them see the same machine state. Medians of per-frame times, in ms; ``ratio`` is
``reference_ms / fast_ms``. ``fast_without_fit_ms`` is the median of (sequential ``l1`` fast -
``l1`` fit): the part the two implementations differ in. The whole set is run with cv2's default
thread count and again with ``cv2.setNumThreads(1)`` (``threads_1``).

    python benchmarks/bench_extract.py --json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import time
from collections.abc import Callable

import cv2
import numpy as np

from pvreplay.pipeline.extract import ExtractParams, FastExtractor, ReferenceExtractor
from pvreplay.pipeline.extract_fit import FITS, fit_huber_pair

Frames = list[tuple[np.ndarray, np.ndarray]]


def rendered_frames(n: int) -> Frames:
    """Noisy simulator frames at 3 m over the array, sweeping lateral offset and yaw."""
    from pvreplay.settings.simulate import CameraConfig, NoiseConfig, SceneConfig
    from pvreplay.sim.camera import SensorNoise, intrinsics
    from pvreplay.sim.render import Renderer
    from pvreplay.sim.scene import build_scene

    scene = build_scene(SceneConfig(), 1)
    k = intrinsics(CameraConfig())
    renderer = Renderer(scene, k)
    noise = SensorNoise(NoiseConfig(), k.width, k.height, 7)
    z = scene.strips[0].height + 3.0
    frames = []
    for i in range(n):
        s = i / max(1, n - 1)
        state = np.array([4.0 + 20.0 * s, 0.4 * math.sin(6.0 * s), z, 0.15 * math.sin(4.0 * s), 0, 0, 0, 0])
        bgr, depth_m = renderer.render(state)
        frames.append((noise.color(bgr), noise.depth(depth_m)))
    return frames


def drawn_frames(n: int) -> Frames:
    """A dark ground and a dark-blue strip 400 px wide with white frames, panel depth 1.8 m, ground 3.1 m."""
    rng = np.random.default_rng(0)
    frames = []
    for i in range(n):
        a = math.radians(10.0 * math.sin(i))
        d, nrm = np.array([math.sin(a), math.cos(a)]), np.array([math.cos(a), -math.sin(a)])
        c = np.array([320.0 + 40.0 * math.cos(i), 240.0])

        def quad(s0: float, s1: float, c=c, d=d, nrm=nrm) -> np.ndarray:
            a, b = c - 900 * d, c + 900 * d
            pts = [a + s0 * nrm, a + s1 * nrm, b + s1 * nrm, b + s0 * nrm]
            return np.round(np.array(pts) * 16).astype(np.int32)

        color = np.empty((480, 640, 3), np.uint8)
        color[:] = (30, 38, 34)
        depth = np.full((480, 640), 3100, np.uint16)
        cv2.fillPoly(color, [quad(-200, 200)], (120, 45, 15), cv2.LINE_8, 4)
        cv2.fillPoly(depth, [quad(-200, 200)], 1800, cv2.LINE_8, 4)
        for s0, s1 in ((-200, -194), (194, 200)):
            cv2.fillPoly(color, [quad(s0, s1)], (255, 255, 255), cv2.LINE_8, 4)
        color = cv2.add(color, rng.integers(0, 4, color.shape, dtype=np.uint8))
        depth[rng.random(depth.shape) < 0.03] = 0
        frames.append((color, depth))
    return frames


def _timed(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter_ns()
    fn()
    return (time.perf_counter_ns() - t0) / 1e6


def measure(frames: Frames, params: ExtractParams, repeats: int) -> dict[str, float]:
    """Medians (ms) of interleaved per-frame timings of every variant."""
    l1 = dataclasses.replace(params, line_fit="l1")
    ref, fast, fast_l1 = ReferenceExtractor(params), FastExtractor(params), FastExtractor(l1)
    seq = FastExtractor(l1, parallel_fit=False)
    for color, depth in frames[:2]:  # warm-up: buffers, thread, cv2 caches
        fast(color, depth)
        fast_l1(color, depth)
        seq(color, depth)
    points = []
    for color, depth in frames:
        e = fast(color, depth)
        points.append((e.left_points, e.right_points))
    pairs = {name: (lambda a, b, f=fit: (f(a, 0.01, 0.01), f(b, 0.01, 0.01))) for name, fit in FITS.items()}
    pairs["huber"] = fit_huber_pair  # as the fast extractor calls it
    t: dict[str, list[float]] = {"reference": [], "fast": [], "fast_l1": [], "sequential": [], "no_fit": []}
    fit_t: dict[str, list[float]] = {name: [] for name in pairs}
    for _ in range(repeats):
        for (color, depth), (left, right) in zip(frames, points, strict=True):
            t["reference"].append(_timed(lambda c=color, d=depth: ref(c, d)))
            t["fast"].append(_timed(lambda c=color, d=depth: fast(c, d)))
            t["fast_l1"].append(_timed(lambda c=color, d=depth: fast_l1(c, d)))
            t["sequential"].append(_timed(lambda c=color, d=depth: seq(c, d)))
            for name, pair in pairs.items():
                fit_t[name].append(_timed(lambda a=left, b=right, f=pair: f(a, b)))
            t["no_fit"].append(t["sequential"][-1] - fit_t["l1"][-1])
    fast_l1.close()
    med = {k: statistics.median(v) for k, v in t.items()}
    return {
        "fast_ms": round(med["fast"], 4),
        "reference_ms": round(med["reference"], 4),
        "ratio": round(med["reference"] / med["fast"], 2),
        "fast_l1_ms": round(med["fast_l1"], 4),
        "fast_l1_sequential_fit_ms": round(med["sequential"], 4),
        "ratio_l1_sequential_fit": round(med["reference"] / med["sequential"], 2),
        "fit_ms": {name: round(statistics.median(v), 4) for name, v in fit_t.items()},
        "fast_without_fit_ms": round(med["no_fit"], 4),
        "points_per_side": statistics.median(len(p) for pair in points for p in pair),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--source", choices=("auto", "sim", "drawn"), default="auto")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()

    source = args.source
    if source in ("auto", "sim"):
        try:
            frames = rendered_frames(args.frames)
            source, params = "sim", ExtractParams.sim()
        except ImportError:
            if source == "sim":
                raise
            source = "drawn"
    if source == "drawn":
        frames, params = drawn_frames(args.frames), ExtractParams.real()

    default_threads = cv2.getNumThreads()
    result: dict[str, object] = measure(frames, params, args.repeats)
    cv2.setNumThreads(1)
    result["threads_1"] = measure(frames, params, args.repeats)
    cv2.setNumThreads(default_threads)
    result.update(
        source=source,
        frames=len(frames),
        repeats=args.repeats,
        cv2_threads=default_threads,
        size="640x480",
    )
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:>22}: {value}")


if __name__ == "__main__":
    main()
