"""NMPC: RTI against converged IPOPT, IPOPT against an independent scipy solve, bounds, yaw, failures,
soft state bounds (equal to the hard ones where those are feasible, recovery from outside them)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from scipy.optimize import minimize

from pvreplay.pipeline import nmpc as nmpc_mod
from pvreplay.pipeline.dynamics import DynamicsParams, rk4_step
from pvreplay.pipeline.nmpc import NMPC_SOLVERS, IpoptNmpc, NmpcParams, NmpcResult, RtiNmpc
from pvreplay.pipeline.nmpc_ocp import (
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
    solver: RtiNmpc | IpoptNmpc, ref: Callable[[int, float], np.ndarray] = servo_reference
) -> tuple[float, np.ndarray, list[NmpcResult]]:
    """Simulate the plant (the model, RK4) under the controller; returns cost, states, results."""
    solver.reset()
    x = np.array([0.0, 0.0, 3.0, 3.0, 0.0, 0.0, 0.0, 0.0])
    cost = 0.0
    states = [x]
    results = []
    for k in range(STEPS):
        nu_c = ref(k, x[2])
        res = solver.solve(x, nu_c)
        results.append(res)
        cost += stage_cost(x, res.u0, nu_c, P)
        x = rk4_step(x, res.u0, P.dt, P.dynamics)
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


def test_closed_loop_rti_matches_ipopt(loops: dict) -> None:
    cost_rti, states_rti, res_rti = loops["rti"]
    cost_ip, states_ip, res_ip = loops["ipopt"]
    assert all(r.status == "ok" for r in res_rti + res_ip)
    assert all(r.iterations == 1 for r in res_rti)
    assert abs(cost_rti - cost_ip) / cost_ip < 0.01
    # The reference keeps pushing up: the height bound is active in the predictions, the
    # bound on the vertical velocity reference too, and the plant never exceeds 4.5 m.
    assert max(r.x_pred[:, 2].max() for r in res_rti) > 4.5 - 1e-6
    assert max(r.u_pred[:, 2].max() for r in res_rti) > 2.0 - 1e-6
    for states in (states_rti, states_ip):
        assert states[:, 2].max() <= 4.5 + 1e-6
        assert states[:, 2].max() > 4.4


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


def _scipy_ocp(x0: np.ndarray, nu_c: np.ndarray, p: NmpcParams) -> tuple[float, np.ndarray]:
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
        return float(np.sum(Q * e * e) + np.sum(R * w.reshape(N, 4) ** 2))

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


@pytest.mark.parametrize(
    ("x0", "nu_c"),
    [
        (np.array([1.0, 2.0, 4.3, 0.5, 0.8, 0.2, 0.6, 0.3]), np.array([1.0, -0.3, 3.0, 2.5])),
        (np.array([0.0, 0.0, 0.2, -2.0, -0.5, 0.4, -1.0, -1.0]), np.array([-2.5, 0.5, -2.0, 0.4])),
    ],
)
def test_ipopt_solves_the_paper_ocp(ipopt: IpoptNmpc, x0: np.ndarray, nu_c: np.ndarray) -> None:
    ipopt.reset()
    res = ipopt.solve(x0, nu_c)
    ref_cost, ref_u = _scipy_ocp(x0, nu_c, P)
    assert res.status == "ok"
    assert res.cost == pytest.approx(ref_cost, rel=1e-5)
    np.testing.assert_allclose(res.u0, ref_u[0], atol=2e-3)
    # Both active: the height bound binds (first case) or the z >= 0 / vz bounds (second).
    assert constraint_violation(res.x_pred, res.u_pred, P) <= 1e-6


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
    for name in ("rti", "ipopt"):
        _, states_h, res_h = closed_loop(hard[name])
        _, states_s, res_s = loops[name]
        assert all(r.status == "ok" for r in res_h)
        u_h = np.array([r.u0 for r in res_h])
        u_s = np.array([r.u0 for r in res_s])
        np.testing.assert_allclose(u_s, u_h, atol=1e-6, rtol=0)
        np.testing.assert_allclose(states_s, states_h, atol=1e-6, rtol=0)

    hard_step = build_rti_step(PH, error_on_fail=False)
    soft_step = build_rti_step(P, error_on_fail=False, slacked=True)
    _, states, results = loops["rti"]
    Xp, Up = np.tile(states[0], (P.N + 1, 1)), np.zeros((P.N, 4))
    worst = 0.0
    for k in range(0, STEPS, 4):
        nu_c = servo_reference(k, states[k][2])
        if k > 0:
            Xp, Up = results[k - 1].x_pred, results[k - 1].u_pred
        args = (states[k], nu_c, Xp.T, Up.T)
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
        for k in range(STEPS):
            nu_c = servo_reference(k, x[2])
            res = solver.solve(x, nu_c)
            assert res.status == "ok"
            xw = x.copy()
            xw[3] = wrap_angle(x[3])
            total += stage_cost(x, res.u0, nu_c, P) + slack_penalty(np.vstack((xw, xw)), P)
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


def _scipy_soft_ocp(x0: np.ndarray, nu_c: np.ndarray, p: NmpcParams) -> float:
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
        return float(
            np.sum(Q * e * e)
            + np.sum(R * w[: 4 * N].reshape(N, 4) ** 2)
            + p.slack_l1 * s.sum()
            + p.slack_l2 * s @ s
        )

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


def test_ipopt_solves_the_soft_ocp(ipopt: IpoptNmpc) -> None:
    x0 = OUTSIDE["high"][0]
    nu_c = np.array([0.5, 0.0, 0.5, 0.1])
    ipopt.reset()
    res = ipopt.solve(x0, nu_c)
    assert res.status == "ok" and res.max_violation > 1.0
    assert soft_objective(res.x_pred, res.u_pred, nu_c, P) == pytest.approx(
        _scipy_soft_ocp(x0, nu_c, P), rel=1e-5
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
