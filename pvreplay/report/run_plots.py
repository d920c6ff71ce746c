"""The per-run figures of ``pvreplay run`` (DESIGN "Output of pvreplay run": ``plots/``).

Matplotlib's object API on the Agg canvas only: no ``pyplot``, no global state, no backend
switch at import, so plotting works headless and in worker processes. Every function takes
the ``frames.csv`` columns (a mapping of column names to arrays: ``report.frame_table``,
or a pandas DataFrame) and writes one PNG; time is in seconds from the first frame, the
only place seconds appear.

Kept cheap (the figures were 3 s of a 5 s ``pvreplay run``): fixed margins instead of the
constrained layout (which draws each figure several times to measure it), plain-text
labels instead of mathtext, few ticks (every tick is five artists), titles and axis labels
at fixed positions (otherwise every tick label is measured to place them), the empty
figures laid out and drawn once beforehand where a helper has the time (``Prepared``),
the lost-feature bands as one collection per axes, long series decimated to at most
``MAX_POINTS`` points (the minimum and maximum of each bucket, so no peak disappears),
PNGs written with light zlib compression.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pvreplay.numeric import median
from pvreplay.report.stats import percentile

#: Shaded in the error and command plots: frames where the controller had no valid features.
_LOST = ("no_lines", "decode_error", "no_odom", "nan_odom", "time_backwards", "error")
#: Points per drawn series at most (an image 900 px wide shows no more).
MAX_POINTS = 2000
#: Points of the time-coloured trajectory scatter at most.
MAX_MARKERS = 600


#: Ticks made per axis beforehand: ``MaxNLocator(n)`` gives up to ``n + 1`` in view, and one
#: beyond each end.
_TICKS_MADE = 9


class Prepared:
    """Empty figures of the named plots, laid out and drawn once before the data is there.

    Most of the cost of a figure is its axes and their ticks (five artists each, made when
    the axes are first drawn), not the data. A plot helper builds them while the replay
    runs; the plot then only adds its lines and reuses the ticks. ``stop`` is asked before
    each figure (True: leave the rest to be laid out when drawn).
    """

    def __init__(self, names: Any = None, stop: Callable[[], bool] | None = None) -> None:
        from matplotlib.ticker import NullLocator

        self._ready: dict[str, tuple[Any, Any]] = {}
        for name in (*PLOTS, "divergence") if names is None else names:
            if stop is not None and stop():  # the data is there: draw now, lay out the rest then
                break
            fig = _new_figure()
            axes = _LAYOUTS[name](fig)
            fig.canvas.draw()  # fonts loaded, axes made
            for ax in fig.axes:  # as many ticks as the locators give on any data (few_ticks)
                for axis in (ax.xaxis, ax.yaxis):
                    if not isinstance(axis.get_major_locator(), NullLocator):  # the rows above the time axis
                        axis.get_major_ticks(_TICKS_MADE)
            self._ready[name] = (fig, axes)

    def take(self, name: str) -> tuple[Any, Any]:
        """The prepared figure and axes of ``name`` (once), or a fresh one."""
        got = self._ready.pop(name, None)
        if got is None:
            fig = _new_figure()
            got = (fig, _LAYOUTS[name](fig))
        return got


def _new_figure() -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure()
    FigureCanvasAgg(fig)
    return fig


def _reset(fig: Any, width: float, height: float, **margins: float) -> Any:
    """``fig`` at ``width x height`` inches with fixed margins."""
    fig.set_size_inches(width, height)
    fig.subplots_adjust(**{"left": 0.09, "right": 0.98, "top": 0.94, "bottom": 0.1, **margins})
    return fig


def _fixed_labels(fig: Any, axes: Any, below_in: float = 0.27, left_in: float = 0.62) -> None:
    """Axis labels at fixed distances (inches) from their axes.

    Otherwise matplotlib measures every tick label of the axes (and of those sharing them)
    to place the labels, at every draw.
    """
    width_in, height_in = fig.get_size_inches()
    for ax in np.ravel(axes):
        box = ax.get_position()
        ax.xaxis.set_label_coords(0.5, -below_in / (box.height * height_in))
        ax.yaxis.set_label_coords(-left_in / (box.width * width_in), 0.5)


def _rows(fig: Any, rows: int, height: float = 2.2, cols: int = 1, width: float = 9.0) -> Any:
    """``rows`` axes over each other on one time axis (per column): the time-series figures.

    The axes are not ``sharex``: only the bottom row has time ticks, the rows above get the
    same limits and its tick positions as plain grid lines (``_align_time``). A shared axis
    would give every row its own tick objects (five artists each, most of a figure's cost)
    only to hide their labels.
    """
    total = 0.6 + height * rows
    margins = {"top": 1.0 - 0.35 / total, "bottom": 0.5 / total, "hspace": 0.12}
    if cols > 1:
        margins["wspace"] = 0.22
    _reset(fig, width, total, **margins)
    axes = fig.subplots(rows, cols, squeeze=False)
    from matplotlib.ticker import NullLocator

    for k, ax in enumerate(axes.ravel()):
        _few_ticks(ax)
        ax.grid(True, alpha=0.3)
        if k < (rows - 1) * cols:  # not the bottom row
            ax.xaxis.set_major_locator(NullLocator())
            ax.xaxis.set_minor_locator(NullLocator())
    _fixed_labels(fig, axes)
    return axes[:, 0] if cols == 1 else axes


def _align_time(axes: Any, t: np.ndarray) -> None:
    """One time range on every axes of a ``_rows`` grid, with the bottom row's ticks as grid lines above."""
    grid = np.atleast_2d(np.asarray(axes, dtype=object).T).T  # (rows, cols)
    finite = t[np.isfinite(t)]
    if finite.size == 0:
        return
    lo, hi = float(finite.min()), float(finite.max())
    pad = 0.05 * (hi - lo) if hi > lo else 0.5  # matplotlib's default margins
    limits = (lo - pad, hi + pad)
    for ax in grid.ravel():
        ax.set_xlim(*limits)
    for col in grid.T:
        locs = [
            x for x in col[-1].xaxis.get_major_locator().tick_values(*limits) if limits[0] <= x <= limits[1]
        ]
        for ax in col[:-1]:
            ax.vlines(
                locs,
                0.0,
                1.0,
                transform=ax.get_xaxis_transform(),
                colors="#b0b0b0",
                linewidths=0.8,
                alpha=0.3,
                zorder=0.5,
            )


def _trajectory_layout(fig: Any) -> Any:
    _reset(fig, 10.0, 4.5, left=0.07, bottom=0.12, top=0.92, wspace=0.3)
    ax_xy, ax_z = fig.subplots(1, 2, width_ratios=(1.2, 1.0))
    _few_ticks(ax_xy, 6, 5)
    _few_ticks(ax_z, 6, 5)
    for ax in (ax_xy, ax_z):
        ax.grid(True, alpha=0.3)
    _fixed_labels(fig, (ax_xy, ax_z), left_in=0.5)
    return ax_xy, ax_z


def _runtime_layout(fig: Any) -> Any:
    _reset(fig, 8.0, 4.0, left=0.11, bottom=0.24, top=0.92)
    ax = fig.subplots()
    ax.grid(True, alpha=0.3, axis="x")
    return ax


def _divergence_layout(fig: Any) -> Any:
    return _rows(fig, 4, height=1.8, cols=2, width=11.0)


_LAYOUTS = {
    "errors": lambda fig: _rows(fig, 3),
    "commands": lambda fig: _rows(fig, 4),
    "trajectory": _trajectory_layout,
    "runtime": _runtime_layout,
    "divergence": _divergence_layout,
}


def _layout(name: str, layout: tuple[Any, Any] | None) -> tuple[Any, Any]:
    if layout is not None:
        return layout
    fig = _new_figure()
    return fig, _LAYOUTS[name](fig)


def _few_ticks(ax: Any, x: int = 6, y: int = 4) -> None:
    """At most ``x`` / ``y`` major ticks: every tick is four artists (marks and labels) to draw."""
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(x))
    ax.yaxis.set_major_locator(MaxNLocator(y))


