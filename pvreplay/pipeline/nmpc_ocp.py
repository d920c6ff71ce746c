"""The NMPC's optimal control problem (paper eq. mpc:5, DESIGN step 7): parameters and cost.

Shared by the RTI and the IPOPT solvers so that both solve exactly the same problem.

Yaw: the bound ``|psi| <= pi`` of DESIGN is a statement about how the angle is
represented, not a limit on the motion (yaw is periodic). Imposed on the unwrapped
predicted yaw it makes the problem infeasible whenever the measured yaw is near ``+-pi``
and the UAV turns towards it. Nothing in the cost, in the velocity dynamics or in the
other constraints depends on ``psi`` (it only rotates the unconstrained ``x, y``), so both
solvers wrap the measured yaw into ``[-pi, pi)``, leave the predicted yaw unbounded while
solving, and wrap the returned prediction back into ``[-pi, pi)``, where it satisfies the
bound. The optimal controls are the same as with any yaw offset.

Soft state bounds (default): pvreplay replays real flights open loop, so the measured
initial state can lie outside the state bounds (a pilot 6 m over the array, a gust at
2.3 m/s); with hard bounds the OCP is then infeasible. Each bound row ``i`` of
``x_1..x_N`` gets a slack ``s_i >= 0`` (``lo - s_i <= x_i <= hi + s_i``: one slack per row
suffices, only one side of a row can be violated) with the penalty
``slack_l1 * s_i + slack_l2 * s_i^2``. The L1 term makes it an exact penalty: whenever the
hard problem is feasible and every state-bound multiplier is below ``slack_l1``, its
solution with ``s = 0`` satisfies the soft problem's KKT conditions (the L2 term has zero
slope at ``s = 0``), and the soft problem is strictly convex in ``s``, so both solutions
are the same. The L2 term keeps the slack block of the QP Hessian positive definite
(DAQP needs that). The control bounds stay hard: they are actuator limits.

Input cost (``NmpcParams.input_cost``, DESIGN step 7): ``absolute`` ``||u_k||_R^2`` is the
paper's printed cost; since holding a speed ``v`` takes the input ``X10 v``, it trades
tracking against that input and settles the forward speed well below the command. ``rate``
(default) ``||u_k - u_{k-1}||_R^2`` with ``u_{-1}`` the previously applied control, and
``steady_state`` ``||u_k - u_ss||_R^2`` with ``u_ss = C(nu_c) nu_c`` (the input that holds
``nu_c``: ``M^-1 (u - C(nu) nu) = 0`` at ``nu = nu_c``), cost nothing at the tracked steady
state, so they do not bias it. All three are ``||D U - r||_R^2`` (see ``input_residuals``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pvreplay.pipeline.dynamics import NU, NX, DynamicsParams, coriolis_matrix

PSI = 3
"""Index of the yaw in the state."""
VEL = slice(4, 8)
"""``C_v``: the velocities ``(u, v, w, r)`` in the state."""

_INF = math.inf

INPUT_COSTS: tuple[str, ...] = ("rate", "steady_state", "absolute")
"""The ``input_cost`` options (module doc); the first is the default."""
FORMULATIONS: tuple[str, ...] = ("paper", "authors")
"""``paper``: eq. mpc:5 (this module); ``authors``: their published cost (``nmpc_authors``)."""


@dataclass(frozen=True, slots=True)
class NmpcParams:
    """Parameters of the OCP (defaults: paper / DESIGN step 7).

    Attributes:
        N: horizon in steps.
        dt: RK4 step (s).
        Q: diagonal of the velocity-tracking weight (4).
        R: diagonal of the control weight (4).
        u_max: symmetric bound on ``nu_ref = (u, v, w, r)``.
        x_min: lower state bounds on ``x_1..x_N`` (8); ``-inf`` for none.
        x_max: upper state bounds (8); the z bound is the 4.5 m height limit.
        dynamics: parameters of the UAV model.
        soft_state_bounds: slack the state bounds (default; see the module doc), else hard.
        slack_l1: exact-penalty weight per metre (or m/s, rad/s) of violation and stage.
            It must exceed the state-bound multipliers for the soft and hard solutions to
            coincide: the largest measured on the tests' 200-step closed loop (servo
            reference with vz = 10 tanh(5 - z), height bound active) is 263, and they grow
            with the tracking error; 1e3 leaves a margin of about 4. Not more, because a
            larger weight buys tiny reductions of a violation with large other commands
            (measured at 1e4 from u = 2.5 m/s: full sway and yaw-rate commands to shed
            0.006 m/s of overspeed through the model's coupling).
        slack_l2: quadratic penalty weight (conditioning only; small against ``slack_l1``).
        input_cost: ``rate``, ``steady_state`` or ``absolute`` (module doc).
        formulation: ``paper`` or ``authors`` (``nmpc_authors``: stages 0..N-1, the height
            barrier, the w weight scaled by it, the previous iterate reused unshifted).
        barrier: ``(weight, z_max, n, a_z)`` of the authors' height barrier (``authors`` only).
    """

    N: int = 10
    dt: float = 0.05
    Q: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    R: tuple[float, ...] = (1.4, 1.4, 1.4, 1.4)
    u_max: tuple[float, ...] = (2.0, 2.0, 2.0, 1.5)
    x_min: tuple[float, ...] = (-_INF, -_INF, 0.0, -math.pi, -2.0, -2.0, -2.0, -1.5)
    x_max: tuple[float, ...] = (_INF, _INF, 4.5, math.pi, 2.0, 2.0, 2.0, 1.5)
    dynamics: DynamicsParams = field(default_factory=DynamicsParams)
    soft_state_bounds: bool = True
    slack_l1: float = 1e3
    slack_l2: float = 1.0
    input_cost: str = INPUT_COSTS[0]
    formulation: str = FORMULATIONS[0]
    barrier: tuple[float, float, float, float] = (5.0, 4.3, 2.0, 0.1)

    def __post_init__(self) -> None:
        if self.N < 1:
            raise ValueError(f"NmpcParams.N must be >= 1, got {self.N}")
        if not self.dt > 0.0:
            raise ValueError(f"NmpcParams.dt must be > 0, got {self.dt}")
        for name, n in (("Q", NU), ("R", NU), ("u_max", NU), ("x_min", NX), ("x_max", NX)):
            value = getattr(self, name)
            if len(value) != n:
                raise ValueError(f"NmpcParams.{name} needs {n} values, got {len(value)}")
            object.__setattr__(self, name, tuple(float(v) for v in value))
        if min(self.R) <= 0.0 or min(self.Q) < 0.0:
            raise ValueError("NmpcParams.R must be > 0 and Q >= 0 (the QP needs a positive definite Hessian)")
        if min(self.u_max) <= 0.0:
            raise ValueError("NmpcParams.u_max must be > 0")
        if any(lo > hi for lo, hi in zip(self.x_min, self.x_max, strict=True)):
            raise ValueError("NmpcParams.x_min must not exceed x_max")
        object.__setattr__(self, "soft_state_bounds", bool(self.soft_state_bounds))
        for name in ("slack_l1", "slack_l2"):
            value = float(getattr(self, name))
            if not (value > 0.0 and math.isfinite(value)):
                raise ValueError(f"NmpcParams.{name} must be finite and > 0, got {value}")
            object.__setattr__(self, name, value)
        if self.input_cost not in INPUT_COSTS:
            raise ValueError(f"NmpcParams.input_cost must be one of {INPUT_COSTS}, got {self.input_cost!r}")
        if self.formulation not in FORMULATIONS:
            raise ValueError(
                f"NmpcParams.formulation must be one of {FORMULATIONS}, got {self.formulation!r}"
            )
        barrier = tuple(float(v) for v in self.barrier)
        if len(barrier) != 4 or not all(map(math.isfinite, barrier)) or barrier[3] <= 0.0 or barrier[0] < 0.0:
            raise ValueError(
                f"NmpcParams.barrier must be (weight >= 0, z_max, n, a_z > 0), got {self.barrier}"
            )
        object.__setattr__(self, "barrier", barrier)

    def soft_rows(self) -> np.ndarray:
        """Indices of the state components with a finite solver bound: one slack each per stage."""
        lo, hi = self.solver_x_bounds()
        return np.flatnonzero(np.isfinite(lo) | np.isfinite(hi))

    def solver_x_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """State bounds as the solvers impose them: the yaw is left free (see the module doc)."""
        lo = np.array(self.x_min, dtype=np.float64)
        hi = np.array(self.x_max, dtype=np.float64)
        lo[PSI], hi[PSI] = -_INF, _INF
        return lo, hi


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap to ``[-pi, pi)``."""
    return (np.asarray(a, dtype=np.float64) + math.pi) % (2.0 * math.pi) - math.pi


def steady_state_input(nu: np.ndarray, p: DynamicsParams) -> np.ndarray:
    """``C(nu) nu``: the input that holds the velocity ``nu = (u, v, w, r)`` (``nu_dot = 0``)."""
    v = np.asarray(nu, dtype=np.float64)
    return coriolis_matrix(v, p) @ v


def input_residuals(
    u_pred: np.ndarray, nu_c: np.ndarray, p: NmpcParams, u_prev: np.ndarray | None = None
) -> np.ndarray:
    """``D U - r`` (N, 4), whose ``R``-weighted squares are the input cost of ``p.input_cost``.

    ``u_prev`` (the control applied before ``u_0``) is needed by ``rate`` only.
    """
    u = np.asarray(u_pred, dtype=np.float64).reshape(-1, NU)
    if p.input_cost == "absolute":
        return u
    if p.input_cost == "steady_state":
        return u - steady_state_input(nu_c, p.dynamics)[None, :]
    if u_prev is None:
        raise ValueError("the rate input cost needs u_prev, the control applied before u_0")
    return np.diff(np.vstack((np.asarray(u_prev, dtype=np.float64).reshape(1, NU), u)), axis=0)


def input_difference_matrix(p: NmpcParams) -> np.ndarray:
    """``D`` (4N x 4N) of the input cost ``||D U - r||_R^2``: first differences for ``rate``, else I."""
    n = NU * p.N
    D = np.eye(n)
    if p.input_cost == "rate":
        D -= np.eye(n, k=-NU)
    return D


def casadi_input_offset(p: NmpcParams, nu_c: Any, u_prev: Any) -> Any:
    """``r`` (4N, symbolic) of ``||D U - r||_R^2``: ``(u_prev, 0, ..)``, ``u_ss`` per stage, or 0.

    ``u_ss = C(nu_c) nu_c`` is read off the model itself: with zero input the velocity
    derivative is ``-M^-1 C(nu) nu``.
    """
    import casadi as ca

    from pvreplay.pipeline.dynamics import casadi_dynamics, mass_matrix

    if p.input_cost == "absolute":
        return ca.DM.zeros(NU * p.N)
    if p.input_cost == "rate":
        return ca.vertcat(u_prev, ca.DM.zeros(NU * (p.N - 1)))
    f = casadi_dynamics(p.dynamics)
    M = ca.DM(mass_matrix(np.zeros(NU), p.dynamics))
    u_ss = -ca.mtimes(M, f(ca.vertcat(ca.DM.zeros(4), nu_c), ca.DM.zeros(NU))[4:8])
    return ca.repmat(u_ss, p.N, 1)


def ocp_cost(
    x_pred: np.ndarray,
    u_pred: np.ndarray,
    nu_c: np.ndarray,
    p: NmpcParams,
    u_prev: np.ndarray | None = None,
) -> float:
    """Objective of eq. mpc:5 for a prediction: ``sum_k |nu_c - C_v x_k|_Q^2 + l_u(u_k)`` + terminal.

    Under ``formulation = authors`` their objective (``nmpc_authors.authors_cost``).
    """
    if p.formulation == "authors":
        from pvreplay.pipeline.nmpc_authors import authors_cost

        return authors_cost(x_pred, u_pred, nu_c, p.Q, p.R, p.barrier)
    e = np.asarray(x_pred)[:, VEL] - np.asarray(nu_c)[None, :]
    d = input_residuals(u_pred, nu_c, p, u_prev)
    return float(np.sum(e * e * np.asarray(p.Q)) + np.sum(d * d * np.asarray(p.R)))


def stage_cost(
    x: np.ndarray, u: np.ndarray, nu_c: np.ndarray, p: NmpcParams, u_prev: np.ndarray | None = None
) -> float:
    """One closed-loop stage ``|nu_c - C_v x|_Q^2 + l_u(u)`` (for comparing controllers).

    ``u_prev`` is the control applied on the previous stage (``rate`` only).
    """
    e = np.asarray(x)[VEL] - np.asarray(nu_c)
    d = input_residuals(np.asarray(u).reshape(1, NU), nu_c, p, u_prev)
    return float(np.sum(e * e * np.asarray(p.Q)) + np.sum(d * d * np.asarray(p.R)))


def state_violations(x_pred: np.ndarray, p: NmpcParams) -> np.ndarray:
    """Per-row violation ``max(lo - x, x - hi, 0)`` of ``x_1..x_N`` (N, 8): what the slacks measure.

    For a returned (yaw-wrapped) prediction the yaw bound of ``p.x_min``/``p.x_max`` holds.
    """
    x = np.asarray(x_pred, dtype=np.float64)[1:]
    with np.errstate(invalid="ignore"):
        return np.maximum(np.maximum(np.array(p.x_min) - x, x - np.array(p.x_max)), 0.0)


def state_violation(x_pred: np.ndarray, p: NmpcParams) -> float:
    """Largest violation of the state bounds by ``x_1..x_N`` (0 when none, inf when not finite)."""
    x = np.asarray(x_pred)
    if not np.all(np.isfinite(x)):
        return math.inf
    return float(np.max(state_violations(x, p), initial=0.0))


def slack_penalty(x_pred: np.ndarray, p: NmpcParams) -> float:
    """The soft-bound penalty ``sum slack_l1 s + slack_l2 s^2`` of a prediction (s = violations)."""
    v = state_violations(x_pred, p)
    return float(p.slack_l1 * np.sum(v) + p.slack_l2 * np.sum(v * v))


def soft_objective(
    x_pred: np.ndarray,
    u_pred: np.ndarray,
    nu_c: np.ndarray,
    p: NmpcParams,
    u_prev: np.ndarray | None = None,
) -> float:
    """What the soft OCP minimises: the cost of eq. mpc:5 plus the slack penalty."""
    return ocp_cost(x_pred, u_pred, nu_c, p, u_prev) + slack_penalty(x_pred, p)


def control_violation(u_pred: np.ndarray, p: NmpcParams) -> float:
    """Largest violation of the (always hard) control bounds, 0 when none, inf when not finite."""
    u = np.asarray(u_pred)
    if not np.all(np.isfinite(u)):
        return math.inf
    return float(np.max(np.abs(u) - np.array(p.u_max), initial=0.0))


def constraint_violation(x_pred: np.ndarray, u_pred: np.ndarray, p: NmpcParams) -> float:
    """Largest violation of the bounds by a returned prediction (``x_1..x_N`` and ``u``), 0 when none."""
    return max(state_violation(x_pred, p), control_violation(u_pred, p))
