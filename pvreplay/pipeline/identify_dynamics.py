"""Least-squares identification of the UAV dynamic parameters X1..X19 (paper eq. 3, DESIGN step 8).

The model ``nu_ref = M nu_dot + C(nu) nu`` is linear in X (``dynamics.regressor``), so the
parameters follow from ordinary least squares once ``nu_dot`` is known. How it is had:

1. **The exact interval equation.** The autopilot holds each velocity reference (zero-order
   hold), so integrating the model over one odometry interval ``[t_k, t_k+1]`` gives
   ``M (nu_k+1 - nu_k) / dt + mean(C(nu) nu) = mean(nu_ref)`` with the mean of the held
   reference over the interval computed exactly (``zoh_interval_means``) and the damping
   term by the trapezoid rule (error O(dt^2)). This holds across reference steps, where a
   pointwise derivative would not.
2. **Savitzky-Golay smoothing** (``scipy.signal.savgol_filter``, window ``SAVGOL_WINDOW`` = 11
   samples = 0.22 s at 50 Hz, polynomial order ``SAVGOL_ORDER`` = 3) is applied to each of the
   three sequences of that equation: the same linear filter on both sides keeps the equation
   exact while it removes the odometry noise that differencing amplifies (noise in the
   regressor would bias the inertia terms towards zero). The smoothed left-hand side is the
   difference of the Savitzky-Golay-smoothed velocities, i.e. a Savitzky-Golay derivative.

Every parameter enters exactly one row of the model, so the four rows are solved as four
independent least-squares problems. Parameters whose regressor column is zero are not
estimated: with ``a = b = 0`` the columns of X2, X4, X6, X7, X8, X12, X15, X17, X18 vanish
identically (structurally unidentifiable); with ``a, b != 0`` X8 only shifts X9 (same
column times ``a^2 + b^2``); a flight that never yaws leaves the yaw columns empty. They
are reported as fixed at the prior (the authors') values, never
invented. Validation is by free simulation (``dynamics.rk4_step``) under the logged references.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pvreplay.pipeline.dynamics import AUTHORS_X, N_PARAMS, NU, DynamicsParams, regressor, rk4_step
from pvreplay.pipeline.identify import IllPosedError, nrmse

#: Savitzky-Golay window (odd, in samples): 0.22 s at the 50 Hz of DJI odometry.
SAVGOL_WINDOW = 11
#: Savitzky-Golay polynomial order: cubic keeps the curvature of a step response.
SAVGOL_ORDER = 3
PARAM_NAMES: tuple[str, ...] = tuple(f"X{i}" for i in range(1, N_PARAMS + 1))
VELOCITY_NAMES: tuple[str, ...] = ("u", "v", "w", "r")
#: Row (velocity equation) in which each parameter acts; each acts in exactly one.
PARAM_ROW: tuple[int, ...] = (0, 0, 1, 1, 2, 3, 3, 3, 3, 0, 0, 0, 1, 1, 1, 2, 3, 3, 3)
#: Above this condition number of a row's (column-normalised) regressor the fit is refused.
COND_MAX = 1e8
#: A regressor column whose RMS is below this is not excited by the data.
EXCITATION_MIN = 1e-9


@dataclass(frozen=True, slots=True)
class DynamicsSegment:
    """Consecutive odometry samples without gaps.

    Attributes:
        t_s: sample times in seconds (m,), increasing (seconds only for arithmetic).
        nu: measured body velocities ``[u, v, w, r]`` (m, 4).
        ref: the mean held reference over each interval ``[t_k, t_k+1]`` (m-1, 4).
    """

    t_s: np.ndarray
    nu: np.ndarray
    ref: np.ndarray

    def __post_init__(self) -> None:
        m = self.t_s.shape[0]
        if self.nu.shape != (m, NU) or self.ref.shape != (max(m - 1, 0), NU):
            raise ValueError(
                f"segment shapes disagree: t {self.t_s.shape}, nu {self.nu.shape}, ref {self.ref.shape}"
            )


def zoh_interval_means(cmd_t_ns: np.ndarray, cmd: np.ndarray, edges_ns: np.ndarray) -> np.ndarray:
    """Exact mean of a zero-order-held command over each interval ``[edges[k], edges[k+1]]``.

    The integral of a held signal is piecewise linear between command times, so it is
    evaluated exactly at the edges; commands may come at any rate. Intervals that start
    before the first command are NaN.

    Args:
        cmd_t_ns: command times (n,), int ns, non-decreasing.
        cmd: command values (n, q).
        edges_ns: interval edges (m,), int ns, increasing.

    Returns:
        (m-1, q) means.
    """
    cmd_t_ns = np.asarray(cmd_t_ns, dtype=np.int64)
    edges_ns = np.asarray(edges_ns, dtype=np.int64)
    cmd = np.asarray(cmd, dtype=np.float64).reshape(cmd_t_ns.size, -1)
    if cmd_t_ns.size == 0:
        return np.full((max(edges_ns.size - 1, 0), cmd.shape[1]), np.nan)
    t0 = int(min(cmd_t_ns[0], edges_ns[0]))
    tc = (cmd_t_ns - t0) / 1e9
    te = (edges_ns - t0) / 1e9
    cum = np.concatenate([np.zeros((1, cmd.shape[1])), np.cumsum(cmd[:-1] * np.diff(tc)[:, None], axis=0)])
    j = np.searchsorted(cmd_t_ns, edges_ns, side="right") - 1
    jc = np.clip(j, 0, None)
    integral = cum[jc] + cmd[jc] * (te - tc[jc])[:, None]
    integral[j < 0] = np.nan
    return np.diff(integral, axis=0) / np.diff(te)[:, None]


def _smooth(x: np.ndarray, window: int, order: int) -> np.ndarray:
    from scipy.signal import savgol_filter

    return savgol_filter(x, window, order, axis=0, mode="interp")


def interval_regression(
    seg: DynamicsSegment,
    window: int = SAVGOL_WINDOW,
    order: int = SAVGOL_ORDER,
    a: float = 0.0,
    b: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Regressor ``Y`` (k, 4, 19) and target ``y`` (k, 4) of one segment, smoothed (module doc).

    Segments shorter than the window + 1 samples give no rows (k = 0).
    """
    m = seg.t_s.shape[0]
    if m < window + 1:
        return np.zeros((0, NU, N_PARAMS)), np.zeros((0, NU))
    dt = np.diff(seg.t_s)
    nu_dot = np.diff(seg.nu, axis=0) / dt[:, None]
    zero = np.zeros_like(seg.nu)
    damping = regressor(seg.nu, zero, a, b)  # the C(nu) nu columns at each sample
    Y = regressor(np.zeros_like(nu_dot), nu_dot, a, b) + 0.5 * (damping[:-1] + damping[1:])
    Y = _smooth(Y.reshape(m - 1, -1), window, order).reshape(m - 1, NU, N_PARAMS)
    return Y, _smooth(seg.ref, window, order)


