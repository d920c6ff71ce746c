"""Simulator speed: render frames/s at 640x480 and end-to-end simulate frames/s.

Usage: ``python benchmarks/bench_sim.py [--json] [--frames N] [--repeats R]``.
Reports medians over repeats. The baseline measured in the same run is a plain
per-pixel numpy gather of a full 640x480x3 image (``atlas[index]``), the floor any
texture-lookup renderer pays, so the ratio shows how far the renderer is above it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from pvreplay.commands.simulate import simulate
from pvreplay.settings.simulate import load_sim_config
from pvreplay.sim.camera import SensorNoise, intrinsics
from pvreplay.sim.render import Renderer
from pvreplay.sim.scene import build_scene


def _render_fps(frames: int, preset: str, noise: bool) -> float:
    cfg = load_sim_config(None, {"camera.preset": preset})
    scene = build_scene(cfg.scene, 0)
    k = intrinsics(cfg.camera)
    r = Renderer(scene, k)
    nz = SensorNoise(cfg.noise, k.width, k.height, 0)
    states = [
        np.array([5.0 + 0.03 * i, 0.2 * np.sin(i / 9), 4.3, 0.2 * np.sin(i / 13), 0, 0, 0, 0])
        for i in range(frames)
    ]
    t0 = time.perf_counter()
    for s in states:
        bgr, d = r.render(s)
        if noise:
            nz.color(bgr)
            nz.depth(d)
    return frames / (time.perf_counter() - t0)


def _gather_fps(frames: int) -> float:
    rng = np.random.default_rng(0)
    atlas = rng.integers(0, 255, (2_700_000, 3), dtype=np.uint8)
    index = rng.integers(0, atlas.shape[0], (480, 640), dtype=np.int32)
    t0 = time.perf_counter()
    for _ in range(frames):
        atlas[index]
    return frames / (time.perf_counter() - t0)


def _simulate_fps(fmt: str, compress: bool, duration: float) -> float:
    cfg = load_sim_config(
        None, {"flight.duration_s": duration, "flight.fps": 30, "output.compress": compress}
    )
    with tempfile.TemporaryDirectory() as tmp:
        res = simulate(cfg, Path(tmp) / "out", fmt)
        return res.frames_per_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--duration", type=float, default=4.0, help="simulated seconds per end-to-end run")
    a = ap.parse_args()

    def med(f, *args) -> float:  # type: ignore[no-untyped-def]
        return statistics.median(f(*args) for _ in range(a.repeats))

    res = {
        "resolution": "640x480",
        "baseline_gather_fps": med(_gather_fps, a.frames),
        "render_fps_d435i": med(_render_fps, a.frames, "d435i", False),
        "render_fps_webots": med(_render_fps, a.frames, "webots", False),
        "render_plus_noise_fps": med(_render_fps, a.frames, "d435i", True),
        "simulate_fps_mcap_compressed": med(_simulate_fps, "mcap", True, a.duration),
        "simulate_fps_mcap_raw": med(_simulate_fps, "mcap", False, a.duration),
        "simulate_fps_ros1_compressed": med(_simulate_fps, "ros1", True, a.duration),
    }
    res["render_vs_gather_ratio"] = res["render_fps_d435i"] / res["baseline_gather_fps"]
    if a.json:
        print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in res.items()}, indent=2))
    else:
        for key, value in res.items():
            print(f"{key:32s} {value:.1f}" if isinstance(value, float) else f"{key:32s} {value}")


if __name__ == "__main__":
    main()
