"""The NMPC of paper Algorithm 2 / eq. mpc:5: velocity tracking with dynamic compensation and bounds.

Two solvers behind one interface (``NMPC_SOLVERS``):

* ``RtiNmpc`` - SQP in the real-time iteration scheme, as the paper did with acados: one
  condensed QP per call, linearised at the previous solution shifted by one step. The
  iteration is one CasADi Function (``nmpc_rti``) compiled to native code when a C
  compiler is available (``nmpc_native``), else interpreted.
* ``IpoptNmpc`` - the same OCP (``nmpc_ocp``) solved to convergence by IPOPT with multiple
  shooting and a warm start; kept to validate the RTI.

Both solve the OCP with soft state bounds by default (``NmpcParams.soft_state_bounds``,
exact L1 penalty, see ``nmpc_ocp``): a replayed flight that starts outside the bounds
still gets commands that lead back inside, and ``NmpcResult.max_violation`` says by how
much the prediction violates them. With ``soft_state_bounds=False`` such a state is
infeasible and the call is a ``solver_fail``.

Neither raises on a failed solve: the result has status ``"solver_fail"``, ``u0`` comes
from the previous solution shifted by one step (zeros when there is none), and the next
call starts again from that shifted guess (or cold when it is unusable).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, Protocol

import numpy as np

from pvreplay.pipeline.dynamics import NU, NX
from pvreplay.pipeline.nmpc_ocp import (
    PSI,
    NmpcParams,
    constraint_violation,
    control_violation,
    ocp_cost,
    state_violation,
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
_CERT_TOL = 1e-8
"""Feasibility the hard QP must show to stand for the slacked one (DAQP's tolerance is 1e-9)."""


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
        max_violation: largest violation of the state bounds by ``x_1..x_N`` of the
            prediction (m, m/s or rad/s; 0.0 when every predicted state meets them to 1e-6,
            ``nan`` on failure). Positive only with soft bounds, where a solved call is
            still ``"ok"``.
    """

    u0: np.ndarray
    status: Status
    iterations: int
    x_pred: np.ndarray
    u_pred: np.ndarray
    cost: float
    solve_ms: float
    max_violation: float = 0.0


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
    return NmpcResult(u0, "solver_fail", 0, X, U, math.nan, (time.perf_counter_ns() - t0) / 1e6, math.nan)


def _reported(viol: float) -> float:
    """Violations within the solvers' feasibility tolerance count as none."""
    return viol if viol > _FEAS_TOL else 0.0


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


_StepOut = tuple[np.ndarray, np.ndarray, float, float, float, float]
"""``(U (N, 4), X (N+1, 8), cost, viol, xviol, lam_max)`` of one RTI step (see ``build_rti_step``)."""


class _Step:
    """One RTI step function, compiled or interpreted, called on numpy arrays."""

    def __init__(self, p: NmpcParams, *, slacked: bool, compiled: bool | None) -> None:
        self.N = p.N
        self.native = None
        if compiled is not False:
            self.native = _native_step(p, _cached_step(p, error_on_fail=True, slacked=slacked), slacked)
            if self.native is None and compiled:
                raise RuntimeError("RtiNmpc(compiled=True): the RTI step could not be compiled")
        self.f = None if self.native is not None else _cached_step(p, error_on_fail=False, slacked=slacked)

    def __call__(self, x: np.ndarray, nu: np.ndarray, Xp: np.ndarray, Up: np.ndarray) -> _StepOut | None:
        """The step's outputs, or None when the evaluation failed."""
        N = self.N
        if self.native is not None:
            nat = self.native
            nat.inputs[0][:] = x
            nat.inputs[1][:] = nu
            nat.inputs[2][:] = Xp.reshape(-1)
            nat.inputs[3][:] = Up.reshape(-1)
            if nat() != 0:
                return None
            o = nat.outputs
            return (
                o[0].reshape(N, NU).copy(),
                o[1].reshape(N + 1, NX).copy(),
                float(o[2][0]),
                float(o[3][0]),
                float(o[4][0]),
                float(o[5][0]),
            )
        assert self.f is not None
        try:
            out = self.f(x, nu, Xp.T, Up.T)
        except RuntimeError:
            return None
        U = np.array(out[0]).T.copy()
        X = np.array(out[1]).T.copy()
        return U, X, float(out[2]), float(out[3]), float(out[4]), float(out[5])


class RtiNmpc:
    """NMPC by SQP real-time iteration: one condensed QP per call, warm-started by shifting.

    With soft state bounds the hard QP is solved first and kept when it certifies itself
    as the solution of the slacked QP (feasible, multipliers below ``slack_l1``); only
    otherwise, i.e. when the state is outside the bounds, the slacked QP is solved (see
    ``nmpc_rti.build_rti_step``). Either way the result is the slacked QP's solution.

    Args:
        params: the OCP.
        compiled: ``True`` to require native code, ``False`` to interpret, ``None`` (default)
            to compile when a C compiler is available and interpret otherwise.
    """

    def __init__(self, params: NmpcParams | None = None, *, compiled: bool | None = None) -> None:
        self.params = p = params if params is not None else NmpcParams()
        self._hard = _Step(p, slacked=False, compiled=compiled)
        self._slacked = _Step(p, slacked=True, compiled=compiled) if p.soft_state_bounds else None
        self._native = self._hard.native
        self._ws = _WarmStart(p)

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
        prepared = _prepare_inputs(x0, nu_c)
        if prepared is None:
            return _failed(self._ws, t0)
        x, nu = prepared
        ws = self._ws
        Xp, Up = ws.guess(x)
        out = self._hard(x, nu, Xp, Up)
        # viol is NaN when anything is: the comparisons then fail too.
        if self._slacked is not None and not (
            out is not None and out[3] <= _CERT_TOL and out[5] <= self.params.slack_l1
        ):
            out = self._slacked(x, nu, Xp, Up)
        if out is None:
            return _failed(ws, t0)
        U, X, cost, viol, xviol, _ = out
        if not (viol <= _FEAS_TOL and math.isfinite(cost)):
            return _failed(ws, t0)
        Xw = X.copy()
        Xw[:, PSI] = wrap_angle(X[:, PSI])
        ws.store(X, U)
        ms = (time.perf_counter_ns() - t0) / 1e6
        return NmpcResult(U[0].copy(), "ok", 1, Xw, U.copy(), cost, ms, _reported(xviol))


_STEP_CACHE: dict[tuple[NmpcParams, bool, bool], casadi.Function] = {}
_NATIVE_CACHE: dict[tuple[NmpcParams, bool], Path | None] = {}


def _cached_step(p: NmpcParams, *, error_on_fail: bool, slacked: bool) -> casadi.Function:
    """Build (once per parameter set and process) the symbolic RTI step."""
    from pvreplay.pipeline.nmpc_rti import build_rti_step

    key = (p, error_on_fail, slacked)
    f = _STEP_CACHE.get(key)
    if f is None:
        f = _STEP_CACHE[key] = build_rti_step(p, error_on_fail=error_on_fail, slacked=slacked)
    return f


def _native_step(p: NmpcParams, f: casadi.Function, slacked: bool) -> NativeFunction | None:
    """Compiled step with its own buffers; the shared object is found or built once per process."""
    from pvreplay.pipeline.nmpc_native import NativeFunction, compile_function

    key = (p, slacked)
    if key in _NATIVE_CACHE:
        path = _NATIVE_CACHE[key]
        return None if path is None else NativeFunction(path, f)
    native = compile_function(f, libs=("daqp",))
    _NATIVE_CACHE[key] = None if native is None else native.path
    return native


class IpoptNmpc:
    """The same OCP solved to convergence with IPOPT (multiple shooting, warm-started by shifting).

    Soft state bounds as in the RTI: slack variables ``S`` (one per bounded state row of
    ``x_1..x_N``, ``>= 0``), rows ``x + s >= lo`` and ``x - s <= hi``, penalty
    ``slack_l1 sum S + slack_l2 S'S``; with hard bounds the states are bounded directly.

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
        J: ca.SX | int = 0
        for k in range(N + 1):
            e = X[4:8, k] - nu_c
            J += ca.dot(Q * e, e)
        for k in range(N):
            J += ca.dot(R * U[:, k], U[:, k])
        g = [X[:, 0] - x0] + [X[:, k + 1] - F(X[:, k], U[:, k]) for k in range(N)]
        ng = NX * (N + 1)
        lo, hi = p.solver_x_bounds()
        rows = p.soft_rows()
        self._rows = rows
        self._nS = nS = len(rows) * N if p.soft_state_bounds else 0
        lbg = [np.zeros(ng)]
        ubg = [np.zeros(ng)]
        wv = [ca.vec(X), ca.vec(U)]
        if nS:
            S = ca.SX.sym("S", len(rows), N)
            J += p.slack_l1 * ca.sum1(ca.vec(S)) + p.slack_l2 * ca.sumsqr(S)
            Xr = X[[int(i) for i in rows], 1:]
            g += [ca.vec(Xr + S), ca.vec(Xr - S)]
            inf = np.full(nS, np.inf)
            lbg += [np.tile(lo[rows], N), -inf]
            ubg += [inf, np.tile(hi[rows], N)]
            wv.append(ca.vec(S))
        w = ca.vertcat(*wv)
        nlp: dict[str, ca.SX | int] = {"x": w, "p": ca.vertcat(x0, nu_c), "f": J, "g": ca.vertcat(*g)}
        opts: dict[str, Any] = {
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
        lbX = np.tile(lo, (N + 1, 1))
        ubX = np.tile(hi, (N + 1, 1))
        lbX[0], ubX[0] = -np.inf, np.inf  # x_0 is fixed by the equality constraint
        if nS:
            lbX[:], ubX[:] = -np.inf, np.inf  # bounded through the slacked rows instead
        umax = np.array(p.u_max)
        self._lbw = np.concatenate((lbX.reshape(-1), np.tile(-umax, N), np.zeros(nS)))
        self._ubw = np.concatenate((ubX.reshape(-1), np.tile(umax, N), np.full(nS, np.inf)))
        self._lbg = np.concatenate(lbg)
        self._ubg = np.concatenate(ubg)
        self._lo, self._hi = lo, hi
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
        parts = [Xg.reshape(-1), Ug.reshape(-1)]
        if self._nS:
            # Slacks of the guess: its own violations (transposed to S's column-major order).
            Xr = Xg[1:, self._rows]
            parts.append(
                np.maximum(np.maximum(self._lo[self._rows] - Xr, Xr - self._hi[self._rows]), 0.0).reshape(-1)
            )
        w0 = np.concatenate(parts)
        args = {
            "x0": w0,
            "p": np.concatenate((x, nu)),
            "lbx": self._lbw,
            "ubx": self._ubw,
            "lbg": self._lbg,
            "ubg": self._ubg,
        }
        if self._lam_g is not None and self._lam_x is not None:  # set and cleared together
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
        U = w[NX * (N + 1) : NX * (N + 1) + NU * N].reshape(N, NU).copy()
        Xw = X.copy()
        Xw[:, PSI] = wrap_angle(X[:, PSI])
        xviol = state_violation(Xw, p)
        viol = control_violation(U, p) if self._nS else constraint_violation(Xw, U, p)
        if not (stats.get("success", False) and viol <= _FEAS_TOL and math.isfinite(xviol)):
            self._lam_g = self._lam_x = None
            return _failed(ws, t0)
        self._lam_g = np.array(sol["lam_g"]).reshape(-1)
        self._lam_x = np.array(sol["lam_x"]).reshape(-1)
        ws.store(X, U)
        cost = ocp_cost(X, U, nu, p)
        ms = (time.perf_counter_ns() - t0) / 1e6
        return NmpcResult(U[0].copy(), "ok", iters, Xw, U.copy(), cost, ms, _reported(xviol))


NMPC_SOLVERS: dict[str, type[RtiNmpc] | type[IpoptNmpc]] = {"rti": RtiNmpc, "ipopt": IpoptNmpc}
"""Solver backends by the name used in the configuration and on the command line (``--nmpc``)."""
