"""The run plots drawn in a helper process started before the replay, so they cost little wall time.

Importing matplotlib (most of a second on a slow machine) and drawing the figures were a
large part of a short ``pvreplay run``, all of it single-threaded after the last frame. A
``PlotWorkers`` started when the replay starts imports matplotlib in a ``spawn`` process (a
fresh interpreter: nothing of the parent's threads or state is inherited) while the parent
is still starting up, then waits; once the replay is done the parent sends the columns the
figures read (``report.frame_table``, a few arrays: no CSV is parsed again) and the helper
draws while the parent writes the summary. The helper runs at a lower priority
(``os.nice``) so that on a machine with few cores it takes only what the replay (the main
thread and the decoding thread) leaves.

One helper, started as early as possible: ``pvreplay run`` calls ``start_early`` before it
parses its command line (``commands._early``), so matplotlib is imported on the second core
while the first is still busy with the parsing, the configuration and the replay's own
imports (the one stretch of a short run where a core is idle), and the replay's first log
takes that helper (``take_plot_workers``). Measured on the 150-frame sample (2 cores): 2.0 s with one early
helper, 2.3 s with two helpers started with the replay (two matplotlib imports compete with
the replay for the same two cores, and what they save afterwards is less). Once the data
has come, that helper forks: the copy draws half of the figures on the core the finished
replay left free, with matplotlib already imported and the figures laid out (``_serve``).

Where no process can be started (a daemonic pool worker may not have children, or ``spawn``
fails) the figures are drawn in this process.
"""

from __future__ import annotations

import atexit
import contextlib
import multiprocessing as mp
import os
import pickle
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pvreplay.machine import usable_cpus

#: How much lower the helper's priority is than the replay's (``os.nice`` increment).
HELPER_NICENESS = 10
#: How long ``close`` waits for a helper to quit before it ends it (s).
_QUIT_S = 0.2

#: How the figures are shared out between two helpers, chosen before the data is there
#: (about equal drawing times: errors 0.25 s, trajectory 0.14, runtime 0.09 against commands
#: 0.2 and divergence 0.27 on the 2-core machine, each figure drawn from scratch).
SHARES: tuple[tuple[str, ...], ...] = (("errors", "trajectory", "runtime"), ("commands", "divergence"))
#: How a helper and its fork share them, by whether the log has flown commands (then the
#: divergence figure is drawn too): about equal halves of the drawing times of figures laid
#: out beforehand (errors 0.084 s, commands 0.110, trajectory 0.092, runtime 0.067 and
#: divergence 0.166 on the 2-core machine). The helper draws the first, its fork the second.
FORK_SHARES: dict[bool, tuple[tuple[str, ...], tuple[str, ...]]] = {
    True: (("errors", "commands", "runtime"), ("trajectory", "divergence")),
    False: (("errors", "trajectory"), ("commands", "runtime")),
}

_Request = tuple[dict[str, Any], Path, str, "float | None"]


def _serve(conn: Any, share: tuple[str, ...] | None) -> None:
    """Helper process: import and lay out the figures of ``share``, then draw one request.

    A helper that draws every figure on a machine with a second core forks once the request
    has come: the copy draws half of the figures (``FORK_SHARES``, by whether the data has
    flown commands) while this process draws the other half. The fork inherits matplotlib
    and the laid-out figures, so the half costs no second import; the replay is over by
    then, so the second core is free. Replies ``(ok, paths or message)`` and exits at once
    (nothing to tear down that matters).
    """
    with contextlib.suppress(OSError, AttributeError):  # no nice() on this platform: same priority
        os.nice(HELPER_NICENESS)
    from pvreplay.report.run_plots import Prepared

    # imports, fonts, axes and ticks before the request; on a short replay the request comes
    # first and the remaining figures are laid out as they are drawn (no work is wasted)
    prepared = Prepared(share, stop=conn.poll)
    try:
        request = conn.recv()
    except EOFError:
        return
    if request is None:
        return
    child = None
    if share is None and usable_cpus() > 1:
        from pvreplay.report.run_plots import has_commands

        halves = FORK_SHARES[has_commands(request[0])]
        child = _fork_draw(request, halves[1], prepared, conn)
    if child is None:
        reply = _draw(request, share, prepared)
    else:
        mine = _draw(request, halves[0], prepared)
        theirs = _join(child)
        if not theirs[0]:  # the copy failed: its figures are drawn here
            theirs = _draw(request, halves[1], prepared)
        # a half that still failed sends its message: the parent then draws every figure
        failed = next((half for half in (mine, theirs) if not half[0]), None)
        reply = failed or (True, mine[1] + theirs[1])
    conn.send(reply)
    conn.close()
    os._exit(0)  # a full interpreter shutdown (matplotlib's objects) would keep the parent waiting


