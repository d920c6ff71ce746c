"""NMPC speed: RTI (compiled and interpreted) against converged IPOPT on one closed-loop sequence.

Each controller flies the same 200-step closed loop (plant = the model under RK4) under a
servo-like reference that includes eta_zd = 5 m, so the 4.5 m height bound and the vz
bound are active. Reported: median milliseconds per call, the IPOPT/RTI ratio, the gap of
the closed-loop costs, and a per-stage split of the compiled RTI call (linearise + condense
alone, the whole native step, Python around it).

Soft state bounds (the default): the same loop with hard bounds as the baseline
(``rti_hard_ms``), the slacked QP timed alone on the same calls (``rti_stages``: what an
RTI that always solved it would cost), and a second scenario, ``outside``, that starts
6 m high at 2.3 m/s forward, -2.2 m/s sideways and 1.7 rad/s yaw rate (all beyond their
bounds): RTI and IPOPT per-call medians, the median of the RTI calls whose prediction
violates the bounds (they solve the slacked QP), and the gap of the closed-loop soft
objectives (stage cost + slack penalty of the plant state).

Input costs (``nmpc.input_cost``, ``input_costs`` in the output): per option, the compiled
RTI and IPOPT on the servo-like loop (median ms per call, ratio, closed-loop cost gap) and
on ``nu_c = (1, 0, 0, 0)`` held from hover (cost gap and the settled forward speed; the
targets are >= 0.97 m/s for ``rate`` and ``steady_state``, the gap within 0.5 %).
The stage cost of every loop is that of the solver's own input cost, against the control
applied before it.

    .venv/bin/python benchmarks/bench_nmpc.py [--json] [--repeats 3] [--steps 200]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from typing import Any

import numpy as np

from pvreplay.pipeline.dynamics import rk4_step
from pvreplay.pipeline.nmpc import IpoptNmpc, NmpcParams, RtiNmpc
from pvreplay.pipeline.nmpc_ocp import INPUT_COSTS, slack_penalty, stage_cost, steady_state_input, wrap_angle

P = NmpcParams()
PH = NmpcParams(soft_state_bounds=False)
X0 = np.array([0.0, 0.0, 3.0, 3.0, 0.0, 0.0, 0.0, 0.0])
X0_OUTSIDE = np.array([0.0, 0.0, 6.0, 3.0, 2.3, -2.2, 0.0, 1.7])


def reference(k: int, z: float) -> np.ndarray:
    """Steps in vx and yaw rate, a sway in vy, vz = k2 tanh(eta_zd - z) with eta_zd = 5 m."""
    t = k * P.dt
    vx = 1.0 if t < 5.0 else 0.3
    return np.array(
        [
            vx,
            0.4 * math.sin(0.8 * t),
            10.0 * math.tanh(5.0 - z),
            0.8 * math.sin(0.5 * t) + (1.4 if 3 < t < 6 else 0),
        ]
    )


def hold(k: int, z: float) -> np.ndarray:
    """1 m/s forward, held: the input-cost target."""
    return np.array([1.0, 0.0, 0.0, 0.0])


def closed_loop(
    solver: RtiNmpc | IpoptNmpc, steps: int, x0: np.ndarray = X0, ref: Any = reference
) -> tuple[float, list[float], list[tuple], list[float]]:
    """Run the loop; returns the closed-loop cost (with the slack penalty of the plant state),
    per-call times (ms), the visited (x, nu_c, u_prev) and each call's ``max_violation``."""
    p = solver.params
    solver.reset()
    x = x0.copy()
    u_prev = steady_state_input(x[4:8], p.dynamics)
    cost = 0.0
    times: list[float] = []
    visited: list[tuple] = []
    viols: list[float] = []
    for k in range(steps):
        nu_c = ref(k, x[2])
        visited.append((x.copy(), nu_c, u_prev))
        t0 = time.perf_counter_ns()
        res = solver.solve(x, nu_c)
        times.append((time.perf_counter_ns() - t0) / 1e6)
        if res.status != "ok":
            raise SystemExit(f"{type(solver).__name__} failed at step {k}")
        viols.append(res.max_violation)
        xw = x.copy()
        xw[3] = wrap_angle(x[3])
        cost += stage_cost(x, res.u0, nu_c, p, u_prev) + slack_penalty(np.vstack((xw, xw)), p)
        u_prev = res.u0
        x = rk4_step(x, res.u0, p.dt, p.dynamics)
    visited.append((x.copy(), None, u_prev))
    return cost, times, visited, viols


