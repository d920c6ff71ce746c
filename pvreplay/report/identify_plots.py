"""The figures of ``pvreplay identify``: predictions vs measurements, residuals, eigenvalues.

Matplotlib's object API on the Agg canvas only (no ``pyplot``, no backend switch at
import), so the figures are drawn headless. Time is shown in seconds from the first
validation sample, the only place seconds appear.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np


def _figure(rows: int, cols: int = 1, size: tuple[float, float] | None = None) -> tuple[Any, Any]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size or (9.0, 0.6 + 2.0 * rows), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, squeeze=False)


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path


def _seconds(t_ns: np.ndarray, t0: int) -> np.ndarray:
    return (np.asarray(t_ns, dtype=np.int64) - t0) / 1e9


def plot_predictions(
    t_one: np.ndarray,
    one: tuple[np.ndarray, np.ndarray, np.ndarray],
    t_multi: np.ndarray,
    multi: tuple[np.ndarray, np.ndarray, np.ndarray],
    names: Sequence[str],
    horizon: int,
    path: Path,
    title: str = "",
) -> Path:
    """One panel per state: measured, one-step and ``horizon``-step predictions on validation data.

    Samples of different segments (and of both lines, when pooled) are drawn as points so
    no line joins unrelated frames.
    """
    fig, axes = _figure(len(names))
    t0 = int(t_one.min()) if t_one.size else 0
    for i, name in enumerate(names):
        ax = axes[i, 0]
        ax.plot(_seconds(t_one, t0), one[1][:, i], ".", ms=3, color="k", label="measured")
        ax.plot(_seconds(t_one, t0), one[0][:, i], ".", ms=2, color="tab:blue", label="1-step")
        if t_multi.size:
            ax.plot(
                _seconds(t_multi, t0), multi[0][:, i], ".", ms=2, color="tab:orange", label=f"{horizon}-step"
            )
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize="small", ncol=3)
    axes[-1, 0].set_xlabel("time since validation start [s]")
    fig.suptitle(f"{title}: prediction vs measurement (validation)" if title else "prediction vs measurement")
    return _save(fig, path)


def plot_residual_histograms(
    residuals: np.ndarray, names: Sequence[str], path: Path, title: str = "", bins: int = 40
) -> Path:
    """Histogram of the one-step validation residuals of each state, with their mean and std."""
    fig, axes = _figure(1, len(names), size=(3.0 * len(names), 3.0))
    for i, name in enumerate(names):
        ax = axes[0, i]
        r = residuals[:, i]
        r = r[np.isfinite(r)]
        if r.size:
            ax.hist(r, bins=bins, color="tab:blue", alpha=0.8)
            ax.set_title(f"{name}: mean {r.mean():.3g}, std {r.std():.3g}", fontsize="small")
        ax.set_xlabel(f"residual {name}")
    fig.suptitle(f"{title}: one-step residuals (validation)" if title else "one-step residuals")
    return _save(fig, path)


def plot_eigenvalues(eigenvalues: np.ndarray, path: Path, title: str = "") -> Path:
    """Eigenvalues of A in the complex plane with the unit circle (inside: stable)."""
    fig, axes = _figure(1, 1, size=(4.5, 4.5))
    ax = axes[0, 0]
    phi = np.linspace(0.0, 2.0 * np.pi, 361)
    ax.plot(np.cos(phi), np.sin(phi), color="0.5", lw=1)
    eig = np.asarray(eigenvalues)
    ax.plot(eig.real, eig.imag, "x", color="tab:red", ms=8, mew=2)
    lim = max(1.1, float(np.abs(eig).max()) * 1.1 if eig.size else 1.1)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.axhline(0, color="0.8", lw=0.5)
    ax.axvline(0, color="0.8", lw=0.5)
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.set_title(f"{title}: eigenvalues of A" if title else "eigenvalues of A", fontsize="small")
    return _save(fig, path)


def plot_dynamics_validation(
    t_ns: np.ndarray,
    measured: np.ndarray,
    series: Mapping[str, np.ndarray],
    names: Sequence[str],
    path: Path,
) -> Path:
    """Measured body velocities next to free simulations of each parameter set (validation)."""
    fig, axes = _figure(len(names))
    t0 = int(t_ns.min()) if t_ns.size else 0
    t = _seconds(t_ns, t0)
    for i, name in enumerate(names):
        ax = axes[i, 0]
        ax.plot(t, measured[:, i], ".", ms=2, color="k", label="measured")
        for label, sim in series.items():
            ax.plot(t, sim[:, i], ".", ms=1.5, label=f"free run, {label}")
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize="small", ncol=3)
    axes[-1, 0].set_xlabel("time since validation start [s]")
    fig.suptitle("dynamics: free simulation under the logged references (validation)")
    return _save(fig, path)


def write_identify_plots(data: Mapping[str, Any], folder: Path, state_names: Sequence[str]) -> list[Path]:
    """All figures for the ``plot`` data ``identification.identify`` collects, per model."""
    paths: list[Path] = []
    for name, d in data.items():
        if name == "dynamics":
            paths.append(
                plot_dynamics_validation(
                    d["t"], d["measured"], d["series"], d["names"], folder / "dynamics_free_run.png"
                )
            )
            continue
        horizon = int(d.get("horizon", 30))
        paths.append(
            plot_predictions(
                d["t_one"],
                d["one"],
                d["t_multi"],
                d["multi"],
                state_names,
                horizon,
                folder / f"{name}_prediction.png",
                name,
            )
        )
        pred, meas, _ = d["one"]
        paths.append(
            plot_residual_histograms(meas - pred, state_names, folder / f"{name}_residuals.png", name)
        )
        paths.append(plot_eigenvalues(d["eig"], folder / f"{name}_eigenvalues.png", name))
    return paths
