"""The experiments' results: per-flight series and metrics, and each claim's numbers for ``results.json``."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pvreplay.experiments.definitions import (
    EIGHT_STARTS,
    FIELD,
    INPUT_COSTS,
    PAPER,
    PLANT_SCALES,
    FlightSpec,
    plant_name,
    seeded_scene,
)
from pvreplay.report.settling import BANDS, FINAL_WINDOW_S, final_window, max_abs, max_abs_step, settling_time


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


_WS = ("W_identity", "W_paper")


def w_selection(m: Mapping[str, dict[str, Any]]) -> dict[str, Any]:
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


def workspace(m: Mapping[str, dict[str, Any]]) -> dict[str, Any]:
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


def eight_flights(m: Mapping[str, dict[str, Any]], report: Mapping[str, Any]) -> dict[str, Any]:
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
    from pvreplay.pipeline.filter_quality import side_quality
    from pvreplay.settings.simulate import load_sim_config
    from pvreplay.sim.camera import intrinsics
    from pvreplay.sim.truth import features

    cfg = load_sim_config(None, dict(spec.overrides))
    scene, k = seeded_scene(cfg.scene, cfg.seed), intrinsics(cfg.camera)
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


def eight_flights_field(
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


def field_results(
    m: Mapping[str, dict[str, Any]],
    flights: Mapping[tuple[str, str], Any],
    by_spec: Mapping[tuple[str, str], Any],
) -> dict[str, Any]:
    """``eight_flights_field``: the field flights' bounds and the filter there and on the clean flights."""

    def quality(experiment: str) -> dict[str, Any]:
        return {n: _filter_quality(f, by_spec[(e, n)]) for (e, n), f in flights.items() if e == experiment}

    return eight_flights_field(m, quality("eight_flights_field"), _filter_summary(quality("eight_flights")))


def input_cost(m: Mapping[str, dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for cost in INPUT_COSTS:
        entry: dict[str, Any] = {}
        for scale in (1.0, *PLANT_SCALES):
            f = m[f"{cost}/{plant_name(scale)}"]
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
                entry.setdefault("plant", {})[plant_name(scale)] = row
        out[cost] = entry
    out["vx_max"] = 1.0
    return out


def runtime(flights: Sequence[Any]) -> dict[str, Any]:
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
