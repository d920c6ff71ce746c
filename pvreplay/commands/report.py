"""``pvreplay report`` as a library function: run folders -> CSV tables, PNGs, one HTML page.

``write_report`` loads every run (a folder of ``pvreplay run``, or a parent of several),
computes the paper's statistics per run and across runs (``report.batch``), draws the
figures (``report.batch_plots``) and assembles ``report.html`` (``report.html``). Outputs
are built in a hidden temporary folder and moved into place only when all exist, so a
failure never leaves a half report that blocks the next attempt without ``--force``; and
only the report's own files are ever replaced, never anything else in ``--out``.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pvreplay.commands._files import check_outputs
from pvreplay.errors import InputError, WorkFailedError
from pvreplay.report.batch import DEFAULT_SIGNALS, DEFAULT_VALID
from pvreplay.version import __version__

ACROSS_CSV = "across_runs.csv"
PER_RUN_CSV = "per_run.csv"
RUNTIME_CSV = "runtime.csv"
ERRORS_PNG = "errors_across_runs.png"
RUNTIME_PNG = "runtime.png"
REPORT_HTML = "report.html"
#: Every file the report writes; only these are checked for and replaced with ``force``.
OUTPUTS: tuple[str, ...] = (ACROSS_CSV, PER_RUN_CSV, RUNTIME_CSV, ERRORS_PNG, RUNTIME_PNG, REPORT_HTML)
#: At most this many rows of the across-run table go into the HTML (the CSV has them all).
HTML_ACROSS_ROWS = 40


@dataclass(frozen=True, slots=True)
class ReportOptions:
    """What to compute: grid step (s), signals, final window (s), which statuses count as valid."""

    grid_s: float = 0.05
    signals: tuple[str, ...] = DEFAULT_SIGNALS
    final_window_s: float = 5.0
    valid_statuses: tuple[str, ...] = DEFAULT_VALID
    force: bool = False

    def checked(self) -> ReportOptions:
        """Self, after rejecting values no report can be made with (one clear line each)."""
        if not self.signals:
            raise InputError("no signals given (e.g. --signals err_r,err_theta,err_vx)")
        if len(set(self.signals)) != len(self.signals):
            raise InputError(f"a signal is named twice in {','.join(self.signals)}")
        if not (math.isfinite(self.grid_s) and self.grid_s > 0):
            raise InputError(f"--grid-s must be a positive number of seconds, not {self.grid_s}")
        if not (math.isfinite(self.final_window_s) and self.final_window_s >= 0):
            raise InputError(f"--final-window must be >= 0 seconds, not {self.final_window_s}")
        if not self.valid_statuses:
            raise InputError("no valid statuses given (e.g. ok)")
        return self


@dataclass(frozen=True, slots=True)
class ReportResult:
    """Where everything went, and the numbers the console prints."""

    out_dir: Path
    run_dirs: tuple[Path, ...]
    runs: tuple[str, ...]
    aligned_runs: tuple[str, ...]
    skipped: tuple[str, ...]
    grid_s: float
    grid_steps: int
    signals: tuple[str, ...]
    per_run: list[dict[str, Any]] = field(default_factory=list)
    runtime: list[dict[str, Any]] = field(default_factory=list)
    files: dict[str, Path] = field(default_factory=dict)


def ordered_statuses(statuses: Iterable[str]) -> list[str]:
    """``ok`` first (the valid frames), then the others by name: stable columns across reports."""
    seen = set(statuses)
    return [s for s in ("ok",) if s in seen] + sorted(seen - {"ok"})


def write_report(
    run_dirs: Sequence[str | Path],
    out_dir: str | Path = "report",
    options: ReportOptions | None = None,
) -> ReportResult:
    """Batch statistics over runs of ``pvreplay run``; writes the ``OUTPUTS`` into ``out_dir``.

    Raises:
        InputError: no runs found, a ``frames.csv`` without the needed columns, bad options,
            existing outputs without ``force``.
        WorkFailedError: no run has a valid frame (the tables are still written).
    """
    from pvreplay.report import batch
    from pvreplay.report.batch_plots import plot_errors_across, plot_runtime_batch

    opts = (options or ReportOptions()).checked()
    out_dir = Path(out_dir)
    if not run_dirs:
        raise InputError("no RUN_DIR given")
    check_outputs(out_dir, OUTPUTS, opts.force, "report")
    runs = batch.load_runs(run_dirs, opts.signals)
    across = batch.across_runs(runs, opts.signals, opts.grid_s, opts.valid_statuses)
    known = ordered_statuses(s for r in runs for s in r.status.tolist())
    per_run = [
        batch.per_run_row(r, opts.signals, opts.final_window_s, opts.valid_statuses, known) for r in runs
    ]
    runtime = batch.runtime_rows(runs)

    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".report.", suffix=".tmp", dir=out_dir))
    try:
        across_cols = ["t_s"] + [f"{s}_{k}" for s in opts.signals for k in ("mean", "std", "n_runs")]
        batch.rows_to_csv(across.rows(), tmp / ACROSS_CSV, across_cols)
        batch.rows_to_csv(per_run, tmp / PER_RUN_CSV)
        batch.rows_to_csv(runtime, tmp / RUNTIME_CSV)
        plot_errors_across(runs, across, tmp / ERRORS_PNG, opts.valid_statuses)
        plot_runtime_batch(runtime, tmp / RUNTIME_PNG)
        result = ReportResult(
            out_dir=out_dir,
            run_dirs=tuple(r.path for r in runs),
            runs=tuple(r.name for r in runs),
            aligned_runs=across.runs,
            skipped=across.skipped,
            grid_s=opts.grid_s,
            grid_steps=int(across.grid_ns.size),
            signals=opts.signals,
            per_run=per_run,
            runtime=runtime,
            files={n: out_dir / n for n in OUTPUTS},
        )
        (tmp / REPORT_HTML).write_text(_html(result, runs, across, tmp, opts), encoding="utf-8")
        for name in OUTPUTS:
            (tmp / name).replace(out_dir / name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if not across.runs:
        raise WorkFailedError(
            f"no run has a frame with status {'/'.join(opts.valid_statuses)}; "
            "nothing to align for the across-run statistics",
            path=out_dir,
            hint=f"see {out_dir / PER_RUN_CSV}",
        )
    return result


def _html(result: ReportResult, runs: Sequence[Any], across: Any, folder: Path, opts: ReportOptions) -> str:
    """The page: the figures embedded, the tables, and the definitions the numbers follow."""
    from pvreplay.report import html

    valid = "/".join(opts.valid_statuses)
    stats_note = (
        f"mean = (1/n) sum |x_i|, std^2 = 1/(n-1) sum (|x_i| - mean)^2 (paper Sec. III-C). Across runs: "
        f"each run aligned at its first frame with status {valid}, resampled to a {opts.grid_s:g} s grid by "
        "linear interpolation between adjacent valid frames (invalid frames are gaps, no extrapolation), "
        "then mean/std of |x| over the runs present at each time (n_runs)."
    )
    rows = across.rows()
    stride = max(1, math.ceil(len(rows) / HTML_ACROSS_ROWS))
    shown = rows[::stride]
    across_cols = ["t_s"] + [f"{s}_{k}" for s in opts.signals for k in ("mean", "std", "n_runs")]
    signal_cols = [f"{s}_{k}" for s in opts.signals for k in ("mean", "std", "final_mean", "final_max")]
    status_cols = [k for k in result.per_run[0] if k.startswith("n_")] if result.per_run else []
    per_run_cols = [
        "run",
        "log",
        "frames",
        "valid",
        *status_cols,
        "duration_s",
        "first_valid_s",
        *signal_cols,
    ]
    runtime_cols = ["stage", "mean", "median", "p95", "max", "n", "paper_jetson_ms"]
    inputs = [
        {
            "run": r.name,
            "folder": str(r.path),
            "log": (r.summary.get("input") or {}).get("path", ""),
            "sha256": (r.summary.get("input") or {}).get("sha256", ""),
        }
        for r in runs
    ]
    skipped = f" Left out (no valid frame): {', '.join(across.skipped)}." if across.skipped else ""
    sections = [
        html.section(
            "Errors across runs",
            html.figure(folder / ERRORS_PNG, "each run (left) and the across-run mean |x| +- std (right)"),
            html.table(shown, across_cols),
            note=stats_note
            + f" {len(shown)} of {len(rows)} grid times shown (every {stride * opts.grid_s:g} s); "
            f"all are in {ACROSS_CSV}." + skipped,
        ),
        html.section(
            "Per run",
            html.table(result.per_run, per_run_cols, text_columns=("run", "log")),
            note=f"Over the frames with status {valid}; final_* over the last {opts.final_window_s:g} s "
            "before each run's last valid frame (final_max: the bound the paper quotes).",
        ),
        html.section(
            "Run time",
            html.figure(folder / RUNTIME_PNG, "run time per stage over all frames of all runs"),
            html.table(result.runtime, runtime_cols, text_columns=("stage",)),
            note="ms per frame on this machine; paper: Jetson Orin NX averages (Table 3), whose feature "
            "extraction includes the Kalman filter (here extract + kalman). "
            "total = extract..nmpc, without decode.",
        ),
        *_divergence_section(result.per_run),
        html.section("Inputs", html.table(inputs, text_columns=("run", "folder", "log", "sha256"))),
    ]
    subtitle = (
        f"pvreplay {__version__}: {len(result.runs)} runs, signals {', '.join(opts.signals)}, "
        f"grid {opts.grid_s:g} s, {result.grid_steps} grid times"
    )
    return html.page(f"pvreplay report: {len(result.runs)} runs", sections, subtitle)


def _divergence_section(per_run: Sequence[dict[str, Any]]) -> list[str]:
    """Computed vs flown commands per run, for the runs whose log carried them (none: no section)."""
    from pvreplay.report import html
    from pvreplay.report.divergence import MAX_LAG_S
    from pvreplay.report.divergence import NOTE as DIVERGENCE_NOTE

    rows = [r for r in per_run if "div_nu_ref_u_n" in r]
    if not rows:
        return []
    cols = [
        f"div_{s}_{a}_{m}"
        for s in ("nu_ref", "nu_c")
        for a in ("u", "v", "w", "r")
        for m in ("rms", "lag_ms")
    ]
    cols = ["div_nu_ref_u_corr", "div_nu_ref_u_over_share", *cols]
    mean: dict[str, Any] = {"run": "mean over runs", "log": ""}
    for c in cols:
        values = [float(r[c]) for r in rows if isinstance(r.get(c), float | int) and math.isfinite(r[c])]
        mean[c] = sum(values) / len(values) if values else math.nan
    return [
        html.section(
            "Command divergence",
            html.table([*rows, mean], ["run", "log", *cols], text_columns=("run", "log")),
            note=DIVERGENCE_NOTE.format(max_lag=MAX_LAG_S, threshold="divergence.threshold")
            + f" All metrics per axis are in {PER_RUN_CSV}.",
        )
    ]


def _num(v: Any, width: int = 9) -> str:
    if isinstance(v, float) and math.isnan(v):
        return "-".rjust(width)
    return f"{v:{width}.4g}" if isinstance(v, float) else f"{v!s:>{width}}"


def format_result(result: ReportResult) -> str:
    """The console lines: where everything went and a short per-run and run-time table."""
    lines = [
        f"{len(result.runs)} run{'s' if len(result.runs) != 1 else ''} found: {', '.join(result.runs)}",
        f"across runs: {len(result.aligned_runs)} aligned, {result.grid_steps} times on a "
        f"{result.grid_s:g} s grid"
        + (f" (left out, no valid frame: {', '.join(result.skipped)})" if result.skipped else ""),
    ]
    head = f"  {'run':<20} {'frames':>7} {'valid':>7}" + "".join(
        f" {s + ' mean|x|':>16}" for s in result.signals
    )
    lines.append(head)
    for r in result.per_run:
        name = str(r["run"])
        name = name if len(name) <= 20 else "..." + name[-17:]
        cells = "".join(f" {_num(r[f'{s}_mean'], 16)}" for s in result.signals)
        lines.append(f"  {name:<20} {r['frames']:>7} {r['valid']:>7}{cells}")
    lines.append(f"  {'run time ms':<20} {'mean':>9} {'median':>9} {'p95':>9} {'paper':>9}")
    for r in result.runtime:
        if r["n"]:
            lines.append(
                f"  {r['stage']:<20} {_num(r['mean'])} {_num(r['median'])} {_num(r['p95'])} "
                f"{_num(r['paper_jetson_ms'])}"
            )
    for name in OUTPUTS:
        lines.append(f"wrote {result.files[name]}")
    return "\n".join(lines)
