"""The line model ``s_k+1 = A s_k + B nu_k`` (DMDc) fitted and scored against persistence, and the
Kalman noise Q, R estimated from the same runs (the filter with them scored on validation).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from pvreplay.errors import InputError
from pvreplay.identification.options import STATE_NAMES, TWIST_NAMES, IdentifyOptions
from pvreplay.identification.segments import Seg
from pvreplay.pipeline.identify import IllPosedError

log = logging.getLogger(__name__)


def _named(values: np.ndarray, names: Sequence[str]) -> dict[str, float | None]:
    """Per-state values as a JSON object (None where not finite)."""
    return {n: (float(v) if np.isfinite(v) else None) for n, v in zip(names, values, strict=True)}


def total_nrmse(nrmse_values: np.ndarray) -> float:
    """One number per predictor: the root of the mean squared NRMSE over the states."""
    finite = nrmse_values[np.isfinite(nrmse_values)]
    return float(np.sqrt(np.mean(finite**2))) if finite.size else math.nan


def _score(pred: np.ndarray, meas: np.ndarray, start: np.ndarray, scale: np.ndarray) -> dict[str, Any]:
    from pvreplay.pipeline.identify import nrmse

    model, pers = nrmse(pred, meas, scale), nrmse(start, meas, scale)
    total_m, total_p = total_nrmse(model), total_nrmse(pers)
    return {
        "n": int(meas.shape[0]),
        "nrmse": _named(model, STATE_NAMES),
        "persistence_nrmse": _named(pers, STATE_NAMES),
        "beats_persistence_per_state": {
            n: bool(m < p) for n, m, p in zip(STATE_NAMES, model, pers, strict=True) if np.isfinite(m + p)
        },
        "nrmse_total": total_m,
        "persistence_nrmse_total": total_p,
        "beats_persistence": bool(total_m < total_p),
    }


def fit_line_model(
    name: str, train: Sequence[Seg], val: Sequence[Seg], options: IdentifyOptions
) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """Fit and validate one line model.

    Returns:
        ``(model_dict, report_section, plot_data)``; ``model_dict`` has the ``model.json`` keys.
    """
    from pvreplay.pipeline.identify import DMDc, horizon_pairs, residual_covariance

    cols = options.input_indices
    names = [f"{TWIST_NAMES[i]} ({options.input_frame} frame)" for i in cols]
    states = [s.states for s in train]
    inputs = [s.inputs[:, cols] for s in train]
    if not val:
        raise IllPosedError(
            f"{name} model: no validation data (fewer than two consecutive valid frames after the "
            f"{options.train_fraction:.0%} training cut)"
        )
    try:
        est = DMDc(rank=options.rank, ridge=options.ridge).fit(states, inputs, names)
    except IllPosedError as exc:
        hint = ""
        if "not excited" in exc.message:
            still = [TWIST_NAMES[i] for i, n in zip(cols, names, strict=True) if n not in exc.message]
            hint = (
                f" (select the excited components with --inputs {','.join(still)}; the others get zero"
                " columns in B)"
            )
        raise IllPosedError(f"{name} model: {exc.message}{hint}", path=exc.path) from None
    A = est.A
    B = np.zeros((4, 6))
    B[:, cols] = est.B
    v_states = [s.states for s in val]
    v_inputs = [s.inputs for s in val]
    one = horizon_pairs(A, B, v_states, v_inputs, 1)
    multi = horizon_pairs(A, B, v_states, v_inputs, options.horizon)
    if multi[0].shape[0] < 2:
        raise IllPosedError(
            f"{name} model: too few valid samples for validation: no run of {options.horizon + 1} "
            "consecutive valid frames after the training cut (use a longer log, or a smaller --horizon)"
        )
    scale = np.std(np.vstack(v_states), axis=0)  # one scale for every horizon
    cov = residual_covariance(A, B, states, [s.inputs for s in train])
    eig = np.linalg.eigvals(A)
    intervals = np.concatenate([np.diff(s.t_ns) for s in train]).astype(np.float64)
    dt_s = options.dt if options.dt is not None else float(np.median(intervals)) / 1e9
    jitter = float(np.max(np.abs(intervals / 1e9 - dt_s)) / dt_s)
    section: dict[str, Any] = {
        "dt": dt_s,
        "dt_jitter": jitter,
        "resampled": options.dt is not None,
        "train": {"segments": len(train), "pairs": int(est.n_snapshots_)},
        "validation": {
            "segments": len(val),
            "one_step": _score(*one, scale),
            f"h{options.horizon}": _score(*multi, scale),
            "horizon": options.horizon,
        },
        "A": A.tolist(),
        "B": B.tolist(),
        "inputs_identified": [TWIST_NAMES[i] for i in cols],
        "inputs_fixed_zero": [n for i, n in enumerate(TWIST_NAMES) if i not in cols],
        "singular_values": est.singular_values.tolist(),
        "eigenvalues": [[float(e.real), float(e.imag)] for e in eig],
        "eigenvalue_abs": np.abs(eig).tolist(),
        "stable": bool(np.all(np.abs(eig) < 1.0)),
        "residual_covariance": cov.tolist(),
        "residual_std": np.sqrt(np.diag(cov)).tolist(),
    }
    noise: tuple[np.ndarray, np.ndarray] | None = None
    try:
        Q, R, section["noise"] = kalman_noise(A, B, train, val)
        noise = (Q, R)
    except InputError as exc:  # e.g. no run of frames as long as the smoother window
        log.warning(
            "%s model: no Kalman noise estimated (%s); the filter will use the authors'", name, exc.message
        )
        section["noise"] = {"error": exc.message}
    model = {
        "A": A.tolist(),
        "B": B.tolist(),
        "input_frame": options.input_frame,
        "dt": dt_s,
        "Q": noise[0].tolist() if options.estimate_noise and noise is not None else None,
        "R": noise[1].tolist() if options.estimate_noise and noise is not None else None,
        "rank": options.rank,
        "dynamics": None,
    }
    t_val = np.concatenate([s.t_ns[1:] for s in val])
    t_multi = np.concatenate([s.t_ns[options.horizon :] for s in val if s.t_ns.size > options.horizon])
    plot = {
        "t_one": t_val,
        "one": one,
        "t_multi": t_multi,
        "multi": multi,
        "eig": eig,
        "horizon": options.horizon,
    }
    return model, section, plot


def kalman_noise(
    A: np.ndarray, B: np.ndarray, train: Sequence[Seg], val: Sequence[Seg]
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Q and R from the training runs, and the filter with them on the validation runs.

    Returns ``(Q, R, report_section)``; the section has the estimates, the steady-state gain,
    the innovations' whiteness and, for runs with truth, ``filter_quality`` per side.
    """
    from pvreplay.pipeline.filter_quality import side_quality
    from pvreplay.pipeline.kalman_noise import (
        ORDER,
        WINDOW,
        filter_segment,
        lag1_autocorrelation,
        measurement_noise,
        process_noise,
        steady_gain,
    )

    R, n_res = measurement_noise([s.states for s in train])
    Q, resid_cov = process_noise(A, B, [s.states for s in train], [s.inputs for s in train], R)
    K = steady_gain(A, Q, R)
    innovations: list[np.ndarray] = []
    quality_runs: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    for s in val:
        filtered, innov = filter_segment(A, B, Q, R, s.states, s.inputs)
        innovations.append(innov)
        if s.truth is not None:
            quality_runs.setdefault(s.line, []).append((s.states, filtered, s.truth))
    white = lag1_autocorrelation(innovations)
    quality: dict[str, Any] = {}
    for line, runs in sorted(quality_runs.items()):
        gap = np.full((1, 4), np.nan)  # keeps differences from spanning two runs
        raw = np.vstack([np.vstack([r, gap]) for r, _, _ in runs])
        filt = np.vstack([np.vstack([f, gap]) for _, f, _ in runs])
        truth = np.vstack([np.vstack([tr, gap]) for _, _, tr in runs])
        quality[line] = side_quality(raw, filt, truth, truth[:, 3])
    section = {
        "method": (
            f"R: Savitzky-Golay (window {WINDOW}, order {ORDER}) residuals of the measured states "
            "over (1 - central weight); Q: one-step residual covariance - R - A R A^T"
        ),
        "Q": Q.tolist(),
        "R": R.tolist(),
        "Q_std": _named(np.sqrt(np.diag(Q)), STATE_NAMES),
        "R_std": _named(np.sqrt(np.diag(R)), STATE_NAMES),
        "one_step_residual_std": _named(np.sqrt(np.diag(resid_cov)), STATE_NAMES),
        "smoother_residuals": n_res,
        "steady_gain_diag": _named(np.diag(K), STATE_NAMES),
        "innovation_lag1_autocorrelation": _named(white, STATE_NAMES) if white.size else None,
        "filter_quality": quality or None,
    }
    return Q, R, section


