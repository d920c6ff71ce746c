"""``pvreplay sweep --closed-loop SCENARIOS.toml``: every combination flown in closed loop on every scenario.

The open-loop sweep replays a recorded flight, so the features it ranks by are the log's; here
each combination of the grid file (``sweep_grid``) flies the UAV itself (``sim.engine.fly``, the
flight ``pvreplay simulate --mode closed-loop`` writes) on every scenario and seed of the
scenario file (``sim.scenarios``), and is ranked by what it achieved
(``report.flight_outcomes``), the mean and the worst case over the scenarios
(``report.closed_sweep``). A flight is a pure function of its ``SimConfig``, so it is
deterministic per seed and the same wherever it runs: here, in ``workers`` processes or on a
Dask ``scheduler``. Outputs, built in a hidden folder and moved into place at the end:

- ``sweep.csv`` / ``sweep.json``: one row per combination, scenario and seed;
- ``ranked.csv``: per metric, the combinations best first (mean, worst, worst scenario);
- ``sweep.html``: the Pareto view (final error against effort), the rankings, traces;
- ``flights/<combination>/<scenario>-<seed>.toml``: the flight as ``pvreplay simulate --config`` takes it;
- ``situations.json`` (with ``--scenario-from LOG``): each log's fitted situation and residuals.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pvreplay.commands.sweep_closed_worker import Flight, execute
from pvreplay.errors import InputError, WorkFailedError
from pvreplay.version import __version__

log = logging.getLogger(__name__)

FLIGHTS_DIR = "flights"
PLOTS_DIR = "plots"


@dataclass(frozen=True, slots=True)
class ClosedSweepResult:
    """What the closed-loop sweep wrote and its rows."""

    out_dir: Path
    keys: tuple[str, ...]
    rows: list[dict[str, Any]]
    ranked: dict[str, list[dict[str, Any]]]
    wall_s: float
    files: dict[str, Path] = field(default_factory=dict)


def sweep_closed(
    grid: str | Path,
    scenarios: str | Path | None,
    out_dir: str | Path,
    *,
    scenario_from: Sequence[str | Path] = (),
    config: str | Path | None = None,
    preset: str | None = None,
    sim_config: str | Path | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    force: bool = False,
    on_flight: Callable[[dict[str, Any]], None] | None = None,
) -> ClosedSweepResult:
    """Fly every combination of ``grid`` on every scenario and seed of ``scenarios``; write the outputs.

    Args:
        grid: the grid TOML (``sweep_grid``: ``pvreplay run`` keys with value lists).
        scenarios: the scenario TOML (``sim.scenarios``), or None with ``scenario_from``.
        scenario_from: logs whose situations are scenarios too (``commands.scenario_from``; the
            fit and its residuals go to ``situations.json``).
        config, preset: the pipeline's base (a ``pvreplay run`` TOML; the preset, ``sim`` by default).
        sim_config: a ``pvreplay simulate`` TOML the scenarios start from (camera, noise, scene, ...).

    Raises:
        ConfigError: a bad grid, scenario or base file, naming the key and the file, before any flight.
        WorkFailedError: a flight failed (after all were flown and the outputs written).
    """
    from pvreplay import config as mechanism
    from pvreplay.commands._outputs import OutputClaim
    from pvreplay.commands.sweep_grid import combinations, swept_keys, value_text
    from pvreplay.settings.simulate import to_toml
    from pvreplay.sim.scenarios import load_scenarios

    t_start = time.perf_counter()
    chosen = preset or "sim"
    base_run = mechanism.read_toml(config) if config is not None else {}
    combos = combinations(grid, base_run, preset=chosen, base_where=None if config is None else str(config))
    keys = swept_keys(combos)
    base_sim = mechanism.read_toml(sim_config) if sim_config is not None else {}
    scens = load_scenarios(scenarios, base_sim) if scenarios is not None else []
    situations = []
    for log in scenario_from:
        from pvreplay.commands.scenario_from import scenario_from_log

        scen, report = scenario_from_log(Path(log), preset=preset or "real")
        scens.append(scen)
        situations.append({"scenario": scen.name, **report})
    if not scens:
        raise InputError("no scenario: give --closed-loop SCENARIOS.toml or --scenario-from LOG")
    if len({s.name for s in scens}) != len(scens):
        raise InputError("two scenarios have one name", hint="rename the logs or the [[scenario]] tables")
    jobs = []
    for c in combos:
        pipeline: dict[str, Any] = {"preset": c.values.get("preset", chosen)}
        if config is not None:
            pipeline["config"] = str(Path(config).resolve())
        pipeline.update({k: v for k, v in c.values.items() if k != "preset"})
        for s in scens:
            jobs += [
                Flight(c.index, s.name, seed, s.sim_config(base_sim, seed, pipeline)) for seed in s.seeds
            ]
    _warn_short(jobs)
    out_dir = Path(out_dir)
    rows: list[dict[str, Any]] = []
    traces: dict[str, list[dict[str, Any]]] = {}
    with OutputClaim(out_dir, force=force, command="sweep") as claim, claim.building() as tmp:
        if situations:
            (tmp / "situations.json").write_text(json.dumps(situations, indent=1) + "\n", encoding="utf-8")
        for job in jobs:
            target = tmp / FLIGHTS_DIR / combos[job.combination].name / f"{job.scenario}-{job.seed}.toml"
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(to_toml(job.config), encoding="utf-8")
        for res in execute(jobs, workers, scheduler):
            c = combos[res["combination"]]
            trace = res.pop("trace", None)
            row = {**res, "combination": c.name}
            row.update({k: value_text(c.values[k]) if k in c.values else "" for k in keys})
            rows.append(row)
            if trace is not None:
                traces.setdefault(c.name, []).append(
                    {"scenario": row["scenario"], "seed": row["seed"], **trace}
                )
            if on_flight is not None:
                on_flight(row)
        order = {
            (c.name, s.name, seed): i
            for i, (c, s, seed) in enumerate((c, s, seed) for c in combos for s in scens for seed in s.seeds)
        }
        rows.sort(key=lambda r: order[(r["combination"], r["scenario"], r["seed"])])
        for tr in traces.values():
            tr.sort(key=lambda t: (t["scenario"], t["seed"]))
        wall = time.perf_counter() - t_start
        table_combos = [
            {"combination": c.name, **{k: value_text(c.values[k]) if k in c.values else "" for k in keys}}
            for c in combos
        ]
        scen_rows = [
            {
                "scenario": s.name,
                "settings": ", ".join(
                    f"{k} = {v}"
                    for k, v in (
                        *s.settings,
                        *(("scene." + k, v) for k, v in s.scene),
                        *(("disturbance." + k, v) for k, v in s.disturbance),
                    )
                )
                or "(base)",
                "seeds": " ".join(str(x) for x in s.seeds),
            }
            for s in scens
        ]
        ranked = _write(tmp, out_dir, keys, table_combos, scen_rows, rows, traces, wall, workers, scheduler)
    files = {n: out_dir / n for n in ("sweep.csv", "sweep.json", "ranked.csv", "sweep.html", FLIGHTS_DIR)}
    failures = [r for r in rows if r["status"] != "ok"]
    if failures:
        raise WorkFailedError(
            f"{len(failures)} of {len(rows)} flights failed (first: {failures[0]['error']})",
            path=out_dir,
            hint=f"see {out_dir / 'sweep.csv'}",
        )
    return ClosedSweepResult(out_dir, tuple(keys), rows, ranked, wall, files)


def _write(
    tmp: Path,
    out_dir: Path,
    keys: Sequence[str],
    combos: Sequence[Mapping[str, Any]],
    scenarios: Sequence[Mapping[str, Any]],
    rows: list[dict[str, Any]],
    traces: Mapping[str, Sequence[Mapping[str, Any]]],
    wall: float,
    workers: int,
    scheduler: str | None,
) -> dict[str, list[dict[str, Any]]]:
    from pvreplay.commands.run_summary import plain
    from pvreplay.report import closed_sweep as rep
    from pvreplay.report.batch import rows_to_csv
    from pvreplay.report.flight_outcomes import COLUMNS

    columns = ["combination", *keys, "scenario", "seed", "status", "error", *COLUMNS, "wall_s"]
    rows_to_csv(rows, tmp / "sweep.csv", columns)
    tables = {m.column: rep.ranked(rows, m, keys, combos) for m in rep.METRICS}
    rows_to_csv(
        [r for t in tables.values() for r in t],
        tmp / "ranked.csv",
        ["metric", "rank", "combination", *keys, "mean", "worst", "worst_scenario", "n_scenarios"],
    )
    doc = {
        "pvreplay_version": __version__,
        "mode": "closed-loop",
        "keys": list(keys),
        "combinations": combos,
        "scenarios": scenarios,
        "flights": len(rows),
        "workers": 0 if scheduler else workers,
        "scheduler": scheduler,
        "wall_s": wall,
        "rows": rows,
        "ranked": tables,
    }
    (tmp / "sweep.json").write_text(
        json.dumps(plain(doc), indent=1, allow_nan=False) + "\n", encoding="utf-8"
    )
    pareto = rep.pareto_plot(tables, tmp / PLOTS_DIR / "pareto.png")
    shown = [rep.trace_plot(name, tr, tmp / PLOTS_DIR / f"traces_{name}.png") for name, tr in traces.items()]
    page = rep.page(
        title=f"pvreplay sweep --closed-loop: {len(combos)} combinations x {len(scenarios)} scenarios",
        subtitle=f"pvreplay {__version__}: {len(rows)} flights in {wall:.1f} s (renderer in the loop)",
        keys=keys,
        combos=combos,
        scenarios=scenarios,
        tables=tables,
        pareto=pareto,
        traces=list(zip(traces, shown, strict=True)),
        rows=rows,
        columns=["combination", *keys, "scenario", "seed", "status", *COLUMNS[2:12]],
    )
    (tmp / "sweep.html").write_text(page, encoding="utf-8")
    return tables


def format_flight(row: Mapping[str, Any]) -> str:
    """The console line per flight."""
    if row["status"] != "ok":
        return f"{row['combination']} {row['scenario']}/{row['seed']}: failed: {row['error']}"
    return (
        f"{row['combination']} {row['scenario']}/{row['seed']}: final |r~| {row['final_abs_r_max']:.4g}, "
        f"|theta~| {row['final_abs_theta_max']:.4g}, RMS input rate {row['rms_input_rate']:.3g}"
    )


def format_result(result: ClosedSweepResult) -> str:
    """The closing lines: the headline ranking and where the outputs went."""
    best = result.ranked["final_abs_r_max"][0]
    lines = [
        f"{len(result.rows)} flights in {result.wall_s:.1f} s; best by final |r~|: {best['combination']} "
        f"(mean {best['mean']:.4g}, worst {best['worst']:.4g} on {best['worst_scenario']})"
    ]
    return "\n".join(lines + [f"wrote {p}" for p in result.files.values()])


def closed_loop_command(
    logs: Sequence[Path],
    grid: Path,
    out: Path,
    scenarios: Path | None,
    scenario_from: Sequence[Path],
    config: Path | None,
    preset: str | None,
    sim_config: Path | None,
    workers: int,
    scheduler: str | None,
    force: bool,
    echo: Callable[[str], None],
) -> str:
    """The CLI's ``sweep --closed-loop``: checks the options, flies, returns the closing lines."""
    if scenarios is None and not scenario_from:
        raise InputError("--sim-config needs --closed-loop SCENARIOS.toml or --scenario-from LOG")
    if logs:
        raise InputError("a closed-loop sweep flies scenarios: give no LOG", hint="or --scenario-from LOG")
    result = sweep_closed(
        grid, scenarios, out, scenario_from=scenario_from, config=config, preset=preset,
        sim_config=sim_config, workers=workers, scheduler=scheduler, force=force,
        on_flight=lambda row: echo(format_flight(row)),
    )  # fmt: skip
    return format_result(result)


def _warn_short(jobs: Sequence[Any]) -> None:
    """Flights no longer than the final window: their "final" maxima would include the start."""
    from pvreplay.report.settling import FINAL_WINDOW_S

    short = sorted({j.scenario for j in jobs if j.config.flight.duration_s <= FINAL_WINDOW_S})
    if short:
        log.warning(
            "scenario %s: flights no longer than the %g s final window, so the final-window maxima "
            "include the start; give a longer duration_s",
            ", ".join(short), FINAL_WINDOW_S,
        )  # fmt: skip