#: Order in which columns are admitted by ``structural_fixes``: X9 (yaw inertia) before X8,
#: which multiplies the same ``r_dot`` scaled by ``a^2 + b^2`` and so only shifts it.
_ADMIT_ORDER: tuple[int, ...] = (0, 1, 2, 3, 4, 5, 6, 8, 7, *range(9, N_PARAMS))


def structural_fixes(a: float, b: float) -> dict[int, str]:
    """Parameters no flight can identify for the offsets a, b, with the reason.

    Decided on the regressor of random motions: a zero column (with ``a = b = 0``: X2, X4,
    X6, X7, X8, X12, X15, X17, X18) or a column in the span of those already admitted in
    the same row (with ``a, b != 0``: X8, whose column is ``(a^2 + b^2)`` times X9's).
    """
    rng = np.random.default_rng(0)
    Y = regressor(rng.standard_normal((64, NU)), rng.standard_normal((64, NU)), a, b)
    out: dict[int, str] = {}
    admitted: dict[int, list[int]] = {row: [] for row in range(NU)}
    for j in _ADMIT_ORDER:
        row = PARAM_ROW[j]
        col = Y[:, row, j]
        if not np.any(col != 0.0):
            out[j] = f"its regressor column is identically zero with a = {a:g}, b = {b:g}"
            continue
        base = Y[:, row, admitted[row]]
        if admitted[row]:
            coef, *_ = np.linalg.lstsq(base, col, rcond=None)
            if np.linalg.norm(base @ coef - col) <= 1e-9 * np.linalg.norm(col):
                big = np.abs(coef) > 1e-6 * np.abs(coef).max()
                names = ", ".join(PARAM_NAMES[k] for k, keep in zip(admitted[row], big, strict=True) if keep)
                out[j] = f"its regressor column is a multiple of that of {names}: only the combination acts"
                continue
        admitted[row].append(j)
    return out