def interaction_noise(
    train: Sequence[Seg],
    val: Sequence[Seg],
    section: dict[str, Any],
    options: IdentifyOptions,
    config: Any,
    both: Sequence[Seg],
) -> tuple[np.ndarray, dict[str, Any]]:
    """``Q_interaction`` and its report: ``pipeline.kalman_interaction_identify`` with this fit's R, A, B.

    ``both``: every line's segments (the depth comes from the two lines' distance).
    """
    from pvreplay.identification.segments import twist_converter
    from pvreplay.pipeline.kalman_interaction_identify import identify_interaction

    to_camera = twist_converter(options.input_frame, "camera", config.camera.extrinsics())
    args = (np.array(section["noise"]["R"]), np.array(section["A"]), np.array(section["B"]))
    intr, width = config.camera.intrinsics(), config.features.array_width_m
    return identify_interaction(
        train, val, *args, intr=intr, to_camera=to_camera, array_width_m=width, depth_segments=both
    )


def add_interaction_noise(
    model: dict[str, Any],
    section: dict[str, Any],
    train: Sequence[Seg],
    val: Sequence[Seg],
    options: IdentifyOptions,
    config: Any,
    both: Sequence[Seg],
) -> None:
    """``kalman.prediction = interaction``'s ``Q`` beside DMD's, where the DMD fit has an ``R``."""
    if not isinstance(section["noise"].get("R"), list):
        return
    try:
        q_int, section["interaction"] = interaction_noise(train, val, section, options, config, both)
        model["Q_interaction"] = q_int.tolist() if options.estimate_noise else None
    except InputError as exc:
        section["interaction"] = {"error": exc.message}
