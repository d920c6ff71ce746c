"""``reproduce``'s results under a second reading (``experiments.readings``): summarised as the
paper's are, its eight flights written as run folders with their own report."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from pvreplay.experiments.readings import READINGS


def _json_safe(value: Any) -> Any:
    """``inf`` as the string ``config.to_dict`` writes for it (``json.dumps`` would write ``Infinity``)."""
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and value in (float("inf"), -float("inf")):
        return "inf" if value > 0 else "-inf"
    return value


def reading_results(
    reading: str,
    metrics: Mapping[str, Mapping[str, dict[str, Any]]],
    flights: Mapping[tuple[str, str], Any],
    specs: Sequence[Any],
    eight_dir: Path,
    summarise: Mapping[str, Any],  # reproduce's per-experiment summaries, by experiment
    write_frames: Callable[[Path, Any, Any], None],
    final_window_s: float,
) -> dict[str, Any]:
    """The reading's ``{w_selection, workspace, eight_flights}``, summarised as the paper's are.

    Its eight flights are written as ``pvreplay run`` folders under ``eight_dir/<reading>/`` with
    their own ``pvreplay report`` (``report_info`` as the top-level key has).
    """
    from pvreplay.commands.report import ERRORS_PNG, ReportOptions, write_report

    by_spec = {(s.experiment, s.name): s for s in specs}
    folder = eight_dir / reading
    experiment = f"{reading}/eight_flights"
    names = sorted(metrics[experiment], key=int)
    for name in names:  # the summary's overrides as strict JSON (their OCP has infinite bounds)
        spec = by_spec[(experiment, name)]
        shown = dataclasses.replace(spec, overrides=tuple((k, _json_safe(v)) for k, v in spec.overrides))
        write_frames(folder / name, flights[(experiment, name)], shown)
    report = write_report(
        [folder / n for n in names],
        folder / "report",
        ReportOptions(final_window_s=final_window_s, force=True),
    )
    info = {"folder": str(report.out_dir), "errors_png": str(report.files[ERRORS_PNG])}
    return {
        "w_selection": summarise["w_selection"](metrics[f"{reading}/w_selection"]),
        "workspace": summarise["workspace"](metrics[f"{reading}/workspace"]),
        "eight_flights": summarise["eight_flights"](metrics[experiment], info),
        "overrides": {k: _json_safe(v) for k, v in READINGS[reading].items()},
    }


__all__ = ["reading_results"]
