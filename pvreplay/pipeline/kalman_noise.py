"""The Kalman noise ``Q`` and ``R`` of an identified line model, from the measured states alone.

Method (DESIGN step 2, "Kalman noise"), chosen because it needs nothing but the snapshots
DMDc already has, and each step is a closed form whose assumptions can be checked:

- **R from a local polynomial smoother.** The measurement noise of the extractor is taken as
  white from frame to frame, while the true line moves smoothly (the UAV has inertia). A
  Savitzky-Golay fit of order ``order`` over ``window`` frames follows the motion and not the
  noise; its residual at the centre of the window is ``(I - H) v`` with ``H`` the smoother's
  hat matrix. ``H`` is a symmetric projection, so ``Cov(e) = (1 - h_0) R`` with ``h_0`` its
  central weight, and ``R = Cov(e) / (1 - h_0)`` over every full window inside a segment.
- **Q from the one-step prediction residual.** ``r_k = s_k+1 - A s_k - B nu_k`` is
  ``w_k + v_k+1 - A v_k`` for process noise ``w`` and measurement noise ``v``, so
  ``Cov(r) = Q + R + A R A^T`` and ``Q = Cov(r) - R - A R A^T``.

Both are projected onto the symmetric positive-definite matrices with an eigenvalue floor
(``FLOOR_REL`` of the largest, at least ``FLOOR_ABS``): a state the data never move (``y0``,
the anchor row) gets a tiny variance instead of a singular filter. Autocovariance least
squares would also estimate both from the innovations; it is not used because it needs a
whiteness that the model residuals of real flights do not have (the model errors are
correlated from frame to frame), and then it fails silently with indefinite estimates.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pvreplay.errors import InputError

#: Smoother window (frames, odd) and polynomial order for R.
WINDOW = 7
ORDER = 2
#: Eigenvalue floor of the estimates, relative to the largest eigenvalue and absolute.
FLOOR_REL = 1e-12
FLOOR_ABS = 1e-14


def _smoother_weights(window: int, order: int) -> np.ndarray:
    """Savitzky-Golay weights of the centre point: the centre row of the local fit's hat matrix."""
    half = window // 2
    t = np.arange(-half, half + 1, dtype=np.float64)
    V = np.vander(t, order + 1, increasing=True)
    H = V @ np.linalg.pinv(V)
    return H[half]


def project_spd(m: np.ndarray) -> np.ndarray:
    """The nearest symmetric matrix with eigenvalues at or above the floor (module docstring)."""
    sym = (np.asarray(m, dtype=np.float64) + np.asarray(m, dtype=np.float64).T) / 2.0
    w, V = np.linalg.eigh(sym)
    floor = max(FLOOR_ABS, FLOOR_REL * float(max(w.max(), 0.0)))
    out = (V * np.maximum(w, floor)) @ V.T
    return (out + out.T) / 2.0


def measurement_noise(
    segments: Sequence[np.ndarray], window: int = WINDOW, order: int = ORDER
) -> tuple[np.ndarray, int]:
    """``R`` from the smoother residuals of each ``(m, n)`` state segment, and the residuals used.

    Raises:
        InputError: a bad window, or fewer than ``n + 1`` full windows in the data.
    """
    if window % 2 != 1 or window <= order + 1:
        raise InputError(f"smoother window must be odd and > order + 1, got {window} (order {order})")
    c = _smoother_weights(window, order)
    half = window // 2
    res = []
    for seg in segments:
        s = np.asarray(seg, dtype=np.float64)
        if s.shape[0] < window:
            continue
        smooth = np.stack([np.convolve(s[:, i], c[::-1], mode="valid") for i in range(s.shape[1])], axis=1)
        res.append(s[half:-half] - smooth)
    if not res:
        raise InputError(f"too few samples for the measurement noise: no run of {window} valid frames")
    e = np.vstack(res)
    if e.shape[0] <= e.shape[1]:
        raise InputError(f"too few samples for the measurement noise: {e.shape[0]} smoother residuals")
    cov = e.T @ e / (e.shape[0] - 1)  # the residuals have zero mean by construction (up to drift)
    return project_spd(cov / (1.0 - c[half])), int(e.shape[0])


