"""Several logs of ``pvreplay run``: one after the other, in a pool of processes, or on a Dask cluster.

Every log is claimed (``OUT/<stem>``) before any starts; each job is ``run.run_log``. SIGINT/SIGTERM
stop the pool at once (``commands._signals``) and what a killed worker left is removed.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pvreplay.commands._msg_path import forwarded
from pvreplay.commands._outputs import OutputClaim, run_name
from pvreplay.commands._signals import stop_pool, worker_job
from pvreplay.commands._warning_lines import worker_warnings
from pvreplay.commands.run_frames import _init_pool_worker
from pvreplay.errors import InputError, PvreplayError, WorkFailedError
from pvreplay.machine import usable_cpus

if TYPE_CHECKING:
    from pvreplay.commands.run import RunResult

log = logging.getLogger(__name__)


def _run_one(args: tuple[Any, ...]) -> RunResult:
    """Worker entry point (module level so it pickles)."""
    from pvreplay.commands.run import run_log

    log_path, out_dir, config, topics, mcap_out, force, mcap_options, time_range, token, msg_paths = args
    _quiet_worker_logging()
    with worker_job():
        return run_log(
            log_path,
            out_dir,
            config,
            topics=topics,
            mcap_out=mcap_out,
            force=force,
            progress=False,
            mcap_options=mcap_options,
            claimed=token,
            time_range=time_range,
            msg_paths=msg_paths,
        )


def _quiet_worker_logging() -> None:
    """Workers print their warnings as the CLI does, one ``warning:`` line each (``_warning_lines``)."""
    worker_warnings()


def mcap_out_for(mcap_out: Path | None, log_path: Path, several: bool) -> Path | None:
    """With several logs, ``--mcap-out x.mcap`` becomes ``x_<stem>.mcap`` per log."""
    if mcap_out is None or not several:
        return mcap_out
    stem = run_name(log_path)
    return mcap_out.with_name(f"{mcap_out.stem}_{stem}{mcap_out.suffix or '.mcap'}")


def _run_claimed(
    paths: list[Path],
    out_root: Path,
    targets: list[Path],
    claims: list[OutputClaim],
    config: Any,
    topics: Mapping[str, str | None] | None,
    mcap_out: str | Path | None,
    force: bool,
    workers: int,
    progress: bool,
    on_done: Callable[[RunResult], None] | None,
    scheduler: str | None,
    mcap_options: Mapping[str, Any] | None,
    time_range: Any,
) -> list[RunResult]:
    """``run_logs`` once every ``OUT/<stem>`` is claimed by this process."""
    several = len(paths) > 1
    msg_paths = forwarded()  # a Dask worker does not inherit PVREPLAY_MSG_PATH: each job carries it
    jobs = [
        (
            p,
            t,
            config,
            dict(topics or {}),
            mcap_out_for(None if mcap_out is None else Path(mcap_out), p, several),
            force,
            dict(mcap_options or {}),
            time_range,
            c.token,
            msg_paths,
        )
        for p, t, c in zip(paths, targets, claims, strict=True)
    ]
    results: list[RunResult] = []
    failures: list[tuple[Path, BaseException]] = []
    if scheduler is not None:
        outcomes = _run_on_dask(scheduler, jobs)
    elif workers <= 1 or len(jobs) == 1:
        outcomes = _run_serially(jobs, config, force=force, progress=progress, several=several)
    else:
        outcomes = _run_in_processes(jobs, workers, claims)
    try:
        for log_path, outcome in outcomes:
            if isinstance(outcome, PvreplayError):
                failures.append((log_path, outcome))
                log.warning("%s", outcome.line())
                continue
            results.append(outcome)
            if on_done is not None:
                on_done(outcome)
    finally:
        close = getattr(outcomes, "close", None)
        if close is not None:
            close()  # a pool stops here when the loop above was interrupted
    order = {p: i for i, p in enumerate(paths)}
    results.sort(key=lambda r: order[r.log])
    if failures:
        first = failures[0][1]
        if results:
            log.warning("%d of %d logs failed; the others were written", len(failures), len(paths))
        raise first
    return results


def _run_serially(
    jobs: list[tuple[Any, ...]], config: Any, *, force: bool, progress: bool, several: bool
) -> Iterator[tuple[Path, Any]]:
    """Replay the logs one after the other in this process; a lone log's failure is raised at once."""
    from pvreplay.commands.run import run_log

    for job in jobs:
        try:
            yield (
                job[0],
                run_log(
                    job[0],
                    job[1],
                    config,
                    topics=job[3],
                    mcap_out=job[4],
                    force=force,
                    progress=progress,
                    mcap_options=job[6],
                    claimed=True,
                    time_range=job[7],
                    msg_paths=job[9],
                ),
            )
        except PvreplayError as exc:
            if not several:
                raise
            yield job[0], exc


def _run_in_processes(
    jobs: list[tuple[Any, ...]], workers: int, claims: list[OutputClaim]
) -> Iterator[tuple[Path, Any]]:
    """Replay the logs in a pool of fresh processes; yield results as they finish.

    Interrupted (Ctrl-C, SIGTERM, an error in the caller), the pool stops at once: queued
    logs are dropped, workers clean up and exit (or are killed after a grace time), and
    what a killed worker left is removed here: its temporary output folder (the claim is
    ours), its ``.partial`` annotated MCAP and its temp files (all under a private folder).
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    ctx = multiprocessing.get_context("spawn")  # no fork of a process holding CasADi/OpenCV threads
    scratch = tempfile.mkdtemp(prefix="pvreplay-workers-")
    size = min(workers, len(jobs))
    cpus = usable_cpus()
    pool = ProcessPoolExecutor(
        max_workers=size,
        mp_context=ctx,
        initializer=_init_pool_worker,
        initargs=(scratch, cpus >= 2 * size),  # a core for each worker's reader thread
    )
    try:
        futures = {pool.submit(_run_one, job): job for job in jobs}
        for fut in as_completed(futures):
            try:
                yield futures[fut][0], fut.result()
            except PvreplayError as exc:
                yield futures[fut][0], exc
            except BrokenProcessPool:
                yield futures[fut][0], WorkFailedError("its worker process died", path=futures[fut][0])
    except BaseException:
        stop_pool(pool)
        for claim in claims:
            claim.discard_temps()
        for job in jobs:
            if job[4] is not None:  # io.write names an unfinished log .<name>.partial
                Path(job[4]).with_name(f".{Path(job[4]).name}.partial").unlink(missing_ok=True)
        raise
    else:
        pool.shutdown(wait=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _run_on_dask(scheduler: str, jobs: list[tuple[Any, ...]]) -> Iterator[tuple[Path, Any]]:
    """Submit one task per log to the Dask scheduler at ``scheduler``; yield results as they finish."""
    from pvreplay.commands._scheduler import connect

    try:
        from dask.distributed import Client, as_completed
    except ImportError as exc:
        raise InputError(
            "--scheduler needs dask.distributed", hint="pip install 'pvreplay[cluster]'"
        ) from exc
    client = connect(Client, scheduler)
    try:
        futures = {client.submit(_run_one, job, pure=False): job[0] for job in jobs}
        for fut in as_completed(futures):
            try:
                yield futures[fut], fut.result()
            except PvreplayError as exc:
                yield futures[fut], exc
    finally:
        client.close()
