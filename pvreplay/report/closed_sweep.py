"""The closed-loop sweep's tables, figures and page, from its rows (one per combination, scenario, seed).

A combination's value of a metric on a scenario is the mean over that scenario's seeds; over
the scenarios it is ranked by their ``mean`` and shown with its ``worst`` (the largest for a
lower-is-better metric) beside it. A flight that failed, or a settling time of a flight
that did not settle (NaN in ``sweep.csv``), counts as the flight's whole duration: not
settling is worse than settling late, and leaving it out would reward it. A flight with no
valid frame in its final window (it lost the array) has no final error: its combination's
mean over scenarios is then NaN and ranks after the complete ones, with ``n_scenarios``
counting the others and ``worst_scenario`` naming the first it lost. Among those, fewer lost
scenarios rank first, then the mean over the scenarios they kept: no two combinations tie
because they both lost one.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pvreplay.report import html
from pvreplay.report.sweep_table import Metric

#: What a closed-loop sweep ranks by, the first one being the headline.
METRICS: tuple[Metric, ...] = (
    Metric("final_abs_r_max", "final-window max |r~| [-]"),
    Metric("final_abs_theta_max", "final-window max |theta~| [rad]"),
    Metric("final_abs_vx_max", "final-window max |vx~| [m/s]"),
    Metric("settling_r_s", "settling time of r~ [s]"),
    Metric("settling_theta_s", "settling time of theta~ [s]"),
    Metric("settling_vx_s", "settling time of vx~ [s]"),
    Metric("height_over_bound_m", "max height over the NMPC bound [m]"),
    Metric("no_lines_share", "share of frames without lines"),
    Metric("rms_input", "RMS input [m/s, rad/s]"),
    Metric("rms_input_rate", "RMS input rate [1/s]"),
    Metric("max_abs_input_rate", "max |input rate| [1/s]"),
    Metric("solver_failures", "frames the solver failed"),
)
#: The Pareto view: final error against effort.
PARETO = ("rms_input_rate", "final_abs_r_max")
_SETTLING = ("settling_r_s", "settling_theta_s", "settling_vx_s")


def _value(row: Mapping[str, Any], column: str) -> float:
    v = row.get(column)
    x = math.nan if v is None or isinstance(v, bool | str) else float(v)
    if row.get("status") != "ok" or (column in _SETTLING and not math.isfinite(x)):
        return float(row.get("duration_s") or math.nan) if column in _SETTLING else math.nan
    return x


def per_scenario(rows: Sequence[Mapping[str, Any]], column: str) -> dict[str, dict[str, float]]:
    """``{combination: {scenario: mean over its seeds}}``."""
    acc: dict[str, dict[str, list[float]]] = {}
    for r in rows:
        acc.setdefault(str(r["combination"]), {}).setdefault(str(r["scenario"]), []).append(_value(r, column))
    out: dict[str, dict[str, float]] = {}
    for combo, by in acc.items():
        out[combo] = {}
        for scen, values in by.items():
            a = np.array(values, dtype=float)
            out[combo][scen] = float(np.mean(a)) if np.isfinite(a).all() and a.size else math.nan
    return out


def ranked(
    rows: Sequence[Mapping[str, Any]],
    metric: Metric,
    keys: Sequence[str],
    combos: Sequence[Mapping[str, Any]],
) -> list[dict[str, Any]]:
    """Combinations best first by the mean over scenarios, with the worst scenario's value and name."""
    table = per_scenario(rows, metric.column)
    sign = 1.0 if metric.lower_is_better else -1.0
    out = []
    for c in combos:
        by = table.get(str(c["combination"]), {})
        vals = {s: v for s, v in by.items() if math.isfinite(v)}
        complete = len(vals) == len(by) and bool(by)
        mean = float(np.mean(list(vals.values()))) if complete else math.nan
        worst_s = max(vals, key=lambda s: sign * vals[s]) if complete else ""
        lost = sorted(s for s in by if s not in vals)
        kept = float(np.mean(list(vals.values()))) if vals else math.nan
        out.append(
            {
                "_order": (len(lost) if by else math.inf, sign * kept if math.isfinite(kept) else math.inf),
                "metric": metric.column,
                "combination": c["combination"],
                **{k: c.get(k, "") for k in keys},
                "mean": mean,
                "worst": vals[worst_s] if worst_s else math.nan,
                "worst_scenario": worst_s or (lost[0] if lost else ""),
                "n_scenarios": len(vals),
            }
        )
    out.sort(key=lambda r: r.pop("_order"))
    return [{"rank": i + 1, **r} for i, r in enumerate(out)]


