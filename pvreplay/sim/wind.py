"""Wind for the simulator: a mean vector plus Dryden turbulence (MIL-HDBK-1797, low altitude).

The turbulence is the handbook's low-altitude form (below 1000 ft): with ``h`` the height
above ground in feet and ``W20`` the wind speed at 20 ft (6 m),

    sigma_w = 0.1 W20,   sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4,
    L_u = 2 L_v = h / (0.177 + 0.000823 h)^1.2,   L_w = h / 2,

and the spectra (one-sided, in the temporal frequency omega = V Omega of a UAV moving
through a frozen field at airspeed ``V``)

    Phi_u(w) = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u w / V)^2),
    Phi_v(w) = sigma_v^2 (2 L_v / (pi V)) (1 + 12 (L_v w / V)^2) / (1 + 4 (L_v w / V)^2)^2,

``Phi_w`` as ``Phi_v`` with ``L_w``; each integrates to its sigma^2 over 0 < w < inf. The
intensities are the handbook's ``W20`` of 15, 30 and 45 kt (light, moderate, severe), or
sigmas given outright. ``h`` is clamped to the handbook's [10, 1000] ft (a UAV at 3 m is
below its lower end).

The gusts are sampled exactly, not by an Euler-discretised filter: each axis's shaping
filter ``H(s)`` (with ``|H(jw)|^2 = Phi(w)``, driven by white noise of two-sided intensity
pi) is put in state space and discretised with Van Loan's method, so the sampled sequence
has exactly the continuous process's autocovariance at the sample instants, and the state
starts from its stationary covariance (no transient). Axes: ``u`` along the mean wind's
horizontal direction (world x when there is none), ``v`` across it, ``w`` up.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

FT = 0.3048
"""Metres per foot."""
KT = 0.514444
"""Metres per second per knot."""
#: MIL-HDBK-1797's wind speed at 20 ft for each intensity (kt).
W20_KT: dict[str, float] = {"light": 15.0, "moderate": 30.0, "severe": 45.0}


@dataclass(frozen=True, slots=True)
class DrydenScales:
    """Intensities (m/s) and length scales (m) of the three gust components, and the airspeed (m/s)."""

    sigma: tuple[float, float, float]
    length: tuple[float, float, float]
    airspeed: float


def low_altitude_scales(
    height_m: float, *, intensity: str | None = None, w20_mps: float | None = None, airspeed_mps: float
) -> DrydenScales:
    """The handbook's sigmas and length scales at ``height_m`` for an intensity or a wind at 6 m."""
    if w20_mps is None:
        if intensity not in W20_KT:
            raise ValueError(f"intensity must be one of {', '.join(W20_KT)}, got {intensity!r}")
        w20_mps = W20_KT[intensity] * KT
    h = min(max(height_m / FT, 10.0), 1000.0)
    denom = 0.177 + 0.000823 * h
    sigma_w = 0.1 * w20_mps
    sigma_uv = sigma_w / denom**0.4
    l_u = h / denom**1.2 * FT
    return DrydenScales(
        sigma=(sigma_uv, sigma_uv, sigma_w),
        length=(l_u, l_u / 2.0, h / 2.0 * FT),
        airspeed=airspeed_mps,
    )


def psd(axis: int, omega: np.ndarray, scales: DrydenScales) -> np.ndarray:
    """One-sided PSD ``Phi(omega)`` ((m/s)^2 per rad/s) of gust component ``axis`` (0 u, 1 v, 2 w)."""
    s, L, V = scales.sigma[axis], scales.length[axis], scales.airspeed
    x = L * np.asarray(omega, dtype=np.float64) / V
    if axis == 0:
        return s * s * (2 * L / (math.pi * V)) / (1 + x * x)
    return s * s * (2 * L / (math.pi * V)) * (1 + 12 * x * x) / (1 + 4 * x * x) ** 2


