"""The sweep's figures: each metric against each swept key, mean over logs with the spread.

One PNG per swept key, one panel per metric; each line is one setting of the other swept
keys, its points the mean over logs and the bars the standard deviation over logs. Same
Agg-only, no-pyplot rules as ``run_plots``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pvreplay.report.sweep_table import Metric, against_key

#: At most this many lines per panel are labelled in the legend (the rest are still drawn).
_LEGEND_LINES = 8


def _figure(rows: int, cols: int) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.0 * cols, 0.8 + 2.8 * rows))
    FigureCanvasAgg(fig)
    return fig


def file_name(key: str) -> str:
    """``servo.K`` -> ``servo.K.png`` (anything but letters, digits, ``._-`` becomes ``_``)."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", key) + ".png"


def plot_key(
    rows: Sequence[Mapping[str, Any]], key: str, keys: Sequence[str], metrics: Sequence[Metric], path: Path
) -> Path:
    """Every metric against ``key`` into ``path``."""
    cols = 2 if len(metrics) > 1 else 1
    nrows = math.ceil(len(metrics) / cols)
    fig = _figure(nrows, cols)
    height = 0.8 + 2.8 * nrows
    fig.subplots_adjust(left=0.09, right=0.98, top=1 - 0.75 / height, bottom=0.45 / height, hspace=0.5)
    axes = fig.subplots(nrows, cols, squeeze=False).ravel()
    for ax, metric in zip(axes, metrics, strict=False):
        xs, series = against_key(rows, metric.column, key, keys)
        x = np.arange(len(xs))
        for i, (label, (mean, std)) in enumerate(series.items()):
            ax.errorbar(
                x + (i - (len(series) - 1) / 2) * 0.04, mean, yerr=np.nan_to_num(std), marker="o", ms=4,
                capsize=3, lw=1.0, label=label if i < _LEGEND_LINES else None,
            )  # fmt: skip
        ax.set_xticks(x, xs, fontsize="small", rotation=15 if max(map(len, xs), default=0) > 10 else 0)
        ax.set_title(
            metric.label + (" (higher is better)" if not metric.lower_is_better else ""), fontsize="medium"
        )
        ax.grid(True, alpha=0.3)
        ax.ticklabel_format(axis="y", useOffset=False)
        if len(series) > 1 and ax is axes[0]:
            ax.legend(fontsize="x-small")
    for ax in axes[len(metrics) :]:
        ax.set_visible(False)
    fig.suptitle(f"metrics against {key} (mean over logs, bars: std over logs)", fontsize="medium", y=0.995)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90, pil_kwargs={"compress_level": 1})
    return path


def write_sweep_plots(
    rows: Sequence[Mapping[str, Any]], keys: Sequence[str], metrics: Sequence[Metric], plots_dir: Path
) -> list[Path]:
    """One figure per swept key; none without metrics."""
    if not metrics:
        return []
    return [plot_key(rows, key, keys, metrics, Path(plots_dir) / file_name(key)) for key in keys]