class DynamicsLSQ:
    """Least squares for X1..X19 as an estimator: settings here, ``fit(segments) -> self``.

    Args:
        a, b: the known offsets of the body frame from the centre of mass (m).
        window, order: the Savitzky-Golay smoothing (module doc).
        prior: values reported for the parameters the data cannot identify.
        cond_max: refuse a row whose normalised regressor is worse conditioned than this.
    """

    def __init__(
        self,
        a: float = 0.0,
        b: float = 0.0,
        window: int = SAVGOL_WINDOW,
        order: int = SAVGOL_ORDER,
        prior: Sequence[float] = AUTHORS_X,
        cond_max: float = COND_MAX,
    ) -> None:
        if window < 3 or window % 2 == 0:
            raise IllPosedError(f"Savitzky-Golay window must be odd and >= 3, got {window}")
        if not 0 <= order < window:
            raise IllPosedError(f"Savitzky-Golay order must be in [0, window), got {order}")
        if len(prior) != N_PARAMS:
            raise IllPosedError(f"prior needs {N_PARAMS} values, got {len(prior)}")
        self.a, self.b = float(a), float(b)
        self.window, self.order = int(window), int(order)
        self.prior = np.asarray(prior, dtype=np.float64)
        self.cond_max = cond_max
        self.X_: np.ndarray | None = None
        self.fixed_: dict[str, str] = {}
        self.n_samples_ = 0
        self.residual_rms_ = np.full(NU, np.nan)
        self.r2_ = np.full(NU, np.nan)
        self.cond_ = np.full(NU, np.nan)

    def fit(self, segments: Sequence[DynamicsSegment]) -> DynamicsLSQ:
        """Stack the interval equations of all segments and solve each row."""
        parts = [interval_regression(s, self.window, self.order, self.a, self.b) for s in segments]
        parts = [p for p in parts if p[0].shape[0]]
        n = sum(p[0].shape[0] for p in parts)
        if n < 4 * N_PARAMS:
            raise IllPosedError(
                f"too few odometry samples for --dynamics: {n} usable intervals "
                f"(need >= {4 * N_PARAMS} in segments of >= {self.window + 1} consecutive samples)"
            )
        Y = np.concatenate([p[0] for p in parts])
        y = np.concatenate([p[1] for p in parts])
        X = self.prior.copy()
        structural = structural_fixes(self.a, self.b)
        fixed = {PARAM_NAMES[j]: why for j, why in structural.items()}
        for row in range(NU):
            cols = [j for j in range(N_PARAMS) if PARAM_ROW[j] == row and j not in structural]
            rms = np.sqrt(np.mean(Y[:, row, cols] ** 2, axis=0))
            for j, r in zip(cols, rms, strict=True):
                if not r > EXCITATION_MIN:
                    fixed[PARAM_NAMES[j]] = "not excited by this flight (its regressor column is zero)"
            keep = [j for j, r in zip(cols, rms, strict=True) if r > EXCITATION_MIN]
            held = [j for j in range(N_PARAMS) if PARAM_ROW[j] == row and j not in keep]
            # What the fixed parameters contribute is moved to the known side.
            target = y[:, row] - Y[:, row, held] @ X[held]
            if not keep:
                continue
            An = Y[:, row, keep] / np.sqrt(np.mean(Y[:, row, keep] ** 2, axis=0))
            sv = np.linalg.svd(An, compute_uv=False)
            self.cond_[row] = sv[0] / sv[-1] if sv[-1] > 0 else np.inf
            if not self.cond_[row] <= self.cond_max:
                names = ", ".join(PARAM_NAMES[j] for j in keep)
                raise IllPosedError(
                    f"the {VELOCITY_NAMES[row]} equation is ill-conditioned (condition number "
                    f"{self.cond_[row]:.3g}): {names} cannot be told apart; fly with more varied references"
                )
            sol, *_ = np.linalg.lstsq(Y[:, row, keep], target, rcond=None)
            X[keep] = sol
            resid = target - Y[:, row, keep] @ sol
            self.residual_rms_[row] = float(np.sqrt(np.mean(resid**2)))
            var = float(np.var(y[:, row]))
            self.r2_[row] = 1.0 - float(np.mean(resid**2)) / var if var > 0 else np.nan
        self.X_, self.fixed_, self.n_samples_ = X, fixed, n
        return self

    def _require(self) -> np.ndarray:
        if self.X_ is None:
            raise RuntimeError("DynamicsLSQ is not fitted; call fit() first")
        return self.X_

    @property
    def params(self) -> DynamicsParams:
        """The fitted model (fixed parameters at their prior values)."""
        return DynamicsParams(tuple(self._require()), self.a, self.b)

    @property
    def identified(self) -> tuple[str, ...]:
        """Names of the parameters the data determined."""
        self._require()
        return tuple(n for n in PARAM_NAMES if n not in self.fixed_)

    def to_dict(self) -> dict[str, Any]:
        """The ``dynamics`` block of ``model.json`` (``X``, ``a``, ``b`` as ``simulate`` reads them)."""
        X = self._require()
        return {
            "X": [float(v) for v in X],
            "a": self.a,
            "b": self.b,
            "identified": list(self.identified),
            "fixed": {
                name: {"value": float(X[PARAM_NAMES.index(name)]), "why": why}
                for name, why in self.fixed_.items()
            },
            "derivative": {
                "method": "Savitzky-Golay smoothing of the zero-order-hold interval equation",
                "window_samples": self.window,
                "order": self.order,
            },
            "n_intervals": self.n_samples_,
            "residual_rms": dict(zip(VELOCITY_NAMES, map(float, self.residual_rms_), strict=True)),
            "r2": dict(zip(VELOCITY_NAMES, map(float, self.r2_), strict=True)),
        }


