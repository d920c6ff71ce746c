"""The simulated UAV: DESIGN dynamics integrated by RK4 on a fine, event-aligned grid.

The simulation clock ticks at ``GRID_HZ`` = 300 Hz so that odometry (50 Hz) and both
camera rates (15 and 30 Hz) fall exactly on ticks: every sample is taken at its true
time, never interpolated. Between two events the reference is held (zero-order hold,
as the autopilot sees it) and the state advances by one RK4 step per tick (3.3 ms).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from pvreplay.errors import ConfigError
from pvreplay.pipeline.dynamics import AUTHORS_X, DynamicsParams, kinematic_matrix, rk4_step

GRID_HZ = 300
"""Ticks per second of the simulation clock (the LCM of 50, 30 and 15 Hz, times 2)."""


def tick_ns(tick: int, start_ns: int = 0) -> int:
    """Integer-nanosecond time of a tick (exact for every tick, no float drift)."""
    return start_ns + (tick * 1_000_000_000) // GRID_HZ


def load_dynamics(path: str | Path | None) -> DynamicsParams:
    """The authors' X1..X19, or the parameters of a ``model.json``.

    Accepted JSON: ``{"X": [19 numbers], "a": .., "b": ..}``, or the same object under a
    ``"dynamics"`` key (as ``pvreplay identify --dynamics`` writes it).
    """
    if path is None:
        return DynamicsParams(AUTHORS_X)
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise ConfigError("dynamics model file not found", path=p) from exc
    except (OSError, ValueError) as exc:
        raise ConfigError(f"cannot read the dynamics model: {exc}", path=p) from exc
    if isinstance(data, dict) and isinstance(data.get("dynamics"), dict):
        data = data["dynamics"]
    if not isinstance(data, dict) or "X" not in data:
        raise ConfigError("dynamics model needs an 'X' list of 19 parameters", path=p)
    try:
        return DynamicsParams(tuple(data["X"]), float(data.get("a", 0.0)), float(data.get("b", 0.0)))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"bad dynamics model: {exc}", path=p) from exc


class Uav:
    """State ``[x, y, z, psi, u, v, w, r]`` advanced under held velocity references."""

    def __init__(self, x0: np.ndarray, params: DynamicsParams) -> None:
        self.x = np.asarray(x0, dtype=np.float64).copy()
        if self.x.shape != (8,):
            raise ValueError(f"UAV state must have 8 values, got {self.x.shape}")
        self.params = params

    def advance(self, nu_ref: np.ndarray, ticks: int) -> None:
        """Integrate ``ticks`` grid steps with ``nu_ref`` held; yaw is kept in (-pi, pi]."""
        if ticks <= 0:
            return
        self.x = rk4_step(self.x, nu_ref, ticks / GRID_HZ, self.params, substeps=ticks)
        self.x[3] = math.remainder(self.x[3], 2 * math.pi)


def dji_twist(state: np.ndarray, params: DynamicsParams) -> tuple[np.ndarray, np.ndarray]:
    """``(linear, angular)`` of ``/dji_sdk/odometry``: world-frame linear velocity, body rates.

    The linear part is ``J_b(psi) nu`` (the body-origin velocity in W, offsets a, b
    included); roll and pitch rates are zero.
    """
    eta_dot = kinematic_matrix(float(state[3]), params) @ np.asarray(state[4:8], dtype=np.float64)
    return eta_dot[:3], np.array([0.0, 0.0, float(state[7])])
