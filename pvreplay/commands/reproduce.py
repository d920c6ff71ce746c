"""``pvreplay reproduce``: the paper's experiments (Sec. III) flown in closed loop, claim by claim.

Every experiment is a set of closed-loop flights of the simulator (``pvreplay.sim.engine.fly``:
the rendered RGB-D frames through the whole pipeline, its command flying the UAV, nothing
written but the numbers), described here only by ``pvreplay simulate`` keys:

* ``w_selection`` (paper Fig. 5): ``servo.W = I`` against the paper's ``diag(1,1,1,50,50,1)``,
  ``vx_max`` 1 m/s, ``eta_zd`` 3 m; under the NMPC (the proposal) and under the servo alone;
* ``workspace`` (Fig. 6): ``eta_zd`` 5 m, above the NMPC's 4.5 m ceiling, servo alone against
  servo + NMPC, each also with eq. 6 as printed (``servo.vz_feedback = none``);
* ``eight_flights`` (Fig. 9): eight servo + NMPC flights from different offsets, yaws and
  heights, ``vx_max`` 0.5 m/s, ``eta_zd`` 3 m, ``K = diag(300, 0.8)``; their ``frames.csv`` go
  to ``OUT/eight_flights/<n>/`` and through ``pvreplay report`` (per-time mean/std);
* ``runtime_ms`` (Table 3): the stage timings of every frame flown;
* ``input_cost`` (beyond the paper): ``nmpc.input_cost`` rate / steady_state / absolute, each
  also with the plant's X10 scaled by 0.8 and 1.25 against an unchanged NMPC model.

``--quick`` flies the same experiments shortened (fewer and shorter flights, same keys) for
the tests. The flights run in a pool of processes; ``results.json``, the figures and
``reproduction.md`` (the paper's value beside pvreplay's) are written into ``--out``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import shutil
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from pvreplay import __version__
from pvreplay.commands._files import check_outputs
from pvreplay.progress import ProgressBar
from pvreplay.report.settling import (
    BANDS,
    FINAL_WINDOW_S,
    final_window,
    max_abs,
    max_abs_step,
    settling_time,
)

log = logging.getLogger(__name__)

RESULTS_JSON = "results.json"
REPRODUCTION_MD = "reproduction.md"
FIGURES = "figures"
EIGHT_FLIGHTS = "eight_flights"
#: Everything ``reproduce`` writes into ``--out``; only these are replaced with ``force``.
OUTPUTS: tuple[str, ...] = (RESULTS_JSON, REPRODUCTION_MD, FIGURES, EIGHT_FLIGHTS)

#: Camera rate of every flight: the paper's (Sec. III, 30 fps). Not the simulator's default 15 fps:
#: there the servo's height loop (Table 2's k2 = 10) under the NMPC's ``rate`` input cost
#: limit-cycles by about +-0.17 m, while at 30 fps it decays (``tests/test_sim_closed_loop.py``).
FPS = 30
#: Index of X10 (the forward-speed damping) in X1..X19.
X10 = 9
PLANT_SCALES: tuple[float, ...] = (0.8, 1.25)
#: The workspace flights: (controller, name, ``servo.vz_feedback``). Both controllers with the
#: servo realised for the measured vertical speed (``measured``), and again with eq. 6 as
#: printed (``none``, the pipeline's default), whose lateral command counts on a climb the UAV
#: does not fly (clipped to u_max, or held at the NMPC's bound) and loses the array.
WORKSPACE_FLIGHTS: tuple[tuple[str, str, str], ...] = (
    ("vs", "vs", "measured"),
    ("vs-nmpc", "vs-nmpc", "measured"),
    ("vs", "vs/eq6", "none"),
    ("vs-nmpc", "vs-nmpc/eq6", "none"),
)
INPUT_COSTS: tuple[str, ...] = ("rate", "steady_state", "absolute")
#: The eight flights' starts: lateral offset (m, left > 0), yaw offset (deg), height (m).
EIGHT_STARTS: tuple[tuple[float, float, float], ...] = (
    (0.5, 10.0, 3.0),
    (-0.5, -10.0, 3.0),
    (0.3, -15.0, 2.6),
    (-0.3, 15.0, 3.4),
    (0.6, 0.0, 3.2),
    (-0.6, 5.0, 2.8),
    (0.0, 20.0, 3.0),
    (0.2, -5.0, 3.5),
)

#: The eight flights again under field conditions (``[disturbance]`` of simulate): MIL-HDBK-1797's
#: light Dryden turbulence over a mean wind of 2.8 m/s (across and along the array) and a
#: colour frame 50 ms old when the pipeline gets it (the order of the D435i's colour latency).
FIELD: dict[str, Any] = {
    "disturbance.wind_mps": [2.0, 2.0, 0.0],
    "disturbance.turbulence": "light",
    "disturbance.camera_latency_s": 0.05,
}

#: The paper's numbers, claim by claim (Sec. III-B, III-C, Table 3).
PAPER: dict[str, Any] = {
    "w_selection": {
        "settling_s": {"W_identity": 30.0, "W_paper": 7.0},
        "settling_vx_s": {"W_identity": 30.0, "W_paper": 7.0},
    },
    "workspace": {"z_max_bound_m": 4.5, "eta_zd_m": 5.0},
    "eight_flights": {"final_abs_r_max": 0.18, "final_abs_theta_max": 0.05, "note": "real flights"},
    "runtime_ms": {"extract": 13.9, "servo": 1.2, "nmpc": 3.0, "total": 18.1},
}


@dataclass(frozen=True, slots=True)
class Durations:
    """Flight lengths (s) and how many of the eight flights are flown."""

    w_selection: float
    workspace: float
    eight_flights: float
    input_cost: float
    n_eight: int


#: The full set is sized for 15 minutes on 2 cores at 30 fps: W = I needs the paper's ~30 s and
#: more; the other experiments settle within 10 s and keep a 5 s final window after that.
FULL = Durations(w_selection=40.0, workspace=12.0, eight_flights=20.0, input_cost=15.0, n_eight=8)
QUICK = Durations(w_selection=3.0, workspace=3.0, eight_flights=3.0, input_cost=1.0, n_eight=3)


@dataclass(frozen=True, slots=True)
class FlightSpec:
    """One flight: its experiment, its name there, and the ``pvreplay simulate`` overrides."""

    experiment: str
    name: str
    overrides: tuple[tuple[str, Any], ...]


@dataclass(frozen=True, slots=True)
class ReproduceResult:
    """``results.json`` as a dict, where the files went, and the wall time."""

    results: dict[str, Any]
    out_dir: Path
    files: dict[str, Path] = field(default_factory=dict)
    wall_s: float = 0.0


# --- the experiments -----------------------------------------------------------------------


def _base(duration_s: float, **flight: Any) -> dict[str, Any]:
    base: dict[str, Any] = {
        "flight.mode": "closed-loop",
        "flight.fps": FPS,
        "flight.duration_s": duration_s,
        "flight.start_along_m": 3.0,
        "flight.lateral_offset_m": 0.5,
        "flight.yaw_offset_deg": 10.0,
    }
    base.update({f"flight.{k}": v for k, v in flight.items()})
    return base


def _spec(experiment: str, name: str, values: Mapping[str, Any]) -> FlightSpec:
    return FlightSpec(experiment, name, tuple(values.items()))


def flight_specs(quick: bool = False, has_input_cost: bool = True) -> list[FlightSpec]:
    """Every flight of every experiment (``quick``: the shortened set)."""
    d = QUICK if quick else FULL
    specs: list[FlightSpec] = []
    for controller in ("vs-nmpc", "vs"):
        for w_name, w in (("W_identity", (1.0,) * 6), ("W_paper", (1.0, 1.0, 1.0, 50.0, 50.0, 1.0))):
            values = _base(d.w_selection, controller=controller)
            values.update(
                {"pipeline.servo.W": list(w), "pipeline.servo.vx_max": 1.0, "pipeline.servo.eta_zd": 3.0}
            )
            specs.append(_spec("w_selection", f"{controller}/{w_name}", values))
    for controller, name, feedback in WORKSPACE_FLIGHTS:
        values = _base(d.workspace, controller=controller, lateral_offset_m=0.3, yaw_offset_deg=5.0)
        values.update(
            {
                "pipeline.servo.eta_zd": 5.0,
                "pipeline.servo.vx_max": 1.0,
                "pipeline.servo.vz_feedback": feedback,
            }
        )
        specs.append(_spec("workspace", name, values))
    for n, (lateral, yaw, height) in enumerate(EIGHT_STARTS[: d.n_eight], start=1):
        values = _base(
            d.eight_flights,
            controller="vs-nmpc",
            lateral_offset_m=lateral,
            yaw_offset_deg=yaw,
            height_over_array_m=height,
        )
        values.update(
            {
                "seed": n,
                "pipeline.servo.vx_max": 0.5,
                "pipeline.servo.eta_zd": 3.0,
                "pipeline.servo.K": [300.0, 0.8],
            }
        )
        specs.append(_spec("eight_flights", str(n), values))
        specs.append(_spec("eight_flights_field", str(n), {**values, **FIELD}))
    if has_input_cost:
        for cost in INPUT_COSTS:
            for scale in (1.0, *PLANT_SCALES):
                values = _base(d.input_cost, controller="vs-nmpc")
                factors = [1.0] * 19
                factors[X10] = scale
                values.update(
                    {
                        "pipeline.nmpc.input_cost": cost,
                        "pipeline.servo.vx_max": 1.0,
                        "flight.dynamics_scale": factors,
                    }
                )
                specs.append(_spec("input_cost", f"{cost}/{_plant_name(scale)}", values))
    return specs


def _plant_name(scale: float) -> str:
    return "nominal" if scale == 1.0 else f"X10x{scale:g}"


def input_cost_available() -> bool:
    """Whether this pipeline has ``nmpc.input_cost`` (the ``input_cost`` experiment needs it)."""
    from pvreplay.settings.pipeline import NmpcConfig

    return any(f.name == "input_cost" for f in dataclasses.fields(NmpcConfig))


# --- flying ------------------------------------------------------------------------------


@lru_cache(maxsize=4)
def _scene(scene_cfg: Any, seed: int) -> Any:
    """Scenes are rebuilt only per seed (textures take a second or two)."""
    from pvreplay.sim.scene import build_scene

    return build_scene(scene_cfg, seed)


def fly_spec(spec: FlightSpec) -> Any:
    """Fly one spec in this process; returns its ``LoopFlight`` (module level so it pickles)."""
    from pvreplay.settings.simulate import load_sim_config
    from pvreplay.sim.engine import fly

    cfg = load_sim_config(None, dict(spec.overrides))
    return fly(cfg, _scene(cfg.scene, cfg.seed))


class _Once(logging.Filter):
    """Lets each message through once per process: every flight of a worker warns alike (e.g. the
    default Kalman model, identified at 15 fps, converted to the flights' 30 fps)."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: set[str] = set()

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        if message in self.seen:
            return False
        self.seen.add(message)
        return True


def _quiet_worker() -> None:
    root = logging.getLogger("pvreplay")
    if not root.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.addFilter(_Once())
        handler.setFormatter(logging.Formatter("warning: %(message)s"))
        root.addHandler(handler)
        root.setLevel(logging.WARNING)
        root.propagate = False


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


# --- per-flight numbers --------------------------------------------------------------------


def _column(flight: Any, name: str) -> np.ndarray:
    return np.array([getattr(r, name) for r in flight.rows], dtype=np.float64)


def series(flight: Any, vx_max: float) -> dict[str, np.ndarray]:
    """What the metrics and figures use: errors, speed, height, lost-lines mask, commands."""
    status = np.array([r.status for r in flight.rows])
    u = _column(flight, "u")
    return {
        "t_s": flight.t_s - flight.t_s[0],
        "err_r": _column(flight, "err_r"),
        "err_theta": _column(flight, "err_theta"),
        "err_vx": _column(flight, "err_vx"),
        "vx_tilde": vx_max - u,
        "u": u,
        "height_m": flight.height_m,
        "no_lines": status == "no_lines",
        "wx": _column(flight, "nu_c_wx"),
        "wy": _column(flight, "nu_c_wy"),
        "commands": flight.commands,
    }


def flight_metrics(s: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Settling times, peaks, final-window bounds and the share of lost-lines frames of one flight."""
    t = s["t_s"]
    settle = {
        "r": settling_time(t, s["err_r"], BANDS["r"]),
        "theta": settling_time(t, s["err_theta"], BANDS["theta"]),
        "vx": settling_time(t, s["vx_tilde"], BANDS["vx"]),
    }
    final = final_window(t, FINAL_WINDOW_S)
    return {
        "settling_s": settle,
        "peak_abs_wx": max_abs(s["wx"]),
        "peak_abs_wy": max_abs(s["wy"]),
        "max_z": float(np.max(s["height_m"])),
        "no_lines_share": float(np.mean(s["no_lines"])),
        "final_abs_r_max": max_abs(s["err_r"][final]),
        "final_abs_theta_max": max_abs(s["err_theta"][final]),
        "final_abs_vx_max": max_abs(s["err_vx"][final]),
        "settled_vx": float(np.nanmean(s["u"][final])),
        "max_abs_u": max_abs(s["commands"]),
        "max_abs_du": max_abs_step(s["commands"]),
        "duration_s": float(t[-1]) if t.size else 0.0,
        "frames": int(t.size),
    }


def _all_settled(settle: Mapping[str, float | None], keys: Sequence[str]) -> float | None:
    """When every named signal has settled (None if one has not)."""
    values = [settle[k] for k in keys]
    return None if any(v is None for v in values) else max(v for v in values if v is not None)


# --- the experiments' results ------------------------------------------------------------------

_WS = ("W_identity", "W_paper")


def _w_selection(m: Mapping[str, dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for prefix, key in (("vs-nmpc", None), ("vs", "vs_alone")):
        part = {
            "settling_s": {w: _all_settled(m[f"{prefix}/{w}"]["settling_s"], ("r", "theta")) for w in _WS},
            "settling_vx_s": {w: m[f"{prefix}/{w}"]["settling_s"]["vx"] for w in _WS},
            "settling_s_per_signal": {w: m[f"{prefix}/{w}"]["settling_s"] for w in _WS},
            "peak_abs_wxy": {
                w: max(m[f"{prefix}/{w}"]["peak_abs_wx"], m[f"{prefix}/{w}"]["peak_abs_wy"]) for w in _WS
            },
            "peak_abs_wx": {w: m[f"{prefix}/{w}"]["peak_abs_wx"] for w in _WS},
            "peak_abs_wy": {w: m[f"{prefix}/{w}"]["peak_abs_wy"] for w in _WS},
            "settled_vx": {w: m[f"{prefix}/{w}"]["settled_vx"] for w in _WS},
        }
        if key is None:
            out.update(part, controller="vs-nmpc")
        else:
            out[key] = dict(part, controller="vs")
    out["paper"] = PAPER["w_selection"]
    return out


def _workspace(m: Mapping[str, dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, key in (
        ("vs", "vs"),
        ("vs-nmpc", "vs_nmpc"),
        ("vs/eq6", "vs_eq6"),
        ("vs-nmpc/eq6", "vs_nmpc_eq6"),
    ):
        f = m[name]
        out[key] = {
            "max_z": f["max_z"],
            "no_lines_share": f["no_lines_share"],
            "final_abs_r_max": f["final_abs_r_max"],
            "final_abs_theta_max": f["final_abs_theta_max"],
        }
    bound = PAPER["workspace"]["z_max_bound_m"]
    out["claims"] = {
        "vs_exceeds_bound": out["vs"]["max_z"] > bound,
        "vs_nmpc_within_bound": out["vs_nmpc"]["max_z"] <= bound,
        "vs_loses_more_lines": out["vs"]["no_lines_share"] > out["vs_nmpc"]["no_lines_share"],
        "vs_nmpc_keeps_lines": out["vs_nmpc"]["no_lines_share"] == 0.0,
        "eq6_vs_loses_lines": out["vs_eq6"]["no_lines_share"] > 0.0,
        "eq6_vs_nmpc_loses_lines": out["vs_nmpc_eq6"]["no_lines_share"] > 0.0,
    }
    out["eq6"] = "vs_eq6, vs_nmpc_eq6: servo.vz_feedback = none (eq. 6 as printed, perfect tracking assumed)"
    out["paper"] = PAPER["workspace"]
    return out


def _eight_flights(m: Mapping[str, dict[str, Any]], report: Mapping[str, Any]) -> dict[str, Any]:
    names = sorted(m, key=int)
    per = {
        n: {k: m[n][k] for k in ("final_abs_r_max", "final_abs_theta_max", "final_abs_vx_max", "max_z")}
        for n in names
    }
    out: dict[str, Any] = {
        key: max(per[n][key] for n in names)
        for key in ("final_abs_r_max", "final_abs_theta_max", "final_abs_vx_max")
    }
    out.update(
        flights=len(names),
        final_window_s=FINAL_WINDOW_S,
        starts=[{"lateral_m": a, "yaw_deg": b, "height_m": c} for a, b, c in EIGHT_STARTS[: len(names)]],
        per_flight=per,
        report=dict(report),
        paper=PAPER["eight_flights"],
    )
    out["claims"] = {
        "r_within_paper_bound": out["final_abs_r_max"] < PAPER["eight_flights"]["final_abs_r_max"],
        "theta_within_paper_bound": out["final_abs_theta_max"]
        < PAPER["eight_flights"]["final_abs_theta_max"],
    }
    return out


def _filter_quality(flight: Any, spec: FlightSpec) -> dict[str, Any]:
    """The Kalman filter's jitter and RMS ratios against the true edges over one flight (both sides)."""
    from pvreplay.report.filter_quality import side_quality
    from pvreplay.settings.simulate import load_sim_config
    from pvreplay.sim.camera import intrinsics
    from pvreplay.sim.truth import features

    cfg = load_sim_config(None, dict(spec.overrides))
    scene, k = _scene(cfg.scene, cfg.seed), intrinsics(cfg.camera)
    truth = np.array([features(scene, x, k)[4:12] for x in flight.states]).reshape(-1, 8)
    out = {}
    for i, (side, raw_p, filt_p) in enumerate((("left", "l", "lf"), ("right", "r", "rf"))):
        raw = np.array([[getattr(r, f"{raw_p}_{c}") for c in ("vx", "vy", "x0", "y0")] for r in flight.rows])
        filt = np.array(
            [[getattr(r, f"{filt_p}_{c}") for c in ("vx", "vy", "x0", "y0")] for r in flight.rows]
        )
        out[side] = side_quality(raw.reshape(-1, 4), filt.reshape(-1, 4), truth[:, 4 * i : 4 * i + 4], k.cy)
    return out


def _filter_summary(per: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The filter over flights and sides: the mean and median of its ratios, and the mean jitter and RMS.

    Both are given because they differ where a few flights lose and regain the array: their raw
    jitter is large and dominates the mean jitter, while each flight's ratio counts once.
    """
    keys = (
        "jitter_ratio",
        "rms_ratio",
        "raw_jitter_px",
        "filtered_jitter_px",
        "raw_rms_px",
        "filtered_rms_px",
    )
    vals = {
        k: np.array([q[side][k] for q in per.values() for side in ("left", "right")], float) for k in keys
    }
    out = {k: float(np.nanmean(v)) if np.isfinite(v).any() else math.nan for k, v in vals.items()}
    for k in keys[:2]:
        v = vals[k]
        out[f"{k}_median"] = float(np.nanmedian(v)) if np.isfinite(v).any() else math.nan
    return out


def _eight_flights_field(
    m: Mapping[str, dict[str, Any]], quality: Mapping[str, Mapping[str, Any]], clean: Mapping[str, Any]
) -> dict[str, Any]:
    """The eight flights under ``FIELD``: their final-window bounds beside the paper's, and the filter."""
    names = sorted(m, key=int)
    keys = ("final_abs_r_max", "final_abs_theta_max", "final_abs_vx_max", "max_z", "no_lines_share")
    per = {n: {k: m[n][k] for k in keys} for n in names}
    # a flight with no valid frame in its final window lost the array: it has no final error and
    # fails the bounds; the maxima are over the flights that kept it
    lost = [n for n in names if not math.isfinite(per[n]["final_abs_r_max"])]
    kept = [n for n in names if n not in lost] or names
    out: dict[str, Any] = {k: float(np.nanmax([per[n][k] for n in kept])) for k in keys[:3]}
    out.update(
        flights=len(names),
        lost_array=lost,
        conditions={k.split(".", 1)[1]: v for k, v in FIELD.items()},
        per_flight=per,
        paper=PAPER["eight_flights"],
        filter={**_filter_summary(quality), "clean": clean, "per_flight": dict(quality)},
    )
    out["claims"] = {
        "r_within_paper_bound": not lost
        and out["final_abs_r_max"] < PAPER["eight_flights"]["final_abs_r_max"],
        "theta_within_paper_bound": not lost
        and out["final_abs_theta_max"] < PAPER["eight_flights"]["final_abs_theta_max"],
    }
    return out


def _input_cost(m: Mapping[str, dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for cost in INPUT_COSTS:
        entry: dict[str, Any] = {}
        for scale in (1.0, *PLANT_SCALES):
            f = m[f"{cost}/{_plant_name(scale)}"]
            row = {
                "settled_vx": f["settled_vx"],
                "settling_s": _all_settled(f["settling_s"], ("r", "theta")),
                "settling_r_s": f["settling_s"]["r"],
                "settling_theta_s": f["settling_s"]["theta"],
                "max_abs_u": f["max_abs_u"],
                "max_abs_du": f["max_abs_du"],
            }
            if scale == 1.0:
                entry.update(row)
            else:
                entry.setdefault("plant", {})[_plant_name(scale)] = row
        out[cost] = entry
    out["vx_max"] = 1.0
    return out


def _runtime(flights: Sequence[Any]) -> dict[str, Any]:
    """Mean stage times over every frame that ran the stage, all flights together (ms)."""
    cols = {
        name: np.concatenate([_column(f, f"t_{name}_ms") for f in flights])
        for name in ("extract", "kalman", "servo", "nmpc", "total")
    }

    def mean(a: np.ndarray) -> float:
        a = a[np.isfinite(a)]
        return float(a.mean()) if a.size else math.nan

    return {
        "extract": mean(cols["extract"] + cols["kalman"]),
        "extract_only": mean(cols["extract"]),
        "kalman": mean(cols["kalman"]),
        "servo": mean(cols["servo"]),
        "nmpc": mean(cols["nmpc"]),
        "total": mean(cols["total"]),
        "frames": int(np.isfinite(cols["total"]).sum()),
        "paper": PAPER["runtime_ms"],
        "note": "extract = extractor + Kalman filter (the paper's feature extraction includes the filter)",
    }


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
    specs = flight_specs(quick, has_cost)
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
        "w_selection": _w_selection(metrics["w_selection"]),
        "workspace": _workspace(metrics["workspace"]),
        "eight_flights": _eight_flights(metrics["eight_flights"], report_info),
        "eight_flights_field": _eight_flights_field(
            metrics["eight_flights_field"],
            {
                n: _filter_quality(f, by_spec[(e, n)])
                for (e, n), f in flights.items()
                if e == "eight_flights_field"
            },
            _filter_summary(
                {
                    n: _filter_quality(f, by_spec[(e, n)])
                    for (e, n), f in flights.items()
                    if e == "eight_flights"
                }
            ),
        ),
        "runtime_ms": _runtime(list(flights.values())),
    }
    if has_cost:
        results["input_cost"] = _input_cost(metrics["input_cost"])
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
