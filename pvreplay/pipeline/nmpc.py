"""The NMPC of paper Algorithm 2 / eq. mpc:5: velocity tracking with dynamic compensation and bounds.

Two solvers behind one interface (``NMPC_SOLVERS``):

* ``RtiNmpc`` - SQP in the real-time iteration scheme, as the paper did with acados: one
  condensed QP per call, linearised at the previous solution shifted by the real interval
  since it was computed (``dt_since_last``; one step ``dt`` when not given). The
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
from the previous solution shifted by the interval (zeros when there is none), and the next
call starts again from that shifted guess (or cold when it is unusable).

The ``rate`` input cost (``NmpcParams.input_cost``) needs ``u_{-1}``, the control applied
before this call. Each solver keeps its last output ``u0`` for that (what an open-loop
replay applies); a caller that applied something else passes ``u_prev``, and after a frame
without control (``forget_input``, or ``reset``) the solver uses the steady-state input
``C(nu) nu`` of the measured velocity in ``x0``, the input that would hold it.
"""

from __future__ import annotations

import functools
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
    steady_state_input,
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
        iterations: QPs solved for RTI (1, or 2 when the slacked QP was solved after the
            hard one), IPOPT iterations; 0 when not solved.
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

    def solve(
        self,
        x0: np.ndarray,
        nu_c: np.ndarray,
        *,
        dt_since_last: float | None = None,
        u_prev: np.ndarray | None = None,
    ) -> NmpcResult: ...

    def forget_input(self) -> None: ...

    def reset(self) -> None: ...


_Weights = tuple[np.ndarray, np.ndarray]
"""``(Wx, Wu)`` of ``_WarmStart._interp``."""


def _interp_matrix(n: int, s: float) -> np.ndarray:
    """``W`` (n x n): row ``k`` samples ``n`` nodes at ``k + s`` (linear, the last node held beyond)."""
    t = np.minimum(np.arange(n) + s, n - 1)
    i = np.minimum(np.floor(t).astype(np.intp), max(n - 2, 0))
    f = t - i
    w = np.zeros((n, n))
    rows = np.arange(n)
    w[rows, i] = 1.0 - f
    np.add.at(w, (rows, np.minimum(i + 1, n - 1)), f)  # n == 1: both weights on the one node
    w.setflags(write=False)
    return w


