"""NMPC speed: RTI (compiled and interpreted) against converged IPOPT on one closed-loop sequence.

Each controller flies the same 200-step closed loop (plant = the model under RK4) under a
servo-like reference that includes eta_zd = 5 m, so the 4.5 m height bound and the vz
bound are active. Reported: median milliseconds per call, the IPOPT/RTI ratio, the gap of
the closed-loop costs, and a per-stage split of the compiled RTI call (linearise + condense
alone, the whole native step, Python around it).

    .venv/bin/python benchmarks/bench_nmpc.py [--json] [--repeats 3] [--steps 200]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time

import numpy as np

from pvreplay.pipeline.dynamics import rk4_step
from pvreplay.pipeline.nmpc import IpoptNmpc, NmpcParams, RtiNmpc
from pvreplay.pipeline.nmpc_ocp import stage_cost

P = NmpcParams()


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


def closed_loop(solver: RtiNmpc | IpoptNmpc, steps: int) -> tuple[float, list[float], list[tuple]]:
    """Run the loop; returns the closed-loop cost, per-call times (ms) and the visited (x, nu_c)."""
    solver.reset()
    x = np.array([0.0, 0.0, 3.0, 3.0, 0.0, 0.0, 0.0, 0.0])
    cost = 0.0
    times: list[float] = []
    visited: list[tuple] = []
    for k in range(steps):
        nu_c = reference(k, x[2])
        visited.append((x.copy(), nu_c))
        t0 = time.perf_counter_ns()
        res = solver.solve(x, nu_c)
        times.append((time.perf_counter_ns() - t0) / 1e6)
        if res.status != "ok":
            raise SystemExit(f"{type(solver).__name__} failed at step {k}")
        cost += stage_cost(x, res.u0, nu_c, P)
        x = rk4_step(x, res.u0, P.dt, P.dynamics)
    return cost, times, visited


def native_split(rti: RtiNmpc, visited: list[tuple]) -> dict[str, float]:
    """Median ms of the compiled linearise+condense function alone and of the whole native step."""
    from pvreplay.pipeline.nmpc_native import compile_function
    from pvreplay.pipeline.nmpc_rti import build_rti_prep

    prep = compile_function(build_rti_prep(P))
    if prep is None or not rti.is_compiled:
        return {}
    step = rti._native  # the object solve() calls; timed alone here
    assert step is not None
    rti.reset()
    t_prep: list[float] = []
    t_step: list[float] = []
    for x, nu_c in visited:
        res = rti.solve(x, nu_c)  # keeps the warm start realistic
        for fn, acc in ((prep, t_prep), (step, t_step)):
            fn.inputs[0][:] = x
            fn.inputs[1][:] = nu_c
            fn.inputs[2][:] = res.x_pred.reshape(-1)
            fn.inputs[3][:] = res.u_pred.reshape(-1)
            t0 = time.perf_counter_ns()
            fn()
            acc.append((time.perf_counter_ns() - t0) / 1e6)
    return {"linearise_condense_ms": statistics.median(t_prep), "native_step_ms": statistics.median(t_step)}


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

    times: dict[str, list[float]] = {"rti": [], "rti_interpreted": [], "ipopt": []}
    costs: dict[str, float] = {}
    visited: list[tuple] = []
    # Interleave the solvers per repeat so load changes on a shared machine hit all of them.
    for _ in range(args.repeats):
        for name, solver in (("rti", rti), ("rti_interpreted", rti_interp), ("ipopt", ipopt)):
            cost, ts, vis = closed_loop(solver, args.steps)
            times[name] += ts
            costs[name] = cost
            if name == "rti":
                visited = vis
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
    }
    split = native_split(rti, visited)
    if split:
        split["python_overhead_ms"] = med["rti"] - split["native_step_ms"]
        split["qp_solve_ms"] = split["native_step_ms"] - split["linearise_condense_ms"]
        out["rti_stages"] = split
    if args.json:
        print(json.dumps(out))
        return
    for key, value in out.items():
        print(f"{key:>22}: {value}")


if __name__ == "__main__":
    main()
