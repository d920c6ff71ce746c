"""``pvreplay reproduce``: the paper's experiments (Sec. III) flown in closed loop, claim by claim.

What is flown and how it is scored: ``pvreplay.experiments``. This module flies the specs in a
pool of processes and writes ``results.json``, the figures and ``reproduction.md`` into ``--out``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import shutil
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pvreplay.commands._files import check_outputs
from pvreplay.commands._readings import reading_results
from pvreplay.commands._warning_lines import worker_warnings
from pvreplay.experiments.definitions import (
    FPS,
    FULL,
    INPUT_COSTS,
    PAPER,
    QUICK,
    FlightSpec,
    flight_specs,
    fly_spec,
    input_cost_available,
)
from pvreplay.experiments.results import (
    eight_flights,
    field_results,
    flight_metrics,
    input_cost,
    runtime,
    series,
    w_selection,
    workspace,
)
from pvreplay.progress import ProgressBar
from pvreplay.report.settling import BANDS, FINAL_WINDOW_S
from pvreplay.version import __version__

log = logging.getLogger(__name__)

RESULTS_JSON = "results.json"
REPRODUCTION_MD = "reproduction.md"
FIGURES = "figures"
EIGHT_FLIGHTS = "eight_flights"
#: Everything ``reproduce`` writes into ``--out``; only these are replaced with ``force``.
OUTPUTS: tuple[str, ...] = (RESULTS_JSON, REPRODUCTION_MD, FIGURES, EIGHT_FLIGHTS)


@dataclass(frozen=True, slots=True)
class ReproduceResult:
    """``results.json`` as a dict, where the files went, and the wall time."""

    results: dict[str, Any]
    out_dir: Path
    files: dict[str, Path] = field(default_factory=dict)
    wall_s: float = 0.0


def _quiet_worker() -> None:
    """Each flight's warnings once per worker, as the CLI prints them (every flight of a worker warns alike,
    e.g. the default Kalman model, identified at 15 fps, converted to the flights' 30 fps)."""
    worker_warnings()


def _fly_all(specs: Sequence[FlightSpec], workers: int, progress: bool) -> Iterator[tuple[FlightSpec, Any]]:
    """Fly the specs (in a pool of fresh processes when ``workers`` > 1), as they finish."""
    bar = ProgressBar(progress, len(specs), "reproduce (flights)")
    try:
        if workers <= 1:
            for spec in specs:
                flight = fly_spec(spec)
                bar.advance()
                yield spec, flight
            return
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        ctx = multiprocessing.get_context("spawn")  # no fork of a process holding CasADi/OpenCV threads
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_quiet_worker) as pool:
            futures = {pool.submit(fly_spec, spec): spec for spec in specs}
            for fut in as_completed(futures):
                bar.advance()
                yield futures[fut], fut.result()
    finally:
        bar.stop()


# --- outputs ------------------------------------------------------------------------------------


