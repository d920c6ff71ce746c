"""UAV kinematics and dynamics of the paper (eqs. 2-3, DESIGN step 8), in numpy and in CasADi.

The state is ``x = [x, y, z, psi, u, v, w, r]`` (position in W, yaw, body velocities and
yaw rate) and the input is the autopilot's velocity reference ``nu_ref = [u, v, w, r]``.
The model is

    eta_dot = J_b(psi) nu,        nu_dot = M^-1 (nu_ref - C(nu) nu),

with the 19 parameters ``X1..X19`` of the authors' identified Matrice 100 and the
offsets ``a, b`` of the body frame from the centre of mass. The numpy functions are used
by the simulator and by identification; the CasADi functions build the NMPC. Both are
written from the same matrices (``mass_matrix``, ``coriolis_matrix``, ``kinematic_matrix``)
so they cannot drift apart, and the tests hold them against each other and against scipy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import casadi

NX = 8
"""Number of states ``[x, y, z, psi, u, v, w, r]``."""
NU = 4
"""Number of inputs ``[u_ref, v_ref, w_ref, r_ref]``."""
N_PARAMS = 19
"""Number of dynamic parameters ``X1..X19``."""

AUTHORS_X: tuple[float, ...] = (
    0.6756,
    1.0,
    0.6344,
    1.0,
    0.4080,
    1.0,
    1.0,
    1.0,
    0.2953,
    0.5941,
    -0.8109,
    1.0,
    0.3984,
    0.7040,
    1.0,
    0.9365,
    1.0,
    1.0,
    0.9752,
)
"""The authors' identified Matrice 100 parameters X1..X19 (DESIGN step 8)."""


@dataclass(frozen=True, slots=True)
class DynamicsParams:
    """Parameters of the dynamic model.

    Attributes:
        X: the 19 parameters ``X1..X19`` (``X[0]`` is ``X1``).
        a: offset of the body frame from the centre of mass along body x (m).
        b: offset along body y (m).
    """

    X: tuple[float, ...] = AUTHORS_X
    a: float = 0.0
    b: float = 0.0

    def __post_init__(self) -> None:
        if len(self.X) != N_PARAMS:
            raise ValueError(f"DynamicsParams.X needs {N_PARAMS} values, got {len(self.X)}")
        object.__setattr__(self, "X", tuple(float(v) for v in self.X))
        if not all(np.isfinite(self.X)) or not (np.isfinite(self.a) and np.isfinite(self.b)):
            raise ValueError("DynamicsParams must be finite")


def _mass(X: Sequence[Any], a: Any, b: Any) -> list[list[Any]]:
    """M as nested lists, so the same code builds numpy and CasADi matrices."""
    return [
        [X[0], 0.0, 0.0, b * X[1]],
        [0.0, X[2], 0.0, a * X[3]],
        [0.0, 0.0, X[4], 0.0],
        [b * X[5], a * X[6], 0.0, X[7] * (a * a + b * b) + X[8]],
    ]


def _coriolis(X: Sequence[Any], a: Any, b: Any, r: Any) -> list[list[Any]]:
    """C(nu) as nested lists; it depends on the yaw rate ``r`` only."""
    return [
        [X[9], r * X[10], 0.0, a * r * X[11]],
        [r * X[12], X[13], 0.0, b * r * X[14]],
        [0.0, 0.0, X[15], 0.0],
        [a * r * X[16], b * r * X[17], 0.0, X[18]],
    ]


def _kinematic(c: Any, s: Any, a: Any, b: Any) -> list[list[Any]]:
    """J_b(psi) as nested lists from ``c = cos(psi)``, ``s = sin(psi)``."""
    return [
        [c, -s, 0.0, -(a * s + b * c)],
        [s, c, 0.0, a * c - b * s],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]


def mass_matrix(nu: np.ndarray, p: DynamicsParams) -> np.ndarray:
    """Inertia matrix M (4x4). It is constant; ``nu`` is taken for symmetry with ``coriolis_matrix``."""
    del nu
    return np.array(_mass(p.X, p.a, p.b), dtype=np.float64)


def coriolis_matrix(nu: np.ndarray, p: DynamicsParams) -> np.ndarray:
    """Coriolis/damping matrix C(nu) (4x4) at the velocity ``nu = [u, v, w, r]``."""
    r = float(np.asarray(nu, dtype=np.float64)[3])
    return np.array(_coriolis(p.X, p.a, p.b, r), dtype=np.float64)


def kinematic_matrix(psi: float, p: DynamicsParams) -> np.ndarray:
    """J_b(psi) (4x4): maps body velocities to ``eta_dot = (x_dot, y_dot, z_dot, psi_dot)``."""
    return np.array(_kinematic(np.cos(psi), np.sin(psi), p.a, p.b), dtype=np.float64)


def continuous(x: np.ndarray, nu_ref: np.ndarray, p: DynamicsParams) -> np.ndarray:
    """Time derivative of the state.

    Args:
        x: state ``[x, y, z, psi, u, v, w, r]``.
        nu_ref: velocity reference ``[u_ref, v_ref, w_ref, r_ref]``.
        p: model parameters.

    Returns:
        ``x_dot`` (8,).
    """
    x = np.asarray(x, dtype=np.float64)
    nu_ref = np.asarray(nu_ref, dtype=np.float64)
    nu = x[4:8]
    eta_dot = kinematic_matrix(x[3], p) @ nu
    M = np.array(_mass(p.X, p.a, p.b), dtype=np.float64)
    C = np.array(_coriolis(p.X, p.a, p.b, nu[3]), dtype=np.float64)
    nu_dot = np.linalg.solve(M, nu_ref - C @ nu)
    return np.concatenate((eta_dot, nu_dot))


