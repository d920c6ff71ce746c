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
from typing import Any

import numpy as np

from pvreplay.errors import ConfigError
from pvreplay.pipeline.dynamics import (
    AUTHORS_X,
    DynamicsParams,
    coriolis_matrix,
    kinematic_matrix,
    mass_matrix,
    rk4_step,
)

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


def continuous_in_wind(x: np.ndarray, nu_ref: np.ndarray, p: DynamicsParams, wind: np.ndarray) -> np.ndarray:
    """``x_dot`` of DESIGN's model with the damping acting on the air-relative velocity.

    ``nu_dot = M^-1 (nu_ref - C(nu) (nu - nu_w))`` with ``nu_w = (R(psi)^T w_xy, w_z, 0)``
    the wind ``wind`` (world frame) in the body frame: with no wind it is the model the NMPC
    predicts with (``pipeline.dynamics.continuous``). The identified ``C`` lumps the airframe's
    drag with the autopilot's velocity feedback, so a gust faster than the autopilot's
    integral action moves the UAV with the air; what the integral action removes is taken
    off ``wind`` by the caller (``Uav``).
    """
    nu = x[4:8]
    c, s = math.cos(x[3]), math.sin(x[3])
    nu_w = np.array([c * wind[0] + s * wind[1], -s * wind[0] + c * wind[1], wind[2], 0.0])
    eta_dot = kinematic_matrix(float(x[3]), p) @ nu
    nu_dot = np.linalg.solve(mass_matrix(nu, p), nu_ref - coriolis_matrix(nu, p) @ (nu - nu_w))
    return np.concatenate((eta_dot, nu_dot))


class Uav:
    """State ``[x, y, z, psi, u, v, w, r]`` advanced under held velocity references.

    With ``air`` (a ``sim.wind.AirMass``), every tick draws the wind and integrates
    ``continuous_in_wind``; the autopilot's wind estimate follows the wind with the time
    constant ``wind_tau_s`` (0: no estimate) and is taken off it, so a steady wind is
    cancelled and gusts are not.
    """

    def __init__(
        self, x0: np.ndarray, params: DynamicsParams, air: Any | None = None, wind_tau_s: float = 0.0
    ) -> None:
        self.x = np.asarray(x0, dtype=np.float64).copy()
        if self.x.shape != (8,):
            raise ValueError(f"UAV state must have 8 values, got {self.x.shape}")
        self.params = params
        self.air = air
        self._gain = 1.0 - math.exp(-1.0 / (GRID_HZ * wind_tau_s)) if wind_tau_s > 0 else 0.0
        self._estimate = np.zeros(3)
        self.wind = np.zeros(3)  # the wind of the last tick (world, m/s)

    def advance(self, nu_ref: np.ndarray, ticks: int) -> None:
        """Integrate ``ticks`` grid steps with ``nu_ref`` held; yaw is kept in (-pi, pi]."""
        if ticks <= 0:
            return
        if self.air is None:
            self.x = rk4_step(self.x, nu_ref, ticks / GRID_HZ, self.params, substeps=ticks)
        else:
            ref = np.asarray(nu_ref, dtype=np.float64)
            h, p, xk = 1.0 / GRID_HZ, self.params, self.x
            for _ in range(ticks):
                self.wind = self.air.next()
                d = self.wind - self._estimate
                self._estimate += self._gain * (self.wind - self._estimate)
                k1 = continuous_in_wind(xk, ref, p, d)
                k2 = continuous_in_wind(xk + 0.5 * h * k1, ref, p, d)
                k3 = continuous_in_wind(xk + 0.5 * h * k2, ref, p, d)
                k4 = continuous_in_wind(xk + h * k3, ref, p, d)
                xk = xk + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            self.x = xk
        self.x[3] = math.remainder(self.x[3], 2 * math.pi)


def dji_twist(state: np.ndarray, params: DynamicsParams) -> tuple[np.ndarray, np.ndarray]:
    """``(linear, angular)`` of ``/dji_sdk/odometry``: world-frame linear velocity, body rates.

    The linear part is ``J_b(psi) nu`` (the body-origin velocity in W, offsets a, b
    included); roll and pitch rates are zero.
    """
    eta_dot = kinematic_matrix(float(state[3]), params) @ np.asarray(state[4:8], dtype=np.float64)
    return eta_dot[:3], np.array([0.0, 0.0, float(state[7])])