def _draw(request: _Request, share: tuple[str, ...] | None, prepared: Any) -> tuple[bool, Any]:
    """``write_run_plots`` of ``share`` for ``request``: ``(True, paths)`` or ``(False, message)``."""
    from pvreplay.report.run_plots import write_run_plots

    table, plots_dir, title, threshold = request
    try:
        paths = write_run_plots(table, Path(plots_dir), title, threshold, share, prepared)
        return True, [str(p) for p in paths]
    except Exception as exc:  # reported to the parent, which draws the figures itself
        return False, f"{type(exc).__name__}: {exc}"


def _fork_draw(
    request: _Request, share: tuple[str, ...], prepared: Any, conn: _Channel
) -> tuple[int, int] | None:
    """Draw ``share`` in a forked copy of this process: ``(pid, reply fd)``, or None (no fork here).

    The copy is in this helper's process group, so the parent's ``close`` ends both. It
    closes its copy of ``conn`` (the parent's pipes) first: only this helper speaks there.
    """
    if not hasattr(os, "fork"):
        return None
    rx, tx = os.pipe()
    try:
        pid = os.fork()
    except OSError:
        os.close(rx)
        os.close(tx)
        return None
    if pid == 0:  # the copy: draw, reply on the pipe, and leave without any cleanup
        try:
            os.close(rx)
            conn.close()
            with os.fdopen(tx, "wb") as out:
                pickle.dump(_draw(request, share, prepared), out, protocol=pickle.HIGHEST_PROTOCOL)
        finally:
            os._exit(0)
    os.close(tx)
    return pid, rx


def _join(child: tuple[int, int]) -> tuple[bool, Any]:
    """The reply of a ``_fork_draw`` copy, once it has ended."""
    pid, rx = child
    try:
        with os.fdopen(rx, "rb") as f:
            reply: tuple[bool, Any] = pickle.load(f)
    except (EOFError, OSError, pickle.UnpicklingError):
        reply = (False, "the helper's copy ended without a reply")
    with contextlib.suppress(ChildProcessError):
        os.waitpid(pid, 0)
    return reply


class _Channel:
    """Pickled messages over a pair of pipes: the helper's stdin/stdout, or the parent's ends."""

    def __init__(self, rx: Any, tx: Any) -> None:
        self._rx, self._tx = rx, tx

    def poll(self) -> bool:
        """A message (or the end of the stream) is waiting."""
        import select

        return bool(select.select([self._rx], [], [], 0)[0])

    def recv(self) -> Any:
        return pickle.load(self._rx)  # raises EOFError once the other side closed

    def send(self, obj: Any) -> None:
        pickle.dump(obj, self._tx, protocol=pickle.HIGHEST_PROTOCOL)
        self._tx.flush()

    def close(self) -> None:
        for f in (self._rx, self._tx):
            with contextlib.suppress(OSError):
                f.close()


def main(argv: list[str]) -> None:
    """Helper entry point (``python -m pvreplay.report.plot_worker [FIGURE ...]``).

    The requests come pickled on stdin from the parent (trusted: it started this process);
    the replies go on the original stdout, and anything printed goes to stderr instead.
    """
    reply_fd = os.dup(1)
    os.dup2(2, 1)
    _one_line_warnings()
    channel = _Channel(sys.stdin.buffer, os.fdopen(reply_fd, "wb"))
    _serve(channel, tuple(argv) or None)


