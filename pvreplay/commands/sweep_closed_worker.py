"""The work of a closed-loop sweep: one flight per task, flown here, in worker processes or on Dask.

A ``Flight`` is a whole ``SimConfig`` plus who it belongs to; ``fly_flight`` flies it
(``sim.engine.fly``) and returns its ``report.flight_outcomes`` row and a trace for the page, so a
worker needs nothing but the configuration and the client writes every output.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from pvreplay.errors import InputError, PvreplayError


@dataclass(frozen=True, slots=True)
class Flight:
    """One flight's work: who it belongs to and the whole simulation."""

    combination: int
    scenario: str
    seed: int
    config: Any  # SimConfig


def fly_flight(job: Flight) -> dict[str, Any]:
    """Fly one job: its ``flight_outcomes`` row and a trace for the page (never raises a PvreplayError)."""
    from pvreplay.commands.run import _quiet_worker_logging
    from pvreplay.report.flight_outcomes import COLUMNS, outcomes
    from pvreplay.sim.engine import fly

    _quiet_worker_logging()
    t0 = time.perf_counter()
    head = {"combination": job.combination, "scenario": job.scenario, "seed": job.seed}
    try:
        flight = fly(job.config)
    except PvreplayError as exc:
        return {**head, "status": "failed", "error": exc.line(), **dict.fromkeys(COLUMNS, math.nan)}
    pipe = job.config.pipeline.load()
    row = outcomes(flight, pipe.servo.vx_max, pipe.nmpc.x_max[2])
    trace = {
        "t_s": [float(t - flight.t_s[0]) for t in flight.t_s],
        "err_r": [float(r.err_r) for r in flight.rows],
        "err_theta": [float(r.err_theta) for r in flight.rows],
    }
    return {**head, "status": "ok", "error": "", **row, "wall_s": time.perf_counter() - t0, "trace": trace}


def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the client, which stops them."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def execute(jobs: list[Flight], workers: int, scheduler: str | None) -> Iterator[dict[str, Any]]:
    """Each job's ``fly_flight`` result as it completes: serially, on ``workers`` processes or on Dask."""
    if scheduler is not None:
        yield from _on_dask(jobs, scheduler)
    elif workers <= 1 or len(jobs) == 1:
        yield from map(fly_flight, jobs)
    else:
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")  # no fork of a process holding CasADi/OpenCV threads
        pool = ctx.Pool(min(workers, len(jobs)), initializer=_ignore_sigint)
        try:
            yield from pool.imap_unordered(fly_flight, jobs)
            pool.close()
        finally:
            pool.terminate()
            pool.join()


def _on_dask(jobs: list[Flight], scheduler: str) -> Iterator[dict[str, Any]]:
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
        futures = [client.submit(fly_flight, job, pure=False) for job in jobs]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            client.cancel(futures)
    finally:
        client.close()
