"""Run plots drawn by helper processes: the same four PNGs as drawing them in-process."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from pvreplay.report.plot_worker import PlotWorkers
from pvreplay.report.run_plots import PLOTS

PNG = b"\x89PNG\r\n\x1a\n"


def _frames_csv(path: Path, n: int = 40) -> Path:
    """A small frames.csv with the columns the plots read (status, times, errors, commands)."""
    rng = np.random.default_rng(3)
    cols = ["t_ns", "status", "err_r", "err_theta", "err_vx", "x", "y", "z", "eta_z"]
    cols += [f"nu_c_{a}" for a in ("vx", "vy", "vz", "wz")] + [f"nu_ref_{a}" for a in "uvwr"]
    cols += [f"t_{s}_ms" for s in ("decode", "extract", "kalman", "servo", "nmpc", "total")]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for i in range(n):
            status = "no_lines" if 10 <= i < 14 else "ok"
            w.writerow([i * 33_000_000, status, *rng.normal(size=len(cols) - 2).tolist()])
    return path


def test_helpers_draw_all_plots(tmp_path: Path) -> None:
    csv_path = _frames_csv(tmp_path / "frames.csv")
    with PlotWorkers() as workers:
        assert workers.started == 1  # a test process is no pool worker: the helper starts
        workers.submit(csv_path, tmp_path / "plots", "t")
        paths = workers.result()
    assert [p.name for p in paths] == [f"{name}.png" for name in PLOTS]
    for p in paths:
        assert p.read_bytes()[:8] == PNG


def test_without_helpers_draws_in_process(tmp_path: Path) -> None:
    csv_path = _frames_csv(tmp_path / "frames.csv")
    workers = PlotWorkers(helpers=0)
    assert workers.started == 0
    workers.submit(csv_path, tmp_path / "plots", "t")
    paths = workers.result()
    assert [p.name for p in paths] == [f"{name}.png" for name in PLOTS]
    assert all(p.read_bytes()[:8] == PNG for p in paths)


def test_failed_helper_falls_back(tmp_path: Path) -> None:
    """A helper that cannot draw (a frames.csv without the columns) leaves the figures to us."""
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    workers = PlotWorkers()
    workers.submit(bad, tmp_path / "plots", "t")
    bad.unlink()
    good = _frames_csv(bad)  # the fallback reads the file again: now it can draw
    paths = workers.result()
    assert good.exists()
    assert [p.name for p in paths] == [f"{name}.png" for name in PLOTS]


def test_close_before_submit_stops_helpers() -> None:
    workers = PlotWorkers()
    procs = [proc for proc, _ in workers._workers]
    workers.close()
    assert all(not proc.is_alive() for proc in procs)