def _write_frames(folder: Path, flight: Any, spec: FlightSpec) -> None:
    """One flight as a ``pvreplay run`` folder: ``frames.csv`` (same columns) and a short ``summary.json``."""
    import csv

    from pvreplay.csvsafe import csv_cell as _cell
    from pvreplay.pipeline.replay import CMD_COLUMNS, COLUMNS
    from pvreplay.records import seconds_from_start

    folder.mkdir(parents=True, exist_ok=True)
    columns = [c for c in COLUMNS if c not in CMD_COLUMNS]
    t0 = flight.rows[0].t_ns if flight.rows else 0
    with (folder / "frames.csv").open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow([*columns, "t_s"])
        for row in flight.rows:
            w.writerow([*(_cell(getattr(row, c)) for c in columns), _cell(seconds_from_start(row.t_ns, t0))])
    summary = {
        "input": {"path": f"closed-loop flight {spec.experiment}/{spec.name}"},
        "simulate_overrides": dict(spec.overrides),
        "pvreplay_version": __version__,
    }
    (folder / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _clear(out_dir: Path) -> None:
    for name in OUTPUTS:
        p = out_dir / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        elif p.exists() or p.is_symlink():
            p.unlink()


def reproduce(
    out_dir: str | Path,
    *,
    quick: bool = False,
    force: bool = False,
    workers: int | None = None,
    progress: bool = False,
) -> ReproduceResult:
    """Fly every experiment and write ``results.json``, the figures and ``reproduction.md``.

    Args:
        out_dir: the folder for the outputs (``OUTPUTS``; anything else in it is left alone).
        quick: the shortened set (same keys, fewer and shorter flights).
        force: replace earlier outputs of ``reproduce`` in ``out_dir``.
        workers: processes flying in parallel (default: up to 2, one per core).
        progress: show a progress bar (the CLI passes True on a terminal).

    Raises:
        InputError: ``out_dir`` is a file, or holds earlier outputs without ``force``.
    """
    from pvreplay.commands.report import ERRORS_PNG, ReportOptions, write_report
    from pvreplay.report.reproduction import write_document
    from pvreplay.report.reproduction_plots import write_figures

    t_start = time.perf_counter()
    out = Path(out_dir)
    check_outputs(out, OUTPUTS, force, "reproduce")
    n_workers = workers if workers is not None else max(1, min(2, os.cpu_count() or 1))
    has_cost = input_cost_available()
    specs = flight_specs(quick, has_cost) + flight_specs(quick, False, reading="authors")
    flights: dict[tuple[str, str], Any] = {}
    for spec, flight in _fly_all(specs, n_workers, progress):
        flights[(spec.experiment, spec.name)] = flight
    out.mkdir(parents=True, exist_ok=True)
    _clear(out)

    vx_max = {
        s.experiment + "/" + s.name: float(dict(s.overrides).get("pipeline.servo.vx_max", 1.0)) for s in specs
    }
    all_series = {key: series(f, vx_max["/".join(key)]) for key, f in flights.items()}
    metrics: dict[str, dict[str, dict[str, Any]]] = {}
    for (experiment, name), s in all_series.items():
        metrics.setdefault(experiment, {})[name] = flight_metrics(s)

    eight_dir = out / EIGHT_FLIGHTS
    by_spec = {(s.experiment, s.name): s for s in specs}
    for (experiment, name), flight in flights.items():
        if experiment == "eight_flights":
            _write_frames(eight_dir / name, flight, by_spec[(experiment, name)])
    run_dirs: list[str | Path] = [eight_dir / n for n in sorted(metrics["eight_flights"], key=int)]
    report = write_report(
        run_dirs,
        eight_dir / "report",
        ReportOptions(final_window_s=FINAL_WINDOW_S, force=True),
    )
    report_info = {"folder": str(report.out_dir), "errors_png": str(report.files[ERRORS_PNG])}

    results: dict[str, Any] = {
        "meta": {
            "pvreplay_version": __version__,
            "quick": quick,
            "fps": FPS,
            "durations_s": dataclasses.asdict(QUICK if quick else FULL),
            "settling_bands": BANDS,
            "final_window_s": FINAL_WINDOW_S,
            "flights": len(specs),
            "workers": n_workers,
            "definitions": {
                "settling_s": "first time after which |e| stays within the band to the end of the flight "
                "(NaN samples count as outside); null: not settled within the flight",
                "vx_tilde": "vx_max - u (the forward speed's error to the desired one) for settling; "
                "eight_flights uses frames.csv err_vx = nu_c,x - u",
                "max_z": "largest true height of the body over the array surface (m)",
                "no_lines_share": "share of frames with status no_lines",
            },
        },
        "w_selection": w_selection(metrics["w_selection"]),
        "workspace": workspace(metrics["workspace"]),
        "eight_flights": eight_flights(metrics["eight_flights"], report_info),
        "eight_flights_field": field_results(metrics["eight_flights_field"], flights, by_spec),
        "runtime_ms": runtime([f for (exp, _), f in flights.items() if "/" not in exp]),
    }
    summarise = {"w_selection": w_selection, "workspace": workspace, "eight_flights": eight_flights}
    results["authors"] = reading_results(
        "authors", metrics, flights, specs, eight_dir, summarise, _write_frames, FINAL_WINDOW_S
    )
    if has_cost:
        results["input_cost"] = input_cost(metrics["input_cost"])
    results = _jsonable(results)
    figures = write_figures(out / FIGURES, all_series, report.files[ERRORS_PNG])
    results["meta"]["wall_s"] = round(time.perf_counter() - t_start, 1)
    (out / RESULTS_JSON).write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    write_document(out / REPRODUCTION_MD, results, {k: f"{FIGURES}/{p.name}" for k, p in figures.items()})
    files = {RESULTS_JSON: out / RESULTS_JSON, REPRODUCTION_MD: out / REPRODUCTION_MD, **figures}
    return ReproduceResult(results, out, files, time.perf_counter() - t_start)


def format_result(result: ReproduceResult) -> str:
    """The console lines: each claim's two numbers and where the outputs went."""
    r = result.results
    w, ws, e, rt = r["w_selection"], r["workspace"], r["eight_flights"], r["runtime_ms"]

    def n(v: Any, fmt: str = ".3g") -> str:
        return "not settled" if v is None else format(v, fmt)

    lines = [
        f"w_selection settling (s): W=I {n(w['settling_s']['W_identity'])} (paper 30), "
        f"W=paper {n(w['settling_s']['W_paper'])} (paper 7)",
        f"workspace max z (m): vs {n(ws['vs']['max_z'])}, vs+nmpc {n(ws['vs_nmpc']['max_z'])} (bound 4.5); "
        f"no_lines share: vs {n(ws['vs']['no_lines_share'])}, vs+nmpc {n(ws['vs_nmpc']['no_lines_share'])}",
        f"eight flights final max |r~| {n(e['final_abs_r_max'])} (paper < 0.18), "
        f"|theta~| {n(e['final_abs_theta_max'])} (paper < 0.05)",
        f"run time ms: extract {n(rt['extract'])} servo {n(rt['servo'])} nmpc {n(rt['nmpc'])} "
        f"total {n(rt['total'])} (paper 13.9 / 1.2 / 3.0 / 18.1)",
    ]
    if "input_cost" in r:
        ic = r["input_cost"]
        lines.append(
            "input cost settled vx (m/s, vx_max 1): "
            + ", ".join(f"{c} {n(ic[c]['settled_vx'])}" for c in INPUT_COSTS)
        )
    lines += [f"wrote {p}" for p in result.files.values()]
    lines.append(f"{r['meta']['flights']} flights in {result.wall_s:.0f} s")
    return "\n".join(lines)


__all__ = ["OUTPUTS", "PAPER", "FlightSpec", "ReproduceResult", "flight_specs", "format_result", "reproduce"]
