"""Dynamic mode decomposition with control (Proctor, Brunton & Kutz 2016) for the Kalman model.

The line states follow ``s_k+1 = A s_k + B nu_k``. Stacking snapshots ``X = [s_k]``,
``X' = [s_k+1]`` and inputs ``Upsilon = [nu_k]`` into ``Omega = [X; Upsilon]`` gives the
least-squares operator ``G = [A B] = X' Omega^+``. With many snapshots and few states
(4 states, 6 inputs) the fit is done on the small Gram matrices ``Omega Omega^T`` and
``X' Omega^T``, accumulated over the segments, so memory does not grow with the log and
100k snapshots fit in milliseconds. The Gram route squares the condition number, so it
is only used while ``Omega`` is well conditioned; otherwise, and whenever an SVD
truncation rank is asked for, the SVD of ``Omega`` is taken through a QR of
``[Omega^T | X'^T]`` and the SVD of its small R factor (same result as the textbook
``X' V S^-1 U^T``, without forming the large factors).
Ill-posed data (an input that never changes, too few samples) is refused with a clear
error instead of a silently meaningless model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from pvreplay.errors import InputError

#: Above this condition number of Omega the fit is refused (inputs not excited).
COND_MAX = 1e10
#: Below this condition number of Omega the Gram-matrix route keeps ~1e-8 relative accuracy.
GRAM_COND_MAX = 1e4


class IllPosedError(InputError):
    """The snapshots cannot determine A and B (too few, or inputs not excited)."""


@dataclass(frozen=True, slots=True)
class Segment:
    """A run of consecutive valid frames: states (m, n) and the inputs (m, q) applied at each."""

    states: np.ndarray
    inputs: np.ndarray


def _as_segments(
    states: np.ndarray | Sequence[np.ndarray], inputs: np.ndarray | Sequence[np.ndarray]
) -> list[Segment]:
    if isinstance(states, np.ndarray) and states.ndim == 2:
        states, inputs = [states], [np.asarray(inputs)]
    segs = []
    for s, u in zip(states, inputs, strict=True):
        s = np.asarray(s, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        if s.ndim != 2 or u.ndim != 2 or s.shape[0] != u.shape[0]:
            raise InputError(
                f"a segment has states {s.shape} and inputs {u.shape}; expected (m, n) and (m, q)"
            )
        if s.shape[0] >= 2:
            segs.append(Segment(s, u))
    return segs


class DMDc:
    """DMD with control as an estimator: hyper-parameters here, ``fit(...) -> self``.

    Args:
        rank: SVD truncation rank of ``Omega`` (None: no truncation, the exact least squares).
        ridge: Tikhonov regularisation added to ``Omega Omega^T`` (0: none).
        cond_max: refuse data whose ``Omega`` is worse conditioned than this.
    """

    def __init__(self, rank: int | None = None, ridge: float = 0.0, cond_max: float = COND_MAX) -> None:
        if rank is not None and rank < 1:
            raise InputError(f"rank must be >= 1, got {rank}")
        if ridge < 0:
            raise InputError(f"ridge must be >= 0, got {ridge}")
        self.rank = rank
        self.ridge = ridge
        self.cond_max = cond_max
        self._G: np.ndarray | None = None
        self._n = 0
        self._singular_values: np.ndarray | None = None
        self.n_snapshots_ = 0

    # -- fitting --------------------------------------------------------------------

    def fit(
        self,
        states: np.ndarray | Sequence[np.ndarray],
        inputs: np.ndarray | Sequence[np.ndarray],
        input_names: Sequence[str] | None = None,
    ) -> DMDc:
        """Fit on one (m, n) state array with (m, q) inputs, or on a list of such segments.

        Pairs never cross segment boundaries: gaps in the data split it into segments.
        """
        segs = _as_segments(states, inputs)
        if not segs:
            raise IllPosedError("too few samples: DMDc needs at least two consecutive valid frames")
        n, q = segs[0].states.shape[1], segs[0].inputs.shape[1]
        if any(s.states.shape[1] != n or s.inputs.shape[1] != q for s in segs):
            raise InputError("segments disagree on the number of states or inputs")
        m = sum(s.states.shape[0] - 1 for s in segs)
        if m < n + q:
            raise IllPosedError(
                f"too few samples: {m} snapshot pairs for {n + q} unknowns per row (need >= {n + q})"
            )
        self._check_excitation(segs, input_names)
        self._n, self.n_snapshots_ = n, m
        if self.rank is None:
            gram, cross = self._grams(segs)
            sv2 = np.linalg.eigvalsh(gram)[::-1]
            sv = np.sqrt(np.clip(sv2, 0.0, None))
            cond = sv[0] / sv[-1] if sv[-1] > 0 else np.inf
            self._guard(cond)
            if cond < GRAM_COND_MAX or self.ridge > 0:
                g = gram + self.ridge * np.eye(n + q)
                self._G = np.linalg.solve(g, cross.T).T
                self._singular_values = sv
                return self
        self._G, self._singular_values = self._fit_qr(segs)
        return self

    @staticmethod
    def _grams(segs: list[Segment]) -> tuple[np.ndarray, np.ndarray]:
        """``Omega Omega^T`` and ``X' Omega^T`` from block products: no stacked copy of the data."""
        n, q = segs[0].states.shape[1], segs[0].inputs.shape[1]
        gram = np.zeros((n + q, n + q))
        cross = np.zeros((n, n + q))
        for seg in segs:
            x, u, x_next = seg.states[:-1], seg.inputs[:-1], seg.states[1:]
            xu = x.T @ u
            gram[:n, :n] += x.T @ x
            gram[:n, n:] += xu
            gram[n:, :n] += xu.T
            gram[n:, n:] += u.T @ u
            cross[:, :n] += x_next.T @ x
            cross[:, n:] += x_next.T @ u
        return gram, cross

    def _fit_qr(self, segs: list[Segment]) -> tuple[np.ndarray, np.ndarray]:
        """Accurate route: R of the QR of ``[Omega^T | X'^T]``, then the SVD of the small R.

        ``Omega^T = Q R`` makes ``Omega^+ = Q R^+`` and ``Q^T X'^T`` falls out of the same
        triangularisation, so the large orthogonal factor is never formed.
        """
        n, q = segs[0].states.shape[1], segs[0].inputs.shape[1]
        blocks = [np.hstack([s.states[:-1], s.inputs[:-1], s.states[1:]]) for s in segs]
        # numpy's stubs type every mode as QRResult; mode="r" returns R alone.
        r_aug = cast(np.ndarray, np.linalg.qr(np.vstack(blocks), mode="r"))
        r, c = r_aug[: n + q, : n + q], r_aug[: n + q, n + q :]  # c = Q^T X'^T
        u_r, sv, vt_r = np.linalg.svd(r)
        keep = len(sv) if self.rank is None else min(self.rank, len(sv))
        cond = sv[0] / sv[keep - 1] if sv[keep - 1] > 0 else np.inf
        self._guard(cond)
        s_k = sv[:keep]
        inv = s_k / (s_k**2 + self.ridge)
        # Omega = V_r S (Q U_r)^T  =>  G = X' Q U_r S^-1 V_r^T = c^T U_r S^-1 V_r^T
        g = (c.T @ u_r[:, :keep]) * inv @ vt_r[:keep]
        return g, sv

    def _guard(self, cond: float) -> None:
        if not np.isfinite(cond) or cond > self.cond_max:
            raise IllPosedError(
                f"snapshot matrix is ill-conditioned (condition number {cond:.3g} > {self.cond_max:.0e}): "
                "the states and inputs are linearly dependent; fly with more varied velocities, "
                "or set a truncation rank / ridge"
            )

    @staticmethod
    def _check_excitation(segs: list[Segment], input_names: Sequence[str] | None) -> None:
        lo = np.min([s.inputs[:-1].min(axis=0) for s in segs], axis=0)
        hi = np.max([s.inputs[:-1].max(axis=0) for s in segs], axis=0)
        scale = np.maximum(np.maximum(np.abs(lo), np.abs(hi)), 1.0)
        flat = np.flatnonzero(hi - lo <= 1e-12 * scale)
        if flat.size:
            names = list(input_names) if input_names is not None else [f"input {i}" for i in range(lo.size)]
            which = ", ".join(names[i] for i in flat)
            raise IllPosedError(
                f"inputs are not excited: {which} never change(s) in the data, so B cannot be identified; "
                "use a flight that varies them, or identify in a frame where they vary"
            )

    # -- results --------------------------------------------------------------------

    def _require(self) -> np.ndarray:
        if self._G is None:
            raise RuntimeError("DMDc is not fitted; call fit() first")
        return self._G

    @property
    def A(self) -> np.ndarray:
        g = self._require()
        return g[:, : self._n].copy()

    @property
    def B(self) -> np.ndarray:
        g = self._require()
        return g[:, self._n :].copy()

    @property
    def singular_values(self) -> np.ndarray:
        self._require()
        assert self._singular_values is not None
        return self._singular_values.copy()

    @property
    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of A: inside the unit circle means the free line dynamics are stable."""
        return np.linalg.eigvals(self.A)

    def predict(self, states: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """One-step predictions ``A s_k + B nu_k`` for rows of (m, n) states and (m, q) inputs."""
        g = self._require()
        return np.hstack([np.atleast_2d(states), np.atleast_2d(inputs)]) @ g.T

    def simulate(self, s0: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Free simulation from ``s0`` under ``inputs`` (k, q) for any horizon: returns (k+1, n)."""
        a, b = self.A, self.B
        inputs = np.atleast_2d(np.asarray(inputs, dtype=np.float64))
        out = np.empty((inputs.shape[0] + 1, self._n))
        out[0] = s0
        for k, u in enumerate(inputs):
            out[k + 1] = a @ out[k] + b @ u
        return out


