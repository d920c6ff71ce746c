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

from pvreplay.commands._pool import each_result
from pvreplay.errors import PvreplayError


@dataclass(frozen=True, slots=True)
class Flight:
    """One flight's work: who it belongs to and the whole simulation."""

    combination: int
    scenario: str
    seed: int
    config: Any  # SimConfig


def fly_flight(job: Flight) -> dict[str, Any]:
    """Fly one job: its ``flight_outcomes`` row and a trace for the page (never raises a PvreplayError)."""
    from pvreplay.commands.run_pool import _quiet_worker_logging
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


def execute(jobs: list[Flight], workers: int, scheduler: str | None) -> Iterator[dict[str, Any]]:
    """Each job's ``fly_flight`` result as it completes: serially, on ``workers`` processes or on Dask."""
    return each_result(fly_flight, jobs, workers, scheduler, check_scheduler=True)
