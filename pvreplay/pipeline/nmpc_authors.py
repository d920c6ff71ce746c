"""The NMPC cost of the authors' published node (``nmpc.formulation = authors``), shared by both solvers.

Source: ``lfrecalde1/NMPC_Matrice_100`` (commit 789899a), ``S_UAV_simple_acados.py``; line
numbers are that file's. Their OCP, per stage ``k = 0..N-1`` (acados ``EXTERNAL`` cost on the
stages, l.339-341; no terminal cost: ``cost_type_e`` is left at acados' default, a
``LINEAR_LS`` cost with zero weight)::

    e_k' Q e_k + u_k' R u_k + w_b * exp(-(z_k - z_max)^n / a_z)

with ``e_k = xref - x_k`` on the velocities only (``Q`` is zero on the pose, l.317, 325-329),
``Q = diag(1.1, 1.1, 1 - force, 1.1)`` where ``force = exp(-(z_0 - z_max)^n / a_z)`` is the same
field at the *measured* height, passed as the parameter ``p[8]`` (l.318, 570, 612, 633), so
near ``z_max`` the vertical reference loses its weight; ``R = 1.3 / u_max`` per input, an
absolute input cost (l.331-335); ``w_b = 5``, ``z_max = 4.3``, ``n = 2``, ``a_z = 0.1`` (l.498-500,
341). ``z`` is the odometry's position z (l.82-84, 395), not the height over the array.

The weights, bounds and horizon are ordinary ``nmpc`` keys (the ``authors`` preset sets them:
``N = 11`` intervals because ``len(np.arange(0, 10/30 + 1/30, 1/30)) = 11`` is the ``N`` given to
acados over ``tf = 10/30`` s, l.487-491, 543; ``u_max = 5``, l.530-538; no state bounds); the
``barrier`` tuple is ``(w_b, z_max, n, a_z)``.

The RTI (``nmpc_rti``) takes the barrier's exact slope and its curvature clipped at zero: acados
forms the exact Hessian of an external cost (``GAUSS_NEWTON`` drops only the dynamics' second
derivatives), which is negative within ``sqrt(a_z / 2)`` = 0.22 m of ``z_max``; a dual active-set
QP (DAQP) needs a convex QP there. The gradient is exact, so a converged RTI and IPOPT agree
(tests/test_nmpc_authors.py).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from pvreplay.pipeline.dynamics import NU


def barrier_field(z: Any, z_max: float, n: float, a_z: float) -> Any:
    """``exp(-(z - z_max)^n / a_z)`` (l.322-323, 472-477) on a float or a CasADi expression."""
    if isinstance(z, (float, int, np.floating)):
        return math.exp(-((float(z) - z_max) ** n) / a_z)
    import casadi as ca

    return ca.exp(-((z - z_max) ** n) / a_z)


def velocity_weights(Q: tuple[float, ...], z0: Any, barrier: tuple[float, float, float, float]) -> list[Any]:
    """``Q`` with the w weight times ``1 - force(z0)`` (l.328)."""
    _, z_max, n, a_z = barrier
    return [Q[0], Q[1], Q[2] * (1 - barrier_field(z0, z_max, n, a_z)), Q[3]]


def authors_cost(
    x_pred: np.ndarray, u_pred: np.ndarray, nu_ref: np.ndarray, Q: tuple[float, ...], R: tuple[float, ...],
    barrier: tuple[float, float, float, float],
) -> float:  # fmt: skip
    """Their objective (module doc) for a prediction ``x_0..x_N`` (N+1, 8), ``u_0..u_{N-1}``."""
    X = np.asarray(x_pred, dtype=np.float64)
    U = np.asarray(u_pred, dtype=np.float64).reshape(-1, NU)
    w_b, z_max, n, a_z = barrier
    q = np.array(velocity_weights(Q, float(X[0, 2]), barrier))
    total = 0.0
    for k in range(U.shape[0]):
        e = np.asarray(nu_ref, dtype=np.float64) - X[k, 4:8]
        total += float(np.sum(q * e * e) + np.sum(np.asarray(R) * U[k] * U[k]))
        total += w_b * barrier_field(float(X[k, 2]), z_max, n, a_z)
    return total


def casadi_authors_cost(X: Any, U: Any, x0: Any, nu_ref: Any, Q: tuple[float, ...], R: tuple[float, ...],
                        barrier: tuple[float, float, float, float]) -> Any:  # fmt: skip
    """The same objective on CasADi matrices ``X`` (8 x N+1), ``U`` (4 x N); ``Q``'s w weight from ``x0``."""
    import casadi as ca

    w_b, z_max, n, a_z = barrier
    q = velocity_weights(Q, x0[2], barrier)
    Rd = ca.DM(R)
    J: Any = 0
    for k in range(U.shape[1]):
        e = nu_ref - X[4:8, k]
        J += sum(q[i] * e[i] * e[i] for i in range(NU)) + ca.dot(Rd * U[:, k], U[:, k])
        J += w_b * barrier_field(X[2, k], z_max, n, a_z)
    return J


def authors_reference(nu_c: np.ndarray, scale: float) -> np.ndarray:
    """``xref[4:8] = scale * (hdp[0], hdp[1], hdp[2], hdp[5])`` (l.586-590; theirs: 1.575)."""
    v = np.asarray(nu_c, dtype=np.float64).reshape(-1)
    return scale * np.array([v[0], v[1], v[2], v[5]])


__all__ = ["authors_cost", "authors_reference", "barrier_field", "casadi_authors_cost", "velocity_weights"]
