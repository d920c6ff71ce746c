"""One SQP real-time iteration of the NMPC as a single CasADi Function (condensed QP + DAQP).

Why this shape: the whole iteration - linearisation of the RK4 step at the N shooting
nodes, condensing into a dense QP over the N*4 controls, the QP solve and the expansion of
the predicted states - is one Function, so it can be compiled to one C function and called
once per frame without any Python in between.

The guess ``(Xg, Ug)`` comes in already shifted (the caller shifts the previous solution by
the real interval since it was computed, ``nmpc._WarmStart``). Multiple-shooting
linearisation at that guess (stage 0 at the measured state):
``x_{k+1} ~ f_k + A_k (x_k - xg_k) + B_k (u_k - ug_k)``, with the gaps of the guess carried
in ``f_k``. Eliminating the states gives ``X = c + G U``, affine in the controls, so the
tracking cost is an exact quadratic in U (Gauss-Newton Hessian; the input cost
``||D U - r||_R^2`` of ``nmpc_ocp`` is one already, with ``u_prev`` a parameter) and the
state bounds are linear rows of G. Structural zeros (x, y and yaw never act on the
velocities or the height) are dropped by CasADi's SX graph, so only the rows that matter
are formed. The dense QP (40 variables, 50 rows with the default bounds) is solved by DAQP, a dual
active-set solver made for small dense MPC problems, which CasADi can code-generate.

Soft state bounds add one slack per state row (90 variables, 100 rows, about 12 times
the hard QP's time). They are only needed when the hard QP cannot certify itself as the
soft solution (in practice: a measured state outside the bounds), so the solver runs the
hard step first and the slacked one only then (``build_rti_step``).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from pvreplay.pipeline.dynamics import NU, NX, casadi_rk4
from pvreplay.pipeline.nmpc_authors import barrier_field, casadi_authors_cost, velocity_weights
from pvreplay.pipeline.nmpc_ocp import NmpcParams, casadi_input_offset, input_difference_matrix

DAQP_OPTIONS = {"primal_tol": 1e-9, "iter_limit": 1000}
"""Tighter than DAQP's 1e-6 primal tolerance so that returned states meet the bounds to 1e-6."""