# -- validation of a fitted model ---------------------------------------------------------


def nrmse(pred: np.ndarray, meas: np.ndarray, scale: np.ndarray | None = None) -> np.ndarray:
    """Per-column RMSE of ``pred - meas`` over ``scale`` (default: the standard deviation of ``meas``).

    Normalising by the spread of the measurement makes states of different units (unit
    direction, pixels) comparable; a predictor that always outputs the mean scores 1.
    Pass one ``scale`` to compare scores computed on different subsets of the same data.
    NaN where the scale is 0.
    """
    pred = np.atleast_2d(np.asarray(pred, dtype=np.float64))
    meas = np.atleast_2d(np.asarray(meas, dtype=np.float64))
    rmse = np.sqrt(np.mean((pred - meas) ** 2, axis=0))
    std = np.std(meas, axis=0) if scale is None else np.asarray(scale, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(std > 0, rmse / std, np.nan)


def horizon_pairs(
    A: np.ndarray,
    B: np.ndarray,
    states: np.ndarray | Sequence[np.ndarray],
    inputs: np.ndarray | Sequence[np.ndarray],
    horizon: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``horizon``-step-ahead predictions from every start that stays inside its segment.

    The model runs free from the measured ``s_k`` under the logged ``nu_k .. nu_k+h-1``
    (all starts at once, one matrix product per step), so long logs stay cheap.

    Returns:
        ``(predicted, measured, start)`` arrays of shape (p, n): the model's ``s_k+h``, the
        measured ``s_k+h`` and the measured ``s_k`` (the persistence prediction).
    """
    if horizon < 1:
        raise InputError(f"horizon must be >= 1, got {horizon}")
    segs = _as_segments(states, inputs)
    n = np.asarray(A).shape[0]
    preds, meas, starts = [np.zeros((0, n))], [np.zeros((0, n))], [np.zeros((0, n))]
    for seg in segs:
        m = seg.states.shape[0]
        if m <= horizon:
            continue
        s = seg.states[: m - horizon].copy()
        for j in range(horizon):
            s = s @ A.T + seg.inputs[j : m - horizon + j] @ B.T
        preds.append(s)
        meas.append(seg.states[horizon:])
        starts.append(seg.states[: m - horizon])
    return np.vstack(preds), np.vstack(meas), np.vstack(starts)


def residual_covariance(
    A: np.ndarray,
    B: np.ndarray,
    states: np.ndarray | Sequence[np.ndarray],
    inputs: np.ndarray | Sequence[np.ndarray],
) -> np.ndarray:
    """Covariance of the one-step residuals ``s_k+1 - A s_k - B nu_k``: an estimate of the Kalman Q.

    It lumps process and measurement noise (what a filter using ``H = I`` sees between
    two frames), so it is an upper bound for Q rather than Q itself.
    """
    pred, meas, _ = horizon_pairs(A, B, states, inputs, 1)
    if pred.shape[0] < 2:
        raise IllPosedError("too few samples to estimate the residual covariance")
    resid = meas - pred
    return np.cov(resid, rowvar=False)