def simulate_velocities(
    nu0: np.ndarray, refs: np.ndarray, dts: np.ndarray, params: DynamicsParams, substeps: int = 4
) -> np.ndarray:
    """Free run of the model from ``nu0`` under held references ``refs`` (k, 4): velocities (k+1, 4).

    The velocity dynamics do not depend on position or yaw, which start at zero.
    """
    x = np.zeros(8)
    x[4:] = nu0
    out = np.empty((refs.shape[0] + 1, NU))
    out[0] = nu0
    for k, (ref, dt) in enumerate(zip(refs, dts, strict=True)):
        x = rk4_step(x, ref, float(dt), params, substeps)
        out[k + 1] = x[4:]
    return out


def free_run_nrmse(
    segments: Sequence[DynamicsSegment], models: Mapping[str, DynamicsParams], substeps: int = 4
) -> dict[str, Any]:
    """Free-simulation validation: NRMSE per velocity of each model over all ``segments``.

    Each segment is simulated from its first measured velocity under its logged
    references; errors of all segments are pooled. NRMSE is ``nrmse`` (RMSE over the
    standard deviation of the measurement).

    Returns:
        ``{"n_samples": ..., "models": {name: {"nrmse": {u, v, w, r}, "rmse": {...}}}, "series": ...}``
        where ``series`` holds, per model, the simulated velocities (for plots).
    """
    segments = [s for s in segments if s.t_s.shape[0] >= 2]
    if not segments:
        raise IllPosedError("no validation segment of at least two odometry samples for --dynamics")
    meas = np.concatenate([s.nu for s in segments])
    result: dict[str, Any] = {"n_samples": int(meas.shape[0]), "models": {}, "series": {}}
    for name, p in models.items():
        sims = [simulate_velocities(s.nu[0], s.ref, np.diff(s.t_s), p, substeps) for s in segments]
        pred = np.concatenate(sims)
        rmse = np.sqrt(np.mean((pred - meas) ** 2, axis=0))
        result["models"][name] = {
            "nrmse": dict(zip(VELOCITY_NAMES, map(float, nrmse(pred, meas)), strict=True)),
            "rmse": dict(zip(VELOCITY_NAMES, map(float, rmse), strict=True)),
        }
        result["series"][name] = pred
    return result