def native_split(rti: RtiNmpc, visited: list[tuple]) -> dict[str, float]:
    """Median ms of the compiled linearise+condense function alone, of the whole native step
    (hard QP) and of the native step with the slacked QP, on the same calls."""
    from pvreplay.pipeline.nmpc_native import compile_function
    from pvreplay.pipeline.nmpc_rti import build_rti_prep

    prep = compile_function(build_rti_prep(P))
    if prep is None or not rti.is_compiled or rti._slacked is None:
        return {}
    step = rti._hard.native  # the objects solve() calls; timed alone here
    slacked = rti._slacked.native
    assert step is not None and slacked is not None
    rti.reset()
    t_prep: list[float] = []
    t_step: list[float] = []
    t_slacked: list[float] = []
    for x, nu_c, u_prev in visited[:-1]:
        res = rti.solve(x, nu_c)  # keeps the warm start realistic
        Xg = np.vstack((res.x_pred[1:], res.x_pred[-1:]))  # the one-step shift the solver makes
        Ug = np.vstack((res.u_pred[1:], res.u_pred[-1:]))
        for fn, acc in ((prep, t_prep), (step, t_step), (slacked, t_slacked)):
            fn.inputs[0][:] = x
            fn.inputs[1][:] = nu_c
            fn.inputs[2][:] = Xg.reshape(-1)
            fn.inputs[3][:] = Ug.reshape(-1)
            fn.inputs[4][:] = u_prev
            t0 = time.perf_counter_ns()
            fn()
            acc.append((time.perf_counter_ns() - t0) / 1e6)
    return {
        "linearise_condense_ms": statistics.median(t_prep),
        "native_step_ms": statistics.median(t_step),
        "native_slacked_step_ms": statistics.median(t_slacked),
    }