def rk4_step(
    x: np.ndarray, nu_ref: np.ndarray, dt: float, p: DynamicsParams, substeps: int = 1
) -> np.ndarray:
    """Advance the state by ``dt`` with the classic 4th-order Runge-Kutta method, input held.

    Args:
        x: state (8,).
        nu_ref: input (4,), held constant over ``dt`` (zero-order hold, as the autopilot sees it).
        dt: step (s).
        p: model parameters.
        substeps: RK4 steps of ``dt / substeps`` each; the NMPC uses 1, the simulator more.

    Returns:
        The state after ``dt`` (8,).
    """
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    h = dt / substeps
    xk = np.asarray(x, dtype=np.float64).copy()
    for _ in range(substeps):
        k1 = continuous(xk, nu_ref, p)
        k2 = continuous(xk + 0.5 * h * k1, nu_ref, p)
        k3 = continuous(xk + 0.5 * h * k2, nu_ref, p)
        k4 = continuous(xk + h * k3, nu_ref, p)
        xk = xk + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return xk


def regressor(nu: np.ndarray, nu_dot: np.ndarray, a: float = 0.0, b: float = 0.0) -> np.ndarray:
    """Regressor Y with ``nu_ref = Y @ X`` (``= M nu_dot + C(nu) nu``), linear in X1..X19.

    Identification stacks one Y per sample and solves for X by least squares. With
    ``a = b = 0`` the columns of X2, X4, X6, X7, X8, X12, X15, X17, X18 are zero: those
    parameters do not act on the motion and cannot be identified.

    Args:
        nu: body velocities ``[u, v, w, r]``, shape (4,) or (n, 4).
        nu_dot: their time derivatives, same shape.
        a: body-frame offset along x (m), known.
        b: body-frame offset along y (m), known.

    Returns:
        Y of shape (4, 19), or (n, 4, 19) for stacked samples.
    """
    nu = np.asarray(nu, dtype=np.float64)
    nu_dot = np.asarray(nu_dot, dtype=np.float64)
    if nu.shape != nu_dot.shape or nu.shape[-1] != NU:
        raise ValueError(f"nu and nu_dot need the same shape (..., 4), got {nu.shape} and {nu_dot.shape}")
    u, v, w, r = (nu[..., i] for i in range(NU))
    ud, vd, wd, rd = (nu_dot[..., i] for i in range(NU))
    Y = np.zeros((*nu.shape[:-1], NU, N_PARAMS), dtype=np.float64)
    # Row 1: X1 ud + X2 b rd + X10 u + X11 r v + X12 a r r
    Y[..., 0, 0] = ud
    Y[..., 0, 1] = b * rd
    Y[..., 0, 9] = u
    Y[..., 0, 10] = r * v
    Y[..., 0, 11] = a * r * r
    # Row 2: X3 vd + X4 a rd + X13 r u + X14 v + X15 b r r
    Y[..., 1, 2] = vd
    Y[..., 1, 3] = a * rd
    Y[..., 1, 12] = r * u
    Y[..., 1, 13] = v
    Y[..., 1, 14] = b * r * r
    # Row 3: X5 wd + X16 w
    Y[..., 2, 4] = wd
    Y[..., 2, 15] = w
    # Row 4: X6 b ud + X7 a vd + (X8 (a^2+b^2) + X9) rd + X17 a r u + X18 b r v + X19 r
    Y[..., 3, 5] = b * ud
    Y[..., 3, 6] = a * vd
    Y[..., 3, 7] = (a * a + b * b) * rd
    Y[..., 3, 8] = rd
    Y[..., 3, 16] = a * r * u
    Y[..., 3, 17] = b * r * v
    Y[..., 3, 18] = r
    return Y


def _casadi_xdot(x: Any, u: Any, p: DynamicsParams) -> Any:
    """Symbolic ``x_dot``; M^-1 is formed once from numbers, so the expression stays small."""
    import casadi as ca

    M_inv = ca.DM(np.linalg.inv(np.array(_mass(p.X, p.a, p.b), dtype=np.float64)))
    nu = x[4:8]
    C = ca.vertcat(*[ca.horzcat(*row) for row in _coriolis(p.X, p.a, p.b, x[7])])
    J = ca.vertcat(*[ca.horzcat(*row) for row in _kinematic(ca.cos(x[3]), ca.sin(x[3]), p.a, p.b)])
    return ca.vertcat(ca.mtimes(J, nu), ca.mtimes(M_inv, u - ca.mtimes(C, nu)))


def casadi_dynamics(p: DynamicsParams) -> casadi.Function:
    """The continuous model as ``f(x[8], u[4]) -> x_dot[8]`` (SX, so it code-generates compactly)."""
    import casadi as ca

    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    return ca.Function("f_cont", [x, u], [_casadi_xdot(x, u, p)], ["x", "u"], ["xdot"])


def casadi_rk4(p: DynamicsParams, dt: float, substeps: int = 1) -> casadi.Function:
    """One RK4 step of the continuous model as ``F(x[8], u[4]) -> x_next[8]``."""
    import casadi as ca

    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    h = dt / substeps
    xk = x
    for _ in range(substeps):
        k1 = _casadi_xdot(xk, u, p)
        k2 = _casadi_xdot(xk + 0.5 * h * k1, u, p)
        k3 = _casadi_xdot(xk + 0.5 * h * k2, u, p)
        k4 = _casadi_xdot(xk + h * k3, u, p)
        xk = xk + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("F_rk4", [x, u], [xk], ["x", "u"], ["x_next"])
