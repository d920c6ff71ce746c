"""Sweep benchmark: a sweep against the separate ``run``s it replaces, and 1 against 2 workers.

Logs: ``--logs`` copies of the bundled inspection sample (``data/samples/inspection.mcap``,
150 frames), or, without it, of a flight of the same length simulated into a temporary
folder. Grid: 8 combinations of servo and NMPC keys only (``servo.K``, ``servo.vx_max``,
``nmpc.R``), so one decoding and one extraction per log feed all eight.

* ``runs_s``: the 8 x ``--logs`` separate ``run_log`` calls in this process, one after the
  other (each writes its ``frames.csv``, ``summary.json`` and plots, as ``pvreplay run``);
* ``sweep_s``: ``pvreplay sweep`` of the same pairs with one worker, ``sweep2_s`` with two
  worker processes (both write every pair's ``frames.csv`` too);
* ``speedup_vs_runs`` = ``runs_s / sweep_s`` (target >= 3), ``workers_speedup`` =
  ``sweep_s / sweep2_s`` (target >= 1.7; needs two free cores).

Medians over ``--repeat`` rounds, each measured in the same process run.

    python benchmarks/bench_sweep.py --json
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's pvreplay, also in the spawned workers
SAMPLE = REPO / "data" / "samples" / "inspection.mcap"
GRID = """
servo.K = [[150, 0.5], [300, 0.8]]
servo.vx_max = [0.5, 0.8]
nmpc.R = [[1.4, 1.4, 1.4, 1.4], [0.5, 0.5, 0.5, 0.5]]
"""


def make_logs(folder: Path, n: int) -> list[Path]:
    source = SAMPLE
    if not source.is_file():
        from pvreplay.commands.simulate import simulate
        from pvreplay.settings.simulate import load_sim_config

        source = folder / "simulated.mcap"
        simulate(load_sim_config(None, {"flight.duration_s": 10.0}), source, "mcap", overwrite=True)
    logs = []
    for i in range(n):
        path = folder / f"flight{i + 1}.mcap"
        shutil.copy(source, path)
        logs.append(path)
    return logs


def time_runs(logs: list[Path], grid: Path, out: Path) -> float:
    from pvreplay.commands.run import run_log
    from pvreplay.commands.sweep_grid import combinations

    combos = combinations(grid)
    t0 = time.perf_counter()
    for combo in combos:
        for log in logs:
            run_log(log, out / combo.name / log.stem, combo.config, force=True)
    return time.perf_counter() - t0


def time_sweep(logs: list[Path], grid: Path, out: Path, workers: int) -> float:
    from pvreplay.commands.sweep import sweep

    t0 = time.perf_counter()
    sweep(logs, grid, out, workers=workers, force=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--logs", type=int, default=4, help="number of sample-sized logs")
    ap.add_argument("--repeat", type=int, default=1, help="rounds (medians are reported)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    runs, one, two = [], [], []
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        folder = Path(tmp)
        logs = make_logs(folder, args.logs)
        grid = folder / "grid.toml"
        grid.write_text(GRID, encoding="utf-8")
        for _ in range(args.repeat):
            runs.append(time_runs(logs, grid, folder / "runs"))
            one.append(time_sweep(logs, grid, folder / "sweep1", 1))
            two.append(time_sweep(logs, grid, folder / "sweep2", 2))
    runs_s, sweep_s, sweep2_s = (statistics.median(v) for v in (runs, one, two))
    result = {
        "logs": args.logs,
        "combinations": 8,
        "pairs": 8 * args.logs,
        "cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "runs_s": runs_s,
        "sweep_s": sweep_s,
        "sweep2_s": sweep2_s,
        "speedup_vs_runs": runs_s / sweep_s,
        "workers_speedup": sweep_s / sweep2_s,
    }
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:>16}: {v:.3f}" if isinstance(v, float) else f"{k:>16}: {v}")


if __name__ == "__main__":
    main()