def _figure(w: float, h: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h))
    FigureCanvasAgg(fig)
    return fig


def pareto_plot(tables: Mapping[str, Sequence[Mapping[str, Any]]], path: Path) -> Path:
    """Mean final |r~| over scenarios against the mean RMS input rate, one point per combination."""
    effort = {r["combination"]: r["mean"] for r in tables[PARETO[0]]}
    error = {r["combination"]: r["mean"] for r in tables[PARETO[1]]}
    fig = _figure(6.0, 4.2)
    ax = fig.add_subplot(1, 1, 1)
    names = [c for c in effort if math.isfinite(effort[c]) and math.isfinite(error.get(c, math.nan))]
    xs, ys = [effort[c] for c in names], [error[c] for c in names]
    ax.scatter(xs, ys)
    front = [
        c
        for c in names
        if not any(
            effort[o] <= effort[c]
            and error[o] <= error[c]
            and o != c
            and (effort[o], error[o]) != (effort[c], error[c])
            for o in names
        )
    ]
    front.sort(key=lambda c: effort[c])
    ax.plot([effort[c] for c in front], [error[c] for c in front], "r--", label="Pareto front")
    for c in names:
        ax.annotate(c, (effort[c], error[c]), fontsize=8)
    ax.set_xlabel("mean RMS input rate over scenarios [1/s]")
    ax.set_ylabel("mean final-window max |r~|")
    left_out = [c for c in effort if c not in names]
    if left_out:  # they lost the array in a scenario: no final error to place them by
        ax.set_title(f"not shown (lost the array in a scenario): {', '.join(left_out)}", fontsize=8)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    return path


def trace_plot(name: str, traces: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """|r~| and |theta~| against time of every flight of one combination (one line per scenario, seed)."""
    fig = _figure(9.0, 3.2)
    axes = [fig.add_subplot(1, 2, i + 1) for i in range(2)]
    for tr in traces:
        label = f"{tr['scenario']}/{tr['seed']}"
        for ax, key in zip(axes, ("err_r", "err_theta"), strict=True):
            ax.plot(tr["t_s"], np.abs(np.asarray(tr[key], dtype=float)), lw=0.8, label=label)
    axes[0].set_ylabel("|r~|")
    axes[1].set_ylabel("|theta~| [rad]")
    for ax in axes:
        ax.set_xlabel("t [s]")
        ax.set_yscale("log")
    axes[0].set_title(name, fontsize=9)
    if len(traces) <= 8:
        axes[1].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    return path


def page(
    *,
    title: str,
    subtitle: str,
    keys: Sequence[str],
    combos: Sequence[Mapping[str, Any]],
    scenarios: Sequence[Mapping[str, Any]],
    tables: Mapping[str, Sequence[Mapping[str, Any]]],
    pareto: Path,
    traces: Sequence[tuple[str, Path]],
    rows: Sequence[Mapping[str, Any]],
    columns: Sequence[str],
) -> str:
    """The page: combinations, scenarios, the Pareto view, a ranking per metric, traces, all flights."""
    labels = {m.column: m.label for m in METRICS}
    sections = [
        html.section(
            "Combinations",
            html.table(combos, ["combination", *keys], text_columns=("combination", *keys)),
            note="Every combination flew every scenario and seed in closed loop (renderer, extractor, "
            "filter, servo, NMPC and the UAV model); the features, errors and commands differ because "
            "the settings fly the UAV.",
        ),
        html.section("Scenarios", html.table(scenarios, text_columns=("scenario", "settings", "seeds"))),
        html.section(
            "Final error against effort",
            html.figure(pareto, "mean over scenarios, one point per combination"),
            note="Lower left is better; the dashed line joins the combinations no other beats in both.",
        ),
    ]
    for metric, table in tables.items():
        sections.append(
            html.section(
                f"Ranked by {labels.get(metric, metric)}",
                html.table(
                    table,
                    ["rank", "combination", *keys, "mean", "worst", "worst_scenario", "n_scenarios"],
                    text_columns=("combination", *keys, "worst_scenario"),
                ),
                note="mean over scenarios of the mean over seeds; worst: the worst scenario's value. "
                "A flight that did not settle counts its whole duration. A combination that lost the "
                "array in a scenario has no final error there (mean -): it ranks after the others, by "
                "how many it lost and then by the scenarios it kept; worst_scenario names the first lost.",
            )
        )
    for name, path in traces:
        sections.append(html.section(f"Traces of {name}", html.figure(path, f"every flight of {name}")))
    sections.append(
        html.section(
            "All flights", html.table(rows, columns, text_columns=("combination", "scenario", *keys))
        )
    )
    return html.page(title, sections, subtitle)