def _state_space(axis: int, scales: DrydenScales) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C)`` of the shaping filter of one axis (controllable canonical form)."""
    s, L, V = scales.sigma[axis], scales.length[axis], scales.airspeed
    k = s * math.sqrt(2 * L / (math.pi * V))
    if axis == 0:  # k / (1 + T s), T = L / V
        T = L / V
        return np.array([[-1.0 / T]]), np.array([[1.0]]), np.array([[k / T]])
    # k (1 + a s) / (1 + b s)^2, a = 2 sqrt(3) L / V, b = 2 L / V
    a, b = 2 * math.sqrt(3.0) * L / V, 2 * L / V
    A = np.array([[0.0, 1.0], [-1.0 / (b * b), -2.0 / b]])
    B = np.array([[0.0], [1.0]])
    C = np.array([[k / (b * b), k * a / (b * b)]])
    return A, B, C


def _discretise(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Van Loan: ``Ad = e^{A dt}`` and ``Qd = int_0^dt e^{A t} B q B^T e^{A^T t} dt`` with q = pi."""
    from scipy.linalg import expm

    n = A.shape[0]
    Q = math.pi * (B @ B.T)
    big = np.zeros((2 * n, 2 * n))
    big[:n, :n] = -A
    big[:n, n:] = Q
    big[n:, n:] = A.T
    E = expm(big * dt)
    Ad = E[n:, n:].T
    Qd = Ad @ E[:n, n:]
    return Ad, 0.5 * (Qd + Qd.T)


def _stationary(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Stationary state covariance ``P`` (``A P + P A^T + pi B B^T = 0``)."""
    from scipy.linalg import solve_continuous_lyapunov

    P = solve_continuous_lyapunov(A, -math.pi * (B @ B.T))
    return 0.5 * (P + P.T)


def _chol(P: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(P)
    return V * np.sqrt(np.clip(w, 0.0, None))  # a square root that tolerates a singular P


class DrydenGusts:
    """Seeded gust sequence on a fixed time step: ``next()`` gives the gust (u, v, w) in m/s.

    Args:
        scales: the three components' intensities and length scales, and the airspeed.
        dt: the sample step (s): the simulator's grid step.
        rng: the generator of this stream (its draws are the only randomness).
    """

    def __init__(self, scales: DrydenScales, dt: float, rng: np.random.Generator) -> None:
        self.scales = scales
        self.dt = dt
        self._rng = rng
        self._axes: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None] = []
        for axis in range(3):
            if scales.sigma[axis] == 0.0:
                self._axes.append(None)
                continue
            A, B, C = _state_space(axis, scales)
            Ad, Qd = _discretise(A, B, dt)
            x0 = _chol(_stationary(A, B)) @ rng.standard_normal(A.shape[0])
            self._axes.append((Ad, _chol(Qd), C[0], x0))

    def next(self) -> np.ndarray:
        """The gust at the current sample, then advance one step."""
        out = np.zeros(3)
        for i, ax in enumerate(self._axes):
            if ax is None:
                continue
            Ad, Lq, c, x = ax
            out[i] = float(c @ x)
            self._axes[i] = (Ad, Lq, c, Ad @ x + Lq @ self._rng.standard_normal(x.shape[0]))
        return out

    def series(self, n: int) -> np.ndarray:
        """``n`` consecutive samples, shape (n, 3)."""
        return np.array([self.next() for _ in range(n)]).reshape(n, 3)


def wind_axes(mean_world: Sequence[float] | np.ndarray) -> np.ndarray:
    """Rotation from the gust axes (along, across, up) to world: along the mean wind's heading."""
    wx, wy = float(mean_world[0]), float(mean_world[1])
    heading = math.atan2(wy, wx) if math.hypot(wx, wy) > 1e-9 else 0.0
    c, s = math.cos(heading), math.sin(heading)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class AirMass:
    """The wind at the UAV in the world frame, one sample per simulator tick: mean plus gusts.

    Args:
        mean_world: the mean wind (x, y, z) in m/s.
        scales: the Dryden scales, or None for no turbulence.
        dt: the tick (s).
        rng: this stream's generator.
    """

    def __init__(
        self, mean_world: Sequence[float], scales: DrydenScales | None, dt: float, rng: np.random.Generator
    ) -> None:
        self.mean = np.asarray(mean_world, dtype=np.float64).reshape(3)
        self.gusts = None if scales is None else DrydenGusts(scales, dt, rng)
        self._axes = wind_axes(self.mean)

    def next(self) -> np.ndarray:
        """The wind vector (world, m/s) over the coming tick."""
        if self.gusts is None:
            return self.mean.copy()
        return self.mean + self._axes @ self.gusts.next()
