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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pvreplay.pipeline.dynamics import NU, NX, DynamicsParams

PSI = 3
"""Index of the yaw in the state."""
VEL = slice(4, 8)
"""``C_v``: the velocities ``(u, v, w, r)`` in the state."""

_INF = math.inf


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
    """

    N: int = 10
    dt: float = 0.05
    Q: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    R: tuple[float, ...] = (1.4, 1.4, 1.4, 1.4)
    u_max: tuple[float, ...] = (2.0, 2.0, 2.0, 1.5)
    x_min: tuple[float, ...] = (-_INF, -_INF, 0.0, -math.pi, -2.0, -2.0, -2.0, -1.5)
    x_max: tuple[float, ...] = (_INF, _INF, 4.5, math.pi, 2.0, 2.0, 2.0, 1.5)
    dynamics: DynamicsParams = field(default_factory=DynamicsParams)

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

    def solver_x_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """State bounds as the solvers impose them: the yaw is left free (see the module doc)."""
        lo = np.array(self.x_min, dtype=np.float64)
        hi = np.array(self.x_max, dtype=np.float64)
        lo[PSI], hi[PSI] = -_INF, _INF
        return lo, hi


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap to ``[-pi, pi)``."""
    return (np.asarray(a, dtype=np.float64) + math.pi) % (2.0 * math.pi) - math.pi


def ocp_cost(x_pred: np.ndarray, u_pred: np.ndarray, nu_c: np.ndarray, p: NmpcParams) -> float:
    """Objective of eq. mpc:5 for a prediction: ``sum_k |nu_c - C_v x_k|_Q^2 + |u_k|_R^2`` + terminal."""
    e = np.asarray(x_pred)[:, VEL] - np.asarray(nu_c)[None, :]
    return float(np.sum(e * e * np.asarray(p.Q)) + np.sum(np.asarray(u_pred) ** 2 * np.asarray(p.R)))


def stage_cost(x: np.ndarray, u: np.ndarray, nu_c: np.ndarray, p: NmpcParams) -> float:
    """One closed-loop stage ``|nu_c - C_v x|_Q^2 + |u|_R^2`` (for comparing controllers)."""
    e = np.asarray(x)[VEL] - np.asarray(nu_c)
    return float(np.sum(e * e * np.asarray(p.Q)) + np.sum(np.asarray(u) ** 2 * np.asarray(p.R)))


def constraint_violation(x_pred: np.ndarray, u_pred: np.ndarray, p: NmpcParams) -> float:
    """Largest violation of the bounds by a returned prediction (``x_1..x_N`` and ``u``), 0 when none."""
    lo = np.array(p.x_min)
    hi = np.array(p.x_max)
    x = np.asarray(x_pred)[1:]
    u = np.asarray(u_pred)
    umax = np.array(p.u_max)
    with np.errstate(invalid="ignore"):
        v = max(
            float(np.max(lo - x, initial=0.0)),
            float(np.max(x - hi, initial=0.0)),
            float(np.max(np.abs(u) - umax, initial=0.0)),
        )
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
        return math.inf
    return v
