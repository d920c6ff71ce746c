"""Closed-loop benchmark: frames per second of one flight per core, and a closed-loop sweep's wall time.

A closed-loop flight costs per frame: the render of colour and depth (with sensor noise), the
extractor, the filter, the servo law and the NMPC, and the UAV model between frames. Two numbers:

* ``frames_per_s``: frames per wall second of one 30 fps flight in this process (one core),
  and ``frames_per_cpu_s`` per second of this process's CPU time (what the flight costs on a
  core of its own, when others share the machine), with the share spent rendering
  (``render_share``); the first flight, which builds the compiled NMPC, is not timed;
* ``sweep_s``: ``pvreplay sweep --closed-loop`` over ``--combos`` combinations (``servo.K``
  gains) x ``--scenarios`` scenarios x ``--duration`` s at 30 fps with ``--workers``, beside
  ``serial_s``, the same flights one after the other in this process (``fly``), and the ratio.
  The issue's size is 8 x 4 x 10 s; on a machine shared with others, pass a smaller one.

    python benchmarks/bench_closed_loop.py --json
    python benchmarks/bench_closed_loop.py --json --combos 2 --scenarios 2 --duration 5
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

BASE_SIM = '[camera]\npreset = "webots"\n[flight]\nfps = 30\n'


def _scenarios(n: int, duration: float) -> str:
    out = []
    for i in range(n):
        side = 1 if i % 2 == 0 else -1
        out.append(
            f'[[scenario]]\nname = "s{i}"\nlateral_offset_m = {0.2 * side * (1 + i // 2)}\n'
            f"yaw_offset_deg = {5.0 * side}\nstart_along_m = 3.0\nduration_s = {duration}\n"
            f"seeds = [{i + 1}]\n"
        )
        if i % 2 == 1:
            out.append('[scenario.disturbance]\nwind_mps = [1.0, 1.5, 0.0]\nturbulence = "light"\n'
                       "turbulence_wind_6m_mps = 3.0\ncamera_latency_s = 0.03\n")  # fmt: skip
    return "\n".join(out)


def _grid(n: int) -> str:
    gains = [[150 + 50 * i, 0.5 + 0.05 * i] for i in range(n)]
    return f"servo.K = {json.dumps(gains)}\n"


def one_flight(duration: float) -> dict[str, Any]:
    """Frames per second of one flight (after an untimed warm-up flight)."""
    from pvreplay.settings.simulate import load_sim_config
    from pvreplay.sim.engine import Simulation, fly

    over = {"flight.mode": "closed-loop", "camera.preset": "webots", "flight.fps": 30,
            "flight.start_along_m": 3.0, "flight.lateral_offset_m": 0.3}  # fmt: skip
    fly(load_sim_config(overrides={**over, "flight.duration_s": 1.0}))
    cfg = load_sim_config(overrides={**over, "flight.duration_s": duration})
    t0, c0 = time.perf_counter(), time.process_time()
    sim = Simulation(cfg)
    frames = sum(1 for ev in sim.events() if getattr(ev, "step", None) is not None)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {
        "frames": frames,
        "wall_s": wall,
        "cpu_s": cpu,
        "frames_per_s": frames / wall,
        "frames_per_cpu_s": frames / cpu,
        "render_share": sim.render_s / wall,
    }


def sweep_vs_serial(combos: int, scenarios: int, duration: float, workers: int) -> dict[str, Any]:
    from pvreplay.commands.sweep_closed import sweep_closed
    from pvreplay.settings.simulate import load_sim_config
    from pvreplay.sim.engine import fly

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "grid.toml").write_text(_grid(combos))
        (d / "scen.toml").write_text(_scenarios(scenarios, duration))
        (d / "sim.toml").write_text(BASE_SIM)
        t0 = time.perf_counter()
        res = sweep_closed(
            d / "grid.toml", d / "scen.toml", d / "out", sim_config=d / "sim.toml", workers=workers
        )
        sweep_s = time.perf_counter() - t0
        tomls = sorted((d / "out" / "flights").rglob("*.toml"))
        t0, c0 = time.perf_counter(), time.process_time()
        for p in tomls:
            fly(load_sim_config(p))
        serial_s, serial_cpu = time.perf_counter() - t0, time.process_time() - c0
    return {
        "combos": combos, "scenarios": scenarios, "duration_s": duration, "fps": 30,
        "flights": len(res.rows), "workers": workers, "sweep_s": sweep_s, "serial_s": serial_s,
        "serial_cpu_s": serial_cpu, "speedup": serial_s / sweep_s,
    }  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--combos", type=int, default=8)
    ap.add_argument("--scenarios", type=int, default=4)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--no-sweep", action="store_true", help="only the one-flight frames/s")
    args = ap.parse_args()
    out: dict[str, Any] = {"cores": os.cpu_count(), "one_flight": one_flight(args.duration)}
    if not args.no_sweep:
        out["sweep"] = sweep_vs_serial(args.combos, args.scenarios, args.duration, args.workers)
    print(json.dumps(out, indent=1) if args.json else out)


if __name__ == "__main__":
    main()
