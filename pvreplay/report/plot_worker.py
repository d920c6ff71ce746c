"""The run plots drawn in helper processes started before the replay, so they cost little wall time.

Importing pandas and matplotlib (~1 s) and drawing the four figures (~1 s) were most of a
short ``pvreplay run``, and all of it single-threaded after the last frame. A
``PlotWorkers`` started when the replay starts imports both in a ``spawn`` process (a fresh
interpreter: nothing of the parent's threads or state is inherited) while the replay runs on
the other core, then draws the figures from ``frames.csv`` once
it is written. Where no process can be started (a daemonic pool worker may not have
children, or ``spawn`` fails) the figures are drawn in this process, as before.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
from pathlib import Path
from typing import Any

from pvreplay.report.run_plots import read_frames_csv, write_run_plots


def _serve(conn: Any) -> None:
    """Helper process: import, then draw one request, reply ``(ok, paths or message)``."""
    import matplotlib.backends.backend_agg  # noqa: F401  (the imports are the point: before the request)
    import pandas  # noqa: F401

    try:
        request = conn.recv()
    except EOFError:
        return
    if request is None:
        return
    csv_path, plots_dir, title, threshold = request
    try:
        paths = write_run_plots(read_frames_csv(Path(csv_path)), Path(plots_dir), title, threshold)
        conn.send((True, [str(p) for p in paths]))
    except Exception as exc:  # reported to the parent, which draws the figures itself
        conn.send((False, f"{type(exc).__name__}: {exc}"))


class PlotWorkers:
    """A helper process for ``write_run_plots``: ``submit`` then ``result`` once, or ``close``.

    ``helpers=0`` (and a pool worker, whose other cores replay other logs and which, as a
    daemon, may not start processes) draws in this process in ``result``.
    """

    def __init__(self, helpers: int = 1) -> None:
        self._workers: list[tuple[Any, Any]] = []
        self._request: tuple[Path, Path, str, float | None] | None = None
        self._sent = False
        if helpers < 1 or mp.parent_process() is not None or mp.current_process().daemon:
            return
        ctx = mp.get_context("spawn")
        try:
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_serve, args=(child,), daemon=True, name="pvreplay-plots")
            proc.start()
            child.close()
            self._workers.append((proc, parent))
        except (OSError, RuntimeError, ValueError):
            self.close()

    @property
    def started(self) -> int:
        """How many helper processes run (0: ``result`` draws in this process)."""
        return len(self._workers)

    def submit(
        self, csv_path: Path, plots_dir: Path, title: str = "", threshold: float | None = None
    ) -> None:
        """Ask the helper for the figures of ``csv_path`` (a complete ``frames.csv``)."""
        self._request = (Path(csv_path), Path(plots_dir), title, threshold)
        for _, conn in self._workers:
            try:
                conn.send((str(csv_path), str(plots_dir), title, threshold))
                self._sent = True
            except (OSError, ValueError):
                self._sent = False

    def result(self) -> list[Path]:
        """The paths of the run's figures (``write_run_plots`` order) once drawn; after ``submit``."""
        if self._request is None:
            raise RuntimeError("PlotWorkers.result before submit")
        csv_path, plots_dir, title, threshold = self._request
        paths: list[Path] | None = None
        for _, conn in self._workers if self._sent else []:
            try:
                ok, value = conn.recv()
            except (EOFError, OSError):
                ok, value = False, None
            if ok:
                paths = [Path(p) for p in value]
        self.close()
        if paths is None:  # no helper, or it failed: draw the figures here
            paths = write_run_plots(read_frames_csv(csv_path), plots_dir, title, threshold)
        return paths

    def close(self) -> None:
        """Stop the helper (idempotent); a helper still importing is told to quit and joined."""
        for proc, conn in self._workers:
            with contextlib.suppress(OSError, ValueError):  # a helper that already finished
                conn.send(None)
            conn.close()
            proc.join(timeout=5.0)
            if proc.is_alive():
                proc.terminate()
                proc.join()
        self._workers = []

    def __enter__(self) -> PlotWorkers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
