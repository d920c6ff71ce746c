"""``--scenario-from LOG``: the situation of a recorded flight as a closed-loop scenario.

The log is replayed by the pipeline (``pvreplay run``'s, preset ``real`` unless told), and its
frames with lines, depth and odometry in the first ``FIT_S`` seconds give the array's centre line
and surface height in the log's world and the UAV's start against them (``sim.situation``); the
plant is ``identify --dynamics`` fitted on the log when the log carries the flown commands and the
fit beats the authors' model on its own validation part, else the authors' (the reason is
reported). The simulated scene is simulate's array laid along world x with the UAV placed as
in the log: the scenario keeps what the controller sees (offsets, height, speed task), not the
field's map. The fit's residuals are reported so a user can tell whether to trust it.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Any

import numpy as np

from pvreplay.errors import InputError, PvreplayError
from pvreplay.sim.scenarios import Scenario

#: Seconds of the log the situation is fitted over.
FIT_S = 20.0
#: Seconds from the start within which a frame with lines must come.
FIRST_S = 5.0


def _rows(log: Path, preset: str) -> tuple[list[Any], Any]:
    from pvreplay.io.stream.frames import FrameSource
    from pvreplay.pipeline.replay import ReplayPipeline
    from pvreplay.settings.pipeline import load_config

    cfg = load_config(None, preset=preset)
    camera = cfg.camera.intrinsics()
    rows = []
    with FrameSource(log, cfg.read_options({}), camera) as source:
        pipeline = None
        t0 = None
        for frame in source:
            t0 = frame.t_ns if t0 is None else t0
            if (frame.t_ns - t0) / 1e9 > FIT_S:
                break
            k = frame.camera or camera
            if pipeline is None:
                pipeline = ReplayPipeline(cfg, k)
            rows.append((frame.t_ns, pipeline.step(frame), k))
    return rows, cfg


def _plant(log: Path, cfg: Any) -> tuple[str | None, dict[str, Any]]:
    """A dynamics model JSON fitted on the log (in the private cache), or None with the reason."""
    try:
        from pvreplay.identification.dynamics import fit_dynamics
        from pvreplay.identification.inputs import read_dynamics_log
        from pvreplay.identification.options import IdentifyOptions

        options = IdentifyOptions(dynamics=True)
        block, section, _ = fit_dynamics([read_dynamics_log(log, 0, options, cfg)], options)
    except PvreplayError as exc:
        return None, {"model": "authors", "reason": exc.message}
    except (ValueError, np.linalg.LinAlgError) as exc:
        return None, {"model": "authors", "reason": f"identify --dynamics failed: {exc}"}
    totals = section["validation"]["nrmse_total"]
    if not section["validation"]["beats_authors"]:
        return None, {
            "model": "authors",
            "reason": "the fit does not beat the authors' model",
            "nrmse": totals,
        }
    from pvreplay.private_cache import private_folder, store_json

    folder = private_folder("situations")
    if folder is None:
        return None, {"model": "authors", "reason": "no private cache folder to keep the fitted model in"}
    import json

    text = json.dumps({"dynamics": block}, sort_keys=True, default=float)
    entry = folder / f"{hashlib.sha256(text.encode()).hexdigest()[:16]}.json"
    store_json(entry, json.loads(text))
    return str(entry), {"model": "fitted", "nrmse": totals, "path": str(entry)}


def scenario_from_log(
    log: Path, *, preset: str = "real", duration_s: float = 10.0, seeds: tuple[int, ...] = (0,)
) -> tuple[Scenario, dict[str, Any]]:
    """``(Scenario, report)`` of the situation of ``log``.

    Raises:
        InputError: the log cannot give a situation (no odometry, no lines in its first seconds),
            naming what is missing.
    """
    from pvreplay.sim.situation import fit_situation, world_points

    log = Path(log)
    rows, cfg = _rows(log, preset)
    if not rows:
        raise InputError("no colour frame: a situation needs the camera's view", path=log)
    if all(not math.isfinite(r.x) for _, r, _ in rows):
        raise InputError(
            "no odometry: a situation needs the UAV's pose", path=log, hint="record /dji_sdk/odometry"
        )
    t0 = rows[0][0]
    good = [
        (t, r, k)
        for t, r, k in rows
        if all(math.isfinite(v) for v in (r.u1, r.v1, r.u2, r.v2, r.depth_m, r.x))
    ]
    if not good or (good[0][0] - t0) / 1e9 > FIRST_S:
        raise InputError(f"no frame with both lines, depth and odometry in its first {FIRST_S:g} s", path=log)
    zeta = np.array([[r.u1, r.v1] for _, r, _ in good] + [[r.u2, r.v2] for _, r, _ in good])
    depth = np.array([r.depth_m for _, r, _ in good] * 2)
    pose = np.array([[r.x, r.y, r.z, r.psi] for _, r, _ in good] * 2)
    k = good[0][2]
    pts = world_points(zeta, depth, pose, k.fx, k.fy)
    xy = np.array([[r.x, r.y] for _, r, _ in good])
    span = (good[-1][0] - good[0][0]) / 1e9
    vel = (xy[-1] - xy[0]) / span if span > 0 else np.array([1.0, 0.0])
    first = good[0][1]
    sit = fit_situation(pts, np.array([first.x, first.y, first.z, first.psi]), vel, len(good))
    model, plant = _plant(log, cfg)
    settings: list[tuple[str, Any]] = [
        ("flight.lateral_offset_m", max(-100.0, min(100.0, sit.lateral_offset_m))),
        ("flight.yaw_offset_deg", sit.yaw_offset_deg),
        ("flight.height_over_array_m", max(0.3, sit.height_over_array_m)),
        ("flight.start_along_m", 3.0),
        ("flight.duration_s", duration_s),
        ("pipeline.servo.vx_max", round(float(np.hypot(*vel)), 3)),
    ]
    if model is not None:
        settings.append(("flight.dynamics_model", model))
    report = {
        "log": str(log.resolve()),
        "frames_fitted": sit.frames,
        "points": sit.points,
        "centre_line": {"heading_deg": math.degrees(sit.heading_rad), "through_xy": list(sit.origin_xy)},
        "surface_z_m": sit.surface_z_m,
        "residuals": {"line_rms_m": sit.line_rms_m, "surface_rms_m": sit.surface_rms_m},
        "start": {"lateral_offset_m": sit.lateral_offset_m, "yaw_offset_deg": sit.yaw_offset_deg,
                  "height_over_array_m": sit.height_over_array_m},
        "mean_ground_speed_mps": float(np.hypot(*vel)),
        "plant": plant,
    }  # fmt: skip
    name = log.stem.replace(" ", "_") or "log"
    return Scenario(index=-1, name=f"from-{name}", settings=tuple(settings), seeds=seeds), report
