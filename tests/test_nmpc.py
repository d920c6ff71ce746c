"""NMPC: RTI against converged IPOPT, IPOPT against an independent scipy solve, bounds, yaw, failures,
soft state bounds (equal to the hard ones where those are feasible, recovery from outside them),
the three input costs (the settled speed of each against a derivation), the warm-start shift."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from scipy.optimize import minimize

from pvreplay.pipeline import nmpc as nmpc_mod
from pvreplay.pipeline.dynamics import DynamicsParams, coriolis_matrix, rk4_step
from pvreplay.pipeline.nmpc import NMPC_SOLVERS, IpoptNmpc, NmpcParams, NmpcResult, RtiNmpc
from pvreplay.pipeline.nmpc_ocp import (
    INPUT_COSTS,
    constraint_violation,
    slack_penalty,
    soft_objective,
    stage_cost,
    state_violation,
    wrap_angle,
)
from pvreplay.pipeline.nmpc_rti import build_rti_step

P = NmpcParams()
PH = NmpcParams(soft_state_bounds=False)
STEPS = 200
WARMUP = 5


@pytest.fixture(scope="module")
def rti() -> RtiNmpc:
    return RtiNmpc(P)


@pytest.fixture(scope="module")
def rti_interp() -> RtiNmpc:
    return RtiNmpc(P, compiled=False)


@pytest.fixture(scope="module")
def ipopt() -> IpoptNmpc:
    return IpoptNmpc(P)


PARAMS = {c: P if c == P.input_cost else NmpcParams(input_cost=c) for c in INPUT_COSTS}
U_PREV = np.array([0.5, -0.2, 1.0, 0.3])
"""A previous control for the rate cost's single-call tests (arbitrary, inside the bounds)."""


@pytest.fixture(scope="module")
def ipopts(ipopt: IpoptNmpc) -> dict[str, IpoptNmpc]:
    return {c: ipopt if c == P.input_cost else IpoptNmpc(PARAMS[c]) for c in INPUT_COSTS}


@pytest.fixture(scope="module")
def rtis(rti: RtiNmpc) -> dict[str, RtiNmpc]:
    """The default is compiled; the others interpreted (same step, see the compiled/interpreted test)."""
    return {c: rti if c == P.input_cost else RtiNmpc(PARAMS[c], compiled=False) for c in INPUT_COSTS}


@pytest.fixture(scope="module")
def hard() -> dict[str, RtiNmpc | IpoptNmpc]:
    """The same solvers with hard state bounds (today's behaviour before soft bounds)."""
    return {"rti": RtiNmpc(PH), "rti_interp": RtiNmpc(PH, compiled=False), "ipopt": IpoptNmpc(PH)}


def servo_reference(k: int, z: float) -> np.ndarray:
    """A changing nu_c like the servo's: steps in vx and yaw rate, a sway, and vz = k2 tanh(eta_zd - z)
    with eta_zd = 5 m, which pushes the UAV against the 4.5 m bound (and vz, r beyond their bounds)."""
    t = k * P.dt
    vx = 1.0 if t < 5.0 else 0.3
    vy = 0.4 * math.sin(0.8 * t)
    vz = 10.0 * math.tanh(5.0 - z)
    wz = 0.8 * math.sin(0.5 * t) + (1.4 if 3.0 < t < 6.0 else 0.0)
    return np.array([vx, vy, vz, wz])


def closed_loop(
    solver: RtiNmpc | IpoptNmpc,
    ref: Callable[[int, float], np.ndarray] = servo_reference,
    *,
    steps: int = STEPS,
    interval: float | None = None,
) -> tuple[float, np.ndarray, list[NmpcResult]]:
    """Simulate the plant (the model, RK4) under the controller; returns cost, states, results.

    The control is held over ``interval`` (default the NMPC's ``dt``), and the solver is told
    that interval. The cost is each stage's, the input cost against the control applied
    before it (from rest: zero, the input holding zero velocity).
    """
    p = solver.params
    T = p.dt if interval is None else interval
    solver.reset()
    x = np.array([0.0, 0.0, 3.0, 3.0, 0.0, 0.0, 0.0, 0.0])
    u_prev = np.zeros(4)
    cost = 0.0
    states = [x]
    results = []
    for k in range(steps):
        nu_c = ref(k, x[2])
        res = solver.solve(x, nu_c, dt_since_last=None if k == 0 else interval)
        results.append(res)
        cost += stage_cost(x, res.u0, nu_c, p, u_prev)
        u_prev = res.u0
        x = rk4_step(x, res.u0, T, p.dynamics)
        states.append(x)
    return cost, np.array(states), results


@pytest.fixture(scope="module")
def loops(rti: RtiNmpc, ipopt: IpoptNmpc) -> dict[str, tuple[float, np.ndarray, list[NmpcResult]]]:
    return {"rti": closed_loop(rti), "ipopt": closed_loop(ipopt)}


def test_defaults_are_the_paper_values() -> None:
    assert (P.N, P.dt) == (10, 0.05)
    assert P.Q == (1.0,) * 4 and P.R == (1.4,) * 4
    assert P.u_max == (2.0, 2.0, 2.0, 1.5)
    assert P.x_max[2] == 4.5 and P.x_min[2] == 0.0 and P.x_max[3] == pytest.approx(math.pi)
    assert math.isinf(P.x_max[0]) and P.x_max[4:] == (2.0, 2.0, 2.0, 1.5)
    assert P.soft_state_bounds and P.slack_l1 > 263.0 and P.slack_l2 > 0.0
    assert P.input_cost == "rate" and INPUT_COSTS == ("rate", "steady_state", "absolute")
    assert set(NMPC_SOLVERS) == {"rti", "ipopt"}
    assert NMPC_SOLVERS["rti"] is RtiNmpc and NMPC_SOLVERS["ipopt"] is IpoptNmpc


