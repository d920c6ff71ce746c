"""``pvreplay reproduce --quick``: every results.json key, sane values, the workspace claim, the doc.

One quick run (module fixture, through the CLI) feeds the key and value tests; thresholds
are the spec's (the NMPC's 4.5 m ceiling, DESIGN Table 2 bounds) with stated margins, never a
run's output. The settling-time and plant-scaling helpers are tested against closed forms.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pvreplay.commands.reproduce import input_cost_available
from pvreplay.report.settling import final_window, max_abs_step, settling_time
from tests.conftest import run_cli

#: The NMPC's height bound (DESIGN step 7, paper Table 2) and the margin allowed over it:
#: the bound is soft (exact L1 penalty) and the NMPC's z is the depth-measured height, whose
#: noise (1 cm at 3 m, growing with z^2) the true height does not share.
Z_BOUND_M = 4.5
Z_MARGIN_M = 0.1
#: DESIGN step 7 input bounds u_max = (2, 2, 2, 1.5).
U_MAX = 2.0

#: The quick run is about a minute of CPU on two cores; the module's tests share its fixture,
#: and on a shared machine it can take many times that, beyond the suite's 600 s default.
pytestmark = pytest.mark.timeout(1800)

REQUIRED = (
    "w_selection.settling_s.W_identity",
    "w_selection.settling_s.W_paper",
    "w_selection.settling_vx_s.W_identity",
    "w_selection.settling_vx_s.W_paper",
    "w_selection.peak_abs_wxy.W_identity",
    "w_selection.peak_abs_wxy.W_paper",
    "workspace.vs.max_z",
    "workspace.vs.no_lines_share",
    "workspace.vs_nmpc.max_z",
    "workspace.vs_nmpc.no_lines_share",
    "eight_flights.final_abs_r_max",
    "eight_flights.final_abs_theta_max",
    "eight_flights.final_abs_vx_max",
    "eight_flights_field.final_abs_r_max",
    "eight_flights_field.final_abs_theta_max",
    "eight_flights_field.final_abs_vx_max",
    "eight_flights_field.filter.jitter_ratio",
    "eight_flights_field.filter.rms_ratio",
    "eight_flights_field.filter.clean.jitter_ratio",
    "runtime_ms.extract",
    "runtime_ms.servo",
    "runtime_ms.nmpc",
    "runtime_ms.total",
)
INPUT_COST_KEYS = tuple(
    f"input_cost.{cost}.{key}"
    for cost in ("rate", "steady_state", "absolute")
    for key in ("settled_vx", "settling_s")
)
#: Settling times may be null (not settled within a shortened flight); everything else is a number.
MAY_BE_NULL = ("settling_s", "settling_vx_s")


def _get(d: dict[str, Any], dotted: str) -> Any:
    for part in dotted.split("."):
        assert isinstance(d, dict) and part in d, f"results.json lacks {dotted}"
        d = d[part]
    return d


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("reproduce")
    result = run_cli("reproduce", "--out", str(out), "--quick")
    assert result.code == 0, result.err
    return out, json.loads((out / "results.json").read_text(encoding="utf-8"))


def test_every_key_is_present_and_sane(quick: tuple[Path, dict[str, Any]]) -> None:
    _, r = quick
    keys = REQUIRED + (INPUT_COST_KEYS if input_cost_available() else ())
    for key in keys:
        value = _get(r, key)
        if value is None and any(part in key for part in MAY_BE_NULL):
            continue
        assert isinstance(value, int | float) and math.isfinite(value), f"{key} = {value!r}"
    assert r["meta"]["quick"] is True


def test_values_are_in_their_physical_ranges(quick: tuple[Path, dict[str, Any]]) -> None:
    _, r = quick
    duration = r["meta"]["durations_s"]
    for w in ("W_identity", "W_paper"):
        s = r["w_selection"]["settling_s"][w]
        assert s is None or 0.0 <= s <= duration["w_selection"]
        assert r["w_selection"]["peak_abs_wxy"][w] >= 0.0
    for key in ("vs", "vs_nmpc", "vs_eq6", "vs_nmpc_eq6"):
        assert 0.0 <= r["workspace"][key]["no_lines_share"] <= 1.0
        assert r["workspace"][key]["max_z"] > 0.0
    for name in ("extract", "servo", "nmpc", "total"):
        assert r["runtime_ms"][name] > 0.0
    parts = r["runtime_ms"]["extract"] + r["runtime_ms"]["servo"] + r["runtime_ms"]["nmpc"]
    assert parts <= r["runtime_ms"]["total"] * (1 + 1e-9)
    if input_cost_available():
        for cost in ("rate", "steady_state", "absolute"):
            entry = r["input_cost"][cost]
            assert 0.0 <= entry["max_abs_u"] <= U_MAX + 1e-9  # the loop clips to u_max
            for plant in entry["plant"].values():
                assert math.isfinite(plant["settled_vx"])


def test_workspace_claim_holds_in_quick_mode(quick: tuple[Path, dict[str, Any]]) -> None:
    """eta_zd 5 m: the servo alone climbs past the 4.5 m bound, the NMPC keeps the UAV below it
    and keeps the lines; eq. 6 as printed (``servo.vz_feedback = none``) loses them under VS alone,
    whose climb the 2 m/s input bound clips."""
    _, r = quick
    ws = r["workspace"]
    assert ws["vs"]["max_z"] > Z_BOUND_M
    assert ws["vs_nmpc"]["max_z"] <= Z_BOUND_M + Z_MARGIN_M
    assert ws["vs_nmpc"]["no_lines_share"] == 0.0
    assert ws["vs_eq6"]["no_lines_share"] > 0.0


def test_paper_w_cuts_the_roll_and_pitch_commands(quick: tuple[Path, dict[str, Any]]) -> None:
    """W = diag(1,1,1,50,50,1) weighs wx, wy 50 times more, so the servo puts less on them than W = I."""
    _, r = quick
    peak = r["w_selection"]["peak_abs_wxy"]
    assert peak["W_paper"] < peak["W_identity"]


def test_outputs_and_document(quick: tuple[Path, dict[str, Any]]) -> None:
    out, r = quick
    doc = (out / "reproduction.md").read_text(encoding="utf-8")
    assert "| claim | paper | pvreplay | holds |" in doc
    assert "## Eight flights in field conditions" in doc and "field conditions: final max abs r~" in doc
    for rel in ("figures/w_selection.png", "figures/workspace.png", "figures/eight_flights.png"):
        assert f"]({rel})" in doc
        assert (out / rel).stat().st_size > 0
    n = r["eight_flights"]["flights"]
    assert len(list((out / "eight_flights").glob("*/frames.csv"))) == n
    assert (out / "eight_flights" / "report" / "across_runs.csv").is_file()


def test_existing_outputs_need_force(quick: tuple[Path, dict[str, Any]]) -> None:
    out, _ = quick
    result = run_cli("reproduce", "--out", str(out), "--quick")
    assert result.code == 2
    assert result.err.startswith("error:") and "--force" in result.err


# --- the helpers, against closed forms -----------------------------------------------------------


def test_settling_time_of_an_exponential_decay() -> None:
    """e = e0 exp(-t / tau) enters the band b at tau ln(e0 / b); sampled at dt, the next sample."""
    tau, e0, band, dt = 2.0, 0.4, 0.02, 0.01
    t = np.arange(0.0, 20.0, dt)
    exact = tau * math.log(e0 / band)
    got = settling_time(t, e0 * np.exp(-t / tau), band)
    assert got is not None and exact <= got <= exact + dt + 1e-12


def test_settling_time_counts_the_last_exit_and_gaps() -> None:
    t = np.arange(10.0)
    e = np.array([1.0, 0.0, 0.0, 1.0, 0.0, np.nan, 0.0, 0.0, 0.0, 0.0])
    assert settling_time(t, e, 0.5) == 6.0  # the NaN at t = 5 is outside the band
    assert settling_time(t, np.r_[e[:-1], 1.0], 0.5) is None  # leaves the band at the end
    assert settling_time(t, np.zeros(10), 0.5) == 0.0


def test_final_window_and_command_steps() -> None:
    t = np.arange(0.0, 10.0, 0.5)
    assert final_window(t, 2.0).sum() == 5  # 7.5, 8.0, 8.5, 9.0, 9.5
    c = np.array([[0.0, 0.0], [0.5, -0.1], [0.2, 0.6]])
    assert max_abs_step(c) == pytest.approx(0.7)


def test_plant_scaling_changes_the_plant_not_the_nmpc_model() -> None:
    """Held u_ref: the forward speed settles at u_ref / X10 (nu_dot = 0 in M nu_dot = nu_ref - C nu)."""
    from pvreplay.settings.simulate import load_sim_config
    from pvreplay.sim.engine import plant_dynamics
    from pvreplay.sim.uav import GRID_HZ, Uav

    scale = [1.0] * 19
    scale[9] = 1.25
    cfg = load_sim_config(None, {"flight.dynamics_scale": scale})
    params = plant_dynamics(cfg)
    from pvreplay.pipeline.dynamics import AUTHORS_X

    assert tuple(cfg.pipeline.load().nmpc.X) == AUTHORS_X  # the NMPC keeps the authors' model
    x10 = AUTHORS_X[9] * 1.25
    assert params.X[9] == pytest.approx(x10)
    uav = Uav(np.zeros(8), params)
    uav.advance(np.array([0.5, 0.0, 0.0, 0.0]), 30 * GRID_HZ)  # 30 s >> X1 / X10 ~ 1 s
    assert uav.x[4] == pytest.approx(0.5 / x10, rel=1e-6)


def test_fly_in_memory_is_the_flight_simulate_writes(tmp_path: Path) -> None:
    """Same config, same flight: fly()'s rows and commands equal the log's closed-loop state topic."""
    from pvreplay.commands.simulate import simulate
    from pvreplay.io.formats.open import open_log
    from pvreplay.io.messages.decoder import MessageDecoder
    from pvreplay.settings.simulate import load_sim_config
    from pvreplay.sim.closed_loop import STATE_LABELS, STATE_TOPIC
    from pvreplay.sim.engine import fly

    cfg = load_sim_config(
        None, {"flight.mode": "closed-loop", "flight.duration_s": 0.6, "flight.lateral_offset_m": 0.3}
    )
    flight = fly(cfg)
    log = tmp_path / "loop.mcap"
    simulate(cfg, log, "mcap")
    logged = []
    with open_log(log) as reader:
        decoder = MessageDecoder(reader.topics(), path=log)
        for raw in reader.messages([STATE_TOPIC]):
            logged.append(np.asarray(decoder.deserialize(raw).data, dtype=float))
    assert len(logged) == len(flight.rows) == 9  # 0.6 s at 15 fps
    err_r = STATE_LABELS.index("err_r")
    for values, row, command in zip(logged, flight.rows, flight.commands, strict=True):
        np.testing.assert_array_equal(values[-4:], command)
        assert values[err_r] == row.err_r or (math.isnan(values[err_r]) and math.isnan(row.err_r))
    assert flight.height_m[0] == pytest.approx(cfg.flight.height_over_array_m)


def test_a_field_flight_that_lost_the_array_fails_the_bounds() -> None:
    from pvreplay.experiments.results import eight_flights_field

    def flight(r: float) -> dict[str, float]:
        return {"final_abs_r_max": r, "final_abs_theta_max": r / 10, "final_abs_vx_max": 0.1, "max_z": 3.0,
                "no_lines_share": 0.0 if math.isfinite(r) else 0.9}  # fmt: skip

    side = {"jitter_ratio": 0.5, "rms_ratio": 0.9, "raw_jitter_px": 2.0, "filtered_jitter_px": 1.0,
            "raw_rms_px": 3.0, "filtered_rms_px": 2.7}  # fmt: skip
    q = {n: {"left": side, "right": side} for n in ("1", "2")}
    out = eight_flights_field({"1": flight(0.1), "2": flight(math.nan)}, q, {})
    assert out["lost_array"] == ["2"] and out["final_abs_r_max"] == 0.1
    assert out["claims"] == {"r_within_paper_bound": False, "theta_within_paper_bound": False}
    kept = eight_flights_field({"1": flight(0.1), "2": flight(0.05)}, q, {})
    assert kept["claims"]["r_within_paper_bound"] and kept["filter"]["jitter_ratio_median"] == 0.5
