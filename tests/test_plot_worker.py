"""Run plots drawn by helper processes: the same four PNGs as drawing them in-process."""

from __future__ import annotations

import csv
import os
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


def test_fork_shares_draw_every_figure_once() -> None:
    from pvreplay.report.plot_worker import FORK_SHARES

    for divergence, halves in FORK_SHARES.items():
        expected = (*PLOTS, "divergence") if divergence else PLOTS
        assert sorted(n for half in halves for n in half) == sorted(expected)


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


class _NoPipes:
    """What a forked copy closes first (the helper's pipes to its parent)."""

    closed = False

    def close(self) -> None:
        self.closed = True


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork on this platform")
def test_a_forked_copy_draws_its_share_as_this_process_would(tmp_path: Path) -> None:
    """The helper's copy (``_fork_draw``) replies with its share's paths, drawn as in this process."""
    from PIL import Image

    from pvreplay.report import plot_worker
    from pvreplay.report.run_plots import write_run_plots

    table = _with_commands(read_frame_table(_frames_csv(tmp_path / "frames.csv")))
    share = SHARES[1]
    pipes = _NoPipes()
    child = plot_worker._fork_draw((table, tmp_path / "forked", "t", 0.2), share, None, pipes)  # type: ignore[arg-type]
    assert child is not None and not pipes.closed  # closed in the copy only
    ok, paths = plot_worker._join(child)
    assert ok, paths
    assert [Path(p).stem for p in paths] == list(share)
    here = write_run_plots(table, tmp_path / "here", "t", 0.2, share)
    for a, b in zip(paths, here, strict=True):
        np.testing.assert_array_equal(np.asarray(Image.open(a)), np.asarray(Image.open(b)))


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork on this platform")
def test_a_forked_copy_that_fails_says_why(tmp_path: Path) -> None:
    from pvreplay.report import plot_worker

    table = {k: v for k, v in read_frame_table(_frames_csv(tmp_path / "frames.csv")).items() if k != "t_ns"}
    child = plot_worker._fork_draw((table, tmp_path / "p", "t", None), SHARES[0], None, _NoPipes())  # type: ignore[arg-type]
    assert child is not None
    ok, message = plot_worker._join(child)
    assert not ok and "t_ns" in message


def _alive(pid: int) -> bool:
    """A process that runs (a zombie waiting for a reaper has ended)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


@pytest.mark.skipif(
    not Path("/proc/self/stat").exists() or not hasattr(os, "fork"), reason="needs /proc and fork"
)
def test_closing_a_busy_helper_ends_its_whole_group() -> None:
    """``close`` on a helper that does not quit ends its process group (the copy it forked too)."""
    import subprocess
    import sys
    import time

    from pvreplay.report.plot_worker import _kill_group

    # a stand-in for a helper busy drawing, with a forked copy in its group
    code = (
        "import os, time\npid = os.fork()\nif pid == 0:\n    time.sleep(60)\n"
        "print(pid, flush=True)\ntime.sleep(60)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True, stdout=subprocess.PIPE)
    try:
        assert proc.stdout is not None
        copy = int(proc.stdout.readline())
        assert _alive(copy)
        _kill_group(proc)
        assert proc.wait(timeout=10) != 0
        deadline = time.monotonic() + 10
        while _alive(copy) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(copy), "the forked copy outlived the helper's close"
    finally:
        if proc.poll() is None:
            proc.kill()


def test_a_log_without_flown_commands_gets_the_run_plots_alone(tmp_path: Path) -> None:
    """No divergence figure: the helper and its fork share the four run plots (``FORK_SHARES``)."""
    table = read_frame_table(_frames_csv(tmp_path / "frames.csv"))
    with PlotWorkers(1) as workers:
        workers.submit(table, tmp_path / "plots", "t")
        paths = workers.result()
    assert [p.name for p in paths] == [f"{name}.png" for name in PLOTS]
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == sorted(f"{n}.png" for n in PLOTS)