def build_rti_prep(p: NmpcParams) -> ca.Function:
    """Linearise, condense: ``(x0, nu_c, X_guess, U_guess, u_prev) -> (H, g, A, lba, uba, G, c, const)``.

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
    Xg = ca.SX.sym("X_guess", NX, N + 1)
    Ug = ca.SX.sym("U_guess", NU, N)
    u_prev = ca.SX.sym("u_prev", NU)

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

    authors = p.formulation == "authors"
    if authors:  # nmpc_authors: stages 0..N-1, the w weight scaled by the field at the measured z
        Q = ca.diag(ca.vertcat(*velocity_weights(p.Q, x0[2], p.barrier)))
    stages = range(N) if authors else range(N + 1)
    H = ca.SX(nU, nU)
    g = ca.SX(nU, 1)
    for k in stages:
        Gv = Gs[k][4:8, :]
        ev = cs[k][4:8] - nu_c
        H += ca.mtimes([Gv.T, Q, Gv])
        g += ca.mtimes([Gv.T, Q, ev])
    # Input cost ||D U - r||_R^2 = U'D'RDU - 2 r'RDU + r'Rr.
    D = ca.DM(input_difference_matrix(p))
    Rb = ca.kron(ca.DM.eye(N), R)
    r = casadi_input_offset(p, nu_c, u_prev)
    H = 2.0 * (H + ca.mtimes([D.T, Rb, D]))
    g = 2.0 * (g - ca.mtimes([D.T, Rb, r]))
    const = sum(ca.mtimes([(cs[k][4:8] - nu_c).T, Q, cs[k][4:8] - nu_c]) for k in stages)
    const += ca.bilin(Rb, r, r)
    if authors:
        # The barrier on z_1..z_{N-1} (z_0 is measured): exact slope at the guess's prediction,
        # curvature clipped at zero (nmpc_authors' module doc); z_k = Gz_k U + cz_k.
        w_b, z_max, n, a_z = p.barrier
        zs = ca.SX.sym("zs")
        bz = w_b * barrier_field(zs, z_max, n, a_z)
        db = ca.Function("db", [zs], [ca.jacobian(bz, zs), ca.hessian(bz, zs)[0]])
        u_guess = ca.vec(Ug)
        for k in range(1, N):
            Gz = Gs[k][2, :]
            z_bar = cs[k][2] + ca.mtimes(Gz, u_guess)
            slope, curv = db(z_bar)
            h = ca.fmax(curv, 0.0)
            H += h * ca.mtimes(Gz.T, Gz)
            g += (slope - h * (z_bar - cs[k][2])) * Gz.T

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
        [x0, nu_c, Xg, Ug, u_prev],
        [
            H,
            g,
            ca.vertcat(*rows) if rows else ca.SX(0, nU),  # no state bounds (the authors' OCP)
            ca.vertcat(*lba) if rows else ca.SX(0, 1),
            ca.vertcat(*uba) if rows else ca.SX(0, 1),
            ca.vertcat(*Gs),
            ca.vertcat(*cs),
            const,
        ],
        ["x0", "nu_c", "X_guess", "U_guess", "u_prev"],
        ["H", "g", "A", "lba", "uba", "G", "c", "const"],
    )


def _soft_qp_solver(p: NmpcParams, prep: ca.Function, *, error_on_fail: bool) -> ca.Function:
    """The QP with slacked state rows: ``(H, g, A, lba, uba) -> (U, lam_a)``.

    Variables ``(U, S)`` with one slack per state row: ``A U + S >= lba``, ``A U - S <= uba``,
    ``S >= 0``, objective ``1/2 U'HU + g'U + slack_l1 sum S + slack_l2 S'S``. Always feasible
    (``S`` is unbounded above), so a failure here is a real solver failure.

    Why explicit slacks and not DAQP's own soft constraints: those carry a quadratic
    penalty only (no exact L1 term without its ``SOFT_WEIGHTS`` build), and CasADi's DAQP
    interface and its generated code set every constraint's sense to hard (0 or 5).
    """
    N = p.N
    nU = NU * N
    nr = prep.sparsity_out("A").size1()
    umax = np.tile(np.array(p.u_max), N)
    H = ca.MX.sym("H", prep.sparsity_out("H"))
    g = ca.MX.sym("g", nU)
    A = ca.MX.sym("A", prep.sparsity_out("A"))
    lba = ca.MX.sym("lba", nr)
    uba = ca.MX.sym("uba", nr)
    eye = ca.DM.eye(nr)
    Hs = ca.diagcat(H, 2.0 * p.slack_l2 * eye)
    gs = ca.vertcat(g, p.slack_l1 * ca.DM.ones(nr))
    As = ca.vertcat(ca.horzcat(A, eye), ca.horzcat(A, -eye))
    inf = ca.DM.inf(nr)
    lbs = ca.vertcat(lba, -inf)
    ubs = ca.vertcat(inf, uba)
    qp = ca.conic(
        "rti_soft_qp",
        "daqp",
        {"h": Hs.sparsity(), "a": As.sparsity()},
        {"daqp": DAQP_OPTIONS, "error_on_fail": error_on_fail},
    )
    lbx = np.concatenate((-umax, np.zeros(nr)))
    ubx = np.concatenate((umax, np.full(nr, np.inf)))
    sol = qp(h=Hs, g=gs, a=As, lba=lbs, uba=ubs, lbx=lbx, ubx=ubx)
    # Multipliers of the state rows: of each pair at most one is nonzero.
    lam = sol["lam_a"][:nr] + sol["lam_a"][nr:]
    return ca.Function(
        "rti_soft", [H, g, A, lba, uba], [sol["x"][:nU], lam], ["H", "g", "A", "lba", "uba"], ["U", "lam_a"]
    )


def build_rti_step(p: NmpcParams, *, error_on_fail: bool = True, slacked: bool = False) -> ca.Function:
    """The RTI step ``rti(x0, nu_c, X_guess, U_guess, u_prev) -> (U, X, cost, viol, xviol, lam_max)``.

    Inputs: measured state x0 (8), reference nu_c (4), the linearisation guess
    ``X_guess`` (8 x N+1, column 0 unused: stage 0 is x0) and ``U_guess`` (4 x N), i.e. the
    previous solution shifted by the caller, and ``u_prev`` (4), the control applied before
    ``u_0`` (used by the ``rate`` input cost only).
    Outputs: the new controls U (4 x N), the predicted states X (8 x N+1, linear
    prediction of the QP), the cost of eq. mpc:5 at that prediction (the QP objective
    without any slack penalty), the largest violation of the QP's hard constraints (<= 0
    when solved: control bounds, and the state rows unless ``slacked``), ``xviol``, the
    largest violation of the state bounds by the prediction (0 when none), and
    ``lam_max``, the largest state-row multiplier magnitude, so the caller can verify the
    solve without touching the arrays.

    ``slacked=False`` solves the hard QP (40 variables, 50 rows). ``slacked=True`` solves
    the QP with slacked state rows (``_soft_qp_solver``: 90 variables, 100 rows), which
    costs several times more. With soft bounds the caller runs the hard step first and
    keeps it when it certifies itself as the soft solution: primal feasible and
    ``lam_max <= slack_l1`` are the slacked QP's KKT conditions at ``S = 0``, and the slacked
    QP is strictly convex, so that point is its unique solution. Only otherwise (a state
    outside the bounds: the hard QP is infeasible) the slacked step runs. Two Functions,
    not one with a conditional, because generated code turns any failed QP inside a
    Function into a failed evaluation of the whole Function.

    With ``error_on_fail`` the evaluation fails (flag != 0) when the QP is infeasible or
    does not finish: right for the compiled step, which fails silently. Interpreted, CasADi
    would print the QP's inputs on such a failure, so that variant is built without it
    and a failed QP shows as ``viol > 0`` (an infeasible QP has no point that meets the
    bounds) or as NaN.
    """
    N = p.N
    prep = build_rti_prep(p)
    umax = np.tile(np.array(p.u_max), N)
    mx0 = ca.MX.sym("x0", NX)
    mnu = ca.MX.sym("nu_c", NU)
    mXp = ca.MX.sym("X_guess", NX, N + 1)
    mUp = ca.MX.sym("U_guess", NU, N)
    mup = ca.MX.sym("u_prev", NU)
    Hm, gm, Am, lbam, ubam, Gm, cm, constm = prep(mx0, mnu, mXp, mUp, mup)
    if slacked:
        U, lam_a = _soft_qp_solver(p, prep, error_on_fail=error_on_fail)(Hm, gm, Am, lbam, ubam)
    else:
        qp = ca.conic(
            "rti_qp",
            "daqp",
            {"h": prep.sparsity_out("H"), "a": prep.sparsity_out("A")},
            {"daqp": DAQP_OPTIONS, "error_on_fail": error_on_fail},
        )
        sol = qp(h=Hm, g=gm, a=Am, lba=lbam, uba=ubam, lbx=-umax, ubx=umax)
        U, lam_a = sol["x"], sol["lam_a"]
    X = ca.reshape(ca.mtimes(Gm, U) + cm, NX, N + 1)
    if p.formulation == "authors":  # the barrier is not quadratic: its cost at the prediction
        cost = casadi_authors_cost(X, ca.reshape(U, NU, N), mx0, mnu, p.Q, p.R, p.barrier)
    else:
        cost = 0.5 * ca.bilin(Hm, U, U) + ca.dot(gm, U) + constm
    AU = ca.mtimes(Am, U)
    has_rows = prep.sparsity_out("A").size1() > 0  # none without state bounds
    state_viol = ca.mmax(ca.vertcat(lbam - AU, AU - ubam)) if has_rows else ca.MX(-math.inf)
    lam_max = ca.mmax(ca.fabs(lam_a)) if has_rows else ca.MX(0.0)
    ctrl_viol = ca.mmax(ca.fabs(U) - umax)
    viol = ctrl_viol if slacked else ca.fmax(ctrl_viol, state_viol)
    return ca.Function(
        "pvreplay_rti_soft" if slacked else "pvreplay_rti",
        [mx0, mnu, mXp, mUp, mup],
        [ca.reshape(U, NU, N), X, cost, viol, ca.fmax(state_viol, 0.0), lam_max],
        ["x0", "nu_c", "X_guess", "U_guess", "u_prev"],
        ["U", "X", "cost", "viol", "xviol", "lam_max"],
    )
