"""The figures of ``pvreplay report``: errors of every run and their across-run band, run time.

The error figure follows the paper's eight-experiment figure: on the left every run's
signal against time since its first valid frame (thin), on the right the across-run mean
of ``|x|`` with a +-std band, and the number of runs present (the band is only as good as
that number). Matplotlib's object API on the Agg canvas only, as in ``run_plots``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pvreplay.report.batch import AcrossRuns, Run, valid_mask

#: Axis labels of the paper's signals; any other column is labelled by its name.
LABELS: dict[str, str] = {
    "err_r": r"$\tilde r$ [-]",
    "err_theta": r"$\tilde\theta$ [rad]",
    "err_vx": r"$\tilde v_x$ [m/s]",
}
#: The same for the absolute values the across-run statistics are taken of.
ABS_LABELS: dict[str, str] = {
    "err_r": r"$|\tilde r|$ [-]",
    "err_theta": r"$|\tilde\theta|$ [rad]",
    "err_vx": r"$|\tilde v_x|$ [m/s]",
}


def _figure(size: tuple[float, float]) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path


def _run_trace(run: Run, signal: str, t0_ns: int, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Time since alignment and the signal, NaN on invalid frames so the line breaks there."""
    t = (run.t_ns - t0_ns) / 1e9
    x = np.where(valid, run.signals[signal], np.nan)
    return t, x


def plot_errors_across(
    runs: Sequence[Run],
    across: AcrossRuns,
    path: Path,
    valid_statuses: Sequence[str] = ("ok",),
    title: str = "",
) -> Path:
    """Left: each run (thin) with the mean |x|; right: mean |x| +- std and the runs present."""
    signals = list(across.mean)
    fig = _figure((11.0, 0.8 + 2.4 * max(1, len(signals))))
    axes = fig.subplots(max(1, len(signals)), 2, sharex=True, squeeze=False)
    t = across.t_s
    by_name = {r.name: r for r in runs}
    colors = [f"C{i % 10}" for i in range(len(across.runs))]
    for row, s in enumerate(signals):
        ax_runs, ax_band = axes[row, 0], axes[row, 1]
        for name, color in zip(across.runs, colors, strict=True):
            run = by_name[name]
            ok = valid_mask(run, valid_statuses)
            t0 = int(run.t_ns[ok][0])
            tr, xr = _run_trace(run, s, t0, ok)
            keep = tr >= 0
            ax_runs.plot(tr[keep], xr[keep], lw=0.7, alpha=0.75, color=color, label=name)
        ax_runs.axhline(0.0, color="k", lw=0.5)
        ax_runs.set_ylabel(LABELS.get(s, s))
        ax_runs.grid(True, alpha=0.3)
        mean, std, n = across.mean[s], across.std[s], across.n_runs[s]
        band = np.isfinite(std)
        ax_band.fill_between(
            t, mean - std, mean + std, where=band, color="tab:blue", alpha=0.25, lw=0, label="mean +- std"
        )
        ax_band.plot(t, mean, color="tab:blue", lw=1.4, label="mean |x|")
        ax_band.axhline(0.0, color="k", lw=0.5)
        ax_band.set_ylabel(ABS_LABELS.get(s, f"|{s}|"))
        ax_band.grid(True, alpha=0.3)
        ax_n = ax_band.twinx()
        ax_n.step(t, n, where="mid", color="0.5", lw=0.8, alpha=0.7, label="runs present")
        ax_n.set_ylim(0, max(1, int(n.max()) if n.size else 1) * 1.05 + 0.5)
        ax_n.set_ylabel("runs", color="0.4", fontsize="small")
        ax_n.tick_params(axis="y", colors="0.4", labelsize="small")
    axes[-1, 0].set_xlabel("time since first valid frame [s]")
    axes[-1, 1].set_xlabel("time since first valid frame [s]")
    if not across.runs:
        axes[0, 0].text(
            0.5, 0.5, "no run has a valid frame", ha="center", va="center", transform=axes[0, 0].transAxes
        )
    elif len(across.runs) <= 10:
        axes[0, 0].legend(fontsize="x-small", ncols=2, loc="upper right")
    if across.runs:
        axes[0, 1].legend(fontsize="x-small", loc="upper right")
    head = f"{len(across.runs)} runs: errors (left) and mean/std of |x| across runs (right)"
    axes[0, 0].set_title(f"{title}: {head}" if title else head, loc="left", fontsize="medium")
    return _save(fig, path)


def plot_runtime_batch(rows: Sequence[Mapping[str, Any]], path: Path, title: str = "") -> Path:
    """Per-stage run time over all frames of all runs (median bar, mean dot, p95 tick) vs the paper."""
    fig = _figure((8.5, 4.2))
    ax = fig.subplots()
    shown = [r for r in rows if int(r.get("n", 0)) > 0]
    if shown:
        y = np.arange(len(shown))
        ax.barh(y, [r["median"] for r in shown], color="tab:blue", alpha=0.7, label="median (this machine)")
        ax.plot([r["mean"] for r in shown], y, "o", color="k", ms=4, label="mean")
        ax.plot([r["p95"] for r in shown], y, "|", color="tab:red", ms=14, mew=2, label="p95")
        paper = np.array([float(r.get("paper_jetson_ms", np.nan)) for r in shown])
        has = np.isfinite(paper)
        if has.any():
            ax.plot(paper[has], y[has], "D", color="tab:orange", ms=6, label="paper (Jetson Orin NX, mean)")
        ax.set_yticks(y, [str(r["stage"]) for r in shown])
        ax.invert_yaxis()
        top = max(max(r["p95"], r["median"]) for r in shown)
        top = max(top, float(np.nanmax(paper)) if has.any() else 0.0)
        ax.set_xlim(0.0, 1.15 * top)
        ax.legend(fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.14), ncols=2)
    else:
        ax.text(0.5, 0.5, "no timing columns", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("time per frame [ms]")
    ax.grid(True, alpha=0.3, axis="x")
    head = "run time per stage, all frames of all runs"
    ax.set_title(f"{title}: {head}" if title else head)
    return _save(fig, path)
