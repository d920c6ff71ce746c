"""One function over many tasks, results as they complete: here, in worker processes, or on Dask.

Why one place: both sweeps (``sweep``: one unit per log; ``sweep --closed-loop``: one flight
per task) run their tasks the same way: ``spawn`` processes (no fork of a process holding
CasADi/OpenCV threads) that leave Ctrl-C to the client, which stops them and keeps what
completed; or one Dask task each, cancelled and the client closed however the loop ends.
"""

from __future__ import annotations

import signal
from collections.abc import Callable, Iterator, Sequence
from typing import TypeVar

from pvreplay.errors import InputError

T = TypeVar("T")
R = TypeVar("R")


def ignore_sigint() -> None:
    """Pool initializer: workers leave Ctrl-C to the client, which stops them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def each_result(
    fn: Callable[[T], R],
    tasks: Sequence[T],
    workers: int,
    scheduler: str | None,
    check_scheduler: bool = False,
) -> Iterator[R]:
    """``fn`` of each task as it completes: on Dask at ``scheduler``, serially, or on ``workers`` processes.

    ``check_scheduler``: the address goes through ``_scheduler.checked_scheduler`` first.
    """
    if scheduler is not None:
        yield from _on_dask(fn, tasks, scheduler, check_scheduler)
    elif workers <= 1 or len(tasks) == 1:
        yield from map(fn, tasks)
    else:
        yield from _in_processes(fn, tasks, workers)


def _in_processes(fn: Callable[[T], R], tasks: Sequence[T], workers: int) -> Iterator[R]:
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")  # no fork of a process holding CasADi/OpenCV threads
    pool = ctx.Pool(min(workers, len(tasks)), initializer=ignore_sigint)
    try:
        yield from pool.imap_unordered(fn, tasks)
        pool.close()
    finally:
        pool.terminate()
        pool.join()


def _on_dask(fn: Callable[[T], R], tasks: Sequence[T], scheduler: str, check: bool) -> Iterator[R]:
    """One task each on the cluster at ``scheduler``; results are yielded as they finish."""
    address = scheduler
    if check:
        from pvreplay.commands._scheduler import checked_scheduler

        address = checked_scheduler(scheduler)
    try:
        from dask.distributed import Client, as_completed
    except ImportError as exc:
        raise InputError(
            "--scheduler needs dask.distributed", hint="pip install 'pvreplay[cluster]'"
        ) from exc
    try:
        client = Client(address, timeout=5)
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from exc
    try:
        futures = [client.submit(fn, task, pure=False) for task in tasks]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            client.cancel(futures)
    finally:
        client.close()
