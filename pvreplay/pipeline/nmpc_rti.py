"""One SQP real-time iteration of the NMPC as a single CasADi Function (condensed QP + DAQP).

Why this shape: the whole iteration - shift of the previous solution, linearisation of the
RK4 step at the N shooting nodes, condensing into a dense QP over the N*4 controls, the
QP solve and the expansion of the predicted states - is one Function, so it can be
compiled to one C function and called once per frame without any Python in between.

Multiple-shooting linearisation at the shifted guess ``(Xg, Ug)`` (stage 0 at the measured
state): ``x_{k+1} ~ f_k + A_k (x_k - xg_k) + B_k (u_k - ug_k)``, with the gaps of the guess
carried in ``f_k``. Eliminating the states gives ``X = c + G U``, affine in the controls,
so the tracking cost is an exact quadratic in U (Gauss-Newton Hessian) and the state
bounds are linear rows of G. Structural zeros (x, y and yaw never act on the velocities
or the height) are dropped by CasADi's SX graph, so only the rows that matter are formed.
The dense QP (40 variables, 50 rows with the default bounds) is solved by DAQP, a dual
active-set solver made for small dense MPC problems, which CasADi can code-generate.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from pvreplay.pipeline.dynamics import NU, NX, casadi_rk4
from pvreplay.pipeline.nmpc_ocp import NmpcParams

DAQP_OPTIONS = {"primal_tol": 1e-9, "iter_limit": 1000}
"""Tighter than DAQP's 1e-6 primal tolerance so that returned states meet the bounds to 1e-6."""


def build_rti_prep(p: NmpcParams) -> ca.Function:
    """Shift, linearise, condense: ``(x0, nu_c, X_prev, U_prev) -> (H, g, A, lba, uba, G, c, const)``.

    The QP is ``min 1/2 U'HU + g'U`` s.t. ``lba <= A U <= uba``, ``|U| <= u_max``; the
    predicted states are ``G U + c`` and ``const`` completes the OCP cost.
    """
    N = p.N
    F = casadi_rk4(p.dynamics, p.dt)
    xs = ca.SX.sym("xs", NX)
    us = ca.SX.sym("us", NU)
    fs = F(xs, us)
    lin = ca.Function("lin", [xs, us], [fs, ca.jacobian(fs, xs), ca.jacobian(fs, us)])

    x0 = ca.SX.sym("x0", NX)
    nu_c = ca.SX.sym("nu_c", NU)
    Xp = ca.SX.sym("X_prev", NX, N + 1)
    Up = ca.SX.sym("U_prev", NU, N)

    # Shift: drop the first node, repeat the last control and integrate one more step.
    Ug = ca.horzcat(Up[:, 1:], Up[:, N - 1])
    Xg = ca.horzcat(Xp[:, 1:], F(Xp[:, N], Up[:, N - 1]))

    Q = ca.diag(ca.DM(p.Q))
    R = ca.diag(ca.DM(p.R))
    nU = NU * N
    G = ca.SX(NX, nU)
    c = x0
    Gs = [G]
    cs = [c]
    for k in range(N):
        xl = x0 if k == 0 else Xg[:, k]
        fk, Ak, Bk = lin(xl, Ug[:, k])
        E = ca.SX(NX, nU)
        E[:, NU * k : NU * (k + 1)] = Bk
        G = ca.mtimes(Ak, G) + E
        c = fk + ca.mtimes(Ak, c - xl) - ca.mtimes(Bk, Ug[:, k])
        Gs.append(G)
        cs.append(c)

    H = ca.SX(nU, nU)
    g = ca.SX(nU, 1)
    for k in range(N + 1):
        Gv = Gs[k][4:8, :]
        ev = cs[k][4:8] - nu_c
        H += ca.mtimes([Gv.T, Q, Gv])
        g += ca.mtimes([Gv.T, Q, ev])
    H = 2.0 * (H + ca.kron(ca.DM.eye(N), R))
    g = 2.0 * g
    const = sum(ca.mtimes([(cs[k][4:8] - nu_c).T, Q, cs[k][4:8] - nu_c]) for k in range(N + 1))

    lo, hi = p.solver_x_bounds()
    rows, lba, uba = [], [], []
    for k in range(1, N + 1):
        for i in range(NX):
            if math.isinf(lo[i]) and math.isinf(hi[i]):
                continue
            rows.append(Gs[k][i, :])
            lba.append(lo[i] - cs[k][i])
            uba.append(hi[i] - cs[k][i])

    return ca.Function(
        "rti_prep",
        [x0, nu_c, Xp, Up],
        [
            H,
            g,
            ca.vertcat(*rows),
            ca.vertcat(*lba),
            ca.vertcat(*uba),
            ca.vertcat(*Gs),
            ca.vertcat(*cs),
            const,
        ],
        ["x0", "nu_c", "X_prev", "U_prev"],
        ["H", "g", "A", "lba", "uba", "G", "c", "const"],
    )


def build_rti_step(p: NmpcParams, *, error_on_fail: bool = True) -> ca.Function:
    """The RTI step ``rti(x0, nu_c, X_prev, U_prev) -> (U, X, cost, viol)``.

    Inputs: measured state x0 (8), reference nu_c (4), and the previous solution
    ``X_prev`` (8 x N+1) and ``U_prev`` (4 x N), unshifted (the function shifts them).
    Outputs: the new controls U (4 x N), the predicted states X (8 x N+1, linear
    prediction of the QP, which satisfies the bounds), the QP's objective value (the OCP cost
    of that prediction) and the largest bound violation of the solution (<= 0 when feasible),
    so the caller can verify the solve without touching the arrays.
    With ``error_on_fail`` the evaluation fails (flag != 0) when the QP is infeasible or the
    solver does not finish: right for the compiled step, which fails silently. Interpreted,
    CasADi would print the QP's inputs on such a failure, so that variant is built without
    it and a failed QP shows as ``viol > 0`` (an infeasible QP has no point that meets the
    bounds) or as NaN.
    """
    N = p.N
    prep = build_rti_prep(p)
    umax = np.tile(np.array(p.u_max), N)
    qp = ca.conic(
        "rti_qp",
        "daqp",
        {"h": prep.sparsity_out("H"), "a": prep.sparsity_out("A")},
        {"daqp": DAQP_OPTIONS, "error_on_fail": error_on_fail},
    )

    mx0 = ca.MX.sym("x0", NX)
    mnu = ca.MX.sym("nu_c", NU)
    mXp = ca.MX.sym("X_prev", NX, N + 1)
    mUp = ca.MX.sym("U_prev", NU, N)
    Hm, gm, Am, lbam, ubam, Gm, cm, constm = prep(mx0, mnu, mXp, mUp)
    sol = qp(h=Hm, g=gm, a=Am, lba=lbam, uba=ubam, lbx=-umax, ubx=umax)
    U = sol["x"]
    X = ca.reshape(ca.mtimes(Gm, U) + cm, NX, N + 1)
    cost = sol["cost"] + constm
    AU = ca.mtimes(Am, U)
    viol = ca.mmax(ca.vertcat(lbam - AU, AU - ubam, ca.fabs(U) - umax))
    return ca.Function(
        "pvreplay_rti",
        [mx0, mnu, mXp, mUp],
        [ca.reshape(U, NU, N), X, cost, viol],
        ["x0", "nu_c", "X_prev", "U_prev"],
        ["U", "X", "cost", "viol"],
    )
