"""The figures of ``pvreplay reproduce``: one small PNG per experiment, the paper's figures' axes.

Each takes the per-flight series ``experiments.results.series`` builds (plain arrays keyed by
``(experiment, flight name)``), so this module needs nothing of the simulator. Matplotlib's
object API on the Agg canvas, 100 dpi, few ticks: the PNGs stay small enough to commit.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

Series = Mapping[str, np.ndarray]
Flights = Mapping[tuple[str, str], Series]


def _figure(size: tuple[float, float]) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    return _shrink(path, path)


def _shrink(src: Path, dst: Path) -> Path:
    """Rewrite a PNG with a 256-colour palette: line plots lose nothing visible, the file 2-4x."""
    from PIL import Image

    with Image.open(src) as im:
        small = im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT)
    small.save(dst, optimize=True)
    return dst


def _lost(s: Series, name: str) -> np.ndarray:
    return np.where(s["no_lines"], np.nan, s[name])


def plot_w_selection(flights: Flights, path: Path) -> Path:
    """r~, theta~, vx~ (vx_max - u) and the commanded |wx|, |wy| for W = I and the paper's W."""
    fig = _figure((9.0, 5.2))
    axes = fig.subplots(2, 2, sharex=True)
    styles = {"W_identity": ("tab:red", "W = I"), "W_paper": ("tab:blue", "W = diag(1,1,1,50,50,1)")}
    for w, (color, label) in styles.items():
        for controller, ls in (("vs-nmpc", "-"), ("vs", ":")):
            s = flights.get(("w_selection", f"{controller}/{w}"))
            if s is None:
                continue
            lab = f"{label}, {controller}"
            t = s["t_s"]
            axes[0, 0].plot(t, _lost(s, "err_r"), ls, color=color, lw=1, label=lab)
            axes[0, 1].plot(t, _lost(s, "err_theta"), ls, color=color, lw=1)
            axes[1, 0].plot(t, s["vx_tilde"], ls, color=color, lw=1)
            axes[1, 1].plot(t, np.hypot(s["wx"], s["wy"]), ls, color=color, lw=1)
    for ax, ylabel in zip(
        axes.flat, ("r~ [-]", "theta~ [rad]", "vx_max - u [m/s]", "|(wx, wy)| commanded [rad/s]"), strict=True
    ):
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.locator_params(nbins=5)
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("W selection (paper Fig. 5): vx_max 1 m/s, eta_zd 3 m")
    return _save(fig, path)


def plot_workspace(flights: Flights, path: Path, bound_m: float = 4.5) -> Path:
    """Height over the array and r~ for VS alone and VS + NMPC with eta_zd = 5 m (dotted: eq. 6 as
    printed, ``servo.vz_feedback = none``); lost lines shaded in the flight's colour."""
    fig = _figure((9.0, 4.0))
    ax_h, ax_r = fig.subplots(1, 2, sharex=True)
    for controller, color, ls in (
        ("vs", "tab:red", "-"),
        ("vs-nmpc", "tab:blue", "-"),
        ("vs/eq6", "tab:red", ":"),
        ("vs-nmpc/eq6", "tab:blue", ":"),
    ):
        s = flights.get(("workspace", controller))
        if s is None:
            continue
        t = s["t_s"]
        label = controller.replace("/eq6", " (eq. 6 as printed)")
        ax_h.plot(t, s["height_m"], color=color, ls=ls, lw=1.2, label=label)
        ax_r.plot(t, _lost(s, "err_r"), color=color, ls=ls, lw=1, label=label)
        lost = s["no_lines"]
        if lost.any():
            ax_h.fill_between(
                t, 0, 1, where=lost, color=color, alpha=0.12, transform=ax_h.get_xaxis_transform()
            )
    ax_h.axhline(bound_m, color="k", ls="--", lw=0.8, label=f"NMPC bound {bound_m:g} m")
    ax_h.axhline(5.0, color="0.5", ls=":", lw=0.8, label="eta_zd 5 m")
    ax_h.set_ylabel("height over the array [m]")
    ax_r.set_ylabel("r~ [-] (gaps: no lines)")
    for ax in (ax_h, ax_r):
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
        ax.locator_params(nbins=5)
    ax_h.legend(fontsize=7)
    fig.suptitle("Workspace (paper Fig. 6): shaded = frames without lines")
    return _save(fig, path)


def plot_input_cost(flights: Flights, path: Path, costs: tuple[str, ...], plants: tuple[str, ...]) -> Path:
    """Forward speed u and r~ per input cost; line style per plant (X10 scaled)."""
    fig = _figure((9.0, 4.0))
    ax_u, ax_r = fig.subplots(1, 2, sharex=True)
    colors = dict(zip(costs, ("tab:blue", "tab:green", "tab:red"), strict=False))
    styles = dict(zip(plants, ("-", "--", ":"), strict=False))
    for cost in costs:
        for plant in plants:
            s = flights.get(("input_cost", f"{cost}/{plant}"))
            if s is None:
                continue
            label = cost if plant == plants[0] else None
            ax_u.plot(s["t_s"], s["u"], styles[plant], color=colors[cost], lw=1, label=label)
            ax_r.plot(s["t_s"], _lost(s, "err_r"), styles[plant], color=colors[cost], lw=1)
    ax_u.axhline(1.0, color="k", lw=0.8, ls="--")
    ax_u.set_ylabel("u [m/s] (vx_max 1 m/s dashed)")
    ax_r.set_ylabel("r~ [-]")
    for ax in (ax_u, ax_r):
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
        ax.locator_params(nbins=5)
    ax_u.legend(fontsize=7, title="solid: nominal, --: " + ", :".join(plants[1:]), title_fontsize=6)
    fig.suptitle("NMPC input cost (beyond the paper)")
    return _save(fig, path)


def write_figures(folder: Path, flights: Flights, eight_flights_png: Path | None) -> dict[str, Path]:
    """Every figure into ``folder``; the eight flights' is ``pvreplay report``'s, with a palette."""
    folder.mkdir(parents=True, exist_ok=True)
    out = {
        "w_selection": plot_w_selection(flights, folder / "w_selection.png"),
        "workspace": plot_workspace(flights, folder / "workspace.png"),
    }
    if eight_flights_png is not None and eight_flights_png.is_file():
        out["eight_flights"] = _shrink(eight_flights_png, folder / "eight_flights.png")
    costs = tuple(dict.fromkeys(name.split("/")[0] for exp, name in flights if exp == "input_cost"))
    if costs:
        plants = tuple(dict.fromkeys(name.split("/")[1] for exp, name in flights if exp == "input_cost"))
        out["input_cost"] = plot_input_cost(flights, folder / "input_cost.png", costs, plants)
    return out
