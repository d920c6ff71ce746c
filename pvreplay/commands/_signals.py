"""SIGINT and SIGTERM stop the work at once, cleanly: in the CLI process and in its workers.

Why: Python's default SIGTERM kills the process without running a single ``finally``, so the
temporary output folder, the ``.partial`` annotated MCAP and a reader's decompressed copy
stay behind, and the worker processes of ``--workers`` are orphaned. Both signals are turned
into ``Interrupted`` (a ``KeyboardInterrupt``), so every cleanup on the way out runs, and
the CLI exits with ``128 + signal`` (130 for SIGINT, 143 for SIGTERM).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from types import FrameType
from typing import Any

_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: How long a stopping pool's workers get to clean up before they are killed (the 2 s promise).
STOP_GRACE_S = 1.0
#: How long a worker whose parent is gone may clean up before it exits anyway (DESIGN: 2 s).
ORPHAN_GRACE_S = 2.0
_busy = threading.Event()  # a worker is inside a job (else SIGTERM exits at once)


class Interrupted(KeyboardInterrupt):
    """The process got SIGINT or SIGTERM; ``signum`` says which."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(signal.Signals(signum).name)

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class Caught:
    """The signal ``interruptible`` turned into ``Interrupted``, if any (typer hides the exception)."""

    signum: int | None = None

    @property
    def exit_code(self) -> int:
        return 128 + (self.signum or signal.SIGINT)

    @property
    def name(self) -> str:
        return signal.Signals(self.signum or signal.SIGINT).name


_caught: list[Caught] = []


def _raise_once(signum: int, frame: FrameType | None) -> None:
    for s in _SIGNALS:  # a second Ctrl-C must not interrupt the cleanup the first one started
        signal.signal(s, signal.SIG_IGN)
    if _caught:
        _caught[-1].signum = signum
    raise Interrupted(signum)


@contextlib.contextmanager
def interruptible() -> Iterator[Caught]:
    """Within: SIGINT and SIGTERM raise ``Interrupted`` (main thread only; elsewhere a no-op).

    The yielded ``Caught`` records the signal, for a caller whose framework swallows the
    exception (typer turns any ``KeyboardInterrupt`` into a plain exit code 130).
    """
    caught = Caught()
    if threading.current_thread() is not threading.main_thread():
        yield caught
        return
    old = {s: signal.getsignal(s) for s in _SIGNALS}
    _caught.append(caught)
    for s in _SIGNALS:
        signal.signal(s, _raise_once)
    try:
        yield caught
    finally:
        _caught.remove(caught)
        for s, h in old.items():
            signal.signal(s, h)


def exit_now(code: int) -> None:
    """End the process after the exit handlers but without the interpreter's teardown.

    Why: freeing every module of a process that ran the pipeline (CasADi, OpenCV, numpy)
    takes a second or more on a loaded machine and does nothing for the user, while the
    promise is to be gone within 2 s of Ctrl-C. The ``atexit`` handlers (temporary folders,
    logging) still run; only the CLI's own process calls this, never a library caller.
    """
    import atexit

    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


# --- worker processes ---------------------------------------------------------------------------


def _worker_signal(signum: int, frame: FrameType | None) -> None:
    if not _busy.is_set():
        os._exit(128 + signum)  # idle: nothing to clean up
    _raise_once(signum, frame)


def init_worker(scratch: str) -> None:
    """Pool initializer: temp files under the parent's ``scratch``; SIGTERM cleans up and exits.

    SIGINT is ignored (Ctrl-C reaches the whole process group; the parent then stops the
    workers with SIGTERM). A watchdog exits the worker when its parent is gone, so no worker
    outlives a killed CLI.
    """
    os.environ["TMPDIR"] = scratch
    tempfile.tempdir = scratch
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _worker_signal)
    parent = os.getppid()

    def watch() -> None:
        while not _stopped.wait(0.5):
            if os.getppid() != parent:
                os.kill(os.getpid(), signal.SIGTERM)
                # The handler runs only between bytecodes of the main thread: one stuck in a long
                # C call (a solve, a decode, a compile) would outlive its parent. Cleanup gets
                # the grace DESIGN allows a signal; then the worker ends regardless.
                time.sleep(ORPHAN_GRACE_S)
                os._exit(128 + signal.SIGTERM)

    threading.Thread(target=watch, name="pvreplay-parent-watch", daemon=True).start()


_stopped = threading.Event()


@contextlib.contextmanager
def worker_job() -> Iterator[None]:
    """Mark a job running in a worker; an interrupted job exits the worker after its cleanup."""
    _busy.set()
    try:
        yield
    except Interrupted as exc:
        sys.stderr.flush()
        os._exit(exc.exit_code)
    finally:
        _busy.clear()


def stop_pool(pool: Any, grace_s: float = STOP_GRACE_S) -> None:
    """Cancel queued jobs, SIGTERM the workers, give them ``grace_s`` to clean up, then SIGKILL."""
    import time

    procs = list((getattr(pool, "_processes", None) or {}).values())  # the executor's only handle
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    deadline = time.monotonic() + grace_s
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.is_alive():
            with contextlib.suppress(Exception):
                p.kill()
            p.join(0.5)