def test_params_are_validated() -> None:
    with pytest.raises(ValueError, match="R"):
        NmpcParams(R=(1.0, 0.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="x_min"):
        NmpcParams(x_min=(0.0,) * 7)
    with pytest.raises(ValueError, match="N"):
        NmpcParams(N=0)
    with pytest.raises(ValueError, match="slack_l1"):
        NmpcParams(slack_l1=0.0)
    with pytest.raises(ValueError, match="slack_l2"):
        NmpcParams(slack_l2=math.nan)
    with pytest.raises(ValueError, match="input_cost"):
        NmpcParams(input_cost="du")


def test_closed_loop_rti_matches_ipopt(loops: dict) -> None:
    cost_rti, states_rti, res_rti = loops["rti"]
    cost_ip, states_ip, res_ip = loops["ipopt"]
    assert all(r.status == "ok" for r in res_rti + res_ip)
    assert all(r.iterations == 1 for r in res_rti)  # inside the bounds: the hard QP only
    assert abs(cost_rti - cost_ip) / cost_ip < 0.005
    # The reference keeps pushing up: the height bound is active in the predictions, the
    # bound on the vertical velocity reference too, and the plant never exceeds 4.5 m.
    assert max(r.x_pred[:, 2].max() for r in res_rti) > 4.5 - 1e-6
    assert max(r.u_pred[:, 2].max() for r in res_rti) > 2.0 - 1e-6
    # The plant climbs most (80 %) of the 1.5 m from its start to the bound, never past it.
    for states in (states_rti, states_ip):
        assert states[:, 2].max() <= 4.5 + 1e-6
        assert states[:, 2].max() > 3.0 + 0.8 * 1.5


def test_predictions_satisfy_the_bounds(loops: dict) -> None:
    for name in ("rti", "ipopt"):
        for r in loops[name][2]:
            assert r.x_pred.shape == (P.N + 1, 8) and r.u_pred.shape == (P.N, 4)
            assert constraint_violation(r.x_pred, r.u_pred, P) <= 1e-6
            assert r.max_violation == 0.0
            np.testing.assert_array_equal(r.u0, r.u_pred[0])
            assert r.cost >= 0.0 and r.solve_ms > 0.0


def test_rti_prediction_is_consistent_with_the_model(loops: dict) -> None:
    """The QP's linear prediction stays close to the nonlinear rollout of its own controls."""
    _, states, results = loops["rti"]
    for k in range(WARMUP, STEPS, 17):
        r = results[k]
        x = states[k].copy()
        np.testing.assert_allclose(r.x_pred[0, [0, 1, 2, 4, 5, 6, 7]], x[[0, 1, 2, 4, 5, 6, 7]], atol=1e-12)
        for j in range(P.N):
            x = rk4_step(x, r.u_pred[j], P.dt, P.dynamics)
        err = r.x_pred[-1] - x
        err[3] = (err[3] + math.pi) % (2 * math.pi) - math.pi
        assert np.max(np.abs(err)) < 0.05


def test_first_controls_agree_on_the_same_states(rti: RtiNmpc, ipopt: IpoptNmpc) -> None:
    rti.reset()
    ipopt.reset()
    x = np.array([0.0, 0.0, 3.0, 3.0, 0.0, 0.0, 0.0, 0.0])
    worst = 0.0
    for k in range(STEPS):
        nu_c = servo_reference(k, x[2])
        a = rti.solve(x, nu_c)
        b = ipopt.solve(x, nu_c)
        assert a.status == b.status == "ok"
        if k >= WARMUP:
            worst = max(worst, float(np.linalg.norm(a.u0 - b.u0) / np.linalg.norm(b.u0)))
        x = rk4_step(x, a.u0, P.dt, P.dynamics)
    assert worst < 0.05


def _oracle_input_residuals(u: np.ndarray, nu_c: np.ndarray, p: NmpcParams, u_prev: np.ndarray) -> np.ndarray:
    """``l_u`` of DESIGN step 7 written out (N, 4): ``u_k - u_{k-1}``, ``u_k - C(nu_c) nu_c`` or ``u_k``."""
    if p.input_cost == "rate":
        return u - np.vstack((u_prev, u[:-1]))
    if p.input_cost == "steady_state":
        return u - coriolis_matrix(nu_c, p.dynamics) @ nu_c
    assert p.input_cost == "absolute"
    return u


def _scipy_ocp(
    x0: np.ndarray, nu_c: np.ndarray, p: NmpcParams, u_prev: np.ndarray = U_PREV
) -> tuple[float, np.ndarray]:
    """The OCP of eq. mpc:5 in single shooting with scipy's SLSQP and the numpy model: independent truth."""
    N = p.N
    Q, R = np.array(p.Q), np.array(p.R)

    def rollout(w: np.ndarray) -> np.ndarray:
        xs = [x0]
        for k in range(N):
            xs.append(rk4_step(xs[-1], w[4 * k : 4 * k + 4], p.dt, p.dynamics))
        return np.array(xs)

    def cost(w: np.ndarray) -> float:
        e = rollout(w)[:, 4:8] - nu_c
        d = _oracle_input_residuals(w.reshape(N, 4), nu_c, p, u_prev)
        return float(np.sum(Q * e * e) + np.sum(R * d * d))

    lo = np.array(p.x_min)[[2, 4, 5, 6, 7]]
    hi = np.array(p.x_max)[[2, 4, 5, 6, 7]]

    def ineq(w: np.ndarray) -> np.ndarray:
        xs = rollout(w)[1:, [2, 4, 5, 6, 7]]
        return np.concatenate(((xs - lo).ravel(), (hi - xs).ravel()))

    umax = np.tile(p.u_max, N)
    sol = minimize(
        cost,
        np.zeros(4 * N),
        method="SLSQP",
        bounds=list(zip(-umax, umax, strict=True)),
        constraints=[{"type": "ineq", "fun": ineq}],
        options={"ftol": 1e-12, "maxiter": 300},
    )
    assert sol.success, sol.message
    return float(sol.fun), sol.x.reshape(N, 4)


@pytest.mark.parametrize("input_cost", INPUT_COSTS)
@pytest.mark.parametrize(
    ("x0", "nu_c"),
    [
        (np.array([1.0, 2.0, 4.3, 0.5, 0.8, 0.2, 0.6, 0.3]), np.array([1.0, -0.3, 3.0, 2.5])),
        (np.array([0.0, 0.0, 0.2, -2.0, -0.5, 0.4, -1.0, -1.0]), np.array([-2.5, 0.5, -2.0, 0.4])),
    ],
)
def test_ipopt_solves_the_paper_ocp(
    ipopts: dict[str, IpoptNmpc], rtis: dict[str, RtiNmpc], input_cost: str, x0: np.ndarray, nu_c: np.ndarray
) -> None:
    p = PARAMS[input_cost]
    ipopt = ipopts[input_cost]
    ipopt.reset()
    res = ipopt.solve(x0, nu_c, u_prev=U_PREV)
    ref_cost, ref_u = _scipy_ocp(x0, nu_c, p)
    assert res.status == "ok"
    assert res.cost == pytest.approx(ref_cost, rel=1e-5)
    np.testing.assert_allclose(res.u0, ref_u[0], atol=2e-3)
    # Both active: the height bound binds (first case) or the z >= 0 / vz bounds (second).
    assert constraint_violation(res.x_pred, res.u_pred, p) <= 1e-6
    # The RTI's QP has the same input cost: from IPOPT's solution as the guess, one more
    # iteration stays there (up to the guess' shift, which a zero interval avoids).
    rti = rtis[input_cost]
    rti.reset()
    rti.solve(x0, nu_c, u_prev=U_PREV)
    for _ in range(30):  # SQP iterations on the same problem: converge to IPOPT's solution
        it = rti.solve(x0, nu_c, u_prev=U_PREV, dt_since_last=0.0)
    assert it.status == "ok"
    np.testing.assert_allclose(it.u_pred, res.u_pred, atol=1e-5)
    assert it.cost == pytest.approx(res.cost, rel=1e-4)


@pytest.mark.parametrize("solver_name", ["rti", "ipopt"])
def test_yaw_near_pi_is_feasible_and_irrelevant(solver_name: str, rti: RtiNmpc, ipopt: IpoptNmpc) -> None:
    solver = rti if solver_name == "rti" else ipopt
    nu_c = np.array([0.5, 0.0, 0.0, 1.5])
    base = np.array([0.0, 0.0, 3.0, 0.0, 0.3, 0.0, 0.0, 1.4])
    solver.reset()
    ref = solver.solve(base, nu_c)
    for psi in (math.pi - 0.01, -math.pi + 0.01, 7.0, -20.0):
        solver.reset()
        x0 = base.copy()
        x0[3] = psi
        res = solver.solve(x0, nu_c)
        assert res.status == "ok"
        np.testing.assert_allclose(res.u_pred, ref.u_pred, atol=1e-6)
        assert np.all(res.x_pred[:, 3] >= -math.pi) and np.all(res.x_pred[:, 3] < math.pi)
        assert res.x_pred[0, 3] == pytest.approx((psi + math.pi) % (2 * math.pi) - math.pi)
        # Turning through +-pi with the yaw-rate at its bound: still ok, and the ground-track
        # of the prediction is continuous (no 2 pi jump in the linearised x, y).
        step = np.linalg.norm(np.diff(res.x_pred[:, :2], axis=0), axis=1)
        assert step.max() < 0.1


def test_long_turn_stays_ok(rti: RtiNmpc) -> None:
    """Many turns at the yaw-rate bound: the warm start crosses +-pi again and again."""
    rti.reset()
    x = np.array([0.0, 0.0, 3.0, 3.0, 0.5, 0.0, 0.0, 0.0])
    nu_c = np.array([0.5, 0.0, 0.0, 3.0])
    wraps = 0
    for _ in range(150):
        res = rti.solve(x, nu_c)
        assert res.status == "ok"
        assert np.linalg.norm(np.diff(res.x_pred[:, :2], axis=0), axis=1).max() < 0.1
        x = rk4_step(x, res.u0, P.dt, P.dynamics)
        if x[3] >= math.pi:
            wraps += 1
        x[3] = (x[3] + math.pi) % (2 * math.pi) - math.pi
    assert wraps >= 2
    assert 1.0 < x[7] <= 1.5 + 1e-6


@pytest.mark.parametrize("solver_name", ["rti", "rti_interp", "ipopt"])
def test_failures_return_a_status(
    solver_name: str, hard: dict[str, RtiNmpc | IpoptNmpc], capfd: pytest.CaptureFixture[str]
) -> None:
    """Hard state bounds: NaN inputs and states outside the bounds fail with the shifted solution."""
    solver = hard[solver_name]
    solver.reset()
    nu_c = np.array([0.5, 0.0, 0.2, 0.1])
    bad = np.array([0.0, 0.0, np.nan, 0.0, 0.0, 0.0, 0.0, 0.0])
    res = solver.solve(bad, nu_c)
    assert res.status == "solver_fail" and res.iterations == 0 and math.isnan(res.cost)
    assert math.isnan(res.max_violation)
    np.testing.assert_array_equal(res.u0, np.zeros(4))

    good = np.array([0.0, 0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    ok = solver.solve(good, nu_c)
    assert ok.status == "ok" and ok.max_violation == 0.0
    # NaN in the reference, then an infeasible state (6 m high, cannot get below 4.5 m in
    # one step; then 3 m/s forward, beyond the 2 m/s bound): the shifted previous solution.
    res = solver.solve(good, np.array([np.nan, 0.0, 0.0, 0.0]))
    assert res.status == "solver_fail"
    np.testing.assert_allclose(res.u0, ok.u_pred[1])
    high = good.copy()
    high[2] = 6.0
    res = solver.solve(high, nu_c)
    assert res.status == "solver_fail"
    np.testing.assert_allclose(res.u0, ok.u_pred[2])
    fast = good.copy()
    fast[4] = 3.0
    assert solver.solve(fast, nu_c).status == "solver_fail"
    # ... and the next feasible call recovers.
    again = solver.solve(good, nu_c)
    assert again.status == "ok"
    assert constraint_violation(again.x_pred, again.u_pred, PH) <= 1e-6
    assert capfd.readouterr().out == ""  # failures are quiet: no solver dumps on stdout


@pytest.mark.parametrize("solver_name", ["rti", "rti_interp", "ipopt"])
def test_soft_solvers_still_fail_on_nan(
    solver_name: str, rti: RtiNmpc, rti_interp: RtiNmpc, ipopt: IpoptNmpc, capfd: pytest.CaptureFixture[str]
) -> None:
    solver = {"rti": rti, "rti_interp": rti_interp, "ipopt": ipopt}[solver_name]
    solver.reset()
    nu_c = np.array([0.5, 0.0, 0.2, 0.1])
    good = np.array([0.0, 0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    ok = solver.solve(good, nu_c)
    assert ok.status == "ok"
    res = solver.solve(good, np.array([0.0, np.inf, 0.0, 0.0]))
    assert res.status == "solver_fail" and math.isnan(res.max_violation)
    np.testing.assert_allclose(res.u0, ok.u_pred[1])
    # Out of the bounds is no failure with soft bounds, and prints nothing either.
    high = good.copy()
    high[2] = 6.0
    assert solver.solve(high, nu_c).status == "ok"
    assert capfd.readouterr().out == ""


def test_soft_bounds_equal_hard_bounds_where_feasible(
    loops: dict, hard: dict[str, RtiNmpc | IpoptNmpc]
) -> None:
    """Exact penalty: on the closed loop (height and vz bounds active) soft == hard.

    IPOPT solves two different NLPs (slack variables and rows against bounded states). For
    the RTI the slacked QP itself (90 variables, which the solver only runs when the hard
    QP does not certify itself) is solved on every visited (state, warm start) and must
    give the hard QP's controls.
    """
    # IPOPT stops at a KKT error of 1e-8; how far that leaves the controls from the exact
    # solution scales with the inverse curvature. The rate cost's smallest input-cost
    # eigenvalue is 2 R (2 - 2 cos(pi / (2N + 1))) = 0.06, 45 times below the absolute
    # cost's 2 R, for which 1e-6 held: 1e-5 for IPOPT. The RTI's certified QP is exact.
    lam_min = 2 * P.R[0] * (2 - 2 * math.cos(math.pi / (2 * P.N + 1)))
    assert 2 * P.R[0] / lam_min < 50
    for name, tol in (("rti", 1e-6), ("ipopt", 1e-5)):
        _, states_h, res_h = closed_loop(hard[name])
        _, states_s, res_s = loops[name]
        assert all(r.status == "ok" for r in res_h)
        u_h = np.array([r.u0 for r in res_h])
        u_s = np.array([r.u0 for r in res_s])
        np.testing.assert_allclose(u_s, u_h, atol=tol, rtol=0, err_msg=name)
        np.testing.assert_allclose(states_s, states_h, atol=tol, rtol=0, err_msg=name)

    hard_step = build_rti_step(PH, error_on_fail=False)
    soft_step = build_rti_step(P, error_on_fail=False, slacked=True)
    _, states, results = loops["rti"]
    Xg, Ug, u_prev = np.tile(states[0], (P.N + 1, 1)), np.zeros((P.N, 4)), np.zeros(4)
    worst = 0.0
    for k in range(0, STEPS, 4):
        nu_c = servo_reference(k, states[k][2])
        if k > 0:  # the previous solution shifted by one step, as the solver does
            prev = results[k - 1]
            Xg = np.vstack((prev.x_pred[1:], prev.x_pred[-1:]))
            Ug = np.vstack((prev.u_pred[1:], prev.u_pred[-1:]))
            Xg[:, 3] = np.unwrap(np.concatenate(([states[k][3]], Xg[:, 3])))[1:]
            u_prev = prev.u0
        args = (states[k], nu_c, Xg.T, Ug.T, u_prev)
        uh, us = np.array(hard_step(*args)[0]), np.array(soft_step(*args)[0])
        worst = max(worst, float(np.max(np.abs(uh - us))))
    assert worst < 1e-6


def _neutral(k: int, z: float) -> np.ndarray:
    """Forward flight at constant height rate 0: only the soft bounds ask to come back."""
    return np.array([0.5, 0.0, 0.0, 0.1])


OUTSIDE = {
    "high": (np.array([0.0, 0.0, 6.0, 0.5, 0.3, 0.0, 0.0, 0.0]), 2, -1.0),
    "fast": (np.array([0.0, 0.0, 3.0, 0.5, 2.5, 0.0, 0.0, 0.0]), 4, -1.0),
}
"""A start outside the bounds, the violated component and the sign that reduces it."""


@pytest.mark.parametrize("case", sorted(OUTSIDE))
@pytest.mark.parametrize("solver_name", ["rti", "rti_interp", "ipopt"])
def test_start_outside_the_bounds_comes_back(
    case: str, solver_name: str, rti: RtiNmpc, rti_interp: RtiNmpc, ipopt: IpoptNmpc
) -> None:
    solver = {"rti": rti, "rti_interp": rti_interp, "ipopt": ipopt}[solver_name]
    x0, comp, sign = OUTSIDE[case]
    solver.reset()
    first = solver.solve(x0, _neutral(0, x0[2]))
    assert first.status == "ok"
    # The reported violation is the prediction's, computed here independently.
    assert first.max_violation > 0.1
    assert first.max_violation == pytest.approx(state_violation(first.x_pred, P), abs=1e-9)
    assert np.all(np.abs(first.u_pred) <= np.array(P.u_max) + 1e-6)  # control bounds stay hard
    # Command towards the bounds: down (w_ref < 0) when high, slower (u_ref < u) when fast.
    if case == "high":
        assert -2.0 - 1e-6 <= first.u0[2] < -1.0
    else:
        assert first.u0[0] < 2.0
    viol = [state_violation(np.vstack((x0, x0)), P)]
    x = x0.copy()
    back = None
    for k in range(100):
        res = solver.solve(x, _neutral(k, x[2]))
        assert res.status == "ok"
        x = rk4_step(x, res.u0, P.dt, P.dynamics)
        xw = x.copy()
        xw[3] = wrap_angle(x[3])
        viol.append(state_violation(np.vstack((xw, xw)), P))
        if back is None and viol[-1] <= 1e-6:
            back = k + 1
    # Monotone decrease of the plant's violation, back inside within 1.5 s, and it stays there.
    assert back is not None and back * P.dt <= 1.5
    assert np.all(np.diff(viol[: back + 1]) < 0.0)
    assert max(viol[back:]) <= 1e-6
    assert res.max_violation == 0.0
    assert sign * (x[comp] - x0[comp]) > 0


@pytest.mark.parametrize("x0", [OUTSIDE["high"][0], np.array([0.0, 0.0, 6.0, 3.0, 2.3, -2.2, 0.0, 1.7])])
def test_rti_matches_ipopt_on_the_soft_problem(
    rti: RtiNmpc, ipopt: IpoptNmpc, hard: dict[str, RtiNmpc | IpoptNmpc], x0: np.ndarray
) -> None:
    """Closed loop from outside the bounds: soft objective (stage cost + penalty) within 1 %."""
    costs = {}
    for name, solver in (("rti", rti), ("ipopt", ipopt)):
        solver.reset()
        x = x0.copy()
        total = 0.0
        u_prev = coriolis_matrix(x0[4:8], P.dynamics) @ x0[4:8]  # the solver's first u_{-1}
        for k in range(STEPS):
            nu_c = servo_reference(k, x[2])
            res = solver.solve(x, nu_c)
            assert res.status == "ok"
            if solver is rti:  # a violating prediction can only come from the slacked re-solve
                assert res.iterations in (1, 2) and (res.max_violation == 0.0 or res.iterations == 2)
            xw = x.copy()
            xw[3] = wrap_angle(x[3])
            total += stage_cost(x, res.u0, nu_c, P, u_prev) + slack_penalty(np.vstack((xw, xw)), P)
            u_prev = res.u0
            x = rk4_step(x, res.u0, P.dt, P.dynamics)
        costs[name] = total
    assert abs(costs["rti"] - costs["ipopt"]) / costs["ipopt"] < 0.01
    # Hard bounds: that start is infeasible.
    for name in ("rti", "ipopt"):
        hard[name].reset()
        assert hard[name].solve(x0, servo_reference(0, x0[2])).status == "solver_fail"


def _central_jacobian(f: Callable[[np.ndarray], np.ndarray], w: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central differences: SLSQP's default forward differences are too coarse for its line search
    on this badly scaled problem (the slack penalty dwarfs the tracking cost)."""
    cols = []
    for i in range(w.size):
        e = np.zeros_like(w)
        e[i] = h
        cols.append((np.atleast_1d(f(w + e)) - np.atleast_1d(f(w - e))) / (2 * h))
    return np.stack(cols, axis=-1)


def _scipy_soft_ocp(x0: np.ndarray, nu_c: np.ndarray, p: NmpcParams, u_prev: np.ndarray = U_PREV) -> float:
    """The soft OCP in single shooting with explicit slacks, scipy's SLSQP and the numpy model.

    SLSQP may stop on "Positive directional derivative for linesearch" (exit mode 8) short of the
    optimum, depending on the scipy release and BLAS; it is restarted from where it stopped until the
    objective no longer moves; the final slacks are those the inputs need (a feasible point).
    """
    N = p.N
    Q, R = np.array(p.Q), np.array(p.R)
    rows = [2, 4, 5, 6, 7]
    lo, hi = np.array(p.x_min)[rows], np.array(p.x_max)[rows]
    nS = N * len(rows)

    def rollout(w: np.ndarray) -> np.ndarray:
        xs = [x0]
        for k in range(N):
            xs.append(rk4_step(xs[-1], w[4 * k : 4 * k + 4], p.dt, p.dynamics))
        return np.array(xs)

    def cost(w: np.ndarray) -> float:
        e = rollout(w)[:, 4:8] - nu_c
        s = w[4 * N :]
        d = _oracle_input_residuals(w[: 4 * N].reshape(N, 4), nu_c, p, u_prev)
        return float(np.sum(Q * e * e) + np.sum(R * d * d) + p.slack_l1 * s.sum() + p.slack_l2 * s @ s)

    def ineq(w: np.ndarray) -> np.ndarray:
        xs = rollout(w)[1:, rows].ravel()
        s = w[4 * N :]
        return np.concatenate((xs + s - np.tile(lo, N), np.tile(hi, N) - xs + s))

    umax = np.tile(p.u_max, N)
    bounds = list(zip(-umax, umax, strict=True)) + [(0.0, None)] * nS
    w = np.concatenate((np.zeros(4 * N), np.full(nS, 2.0)))
    best = math.inf
    for _ in range(20):
        sol = minimize(
            cost, w, method="SLSQP", jac=lambda v: _central_jacobian(cost, v)[0], bounds=bounds,
            constraints=[{"type": "ineq", "fun": ineq, "jac": lambda v: _central_jacobian(ineq, v)}],
            options={"ftol": 1e-12, "maxiter": 500},
        )  # fmt: skip
        assert sol.success or sol.status == 8, sol.message
        w = sol.x
        if abs(best - sol.fun) <= 1e-10 * abs(sol.fun):
            break
        best = float(sol.fun)
    # SLSQP tolerates a small constraint violation: charge the slacks the final inputs really need
    xs = rollout(w)[1:, rows]
    w[4 * N :] = np.maximum(0.0, np.maximum(xs - hi, lo - xs)).ravel()
    return float(cost(w))


@pytest.mark.parametrize("input_cost", INPUT_COSTS)
def test_ipopt_solves_the_soft_ocp(ipopts: dict[str, IpoptNmpc], input_cost: str) -> None:
    p = PARAMS[input_cost]
    ipopt = ipopts[input_cost]
    x0 = OUTSIDE["high"][0]
    nu_c = np.array([0.5, 0.0, 0.5, 0.1])
    ipopt.reset()
    res = ipopt.solve(x0, nu_c, u_prev=U_PREV)
    assert res.status == "ok" and res.max_violation > 1.0
    assert soft_objective(res.x_pred, res.u_pred, nu_c, p, U_PREV) == pytest.approx(
        _scipy_soft_ocp(x0, nu_c, p), rel=1e-5
    )


def test_wrong_shapes_are_usage_errors(rti: RtiNmpc) -> None:
    with pytest.raises(ValueError):
        rti.solve(np.zeros(6), np.zeros(4))


def test_compiled_and_interpreted_agree(rti: RtiNmpc, rti_interp: RtiNmpc) -> None:
    if not rti.is_compiled:
        pytest.skip("no C compiler here: only the interpreted step exists")
    interp = rti_interp
    assert not interp.is_compiled
    rti.reset()
    interp.reset()
    x = np.array([0.0, 0.0, 4.2, 1.0, 0.2, 0.0, 0.5, 0.0])
    for k in range(30):
        nu_c = servo_reference(k, x[2])
        a = rti.solve(x, nu_c)
        b = interp.solve(x, nu_c)
        np.testing.assert_allclose(a.u_pred, b.u_pred, atol=1e-9)
        np.testing.assert_allclose(a.x_pred, b.x_pred, atol=1e-9)
        x = rk4_step(x, a.u0, P.dt, P.dynamics)


def test_no_compiler_falls_back_to_interpreted(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CC", "/nonexistent/gcc")
    monkeypatch.setattr(nmpc_mod, "_NATIVE_CACHE", {})
    solver = RtiNmpc(P)
    assert not solver.is_compiled
    assert solver.solve(np.array([0, 0, 3.0, 0, 0, 0, 0, 0]), np.array([0.5, 0, 0, 0])).status == "ok"
    monkeypatch.setattr(nmpc_mod, "_NATIVE_CACHE", {})
    with pytest.raises(RuntimeError, match="compiled"):
        RtiNmpc(P, compiled=True)


def test_offsets_and_other_weights(ipopt: IpoptNmpc) -> None:
    """Non-default model (a, b != 0 couple yaw rate into u, v) and weights: RTI still tracks IPOPT."""
    p = NmpcParams(Q=(2.0, 1.0, 1.0, 0.5), R=(1.0, 1.0, 2.0, 1.0), dynamics=DynamicsParams(a=0.15, b=-0.1))
    rti = RtiNmpc(p, compiled=False)
    ip = IpoptNmpc(p)
    x = np.array([0.0, 0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    worst = 0.0
    for k in range(60):
        nu_c = np.array([0.8, 0.2 * math.sin(0.2 * k), 0.3, 1.0 * math.cos(0.1 * k)])
        a = rti.solve(x, nu_c)
        b = ip.solve(x, nu_c)
        assert a.status == b.status == "ok"
        if k >= WARMUP:
            worst = max(worst, float(np.linalg.norm(a.u0 - b.u0) / np.linalg.norm(b.u0)))
        x = rk4_step(x, a.u0, p.dt, p.dynamics)
    assert worst < 0.05


# -- input costs -----------------------------------------------------------------------------------

HOLD = np.array([1.0, 0.0, 0.0, 0.0])
"""``nu_c`` of the input-cost targets: 1 m/s forward, held (DESIGN step 7 / issue 10)."""


def _hold(k: int, z: float) -> np.ndarray:
    return HOLD


def absolute_settled_gain(p: NmpcParams) -> float:
    """Settled forward speed per unit of held ``nu_c`` under the ``absolute`` input cost, derived.

    At ``v = w = r = 0`` the forward channel of the model is linear and decoupled
    (``X1 u_dot = u_ref - X10 u``), so one RK4 step is ``v+ = a v + b u`` (a and b read off
    the numpy model, exactly, by linearity). The unconstrained OCP over it,
    ``min sum_k Q (c - v_k)^2 + R u_k^2``, is a least-squares problem whose first control is
    affine, ``u_0 = k_c c - k_v v_0``; the closed loop rests where ``v = a v + b u_0(v)``:
    ``v / c = b k_c / (1 - a + b k_v)``. The fixed point does not depend on how long each
    control is held (RK4 keeps the equilibria ``u = X10 v`` exactly). For an infinite
    horizon it would be ``1 / (1 + R X10^2)``; the short horizon settles lower.
    """
    N, q, r = p.N, p.Q[0], p.R[0]
    zero = np.zeros(8)
    one_v = zero.copy()
    one_v[4] = 1.0
    a = rk4_step(one_v, np.zeros(4), p.dt, p.dynamics)[4]
    b = rk4_step(zero, np.array([1.0, 0.0, 0.0, 0.0]), p.dt, p.dynamics)[4]
    phi = a ** np.arange(N + 1)  # v_k = phi_k v_0 + (gam u)_k
    gam = np.array([[a ** (k - 1 - j) * b if j < k else 0.0 for j in range(N)] for k in range(N + 1)])
    K = np.linalg.solve(q * gam.T @ gam + r * np.eye(N), q * gam.T)  # u = K (c - phi v_0)
    k_c, k_v = K[0].sum(), K[0] @ phi
    return float(b * k_c / (1.0 - a + b * k_v))


def test_absolute_gain_derivation_is_consistent() -> None:
    """The derivation against its own limits: below the infinite-horizon value, and DESIGN's 'about 0.43'."""
    g = absolute_settled_gain(P)
    x10, r = P.dynamics.X[9], P.R[0]
    assert g < 1.0 / (1.0 + r * x10**2)
    assert g == pytest.approx(0.43, abs=0.01)
    assert absolute_settled_gain(NmpcParams(N=400)) == pytest.approx(1.0 / (1.0 + r * x10**2), rel=1e-3)


@pytest.fixture(scope="module")
def hold_loops(
    rtis: dict[str, RtiNmpc], ipopts: dict[str, IpoptNmpc]
) -> dict[tuple[str, str], tuple[float, np.ndarray, list[NmpcResult]]]:
    """``nu_c = (1, 0, 0, 0)`` held for 10 s from hover, per input cost and solver."""
    return {
        (c, name): closed_loop(solver[c], _hold)
        for c in INPUT_COSTS
        for name, solver in (("rti", rtis), ("ipopt", ipopts))
    }


@pytest.mark.parametrize("input_cost", INPUT_COSTS)
def test_rti_matches_ipopt_per_input_cost(hold_loops: dict, input_cost: str) -> None:
    """DESIGN target: the RTI's closed-loop cost within 0.5 % of IPOPT's, for each input cost."""
    cost_rti, _, res_rti = hold_loops[(input_cost, "rti")]
    cost_ip, _, res_ip = hold_loops[(input_cost, "ipopt")]
    assert all(r.status == "ok" for r in res_rti + res_ip)
    assert abs(cost_rti - cost_ip) / cost_ip < 0.005


@pytest.mark.parametrize("input_cost", INPUT_COSTS)
@pytest.mark.parametrize("solver_name", ["rti", "ipopt"])
def test_settled_forward_speed(hold_loops: dict, input_cost: str, solver_name: str) -> None:
    """rate and steady_state settle at >= 0.97 m/s (issue 10's target); absolute at the derived bias."""
    _, states, _ = hold_loops[(input_cost, solver_name)]
    late = states[-STEPS // 4 :, 4]  # the last 2.5 s
    assert np.ptp(late) < 1e-3  # settled
    if input_cost == "absolute":
        assert late[-1] == pytest.approx(absolute_settled_gain(P) * HOLD[0], abs=2e-3)
    else:
        assert late[-1] >= 0.97
    np.testing.assert_allclose(states[-1, [5, 6, 7]], 0.0, atol=1e-6)  # nothing else moves


@pytest.mark.parametrize("input_cost", INPUT_COSTS)
def test_rti_matches_ipopt_on_the_servo_reference(
    rtis: dict[str, RtiNmpc], ipopts: dict[str, IpoptNmpc], loops: dict, input_cost: str
) -> None:
    """The changing, bound-pushing reference too: within 0.5 % for each input cost."""
    if input_cost == P.input_cost:
        (cost_rti, _, _), (cost_ip, _, _) = loops["rti"], loops["ipopt"]
    else:
        cost_rti, _, _ = closed_loop(rtis[input_cost])
        cost_ip, _, _ = closed_loop(ipopts[input_cost])
    assert abs(cost_rti - cost_ip) / cost_ip < 0.005


def test_rate_cost_uses_the_previous_control(ipopt: IpoptNmpc) -> None:
    """u_{-1}: the last output; a given u_prev; after forget_input or reset, C(nu) nu of the measured nu.

    IPOPT converges, so two calls with the same (x0, nu_c, u_{-1}) agree whatever the warm start.
    """
    nu_c = np.array([0.8, 0.1, 0.0, 0.2])
    x1 = np.array([0.0, 0.0, 3.0, 0.0, 0.4, 0.1, 0.0, 0.1])
    x2 = np.array([0.02, 0.0, 3.0, 0.005, 0.45, 0.1, 0.0, 0.12])
    u_ss2 = coriolis_matrix(x2[4:8], P.dynamics) @ x2[4:8]

    def explicit(x: np.ndarray, u_prev: np.ndarray) -> NmpcResult:
        ipopt.reset()
        return ipopt.solve(x, nu_c, u_prev=u_prev)

    ipopt.reset()
    first = ipopt.solve(x1, nu_c)
    x1_ss = coriolis_matrix(x1[4:8], P.dynamics) @ x1[4:8]
    np.testing.assert_allclose(first.u_pred, explicit(x1, x1_ss).u_pred, atol=1e-6)  # first frame

    ipopt.reset()
    a = ipopt.solve(x1, nu_c)
    b = ipopt.solve(x2, nu_c)  # u_{-1} = a.u0
    np.testing.assert_allclose(b.u_pred, explicit(x2, a.u0).u_pred, atol=1e-6)
    ipopt.reset()
    ipopt.solve(x1, nu_c)
    ipopt.forget_input()  # a frame without control
    c = ipopt.solve(x2, nu_c)
    np.testing.assert_allclose(c.u_pred, explicit(x2, u_ss2).u_pred, atol=1e-6)
    # The three differ, so each comparison above could fail.
    assert np.abs(b.u0 - c.u0).max() > 1e-3
    given = ipopt.solve(x2, nu_c, u_prev=np.zeros(4))
    np.testing.assert_allclose(given.u_pred, explicit(x2, np.zeros(4)).u_pred, atol=1e-6)
    assert np.abs(given.u0 - c.u0).max() > 1e-3


@pytest.mark.parametrize("input_cost", INPUT_COSTS)
def test_steady_state_input_holds_the_command(input_cost: str) -> None:
    """At nu = nu_c with u_{-1} = u_ss = C(nu_c) nu_c, rate and steady_state stay there; absolute does not."""
    p = PARAMS[input_cost]
    nu_c = np.array([0.7, -0.2, 0.3, 0.4])
    x = np.concatenate(([0.0, 0.0, 3.0, 0.0], nu_c))
    u_ss = coriolis_matrix(nu_c, p.dynamics) @ nu_c
    np.testing.assert_allclose(rk4_step(x, u_ss, p.dt, p.dynamics)[4:8], nu_c, atol=1e-12)  # it holds nu_c
    # One RTI from a cold guess is one Gauss-Newton step of the nonlinear OCP; iterated at the
    # same state (no shift) it converges to the OCP's solution, as IPOPT does.
    rti = RtiNmpc(p, compiled=False)
    for _ in range(20):
        res = rti.solve(x, nu_c, u_prev=u_ss, dt_since_last=0.0)
        assert res.status == "ok"
    ipopt = IpoptNmpc(p).solve(x, nu_c, u_prev=u_ss)
    assert ipopt.status == "ok"
    for r in (res, ipopt):
        if input_cost == "absolute":
            assert np.abs(r.u0 - u_ss).max() > 0.05
        else:
            np.testing.assert_allclose(r.u_pred, np.tile(u_ss, (p.N, 1)), atol=1e-6)
            assert r.cost == pytest.approx(0.0, abs=1e-10)


# -- iterations, IPOPT's status, the warm-start shift ----------------------------------------------


def test_iterations_count_the_slacked_resolve(rti: RtiNmpc, hard: dict[str, RtiNmpc | IpoptNmpc]) -> None:
    """Outside the bounds the hard QP is infeasible and the slacked one is solved too: two QPs."""
    x_out = OUTSIDE["high"][0]
    x_in = np.array([0.0, 0.0, 3.0, 0.5, 0.3, 0.0, 0.0, 0.0])
    rti.reset()
    out = rti.solve(x_out, _neutral(0, 6.0))
    assert out.status == "ok" and out.max_violation > 0.0 and out.iterations == 2
    rti.reset()
    inside = rti.solve(x_in, _neutral(0, 3.0))
    assert inside.status == "ok" and inside.iterations == 1
    h = hard["rti"]
    h.reset()
    assert h.solve(x_in, _neutral(0, 3.0)).iterations == 1
    assert h.solve(x_out, _neutral(0, 6.0)).iterations == 0  # infeasible: nothing solved


def test_ipopt_counts_only_solve_succeeded() -> None:
    """An acceptable-level or iteration-limited stop is no converged solve."""
    x0 = np.array([1.0, 2.0, 4.3, 0.5, 0.8, 0.2, 0.6, 0.3])
    nu_c = np.array([1.0, -0.3, 3.0, 2.5])
    # A tolerance nothing reaches, with an acceptable level everything reaches after one iteration.
    acceptable = IpoptNmpc(P, tol=1e-30, ipopt_options={"acceptable_tol": 1e30, "acceptable_iter": 1,
                                                          "acceptable_constr_viol_tol": 1e30,
                                                          "acceptable_dual_inf_tol": 1e30,
                                                          "acceptable_compl_inf_tol": 1e30})  # fmt: skip
    res = acceptable.solve(x0, nu_c)
    stats = acceptable._solver.stats()
    assert stats["return_status"] == "Solved_To_Acceptable_Level" and stats["success"]
    assert res.status == "solver_fail" and math.isnan(res.cost)
    limited = IpoptNmpc(P, ipopt_options={"max_iter": 1})
    res = limited.solve(x0, nu_c)
    assert limited._solver.stats()["return_status"] == "Maximum_Iterations_Exceeded"
    assert res.status == "solver_fail"
    assert IpoptNmpc(P).solve(x0, nu_c).status == "ok"


def test_warm_start_shifts_by_the_real_interval(rti: RtiNmpc) -> None:
    """The guess is the previous prediction sampled dt_since_last later (np.interp per component)."""
    captured: list[tuple[np.ndarray, np.ndarray]] = []
    step = rti._hard

    def spy(x: np.ndarray, nu: np.ndarray, Xg: np.ndarray, Ug: np.ndarray, up: np.ndarray):  # type: ignore[no-untyped-def]
        captured.append((Xg.copy(), Ug.copy()))
        return step(x, nu, Xg, Ug, up)

    rti.reset()
    x = np.array([0.0, 0.0, 3.0, 0.2, 0.3, 0.1, 0.2, 0.4])
    nu_c = np.array([1.0, 0.3, -0.2, 0.6])
    prev = rti.solve(x, nu_c)
    X_prev = prev.x_pred.copy()
    X_prev[:, 3] = np.unwrap(X_prev[:, 3])
    t_x = np.arange(P.N + 1) * P.dt
    t_u = np.arange(P.N) * P.dt
    rti._hard = spy  # type: ignore[assignment]
    try:
        for since in (0.05, 1.0 / 15.0, 0.02, 0.3, 2.0):
            rti._ws.store(X_prev.copy(), prev.u_pred.copy())
            rti._ws.u_last = prev.u0
            assert rti.solve(x, nu_c, dt_since_last=since).status == "ok"
            Xg, Ug = captured[-1]
            for i in (0, 1, 2, 4, 5, 6, 7):
                np.testing.assert_allclose(Xg[:, i], np.interp(t_x + since, t_x, X_prev[:, i]), atol=1e-12)
            for i in range(4):
                np.testing.assert_allclose(
                    Ug[:, i], np.interp(t_u + since, t_u, prev.u_pred[:, i]), atol=1e-12
                )
    finally:
        rti._hard = step
    # 1/15 s is not one step: the guess differs from the one-step shift.
    assert np.abs(captured[1][0] - captured[0][0]).max() > 1e-3


def test_closed_loop_at_the_camera_rate(rti: RtiNmpc, ipopt: IpoptNmpc) -> None:
    """Controls held 1/15 s (the simulator's frame rate) and told so: the RTI still within 0.5 % of IPOPT."""
    T = 1.0 / 15.0
    cost_rti, _, res_rti = closed_loop(rti, steps=150, interval=T)
    cost_ip, _, res_ip = closed_loop(ipopt, steps=150, interval=T)
    assert all(r.status == "ok" for r in res_rti + res_ip)
    assert abs(cost_rti - cost_ip) / cost_ip < 0.005
