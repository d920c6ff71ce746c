"""The NMPC of paper Algorithm 2 / eq. mpc:5: velocity tracking with dynamic compensation and bounds.

Two solvers behind one interface (``NMPC_SOLVERS``):

* ``RtiNmpc`` - SQP in the real-time iteration scheme, as the paper did with acados: one
  condensed QP per call, linearised at the previous solution shifted by one step. The
  iteration is one CasADi Function (``nmpc_rti``) compiled to native code when a C
  compiler is available (``nmpc_native``), else interpreted.
* ``IpoptNmpc`` - the same OCP (``nmpc_ocp``) solved to convergence by IPOPT with multiple
  shooting and a warm start; kept to validate the RTI.

Neither raises on a failed solve: the result has status ``"solver_fail"``, ``u0`` comes
from the previous solution shifted by one step (zeros when there is none), and the next
call starts again from that shifted guess (or cold when it is unusable).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, Protocol

import numpy as np

from pvreplay.pipeline.dynamics import NU, NX
from pvreplay.pipeline.nmpc_ocp import (
    PSI,
    NmpcParams,
    constraint_violation,
    ocp_cost,
    wrap_angle,
)

__all__ = ["NMPC_SOLVERS", "IpoptNmpc", "NmpcParams", "NmpcResult", "NmpcSolver", "RtiNmpc"]

if TYPE_CHECKING:
    from pathlib import Path

    import casadi

    from pvreplay.pipeline.nmpc_native import NativeFunction

log = logging.getLogger(__name__)

Status = Literal["ok", "solver_fail"]

_FEAS_TOL = 1e-6


@dataclass(frozen=True, slots=True)
class NmpcResult:
    """Outcome of one NMPC call.

    Attributes:
        u0: the control to apply now, ``nu_ref = (u, v, w, r)`` (4,).
        status: ``"ok"`` or ``"solver_fail"``.
        iterations: SQP iterations (always 1 for RTI), IPOPT iterations, 0 when not solved.
        x_pred: predicted states (N+1, 8), yaw wrapped to ``[-pi, pi)``.
        u_pred: predicted controls (N, 4).
        cost: objective of eq. mpc:5 at the prediction (``nan`` on failure).
        solve_ms: wall time of the call in milliseconds.
    """

    u0: np.ndarray
    status: Status
    iterations: int
    x_pred: np.ndarray
    u_pred: np.ndarray
    cost: float
    solve_ms: float


class NmpcSolver(Protocol):
    """What the replay needs from an NMPC solver."""

    params: NmpcParams

    def solve(self, x0: np.ndarray, nu_c: np.ndarray) -> NmpcResult: ...

    def reset(self) -> None: ...


class _WarmStart:
    """The previous solution, shifted for reuse after a failure (shared by both solvers)."""

    def __init__(self, p: NmpcParams) -> None:
        self.p = p
        self.X: np.ndarray | None = None  # (N+1, 8)
        self.U: np.ndarray | None = None  # (N, 4)

    def store(self, X: np.ndarray, U: np.ndarray) -> None:
        """Keep a solution with its yaw unwrapped (continuous along the horizon)."""
        self.X, self.U = X, U

    def guess(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The previous solution ``(X, U)`` (unshifted), cold when none, yaw aligned with ``x``.

        The measured yaw is wrapped; the stored one is continuous. Shifting the stored
        yaw by a whole number of turns keeps the guess next to the measurement, so the
        linearisation sees no 2 pi gap.
        """
        N = self.p.N
        if self.X is None or self.U is None:
            return np.tile(x, (N + 1, 1)), np.zeros((N, NU))
        turns = np.round((x[PSI] - self.X[min(1, N), PSI]) / (2.0 * math.pi))
        if turns != 0.0:
            self.X = self.X.copy()
            self.X[:, PSI] += 2.0 * math.pi * turns
        return self.X, self.U

    def fallback(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(u0, X, U)`` for a failed call, and keep the shifted guess for the next call."""
        N = self.p.N
        if (
            self.U is None
            or self.X is None
            or not (np.all(np.isfinite(self.U)) and np.all(np.isfinite(self.X)))
        ):
            self.X = self.U = None
            return np.zeros(NU), np.full((N + 1, NX), np.nan), np.zeros((N, NU))
        U = np.vstack((self.U[1:], self.U[-1:]))
        X = np.vstack((self.X[1:], self.X[-1:]))
        self.X, self.U = X, U
        Xw = X.copy()
        Xw[:, PSI] = wrap_angle(X[:, PSI])
        return U[0].copy(), Xw, U.copy()


def _failed(ws: _WarmStart, t0: int) -> NmpcResult:
    u0, X, U = ws.fallback()
    return NmpcResult(u0, "solver_fail", 0, X, U, math.nan, (time.perf_counter_ns() - t0) / 1e6)


def _prepare_inputs(x0: np.ndarray, nu_c: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Validated float copies with the yaw wrapped, or None when unusable (NaN, wrong shape)."""
    x = np.array(x0, dtype=np.float64).reshape(-1)
    nu = np.asarray(nu_c, dtype=np.float64).reshape(-1)
    if x.shape != (NX,) or nu.shape != (NU,):
        raise ValueError(f"NMPC needs x0 of 8 and nu_c of 4 values, got {x.shape} and {nu.shape}")
    # One scalar test instead of two array passes: any NaN or inf makes the sum non-finite
    # (and so does an overflow, which is no usable state either).
    with np.errstate(over="ignore", invalid="ignore"):
        if not math.isfinite(float(x.sum()) + float(nu.sum())):
            return None
    x[PSI] = (x[PSI] + math.pi) % (2.0 * math.pi) - math.pi
    return x, nu


class RtiNmpc:
    """NMPC by SQP real-time iteration: one condensed QP per call, warm-started by shifting.

    Args:
        params: the OCP.
        compiled: ``True`` to require native code, ``False`` to interpret, ``None`` (default)
            to compile when a C compiler is available and interpret otherwise.
    """

    def __init__(self, params: NmpcParams | None = None, *, compiled: bool | None = None) -> None:
        self.params = params if params is not None else NmpcParams()
        self._native = None
        if compiled is not False:
            self._native = _native_step(self.params, _cached_step(self.params, error_on_fail=True))
            if self._native is None and compiled:
                raise RuntimeError("RtiNmpc(compiled=True): the RTI step could not be compiled")
        self._f = None if self._native is not None else _cached_step(self.params, error_on_fail=False)
        self._ws = _WarmStart(self.params)

    @property
    def is_compiled(self) -> bool:
        """Whether the iteration runs as native code (else interpreted by CasADi)."""
        return self._native is not None

    def reset(self) -> None:
        """Forget the previous solution (e.g. after a gap in the log); the next call starts cold."""
        self._ws = _WarmStart(self.params)

    def solve(self, x0: np.ndarray, nu_c: np.ndarray) -> NmpcResult:
        """One real-time iteration from the measured state ``x0`` towards the velocity ``nu_c``."""
        t0 = time.perf_counter_ns()
        p = self.params
        N = p.N
        prepared = _prepare_inputs(x0, nu_c)
        if prepared is None:
            return _failed(self._ws, t0)
        x, nu = prepared
        ws = self._ws
        Xp, Up = ws.guess(x)
        if self._native is not None:
            nat = self._native
            nat.inputs[0][:] = x
            nat.inputs[1][:] = nu
            nat.inputs[2][:] = Xp.reshape(-1)
            nat.inputs[3][:] = Up.reshape(-1)
            if nat() != 0:
                return _failed(ws, t0)
            U = nat.outputs[0].reshape(N, NU).copy()
            X = nat.outputs[1].reshape(N + 1, NX).copy()
            cost = float(nat.outputs[2][0])
            viol = float(nat.outputs[3][0])
        else:
            assert self._f is not None
            try:
                out = self._f(x, nu, Xp.T, Up.T)
            except RuntimeError:
                return _failed(ws, t0)
            U = np.array(out[0]).T.copy()
            X = np.array(out[1]).T.copy()
            cost = float(out[2])
            viol = float(out[3])
        # viol is NaN when anything is: the comparison then fails too.
        if not (viol <= _FEAS_TOL and math.isfinite(cost)):
            return _failed(ws, t0)
        Xw = X.copy()
        Xw[:, PSI] = wrap_angle(X[:, PSI])
        ws.store(X, U)
        return NmpcResult(U[0].copy(), "ok", 1, Xw, U.copy(), cost, (time.perf_counter_ns() - t0) / 1e6)


_STEP_CACHE: dict[tuple[NmpcParams, bool], casadi.Function] = {}
_NATIVE_CACHE: dict[NmpcParams, Path | None] = {}


def _cached_step(p: NmpcParams, *, error_on_fail: bool) -> casadi.Function:
    """Build (once per parameter set and process) the symbolic RTI step."""
    from pvreplay.pipeline.nmpc_rti import build_rti_step

    key = (p, error_on_fail)
    f = _STEP_CACHE.get(key)
    if f is None:
        f = _STEP_CACHE[key] = build_rti_step(p, error_on_fail=error_on_fail)
    return f


def _native_step(p: NmpcParams, f: casadi.Function) -> NativeFunction | None:
    """Compiled step with its own buffers; the shared object is found or built once per process."""
    from pvreplay.pipeline.nmpc_native import NativeFunction, compile_function

    if p in _NATIVE_CACHE:
        path = _NATIVE_CACHE[p]
        return None if path is None else NativeFunction(path, f)
    native = compile_function(f, libs=("daqp",))
    _NATIVE_CACHE[p] = None if native is None else native.path
    return native


class IpoptNmpc:
    """The same OCP solved to convergence with IPOPT (multiple shooting, warm-started by shifting).

    Args:
        params: the OCP.
        tol: IPOPT's convergence tolerance.
    """

    def __init__(self, params: NmpcParams | None = None, *, tol: float = 1e-8) -> None:
        import casadi as ca

        from pvreplay.pipeline.dynamics import casadi_rk4

        self.params = p = params if params is not None else NmpcParams()
        N = p.N
        F = casadi_rk4(p.dynamics, p.dt)
        X = ca.SX.sym("X", NX, N + 1)
        U = ca.SX.sym("U", NU, N)
        x0 = ca.SX.sym("x0", NX)
        nu_c = ca.SX.sym("nu_c", NU)
        Q = ca.DM(p.Q)
        R = ca.DM(p.R)
        J = 0
        for k in range(N + 1):
            e = X[4:8, k] - nu_c
            J += ca.dot(Q * e, e)
        for k in range(N):
            J += ca.dot(R * U[:, k], U[:, k])
        g = [X[:, 0] - x0] + [X[:, k + 1] - F(X[:, k], U[:, k]) for k in range(N)]
        w = ca.vertcat(ca.vec(X), ca.vec(U))
        nlp = {"x": w, "p": ca.vertcat(x0, nu_c), "f": J, "g": ca.vertcat(*g)}
        opts = {
            "print_time": False,
            "error_on_fail": False,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                "tol": tol,
                "max_iter": 200,
                "warm_start_init_point": "yes",
                "mu_strategy": "adaptive",
            },
        }
        self._solver = ca.nlpsol("pvreplay_ipopt", "ipopt", nlp, opts)
        lo, hi = p.solver_x_bounds()
        lbX = np.tile(lo, (N + 1, 1))
        ubX = np.tile(hi, (N + 1, 1))
        lbX[0], ubX[0] = -np.inf, np.inf  # x_0 is fixed by the equality constraint
        umax = np.array(p.u_max)
        self._lbw = np.concatenate((lbX.reshape(-1), np.tile(-umax, N)))
        self._ubw = np.concatenate((ubX.reshape(-1), np.tile(umax, N)))
        self._ng = NX * (N + 1)
        self.reset()

    def reset(self) -> None:
        """Forget the previous solution and multipliers."""
        self._ws = _WarmStart(self.params)
        self._lam_g: np.ndarray | None = None
        self._lam_x: np.ndarray | None = None

    def solve(self, x0: np.ndarray, nu_c: np.ndarray) -> NmpcResult:
        """Solve the OCP from ``x0`` to convergence."""
        t0 = time.perf_counter_ns()
        p = self.params
        N = p.N
        prepared = _prepare_inputs(x0, nu_c)
        if prepared is None:
            return _failed(self._ws, t0)
        x, nu = prepared
        ws = self._ws
        Xp, Up = ws.guess(x)
        Xg = np.vstack((Xp[1:], Xp[-1:]))
        Ug = np.vstack((Up[1:], Up[-1:]))
        Xg[0] = x
        w0 = np.concatenate((Xg.reshape(-1), Ug.reshape(-1)))
        args = {
            "x0": w0,
            "p": np.concatenate((x, nu)),
            "lbx": self._lbw,
            "ubx": self._ubw,
            "lbg": np.zeros(self._ng),
            "ubg": np.zeros(self._ng),
        }
        if self._lam_g is not None:
            args["lam_g0"] = self._lam_g
            args["lam_x0"] = self._lam_x
        try:
            sol = self._solver(**args)
        except RuntimeError:
            return _failed(ws, t0)
        stats = self._solver.stats()
        iters = int(stats.get("iter_count", 0))
        w = np.array(sol["x"]).reshape(-1)
        X = w[: NX * (N + 1)].reshape(N + 1, NX).copy()
        U = w[NX * (N + 1) :].reshape(N, NU).copy()
        Xw = X.copy()
        Xw[:, PSI] = wrap_angle(X[:, PSI])
        if not stats.get("success", False) or constraint_violation(Xw, U, p) > _FEAS_TOL:
            self._lam_g = self._lam_x = None
            return _failed(ws, t0)
        self._lam_g = np.array(sol["lam_g"]).reshape(-1)
        self._lam_x = np.array(sol["lam_x"]).reshape(-1)
        ws.store(X, U)
        cost = ocp_cost(X, U, nu, p)
        return NmpcResult(U[0].copy(), "ok", iters, Xw, U.copy(), cost, (time.perf_counter_ns() - t0) / 1e6)


NMPC_SOLVERS: dict[str, type[RtiNmpc] | type[IpoptNmpc]] = {"rti": RtiNmpc, "ipopt": IpoptNmpc}
"""Solver backends by the name used in the configuration and on the command line (``--nmpc``)."""
