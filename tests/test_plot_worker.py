"""Run plots drawn by helper processes: the same four PNGs as drawing them in-process."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from pvreplay.report.frame_table import read_frame_table
from pvreplay.report.plot_worker import SHARES, PlotWorkers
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


def _with_commands(table: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    n = table["t_ns"].size
    return {**table, **{f"cmd_{a}": np.linspace(0.0, 1.0, n) for a in ("vx", "vy", "vz", "wz")}}


@pytest.mark.parametrize("helpers", [1, 2])
def test_helpers_draw_all_plots(tmp_path: Path, helpers: int) -> None:
    table = _with_commands(read_frame_table(_frames_csv(tmp_path / "frames.csv")))
    with PlotWorkers(helpers) as workers:
        assert workers.started == helpers  # a test process is no pool worker: the helpers start
        workers.submit(table, tmp_path / "plots", "t")
        paths = workers.result()
    assert [p.name for p in paths] == [f"{name}.png" for name in (*PLOTS, "divergence")]
    for p in paths:
        assert p.read_bytes()[:8] == PNG
    assert sorted(n for share in SHARES for n in share) == sorted((*PLOTS, "divergence"))


def test_without_helpers_draws_in_process(tmp_path: Path) -> None:
    table = read_frame_table(_frames_csv(tmp_path / "frames.csv"))
    workers = PlotWorkers(helpers=0)
    assert workers.started == 0
    workers.submit(table, tmp_path / "plots", "t")
    paths = workers.result()
    assert [p.name for p in paths] == [f"{name}.png" for name in PLOTS]
    assert all(p.read_bytes()[:8] == PNG for p in paths)


def test_failed_helper_falls_back(tmp_path: Path) -> None:
    """A helper that cannot draw leaves its figures to us (here: a table without ``t_ns``, then fixed)."""
    table = read_frame_table(_frames_csv(tmp_path / "frames.csv"))
    broken = {k: v for k, v in table.items() if k != "t_ns"}
    workers = PlotWorkers()
    workers.submit(broken, tmp_path / "plots", "t")
    assert workers._request is not None
    workers._request[0]["t_ns"] = table["t_ns"]  # the fallback draws from the parent's copy
    paths = workers.result()
    assert [p.name for p in paths] == [f"{name}.png" for name in PLOTS]


def test_close_before_submit_stops_helpers() -> None:
    workers = PlotWorkers()
    procs = [proc for proc, _ in workers._workers]
    workers.close()
    assert all(proc.poll() is not None for proc in procs)  # ended (and reaped)


def test_prepared_figures_draw_the_same_pixels(tmp_path: Path) -> None:
    """Laying the figures out beforehand (what a helper does while the replay runs) changes no pixel."""
    from PIL import Image

    from pvreplay.report.run_plots import Prepared, write_run_plots

    table = _with_commands(read_frame_table(_frames_csv(tmp_path / "frames.csv", n=300)))
    fresh = write_run_plots(table, tmp_path / "fresh", "t", 0.2)
    prepared = write_run_plots(table, tmp_path / "prepared", "t", 0.2, None, Prepared())
    assert (
        [p.name for p in fresh] == [p.name for p in prepared] == [f"{n}.png" for n in (*PLOTS, "divergence")]
    )
    for a, b in zip(fresh, prepared, strict=True):
        np.testing.assert_array_equal(np.asarray(Image.open(a)), np.asarray(Image.open(b)))


def test_preparing_stops_when_asked(tmp_path: Path) -> None:
    """A helper whose request arrived stops laying out figures; the rest are made when drawn."""
    from pvreplay.report.run_plots import Prepared, write_run_plots

    asked: list[int] = []
    prepared = Prepared(stop=lambda: asked.append(1) or len(asked) > 2)  # two figures, then the data
    assert len(prepared._ready) == 2
    table = read_frame_table(_frames_csv(tmp_path / "frames.csv"))
    paths = write_run_plots(table, tmp_path / "plots", "t", None, None, prepared)
    assert [p.name for p in paths] == [f"{name}.png" for name in PLOTS]


def test_the_early_helper_is_taken_once_and_draws(tmp_path: Path) -> None:
    from pvreplay.report import plot_worker

    plot_worker.start_early()
    plot_worker.start_early()  # one at a time: a second call keeps the first
    assert len(plot_worker._early) == 1
    early = plot_worker.take_plot_workers()
    assert early.started == 1 and not plot_worker._early
    table = read_frame_table(_frames_csv(tmp_path / "frames.csv"))
    with early:
        early.submit(table, tmp_path / "plots", "t")
        paths = early.result()
    assert [p.stem for p in paths] == list(PLOTS)
    assert all(p.read_bytes().startswith(PNG) for p in paths)
    later = plot_worker.take_plot_workers()  # none left: a new one
    assert later is not early and later.started == 1
    later.close()


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["run"], True),
        (["run", "a.bag", "--workers", "1"], True),
        (["-v", "--log-file", "x.log", "run", "a.bag"], True),
        (["run", "a.bag", "--workers", "2"], False),
        (["run", "a.bag", "--workers=3"], False),
        (["run", "--scheduler", "tcp://h:8786", "a.bag"], False),
        (["run", "--print-config"], False),
        (["run", "--help"], False),
        (["run", "--", "--help"], True),  # a log named --help
        (["info", "a.bag"], False),
        (["--log-file", "run", "info"], False),  # "run" is the log file's name here
        ([], False),
    ],
)
def test_which_command_lines_start_the_helper_before_parsing(args: list[str], expected: bool) -> None:
    from pvreplay.commands._early import replays_in_this_process

    assert replays_in_this_process(args, ("--log-file",)) is expected


def test_a_command_that_fails_first_leaves_no_helper_behind(tmp_path: Path) -> None:
    from pvreplay.report import plot_worker
    from tests.conftest import run_cli

    result = run_cli("run", str(tmp_path / "missing.bag"), "--out", str(tmp_path / "o"))
    assert result.code == 2, result.err
    assert plot_worker._early == []  # started before parsing, stopped when the command failed
