"""``Q`` of the camera-motion line filter from data, and its one-step error beside DMD's and persistence's.

The same method as ``kalman_noise.process_noise`` for DMD (DESIGN step 2, "Kalman noise"):
the one-step residual ``r_k = s_k+1 - f(s_k)`` of the prediction ``f`` of
``kalman_interaction.predict_line`` contains the process noise, the new measurement's noise
and the old one's carried through the step, so ``Q = Cov(r) - R - mean(F R F^T)`` with ``F``
the step's Jacobian, projected onto the positive-definite matrices. The anchor row ``y0``
carries no noise (the filter does not estimate it): its rows and columns get the floor.

The depth at which each frame's lines are back-projected comes from the lines themselves:
the array's known width over their perpendicular distance in the image,
``z = fx * array_width_m / (d_row * ey)`` (``d_row`` the distance along row ``cy``, ``ey`` the
lines' mean direction's row component), the geometry the feature distance ``p_f`` already
assumes (DESIGN step 3). Identification streams carry lines and twists, not depth images,
and this depth is what a flat, level array under a camera looking down gives everywhere.

Segments are duck-typed: any object with ``source``, ``line``, ``t_ns`` ``(m,)``, ``states``
``(m, 4)`` and ``inputs`` ``(m, 6)`` (the twist in the model's input frame) will do.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from pvreplay.errors import InputError
from pvreplay.pipeline.kalman_interaction import camera_motion, predict_line
from pvreplay.pipeline.kalman_noise import project_spd
from pvreplay.records import CameraIntrinsics

STATE_NAMES: tuple[str, ...] = ("vx", "vy", "x0", "y0")


def width_depths(
    segments: Sequence[Any], intr: CameraIntrinsics, array_width_m: float, *, truth: bool = False
) -> dict[tuple[int, int], float]:
    """Depth (m) per ``(source, t_ns)`` where both lines exist, from the array's apparent width.

    ``truth``: from the true lines where a segment has them (the replay measures its depth in
    the depth image; the fitted lines' outward bias, ~1 % of the width, would add its own
    error to the prediction's), else from the fitted ones.
    """
    by_time: dict[tuple[int, int], dict[str, np.ndarray]] = {}
    for seg in segments:
        lines = seg.truth if truth and getattr(seg, "truth", None) is not None else seg.states
        for t, s in zip(seg.t_ns.tolist(), lines, strict=True):
            if np.isfinite(s).all():
                by_time.setdefault((seg.source, int(t)), {})[seg.line] = s
    out: dict[tuple[int, int], float] = {}
    for key, lines in by_time.items():
        left, right = lines.get("left"), lines.get("right")
        if left is None or right is None:
            continue
        cols = [s[2] + (intr.cy - s[3]) * s[0] / s[1] for s in (left, right)]
        ex, ey = left[0] + right[0], left[1] + right[1]
        n = math.hypot(ex, ey)
        d_perp = abs(cols[1] - cols[0]) * abs(ey) / n if n > 0 else 0.0
        if d_perp > 1.0 and math.isfinite(d_perp):
            out[key] = intr.fx * array_width_m / d_perp
    return out


def one_step(
    segments: Sequence[Any],
    depths: dict[tuple[int, int], float],
    intr: CameraIntrinsics,
    to_camera: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray], list[tuple[int, int]]]:
    """``(predicted, measured, start, jacobians, pairs)`` of every one-step pair the prediction can make.

    ``pairs`` are ``(segment index, k)`` of each start ``s_k``.
    """
    preds, meas, starts, jacs, pairs = [], [], [], [], []
    for i, seg in enumerate(segments):
        nu = np.asarray(seg.inputs, dtype=np.float64) @ np.asarray(to_camera).T
        t = seg.t_ns.tolist()
        for k in range(len(t) - 1):
            z = depths.get((seg.source, int(t[k])))
            if z is None or t[k + 1] <= t[k] or not np.isfinite(seg.states[k : k + 2]).all():
                continue
            motion = camera_motion(tuple(nu[k].tolist()), tuple(nu[k + 1].tolist()), (t[k + 1] - t[k]) / 1e9)
            out = predict_line(tuple(seg.states[k].tolist()), motion, z, intr)
            if out is None:
                continue
            preds.append(out[0])
            meas.append(seg.states[k + 1])
            starts.append(seg.states[k])
            jacs.append(np.array(out[1]).reshape(3, 3))
            pairs.append((i, k))
    empty = np.zeros((0, 4))
    if not preds:
        return empty, empty, empty, [], []
    return np.array(preds), np.array(meas), np.array(starts), jacs, pairs


def _anchored(truth: np.ndarray, y0: float) -> tuple[float, float, float]:
    """A true line ``(vx, vy, x0, y0)`` as ``(vx, vy, x0)`` at the measurement's anchor row ``y0``."""
    vx, vy, x0, ty = (float(v) for v in truth)
    return vx, vy, x0 + (y0 - ty) * vx / vy


def truth_residuals(
    segments: Sequence[Any],
    depths: dict[tuple[int, int], float],
    intr: CameraIntrinsics,
    to_camera: np.ndarray,
    pairs: Sequence[tuple[int, int]],
) -> np.ndarray | None:
    """The prediction's own one-step error on the true lines: ``s_true,k+1 - f(s_true,k)`` (3 columns).

    ``depths`` are the true lines' (``width_depths(truth=True)``).

    The one-step residual of the measured lines minus the measurement noise it carries
    (``v_k+1 - F v_k``, ``v = s - s_true``) is this, to first order; taken on the true lines
    directly, it is exact. Same pairs, depths and motions as the measured residuals. None
    unless every segment has truth (simulated logs) and at least 5 pairs have it at both ends.

    Why truth when there is some: the extractor's error is coloured (it follows the image
    content sliding under the edge from frame to frame), so a smoother cannot tell it from the
    prediction's error, and the residual minus a smoother's ``R`` puts most of it into ``Q``.
    """
    if not segments or any(getattr(s, "truth", None) is None for s in segments):
        return None
    out = []
    for i, k in pairs:
        seg = segments[i]
        y0 = float(seg.states[k][3])
        t0, t1 = seg.truth[k], seg.truth[k + 1]
        if not (np.isfinite(t0).all() and np.isfinite(t1).all()) or t0[1] == 0.0 or t1[1] == 0.0:
            continue
        nu = np.asarray(seg.inputs[k : k + 2], dtype=np.float64) @ np.asarray(to_camera).T
        dt = (int(seg.t_ns[k + 1]) - int(seg.t_ns[k])) / 1e9
        motion = camera_motion(tuple(nu[0].tolist()), tuple(nu[1].tolist()), dt)
        z = depths.get((seg.source, int(seg.t_ns[k])))
        pred = None if z is None else predict_line((*_anchored(t0, y0), y0), motion, z, intr)
        if pred is not None:
            out.append(np.array(_anchored(t1, y0)) - np.array(pred[0][:3]))
    return np.array(out) if len(out) >= 5 else None


def _nrmse_total(
    pred: np.ndarray, meas: np.ndarray, scale: np.ndarray
) -> tuple[dict[str, float | None], float]:
    rmse = np.sqrt(np.mean((pred - meas) ** 2, axis=0)) if pred.size else np.full(4, np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        per = np.where(scale > 0, rmse / scale, np.nan)
    finite = per[np.isfinite(per)]
    total = float(np.sqrt(np.mean(finite**2))) if finite.size else math.nan
    return {n: (float(v) if np.isfinite(v) else None) for n, v in zip(STATE_NAMES, per, strict=True)}, total


def identify_interaction(
    train: Sequence[Any],
    val: Sequence[Any],
    R: np.ndarray,
    A: np.ndarray,
    B: np.ndarray,
    *,
    intr: CameraIntrinsics,
    to_camera: np.ndarray,
    array_width_m: float,
    depth_segments: Sequence[Any] | None = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """``Q_interaction`` (4x4) from the training runs and the report of its one-step validation.

    ``R`` is the measurement noise already identified for DMD (it does not depend on the
    predictor); ``A``, ``B`` the DMD model, scored on the same validation pairs as the
    interaction prediction and persistence (one scale: the validation states' spread).
    ``to_camera`` maps the segments' twists to the camera frame; ``depth_segments`` are the
    segments of both lines the depths come from (default: ``train`` and ``val``, which then
    need both lines).

    Raises:
        InputError: no training pair the prediction can make (no frame with both lines).
    """
    R = np.asarray(R, dtype=np.float64)
    both = [*train, *val] if depth_segments is None else list(depth_segments)
    depths = width_depths(both, intr, array_width_m)
    true_depths = width_depths(both, intr, array_width_m, truth=True)
    pred, meas, _, jacs, pairs = one_step(train, depths, intr, to_camera)
    if pred.shape[0] < 5:
        raise InputError(f"too few one-step pairs for the interaction model's noise: {pred.shape[0]}")
    res = meas - pred
    cov = np.cov(res, rowvar=False)
    R3 = R[:3, :3]
    carried = np.mean([F @ R3 @ F.T for F in jacs], axis=0)
    q_smoother = np.zeros((4, 4))
    q_smoother[:3, :3] = cov[:3, :3] - R3 - carried
    q_smoother = project_spd(q_smoother)
    w = truth_residuals(train, true_depths, intr, to_camera, pairs)
    Q = q_smoother
    if w is not None:
        Q = np.zeros((4, 4))
        Q[:3, :3] = np.cov(w, rowvar=False)
        Q = project_spd(Q)
    v_pred, v_meas, v_start, _, v_pairs = one_step(val, depths, intr, to_camera)
    scale = np.std(np.vstack([s.states for s in val]), axis=0) if val else np.full(4, np.nan)
    inter, inter_total = _nrmse_total(v_pred, v_meas, scale)
    pers, pers_total = _nrmse_total(v_start, v_meas, scale)
    dmd_pred = np.array([A @ val[i].states[k] + B @ val[i].inputs[k] for i, k in v_pairs]).reshape(-1, 4)
    dmd, dmd_total = _nrmse_total(dmd_pred, v_meas, scale)
    depth_values = np.array(list(depths.values())) if depths else np.zeros(0)
    section = {
        "method": (
            "prediction: two points per line at rows "
            "(0.25, 0.75) x (height - 1) moved by the exact flow of the mean camera twist over the interval, "
            "depth from the array width (features.array_width_m) over the lines' distance; "
            "Q: one-step residual covariance - R - mean(F R F^T)"
        ),
        "Q": Q.tolist(),
        "Q_from": "truth" if w is not None else "smoother",
        "Q_std": {n: float(v) for n, v in zip(STATE_NAMES, np.sqrt(np.diag(Q)), strict=True)},
        "Q_smoother_std": {
            n: float(v) for n, v in zip(STATE_NAMES, np.sqrt(np.diag(q_smoother)), strict=True)
        },
        "one_step_residual_std": {
            n: float(v) for n, v in zip(STATE_NAMES, np.sqrt(np.diag(cov)), strict=True)
        },
        "train_pairs": int(pred.shape[0]),
        "depth_m": {
            "median": float(np.median(depth_values)) if depth_values.size else None,
            "min": float(depth_values.min()) if depth_values.size else None,
            "max": float(depth_values.max()) if depth_values.size else None,
        },
        "validation_one_step": {
            "n": int(v_pred.shape[0]),
            "interaction_nrmse": inter,
            "dmd_nrmse": dmd,
            "persistence_nrmse": pers,
            "interaction_nrmse_total": inter_total,
            "dmd_nrmse_total": dmd_total,
            "persistence_nrmse_total": pers_total,
            "interaction_beats_persistence": bool(inter_total < pers_total),
            "interaction_over_persistence": inter_total / pers_total if pers_total > 0 else math.nan,
            "dmd_over_persistence": dmd_total / pers_total if pers_total > 0 else math.nan,
        },
    }
    return Q, section
