"""The run plots drawn in helper processes started before the replay, so they cost little wall time.

Importing pandas and matplotlib (~1 s) and drawing the four figures (~1 s) were most of a
short ``pvreplay run``, and all of it single-threaded after the last frame. A
``PlotWorkers`` started when the replay starts imports both in a ``spawn`` process (a fresh
interpreter: nothing of the parent's threads or state is inherited) while the replay runs on
the other core, then draws its share of the figures from ``frames.csv`` once
it is written. Where no process can be started (a daemonic pool worker may not have
children, or ``spawn`` fails) the figures are drawn in this process, as before.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
from pathlib import Path
from typing import Any

from pvreplay.report.run_plots import PLOTS, read_frames_csv, write_run_plots

#: The figures per helper: one helper for all four. Two (two figures each) drew sooner on an
#: idle machine but cost a second interpreter's imports, which on a busy 2-core machine was
#: slower than the one helper.
SHARES: tuple[tuple[str, ...], ...] = (PLOTS,)


def _serve(conn: Any) -> None:
    """Helper process: import, say ready, draw one request, reply ``(ok, paths or message)``."""
    import matplotlib.backends.backend_agg  # noqa: F401  (the imports are the point: before the request)
    import pandas  # noqa: F401

    try:
        request = conn.recv()
    except EOFError:
        return
    if request is None:
        return
    csv_path, plots_dir, title, names = request
    try:
        paths = write_run_plots(read_frames_csv(Path(csv_path)), Path(plots_dir), title, names)
        conn.send((True, [str(p) for p in paths]))
    except Exception as exc:  # reported to the parent, which draws the figures itself
        conn.send((False, f"{type(exc).__name__}: {exc}"))


class PlotWorkers:
    """Helper processes for ``write_run_plots``: ``submit`` then ``result`` once, or ``close``."""

    def __init__(self, shares: tuple[tuple[str, ...], ...] = SHARES) -> None:
        self._workers: list[tuple[Any, Any, tuple[str, ...]]] = []
        self._sent: list[tuple[Any, Any, tuple[str, ...]]] = []
        self._request: tuple[Path, Path, str] | None = None
        if mp.parent_process() is not None or mp.current_process().daemon:
            return  # a pool worker: the other cores replay other logs (and daemons may not fork)
        ctx = mp.get_context("spawn")
        try:
            for names in shares:
                parent, child = ctx.Pipe()
                proc = ctx.Process(target=_serve, args=(child,), daemon=True, name="pvreplay-plots")
                proc.start()
                child.close()
                self._workers.append((proc, parent, names))
        except (OSError, RuntimeError, ValueError):
            self.close()

    @property
    def started(self) -> int:
        """How many helper processes run (0: ``result`` draws in this process)."""
        return len(self._workers)

    def submit(self, csv_path: Path, plots_dir: Path, title: str = "") -> None:
        """Ask the helpers for their figures of ``csv_path`` (a complete ``frames.csv``)."""
        self._request = (Path(csv_path), Path(plots_dir), title)
        sent = []
        for proc, conn, names in self._workers:
            try:
                conn.send((str(csv_path), str(plots_dir), title, names))
                sent.append((proc, conn, names))
            except (OSError, ValueError):
                pass
        self._sent = sent

    def result(self) -> list[Path]:
        """The paths of all figures of ``PLOTS`` (in that order) once drawn; after ``submit``."""
        if self._request is None:
            raise RuntimeError("PlotWorkers.result before submit")
        csv_path, plots_dir, title = self._request
        done: dict[str, Path] = {}
        for _, conn, names in self._sent:
            try:
                ok, value = conn.recv()
            except (EOFError, OSError):
                ok, value = False, None
            if ok:
                done.update(zip(names, (Path(p) for p in value), strict=True))
        self.close()
        missing = tuple(name for name in PLOTS if name not in done)
        if missing:  # no helper, or one failed: draw its figures here
            paths = write_run_plots(read_frames_csv(csv_path), plots_dir, title, missing)
            done.update(zip(missing, paths, strict=True))
        return [done[name] for name in PLOTS]

    def close(self) -> None:
        """Stop the helpers (idempotent); a helper still importing is told to quit and joined."""
        for proc, conn, _ in self._workers:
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