def _one_line_warnings() -> None:
    """matplotlib's warnings from this helper as the CLI prints them: one ``warning:`` line each.

    The helper is a fresh interpreter without the CLI's logging setup, so Python warnings
    and library log records would otherwise reach the terminal raw (several lines, source
    quoted, control bytes as they are).
    """
    import logging
    import warnings

    def say(text: str) -> None:
        safe = "".join(ch if ch.isprintable() else f"\\x{ord(ch):02x}" for ch in text)
        print(f"warning: {safe}", file=sys.stderr, flush=True)

    class _Lines(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            say(f"{record.name}: {record.getMessage()}")

    def show(
        message: Any, category: Any, filename: str, lineno: int, file: Any = None, line: Any = None
    ) -> None:
        say(f"{message} ({category.__name__})")

    root = logging.getLogger()
    root.handlers[:] = [_Lines(logging.WARNING)]
    warnings.showwarning = show


class PlotWorkers:
    """Helper processes for ``write_run_plots``: ``submit`` then ``result`` once, or ``close``.

    ``helpers=1`` (the default) draws every figure; ``helpers=2`` share them (``SHARES``),
    which pays only where more cores than the replay's two are free. ``helpers=0`` (and a
    pool worker, whose other cores replay other logs and which, as a daemon, may not start
    processes) draws in this process in ``result``.
    """

    def __init__(self, helpers: int = 1) -> None:
        self._workers: list[tuple[Any, Any]] = []
        self._request: _Request | None = None
        self._sent: list[bool] = []
        if helpers < 1 or mp.parent_process() is not None or mp.current_process().daemon:
            return
        shares: list[tuple[str, ...] | None] = [None] if helpers == 1 else list(SHARES[:helpers])
        root = str(Path(__file__).resolve().parents[2])  # the folder this pvreplay is imported from
        env = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")])),
        }
        try:
            for share in shares:
                # A session of its own: a Ctrl-C to the terminal's process group, or a SIGTERM
                # to this process, is for the parent, which ends its helpers (``close``).
                proc = subprocess.Popen(
                    [sys.executable, "-m", "pvreplay.report.plot_worker", *(share or ())],
                    stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE,
                    env=env,
                    start_new_session=True,
                )
                assert proc.stdin is not None and proc.stdout is not None
                self._workers.append((proc, _Channel(proc.stdout, proc.stdin)))
        except (OSError, ValueError):
            self.close()
        else:
            atexit.register(self.close)  # however this process ends, its helpers end with it

    def _shares(self) -> list[tuple[str, ...] | None]:
        """What each helper draws (None: everything)."""
        return [None] if len(self._workers) == 1 else list(SHARES[: len(self._workers)])

    @property
    def started(self) -> int:
        """How many helper processes run (0: ``result`` draws in this process)."""
        return len(self._workers)

    def submit(
        self,
        table: Mapping[str, Any],
        plots_dir: Path,
        title: str = "",
        threshold: float | None = None,
    ) -> None:
        """Ask the helper for the figures of ``table`` (``frames.csv`` columns as arrays, complete)."""
        request: _Request = (dict(table), Path(plots_dir), title, threshold)
        self._request = request
        self._sent = []
        for _, conn in self._workers:
            try:
                conn.send(request)
                self._sent.append(True)
            except (OSError, ValueError):
                self._sent.append(False)

    def result(self) -> list[Path]:
        """The paths of the run's figures (``write_run_plots`` order) once drawn; after ``submit``."""
        if self._request is None:
            raise RuntimeError("PlotWorkers.result before submit")
        table, plots_dir, title, threshold = self._request
        drawn: list[Path] = []
        missing: list[str] = []
        for (_, conn), share, sent in zip(self._workers, self._shares(), self._sent, strict=False):
            ok, value = False, []
            if sent:
                with contextlib.suppress(EOFError, OSError):
                    ok, value = conn.recv()
            if ok:
                drawn += [Path(p) for p in value]
            else:
                missing += list(share) if share is not None else ["*"]
        self.close()
        if missing or len(self._sent) == 0:  # no helper, or one failed: draw its figures here
            from pvreplay.report.run_plots import write_run_plots

            only = None if "*" in missing or len(self._sent) == 0 else missing
            drawn += write_run_plots(table, plots_dir, title, threshold, only)
        return _in_order(drawn)

    def close(self) -> None:
        """Stop the helpers (idempotent): told to quit, and ended if still busy a moment later.

        A helper that replied has exited; one still importing or laying out figures holds
        nothing worth waiting for (an interrupted run must stop at once).
        """
        for proc, conn in self._workers:
            with contextlib.suppress(OSError, ValueError):  # a helper that already finished
                conn.send(None)
            conn.close()
            try:
                proc.wait(timeout=_QUIT_S)
            except subprocess.TimeoutExpired:
                _kill_group(proc)
                proc.wait()
        if self._workers:
            atexit.unregister(self.close)
        self._workers = []

    def __enter__(self) -> PlotWorkers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _kill_group(proc: subprocess.Popen[bytes]) -> None:
    """End a busy helper and the copy it may have forked (its own session and group: ``start_new_session``).

    Called before ``proc`` is reaped, so its id still names its group.
    """
    import signal

    killpg, sigkill = getattr(os, "killpg", None), getattr(signal, "SIGKILL", None)
    if killpg is not None and sigkill is not None:
        with contextlib.suppress(OSError):
            killpg(proc.pid, sigkill)
            return
    proc.kill()


_early: list[PlotWorkers] = []


def start_early() -> None:
    """Start the next run's plot helper now, so its imports overlap the caller's (module notes)."""
    if not _early:
        _early.append(PlotWorkers())


def discard_early() -> None:
    """Stop a helper ``start_early`` started that no replay took (the command ended first).

    It would otherwise serve a later replay of this process with the start's state (the
    umask its folders are made with, the environment), or idle until the process exits.
    """
    while _early:
        _early.pop().close()


def take_plot_workers() -> PlotWorkers:
    """The helper ``start_early`` started (once), else a new one."""
    return _early.pop() if _early else PlotWorkers()


def _in_order(paths: list[Path]) -> list[Path]:
    """``write_run_plots`` order, whichever helper drew what."""
    from pvreplay.report.run_plots import PLOTS

    rank = {name: i for i, name in enumerate((*PLOTS, "divergence"))}
    return sorted(paths, key=lambda p: rank.get(p.stem, len(rank)))


if __name__ == "__main__":
    main(sys.argv[1:])