def input_costs(steps: int, repeats: int) -> dict[str, dict[str, float]]:
    """Per input cost: compiled RTI beside IPOPT on the servo-like loop and on the held 1 m/s."""
    out: dict[str, dict[str, float]] = {}
    for c in INPUT_COSTS:
        p = NmpcParams(input_cost=c)
        rti, ipopt = RtiNmpc(p), IpoptNmpc(p)
        t_rti: list[float] = []
        t_ip: list[float] = []
        costs: dict[str, float] = {}
        for _ in range(repeats):
            for name, solver, acc in (("rti", rti, t_rti), ("ipopt", ipopt, t_ip)):
                cost, ts, _, _ = closed_loop(solver, steps)
                acc += ts
                costs[name] = cost
        held = {name: closed_loop(s, steps, ref=hold) for name, s in (("rti", rti), ("ipopt", ipopt))}
        out[c] = {
            "rti_ms": statistics.median(t_rti),
            "ipopt_ms": statistics.median(t_ip),
            "ratio": statistics.median(t_ip) / statistics.median(t_rti),
            "rti_compiled": float(rti.is_compiled),
            "cost_gap_pct": 100.0 * (costs["rti"] - costs["ipopt"]) / costs["ipopt"],
            "hold_cost_gap_pct": 100.0 * (held["rti"][0] - held["ipopt"][0]) / held["ipopt"][0],
            "hold_settled_vx_rti": float(held["rti"][2][-1][0][4]),
            "hold_settled_vx_ipopt": float(held["ipopt"][2][-1][0][4]),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--repeats", type=int, default=3, help="closed loops per solver (medians over all calls)")
    ap.add_argument("--steps", type=int, default=200)
    args = ap.parse_args()

    t0 = time.perf_counter()
    rti = RtiNmpc(P)
    t_build = time.perf_counter() - t0
    rti_interp = RtiNmpc(P, compiled=False)
    ipopt = IpoptNmpc(P)
    rti_hard = RtiNmpc(PH)
    ipopt_hard = IpoptNmpc(PH)

    names = ("rti", "rti_interpreted", "ipopt", "rti_hard", "ipopt_hard", "out_rti", "out_ipopt")
    times: dict[str, list[float]] = {name: [] for name in names}
    costs: dict[str, float] = {}
    visited: list[tuple] = []
    out_slacked: list[float] = []
    # Interleave the solvers per repeat so load changes on a shared machine hit all of them.
    for _ in range(args.repeats):
        for name, solver, x0 in (
            ("rti", rti, X0),
            ("rti_interpreted", rti_interp, X0),
            ("ipopt", ipopt, X0),
            ("rti_hard", rti_hard, X0),
            ("ipopt_hard", ipopt_hard, X0),
            ("out_rti", rti, X0_OUTSIDE),
            ("out_ipopt", ipopt, X0_OUTSIDE),
        ):
            cost, ts, vis, viols = closed_loop(solver, args.steps, x0)
            times[name] += ts
            costs[name] = cost
            if name == "rti":
                visited = vis
            if name == "out_rti":
                out_slacked += [t for t, v in zip(ts, viols, strict=True) if v > 0.0]
    med = {k: statistics.median(v) for k, v in times.items()}
    out = {
        "rti_ms": med["rti"],
        "ipopt_ms": med["ipopt"],
        "ratio": med["ipopt"] / med["rti"],
        "cost_gap_pct": 100.0 * (costs["rti"] - costs["ipopt"]) / costs["ipopt"],
        "rti_compiled": rti.is_compiled,
        "rti_interpreted_ms": med["rti_interpreted"],
        "rti_p90_ms": float(np.percentile(times["rti"], 90)),
        "ipopt_p90_ms": float(np.percentile(times["ipopt"], 90)),
        "cost_rti": costs["rti"],
        "cost_ipopt": costs["ipopt"],
        "calls_per_solver": len(times["rti"]),
        "rti_setup_s": t_build,
        "rti_hard_ms": med["rti_hard"],
        "ipopt_hard_ms": med["ipopt_hard"],
        "cost_gap_soft_vs_hard_pct": 100.0 * (costs["rti"] - costs["rti_hard"]) / costs["rti_hard"],
        "outside": {
            "rti_ms": med["out_rti"],
            "ipopt_ms": med["out_ipopt"],
            "ratio": med["out_ipopt"] / med["out_rti"],
            "rti_p90_ms": float(np.percentile(times["out_rti"], 90)),
            "rti_violating_calls": len(out_slacked) // args.repeats,
            "rti_violating_ms": statistics.median(out_slacked) if out_slacked else math.nan,
            "cost_gap_pct": 100.0 * (costs["out_rti"] - costs["out_ipopt"]) / costs["out_ipopt"],
            "cost_rti": costs["out_rti"],
            "cost_ipopt": costs["out_ipopt"],
        },
    }
    split = native_split(rti, visited)
    if split:
        split["python_overhead_ms"] = med["rti"] - split["native_step_ms"]
        split["qp_solve_ms"] = split["native_step_ms"] - split["linearise_condense_ms"]
        split["slacked_qp_solve_ms"] = split["native_slacked_step_ms"] - split["linearise_condense_ms"]
        out["rti_stages"] = split
    out["input_costs"] = input_costs(args.steps, args.repeats)
    if args.json:
        print(json.dumps(out))
        return
    for key, value in out.items():
        print(f"{key:>22}: {value}")


if __name__ == "__main__":
    main()