def process_noise(
    A: np.ndarray,
    B: np.ndarray,
    states: Sequence[np.ndarray],
    inputs: Sequence[np.ndarray],
    R: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """``Q = Cov(r) - R - A R A^T`` from the one-step residuals; also returns ``Cov(r)``.

    ``states[i]`` is ``(m, n)`` and ``inputs[i]`` the ``(m, q)`` twists paired with each
    state (``nu_k`` drives ``s_k -> s_k+1``), as DMDc fitted them.
    """
    res = [s[1:] - s[:-1] @ A.T - u[:-1] @ B.T for s, u in zip(states, inputs, strict=True) if len(s) >= 2]
    if not res or sum(r.shape[0] for r in res) < 2:
        raise InputError("too few samples for the process noise")
    r = np.vstack(res)
    cov = np.cov(r, rowvar=False)
    return project_spd(cov - R - A @ R @ A.T), cov


def steady_gain(A: np.ndarray, Q: np.ndarray, R: np.ndarray, iterations: int = 2000) -> np.ndarray:
    """The steady-state Kalman gain for ``H = I`` (Riccati iteration from ``P = Q``)."""
    P = np.array(Q, dtype=np.float64)
    K = np.eye(A.shape[0])
    for _ in range(iterations):
        Pp = A @ P @ A.T + Q
        K = Pp @ np.linalg.inv(Pp + R)
        P_new = (np.eye(A.shape[0]) - K) @ Pp
        if np.allclose(P_new, P, rtol=1e-12, atol=0.0):
            break
        P = P_new
    return K


def filter_segment(
    A: np.ndarray,
    B: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    states: np.ndarray,
    inputs: np.ndarray,
    P0: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Filter one gap-free run of measurements as ``LineKalmanFilter`` does; ``(filtered, innovations)``.

    The same equations (initialise on the first measurement with ``P0``, predict frame k with
    ``nu_k-1``, update with ``H = I`` in Joseph form) in plain numpy, so that validating a
    model needs no filterpy. ``innovations[0]`` is NaN (the first frame initialises).
    """
    z = np.asarray(states, dtype=np.float64)
    u = np.asarray(inputs, dtype=np.float64)
    n = z.shape[1]
    eye = np.eye(n)
    x = z[0].copy()
    P = eye.copy() if P0 is None else np.array(P0, dtype=np.float64)
    out = np.empty_like(z)
    innov = np.full_like(z, np.nan)
    out[0] = x
    for k in range(1, z.shape[0]):
        x = A @ x + B @ u[k - 1]
        P = A @ P @ A.T + Q
        K = P @ np.linalg.inv(P + R)
        innov[k] = z[k] - x
        x = x + K @ innov[k]
        I_K = eye - K
        P = I_K @ P @ I_K.T + K @ R @ K.T
        out[k] = x
    return out, innov


def lag1_autocorrelation(segments: Sequence[np.ndarray]) -> np.ndarray:
    """Per-column lag-1 autocorrelation of innovation runs (0 for an optimal filter's white innovations)."""
    pairs_a, pairs_b, allv = [], [], []
    for seg in segments:
        v = np.asarray(seg, dtype=np.float64)
        v = v[np.isfinite(v).all(axis=1)]
        if v.shape[0] >= 2:
            pairs_a.append(v[:-1])
            pairs_b.append(v[1:])
            allv.append(v)
    if not allv:
        return np.full(0, np.nan)
    a, b, full = np.vstack(pairs_a), np.vstack(pairs_b), np.vstack(allv)
    mean, var = full.mean(axis=0), full.var(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(var > 0, ((a - mean) * (b - mean)).mean(axis=0) / var, np.nan)