def _time_s(df: Any) -> np.ndarray:
    t = np.asarray(df["t_ns"], dtype=np.int64)
    return (t - t[0]) / 1e9 if t.size else np.zeros(0)


def _col(df: Any, name: str) -> np.ndarray:
    if name in df:
        return np.asarray(df[name], dtype=np.float64)
    return np.full(len(np.asarray(df["t_ns"])), np.nan)


def _status(df: Any) -> np.ndarray:
    return np.asarray(df["status"]).astype(str)


def decimate(t: np.ndarray, y: np.ndarray, limit: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """At most ``limit`` points of ``(t, y)``: per bucket its smallest and largest value, in time order.

    A line through them covers the same band as the full series at any width below
    ``limit / 2`` pixels; NaN (not computed) stays a gap where a whole bucket is NaN.
    """
    n = t.size
    if n <= limit:
        return t, y
    buckets = limit // 2
    k = -(-n // buckets)
    buckets = -(-n // k)
    yy = np.concatenate([y, np.full(buckets * k - n, np.nan)]).reshape(buckets, k)
    nan = np.isnan(yy)
    lo = np.where(nan, np.inf, yy).argmin(axis=1)
    hi = np.where(nan, -np.inf, yy).argmax(axis=1)
    idx = np.sort(np.stack([lo, hi], axis=1), axis=1) + (np.arange(buckets) * k)[:, None]
    idx = np.unique(idx.ravel())  # one point where the extremes coincide (or all is NaN)
    idx = idx[idx < n]
    return t[idx], y[idx]


def _line(ax: Any, t: np.ndarray, y: np.ndarray, **kw: Any) -> Any:
    return ax.plot(*decimate(t, y), **kw)


def _shade_lost(ax: Any, t: np.ndarray, status: np.ndarray) -> None:
    """Grey bands over runs of frames without valid features (the paper's coloured backgrounds).

    One collection for all bands (a long flight can have thousands), spanning the axes' height.
    """
    from matplotlib.collections import PolyCollection

    lost = np.isin(status, _LOST)
    if not lost.any() or t.size < 2:
        return
    edges = np.flatnonzero(np.diff(np.r_[0, lost.astype(np.int8), 0]))
    dt = median(np.diff(t))
    x0, x1 = t[edges[::2]], t[edges[1::2] - 1] + dt
    verts = np.stack([np.c_[x0, np.zeros_like(x0)], np.c_[x0, np.ones_like(x0)],
                      np.c_[x1, np.ones_like(x1)], np.c_[x1, np.zeros_like(x1)]], axis=1)  # fmt: skip
    bands = PolyCollection(
        list(verts), facecolors="0.85", edgecolors="none", zorder=0, transform=ax.get_xaxis_transform()
    )
    ax.add_collection(bands, autolim=False)


def _title(prefix: str, what: str) -> str:
    return f"{prefix}: {what}" if prefix else what


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, pil_kwargs={"compress_level": 1})
    return path


def plot_errors(df: Any, path: Path, title: str = "", layout: tuple[Any, Any] | None = None) -> Path:
    """The paper's error figure: ``r~`` (r / r_max units), ``theta~`` (rad), ``vx~ = nu_c_vx - u`` (m/s)."""
    fig, axes = _layout("errors", layout)
    t, status = _time_s(df), _status(df)
    for ax, col, label in zip(
        axes,
        ("err_r", "err_theta", "err_vx"),
        ("r~ [-]", "theta~ [rad]", "vx~ [m/s]"),
        strict=True,
    ):
        _shade_lost(ax, t, status)
        _line(ax, t, _col(df, col), lw=1.0)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(label)
    _align_time(axes, t)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(_title(title, "feature and velocity errors (grey: no valid features)"), y=1.0)
    return _save(fig, path)


def plot_commands(df: Any, path: Path, title: str = "", layout: tuple[Any, Any] | None = None) -> Path:
    """Computed commands (servo ``nu_c``, NMPC ``nu_ref``) beside the logged ones where the log has them."""
    fig, axes = _layout("commands", layout)
    t, status = _time_s(df), _status(df)
    series = (
        ("vx [m/s]", "nu_c_vx", "nu_ref_u", "cmd_vx"),
        ("vy [m/s]", "nu_c_vy", "nu_ref_v", "cmd_vy"),
        ("vz [m/s]", "nu_c_vz", "nu_ref_w", "cmd_vz"),
        ("wz [rad/s]", "nu_c_wz", "nu_ref_r", "cmd_wz"),
    )
    for ax, (label, servo, nmpc, logged) in zip(axes, series, strict=True):
        _shade_lost(ax, t, status)
        _line(ax, t, _col(df, servo), lw=1.0, label="servo nu_c")
        _line(ax, t, _col(df, nmpc), lw=1.0, label="NMPC nu_ref")
        if logged in df and np.isfinite(_col(df, logged)).any():
            _line(ax, t, _col(df, logged), lw=1.0, ls="--", color="k", label="logged")
        ax.set_ylabel(label)
    _align_time(axes, t)
    axes[0].legend(loc="upper right", fontsize="small", ncols=3)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(_title(title, "commands: computed vs logged"), y=1.0)
    return _save(fig, path)


def plot_trajectory(df: Any, path: Path, title: str = "", layout: tuple[Any, Any] | None = None) -> Path:
    """Odometry track in the world x-y plane, coloured by time, and the height over the array."""
    fig, (ax_xy, ax_z) = _layout("trajectory", layout)
    t = _time_s(df)
    x, y = _col(df, "x"), _col(df, "y")
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.any():
        track = np.flatnonzero(ok)
        along = track[np.linspace(0, track.size - 1, min(track.size, MAX_POINTS)).astype(int)]
        ax_xy.plot(x[along], y[along], color="0.6", lw=0.8)
        dots = track[np.linspace(0, track.size - 1, min(track.size, MAX_MARKERS)).astype(int)]
        sc = ax_xy.scatter(x[dots], y[dots], c=t[dots], s=6, cmap="viridis")
        fig.colorbar(sc, ax=ax_xy, label="time [s]")
        ax_xy.set_aspect("equal", adjustable="datalim")
    else:
        ax_xy.text(0.5, 0.5, "no odometry", ha="center", va="center", transform=ax_xy.transAxes)
    ax_xy.set_xlabel("x [m]")
    ax_xy.set_ylabel("y [m]")
    ax_xy.set_title(_title(title, "trajectory (odometry)"), y=1.0)
    _line(ax_z, t, _col(df, "eta_z"), lw=1.0, label="height over array eta_z")
    _line(ax_z, t, _col(df, "z"), lw=1.0, label="odometry z")
    ax_z.set_xlabel("time [s]")
    ax_z.set_ylabel("[m]")
    ax_z.legend(fontsize="small")
    return _save(fig, path)


def plot_runtime(df: Any, path: Path, title: str = "", layout: tuple[Any, Any] | None = None) -> Path:
    """Per-stage run time per frame: median (bar), mean (dot) and 95th percentile (tick)."""
    fig, ax = _layout("runtime", layout)
    stages = ("decode", "extract", "kalman", "servo", "nmpc", "total")
    rows = []
    for stage in stages:
        v = _col(df, f"t_{stage}_ms")
        v = v[np.isfinite(v)]
        if v.size:
            rows.append((stage, median(v), float(v.mean()), percentile(v, 95.0)))
    if rows:
        y = np.arange(len(rows))
        med = np.array([r[1] for r in rows])
        ax.barh(y, med, color="tab:blue", alpha=0.7, label="median")
        ax.plot([r[2] for r in rows], y, "o", color="k", ms=4, label="mean")
        ax.plot([r[3] for r in rows], y, "|", color="tab:red", ms=14, mew=2, label="p95")
        ax.set_yticks(y, [r[0] for r in rows])
        ax.invert_yaxis()
        for yi, r in zip(y, rows, strict=True):
            ax.annotate(
                f"{r[1]:.3g} ms", (max(r[1], r[3]), yi), xytext=(8, 0), textcoords="offset points",
                va="center", fontsize="small",
            )  # fmt: skip
        ax.set_xlim(0.0, 1.25 * max(max(r[1], r[3]) for r in rows))
        ax.legend(fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.14), ncols=3)
    ax.set_xlabel("time per frame [ms]")
    ax.set_title(_title(title, "run time per stage"), y=1.0)
    return _save(fig, path)


def plot_divergence(
    df: Any,
    path: Path,
    title: str = "",
    layout: tuple[Any, Any] | None = None,
    threshold: float | None = None,
) -> Path:
    """Computed (NMPC ``nu_ref``) vs flown commands per axis (left) and the differences (right).

    The right column holds ``nu_ref - cmd`` and ``nu_c - cmd`` with the divergence threshold
    dotted, so what ``summary.json``'s divergence numbers summarise can be seen in time.
    """
    fig, axes = _layout("divergence", layout)
    t, status = _time_s(df), _status(df)
    series = (
        ("u [m/s]", "nu_ref_u", "nu_c_vx", "cmd_vx"),
        ("v [m/s]", "nu_ref_v", "nu_c_vy", "cmd_vy"),
        ("w [m/s]", "nu_ref_w", "nu_c_vz", "cmd_vz"),
        ("r [rad/s]", "nu_ref_r", "nu_c_wz", "cmd_wz"),
    )
    for (ax, ax_d), (label, nmpc, servo, flown) in zip(axes, series, strict=True):
        for a in (ax, ax_d):
            _shade_lost(a, t, status)
        cmd = _col(df, flown)
        _line(ax, t, _col(df, nmpc), lw=1.0, label="computed nu_ref")
        _line(ax, t, cmd, lw=1.0, ls="--", color="k", label="flown cmd")
        ax.set_ylabel(label)
        _line(ax_d, t, _col(df, nmpc) - cmd, lw=1.0, label="nu_ref - cmd")
        _line(ax_d, t, _col(df, servo) - cmd, lw=1.0, alpha=0.8, label="nu_c - cmd")
        ax_d.axhline(0.0, color="k", lw=0.5)
        if threshold is not None:
            for y in (threshold, -threshold):
                ax_d.axhline(y, color="tab:red", lw=0.8, ls=":")
    _align_time(axes, t)
    axes[0, 0].legend(loc="upper right", fontsize="small", ncols=2)
    axes[0, 1].legend(loc="upper right", fontsize="small", ncols=2)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    axes[0, 0].set_title(_title(title, "computed vs flown commands"), y=1.0)
    axes[0, 1].set_title("difference (dotted: threshold)", y=1.0)
    return _save(fig, path)


#: The figures of ``plots/`` every run has, in the order ``write_run_plots`` returns them.
PLOTS: tuple[str, ...] = ("errors", "commands", "trajectory", "runtime")
_CMD_COLUMNS = ("cmd_vx", "cmd_vy", "cmd_vz", "cmd_wz")


def has_commands(df: Any) -> bool:
    """Whether the log carries flown commands (then the divergence figure is drawn)."""
    return any(c in df and np.isfinite(_col(df, c)).any() for c in _CMD_COLUMNS)


_DRAW = {
    "errors": plot_errors,
    "commands": plot_commands,
    "trajectory": plot_trajectory,
    "runtime": plot_runtime,
}


def write_run_plots(
    df: Any,
    plots_dir: Path,
    title: str = "",
    divergence_threshold: float | None = None,
    only: Any = None,
    prepared: Prepared | None = None,
) -> list[Path]:
    """The figures of one run into ``plots_dir``; returns their paths.

    ``PLOTS`` in order, then ``divergence`` when the log carries flown commands; ``only``
    (names of those) draws a part of them, in the same order (helpers share the work);
    ``prepared`` holds their empty figures, made beforehand.
    """
    plots_dir = Path(plots_dir)
    names = [*PLOTS, *(["divergence"] if has_commands(df) else [])]
    paths = []
    for name in names:
        if only is not None and name not in only:
            continue
        path = plots_dir / f"{name}.png"
        layout = None if prepared is None else prepared.take(name)
        if name == "divergence":
            paths.append(plot_divergence(df, path, title, layout, divergence_threshold))
        else:
            paths.append(_DRAW[name](df, path, title, layout))
    return paths