class _WarmStart:
    """The previous solution, shifted by the real interval for reuse (shared by both solvers).

    Also keeps the last output ``u0`` (the ``u_{-1}`` of the ``rate`` cost).
    """

    def __init__(self, p: NmpcParams) -> None:
        self.p = p
        self.X: np.ndarray | None = None  # (N+1, 8)
        self.U: np.ndarray | None = None  # (N, 4)
        self.u_last: np.ndarray | None = None
        self._weights: dict[float, _Weights] = {}

    def store(self, X: np.ndarray, U: np.ndarray) -> None:
        """Keep a solution with its yaw unwrapped (continuous along the horizon)."""
        self.X, self.U = X, U

    def steps(self, dt_since_last: float | None) -> float:
        """The shift in steps of ``dt``: one when not given, none for a time going backwards."""
        if self.p.formulation == "authors":  # acados' RTI reuses its last iterate as is (nmpc_authors)
            return 0.0
        if dt_since_last is None or not math.isfinite(dt_since_last):
            return 1.0
        return max(float(dt_since_last), 0.0) / self.p.dt

    def _interp(self, s: float) -> _Weights:
        """Matrices ``(Wx, Wu)`` with ``Wx @ X``, ``Wu @ U`` the previous solution at ``t = (k + s) dt``.

        States are interpolated linearly between nodes; controls between the stage starts
        (the same nodes). Beyond the horizon the last state and control are held. Row ``k``
        holds the two weights of its neighbouring nodes, so the shift is two small products
        (one numpy call each instead of four gathers and three sums), built once per frame
        interval: a log's intervals take few values.
        """
        key = round(s, 9)
        w = self._weights.get(key)
        if w is None:
            w = (_interp_matrix(self.p.N + 1, s), _interp_matrix(self.p.N, s))
            if len(self._weights) < 64:
                self._weights[key] = w
        return w

    def shifted(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """The stored solution sampled ``s`` steps later (see ``_interp``)."""
        assert self.X is not None and self.U is not None
        wx, wu = self._interp(s)
        return wx @ self.X, wu @ self.U

    def guess(self, x: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
        """The previous solution ``(X, U)`` shifted by ``s`` steps, cold when none, yaw aligned with ``x``.

        The measured yaw is wrapped; the stored one is continuous. Shifting the stored
        yaw by a whole number of turns keeps the guess next to the measurement, so the
        linearisation sees no 2 pi gap.
        """
        N = self.p.N
        if self.X is None or self.U is None:
            return np.tile(x, (N + 1, 1)), np.zeros((N, NU))
        X, U = self.shifted(s)
        gap = float(x[PSI] - X[0, PSI]) / (2.0 * math.pi)
        turns = round(gap) if math.isfinite(gap) else gap  # half to even, as np.round
        if turns != 0.0:
            X = X.copy()
            X[:, PSI] += 2.0 * math.pi * turns
        return X, U

    def u_prev(self, x: np.ndarray, given: np.ndarray | None) -> np.ndarray:
        """``u_{-1}``: the caller's, else the last output, else the input holding the measured velocity."""
        if given is not None:
            u = np.asarray(given, dtype=np.float64).reshape(-1)
            if u.shape != (NU,):
                raise ValueError(f"NMPC needs u_prev of 4 values, got {u.shape}")
            if np.all(np.isfinite(u)):
                return u
        if self.u_last is not None:
            return self.u_last
        return steady_state_input(x[4:8], self.p.dynamics)

    def fallback(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(u0, X, U)`` for a failed call, and keep the shifted guess for the next call."""
        N = self.p.N
        if (
            self.U is None
            or self.X is None
            or not (np.all(np.isfinite(self.U)) and np.all(np.isfinite(self.X)))
        ):
            self.X = self.U = None
            self.u_last = np.zeros(NU)
            return np.zeros(NU), np.full((N + 1, NX), np.nan), np.zeros((N, NU))
        X, U = self.shifted(s)
        self.X, self.U = X, U
        self.u_last = U[0].copy()
        Xw = X.copy()
        Xw[:, PSI] = wrap_angle(X[:, PSI])
        return U[0].copy(), Xw, U.copy()


def _failed(ws: _WarmStart, t0: int, s: float) -> NmpcResult:
    u0, X, U = ws.fallback(s)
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
    # (and so does an overflow, which is no usable state either). Summed as Python floats,
    # which overflow without a warning, so no np.errstate (a few microseconds) is needed.
    if not math.isfinite(sum(x.tolist()) + sum(nu.tolist())):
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
            self.native = _native_step(p, slacked)
            if self.native is None and compiled:
                raise RuntimeError("RtiNmpc(compiled=True): the RTI step could not be compiled")
        self.f = None if self.native is not None else _cached_step(p, error_on_fail=False, slacked=slacked)

    def __call__(
        self, x: np.ndarray, nu: np.ndarray, Xg: np.ndarray, Ug: np.ndarray, u_prev: np.ndarray
    ) -> _StepOut | None:
        """The step's outputs at the shifted guess ``(Xg, Ug)``, or None when the evaluation failed."""
        N = self.N
        if self.native is not None:
            nat = self.native
            nat.inputs[0][:] = x
            nat.inputs[1][:] = nu
            nat.inputs[2][:] = Xg.reshape(-1)
            nat.inputs[3][:] = Ug.reshape(-1)
            nat.inputs[4][:] = u_prev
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
            out = self.f(x, nu, Xg.T, Ug.T, u_prev)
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
        """Forget the previous solution and input (e.g. after a gap in the log); the next call starts cold."""
        self._ws = _WarmStart(self.params)

    def forget_input(self) -> None:
        """A frame passed without control: the next ``u_{-1}`` is the input holding the measured velocity."""
        self._ws.u_last = None

    def solve(
        self,
        x0: np.ndarray,
        nu_c: np.ndarray,
        *,
        dt_since_last: float | None = None,
        u_prev: np.ndarray | None = None,
    ) -> NmpcResult:
        """One real-time iteration from the measured state ``x0`` towards the velocity ``nu_c``.

        Args:
            x0: measured state (8).
            nu_c: velocity reference (4), held over the horizon.
            dt_since_last: seconds since the previous call, by which its solution is
                shifted for the warm start (None: one step ``dt``).
            u_prev: the control applied before this call (``rate`` cost); None: the last
                output, or after ``forget_input``/``reset`` the input holding x0's velocity.
        """
        t0 = time.perf_counter_ns()
        ws = self._ws
        s = ws.steps(dt_since_last)
        prepared = _prepare_inputs(x0, nu_c)
        if prepared is None:
            return _failed(ws, t0, s)
        x, nu = prepared
        up = ws.u_prev(x, u_prev)
        Xg, Ug = ws.guess(x, s)
        out = self._hard(x, nu, Xg, Ug, up)
        qps = 1
        # viol is NaN when anything is: the comparisons then fail too.
        if self._slacked is not None and not (
            out is not None and out[3] <= _CERT_TOL and out[5] <= self.params.slack_l1
        ):
            out = self._slacked(x, nu, Xg, Ug, up)
            qps = 2
        if out is None:
            return _failed(ws, t0, s)
        U, X, cost, viol, xviol, _ = out
        if not (viol <= _FEAS_TOL and math.isfinite(cost)):
            return _failed(ws, t0, s)
        Xw = X.copy()
        Xw[:, PSI] = wrap_angle(X[:, PSI])
        ws.store(X, U)
        u0 = U[0].copy()
        ws.u_last = u0
        ms = (time.perf_counter_ns() - t0) / 1e6
        return NmpcResult(u0.copy(), "ok", qps, Xw, U.copy(), cost, ms, _reported(xviol))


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


#: The names ``nmpc_rti.build_rti_step`` gives its Functions (hard, slacked): the compiled
#: objects are found by them before anything is built (``nmpc_native.compile_cached``).
_STEP_NAMES = {False: "pvreplay_rti", True: "pvreplay_rti_soft"}
#: The modules whose code determines the generated RTI step (with the parameters).
_GENERATOR_MODULES = (
    "pvreplay.pipeline.nmpc_rti",
    "pvreplay.pipeline.nmpc_ocp",
    "pvreplay.pipeline.nmpc_authors",
    "pvreplay.pipeline.dynamics",
)


@functools.cache
def _generator_digest() -> str:
    """sha256 of the sources that build the RTI step, read without importing them (CasADi)."""
    import hashlib
    import importlib.util
    from pathlib import Path

    h = hashlib.sha256()
    for name in _GENERATOR_MODULES:
        spec = importlib.util.find_spec(name)
        if spec is None or spec.origin is None:
            raise ImportError(f"{name} not found")
        h.update(name.encode() + b"\0" + Path(spec.origin).read_bytes() + b"\0")
    return h.hexdigest()


def step_description(p: NmpcParams, slacked: bool) -> str:
    """What determines the compiled RTI step's code: parameters, variant and generator sources."""
    return f"build_rti_step({p!r}, error_on_fail=True, slacked={slacked}) {_generator_digest()}"


def _native_step(p: NmpcParams, slacked: bool) -> NativeFunction | None:
    """Compiled step with its own buffers; the shared object is found or built once per process.

    A cached object is found by ``step_description`` alone: the symbolic step is built (and
    its C generated) only when it must be compiled.
    """
    from pvreplay.pipeline.nmpc_native import NativeFunction, compile_cached

    key = (p, slacked)
    if key in _NATIVE_CACHE:
        path = _NATIVE_CACHE[key]
        return None if path is None else NativeFunction(path, _STEP_NAMES[slacked])
    native = compile_cached(
        _STEP_NAMES[slacked],
        step_description(p, slacked),
        lambda: _cached_step(p, error_on_fail=True, slacked=slacked),
        libs=("daqp",),
    )
    _NATIVE_CACHE[key] = None if native is None else native.path
    return native


class IpoptNmpc:
    """The same OCP solved to convergence with IPOPT (multiple shooting, warm-started by shifting).

    Soft state bounds as in the RTI: slack variables ``S`` (one per bounded state row of
    ``x_1..x_N``, ``>= 0``), rows ``x + s >= lo`` and ``x - s <= hi``, penalty
    ``slack_l1 sum S + slack_l2 S'S``; with hard bounds the states are bounded directly.

    A call counts as solved only when IPOPT reports ``Solve_Succeeded``: CasADi's
    ``success`` also holds for ``Solved_To_Acceptable_Level``, which is no converged
    reference.

    Args:
        params: the OCP.
        tol: IPOPT's convergence tolerance.
        ipopt_options: further IPOPT options (they win over the defaults), e.g. ``max_iter``.
    """

    def __init__(
        self,
        params: NmpcParams | None = None,
        *,
        tol: float = 1e-8,
        ipopt_options: dict[str, Any] | None = None,
    ) -> None:
        import casadi as ca

        from pvreplay.pipeline.dynamics import casadi_rk4
        from pvreplay.pipeline.nmpc_ocp import casadi_input_offset, input_difference_matrix

        self.params = p = params if params is not None else NmpcParams()
        N = p.N
        F = casadi_rk4(p.dynamics, p.dt)
        X = ca.SX.sym("X", NX, N + 1)
        U = ca.SX.sym("U", NU, N)
        x0 = ca.SX.sym("x0", NX)
        nu_c = ca.SX.sym("nu_c", NU)
        u_prev = ca.SX.sym("u_prev", NU)
        Q = ca.DM(p.Q)
        J: ca.SX | int = 0
        if p.formulation == "authors":
            from pvreplay.pipeline.nmpc_authors import casadi_authors_cost

            J = casadi_authors_cost(X, U, x0, nu_c, p.Q, p.R, p.barrier)
        else:
            for k in range(N + 1):
                e = X[4:8, k] - nu_c
                J += ca.dot(Q * e, e)
            d = ca.mtimes(ca.DM(input_difference_matrix(p)), ca.vec(U)) - casadi_input_offset(p, nu_c, u_prev)
            J += ca.dot(ca.repmat(ca.DM(p.R), N, 1) * d, d)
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
        nlp: dict[str, ca.SX | int] = {
            "x": w,
            "p": ca.vertcat(x0, nu_c, u_prev),
            "f": J,
            "g": ca.vertcat(*g),
        }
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
                **(ipopt_options or {}),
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
        """Forget the previous solution, input and multipliers."""
        self._ws = _WarmStart(self.params)
        self._lam_g: np.ndarray | None = None
        self._lam_x: np.ndarray | None = None

    def forget_input(self) -> None:
        """A frame passed without control: the next ``u_{-1}`` is the input holding the measured velocity."""
        self._ws.u_last = None

    def solve(
        self,
        x0: np.ndarray,
        nu_c: np.ndarray,
        *,
        dt_since_last: float | None = None,
        u_prev: np.ndarray | None = None,
    ) -> NmpcResult:
        """Solve the OCP from ``x0`` to convergence (arguments as ``RtiNmpc.solve``)."""
        t0 = time.perf_counter_ns()
        p = self.params
        N = p.N
        ws = self._ws
        s = ws.steps(dt_since_last)
        prepared = _prepare_inputs(x0, nu_c)
        if prepared is None:
            return _failed(ws, t0, s)
        x, nu = prepared
        up = ws.u_prev(x, u_prev)
        Xg, Ug = ws.guess(x, s)
        Xg = Xg.copy()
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
            "p": np.concatenate((x, nu, up)),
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
            return _failed(ws, t0, s)
        stats = self._solver.stats()
        iters = int(stats.get("iter_count", 0))
        w = np.array(sol["x"]).reshape(-1)
        X = w[: NX * (N + 1)].reshape(N + 1, NX).copy()
        U = w[NX * (N + 1) : NX * (N + 1) + NU * N].reshape(N, NU).copy()
        Xw = X.copy()
        Xw[:, PSI] = wrap_angle(X[:, PSI])
        xviol = state_violation(Xw, p)
        viol = control_violation(U, p) if self._nS else constraint_violation(Xw, U, p)
        converged = stats.get("return_status") == "Solve_Succeeded"
        if not (converged and viol <= _FEAS_TOL and math.isfinite(xviol)):
            self._lam_g = self._lam_x = None
            return _failed(ws, t0, s)
        self._lam_g = np.array(sol["lam_g"]).reshape(-1)
        self._lam_x = np.array(sol["lam_x"]).reshape(-1)
        ws.store(X, U)
        ws.u_last = U[0].copy()
        cost = ocp_cost(X, U, nu, p, up)
        ms = (time.perf_counter_ns() - t0) / 1e6
        return NmpcResult(U[0].copy(), "ok", iters, Xw, U.copy(), cost, ms, _reported(xviol))


NMPC_SOLVERS: dict[str, type[RtiNmpc] | type[IpoptNmpc]] = {"rti": RtiNmpc, "ipopt": IpoptNmpc}
"""Solver backends by the name used in the configuration and on the command line (``--nmpc``)."""
