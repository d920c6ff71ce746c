"""``pvreplay sweep --closed-loop``: scenarios, flight outcomes, and flights equal to ``simulate``'s.

The sweep's per-flight outcomes are recomputed from the log ``pvreplay simulate --config`` writes
for the flight's own TOML (``flights/<combination>/<scenario>-<seed>.toml``), read back with the
``mcap`` library: the loop's state topic and the truth. The outcome functions are held against
sums written out here.
"""

from __future__ import annotations

import csv
import logging
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from pvreplay.errors import ConfigError
from pvreplay.report.flight_outcomes import outcomes
from pvreplay.sim.scenarios import load_scenarios

SIM = '[camera]\npreset = "webots"\n[flight]\nfps = 15\n'
GRID = "servo.K = [[150, 0.5], [300, 0.8]]\n"
SCENARIOS = """
[[scenario]]
name = "offset"
lateral_offset_m = 0.4
yaw_offset_deg = 8.0
height_over_array_m = 2.6
start_along_m = 3.0
duration_s = 1.6
seeds = [1]

[[scenario]]
name = "field"
lateral_offset_m = -0.3
start_along_m = 3.0
duration_s = 1.6
vx_max = 0.6
seeds = [2]
[scenario.disturbance]
wind_mps = [1.0, 2.0, 0.0]
turbulence = "light"
camera_latency_s = 0.04
camera_clock_offset_s = 0.01
camera_drop_rate = 0.1
"""


def _write(tmp: Path, name: str, text: str) -> Path:
    p = tmp / name
    p.write_text(text, encoding="utf-8")
    return p


def test_outcomes_against_sums_written_out() -> None:
    t = np.arange(10) * 1.0
    err_r = np.array([0.3, 0.2, 0.1, 0.05, 0.01, 0.015, 0.01, 0.0, 0.005, 0.001])
    rows = [
        SimpleNamespace(err_r=e, err_theta=0.1, err_vx=-0.2, u=0.5, status="no_lines" if i == 2 else "ok")
        for i, e in enumerate(err_r)
    ]
    cmd = np.outer(np.arange(10.0), [1.0, 0.0, 0.0, 0.5])
    flight = SimpleNamespace(rows=rows, t_s=t + 7.0, height_m=np.linspace(3, 4, 10), commands=cmd)
    o = outcomes(flight, vx_max=0.5, z_max=4.5)
    assert o["settling_r_s"] == 4.0  # inside 0.02 from the 5th sample on
    assert math.isnan(o["settling_theta_s"])  # 0.1 rad never inside 0.02
    assert o["settling_vx_s"] == 0.0
    assert o["final_abs_r_max"] == 0.015  # the last 5 s: t >= 4
    assert o["final_abs_vx_max"] == 0.2
    assert o["height_over_bound_m"] == pytest.approx(-0.5)
    assert o["no_lines_share"] == 0.1
    assert o["rms_input"] == pytest.approx(math.sqrt(np.mean((np.arange(10.0) ** 2) * 1.25)))
    assert o["max_abs_input_rate"] == pytest.approx(1.0)  # 1 m/s per s
    assert o["rms_input_rate"] == pytest.approx(math.sqrt(1.25))


def test_scenario_errors_name_the_key_and_the_file(tmp_path: Path) -> None:
    cases = {
        "[[scenario]]\nfoo = 1\n": r"scenario\[0\]\.foo: unknown key",
        "[[scenario]]\n[[scenario]]\nseeds = [1, 1]\n": r"scenario\[1\]\.seeds: a seed is listed twice",
        "[[scenario]]\nseeds = [-1]\n": r"scenario\[0\]\.seeds\[0\]",
        "[[scenario]]\n[scenario.scene]\ntilt_deg = 99\n": r"scenario\[0\]\.scene\.tilt_deg",
        "[[scenario]]\n[scenario.disturbance]\nturbulence = 'gale'\n": r"\[0\]\.disturbance\.turbulence",
        "[[scenario]]\nfps = 20\n": r"scenario\[0\]\.fps",
        "x = 1\n": "x: unknown key",
        "": r"no \[\[scenario\]\]",
    }
    for text, pattern in cases.items():
        path = _write(tmp_path, "s.toml", text)
        with pytest.raises(ConfigError, match=pattern) as info:
            load_scenarios(path)
        assert str(path) in info.value.line()


def test_a_scenario_sets_the_flight(tmp_path: Path) -> None:
    (s,) = load_scenarios(
        _write(tmp_path, "s.toml", "[[scenario]]\neta_zd = 2.5\nfps = 30\nseeds = [4, 5]\n")
    )
    cfg = s.sim_config({}, 5, {"servo.K": [300, 0.8]})
    assert (cfg.seed, cfg.flight.mode, cfg.flight.fps) == (5, "closed-loop", 30)
    pipe = cfg.pipeline.load()
    assert pipe.servo.eta_zd == 2.5 and pipe.servo.K == (300.0, 0.8)
    assert s.seeds == (4, 5) and s.name == "s0"


def _read(path: Path) -> tuple[list[list[float]], list[str], list[float]]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    state, heights = [], []
    labels: list[str] = []
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, m in reader.iter_decoded_messages():
            if channel.topic == "/pvreplay/closed_loop/state":
                state.append([message.log_time, *m.data])
                labels = [d.label for d in m.layout.dim]
            elif channel.topic == "/pvreplay/truth/features":
                heights.append(float(m.data[12]))
    return state, labels, heights


@pytest.fixture(scope="module")
def swept(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict[str, str]]]:
    from pvreplay.commands.sweep_closed import sweep_closed

    tmp = tmp_path_factory.mktemp("closed")
    out = tmp / "out"
    sweep_closed(
        _write(tmp, "grid.toml", GRID),
        _write(tmp, "scen.toml", SCENARIOS),
        out,
        sim_config=_write(tmp, "sim.toml", SIM),
    )
    with (out / "sweep.csv").open(encoding="utf-8") as f:
        return out, list(csv.DictReader(f))


def test_outputs_and_ranking(swept: tuple[Path, list[dict[str, str]]]) -> None:
    out, rows = swept
    assert [(r["combination"], r["scenario"]) for r in rows] == [
        ("c000", "offset"), ("c000", "field"), ("c001", "offset"), ("c001", "field"),
    ]  # fmt: skip
    assert all(r["status"] == "ok" for r in rows)
    page = (out / "sweep.html").read_text(encoding="utf-8")
    assert "Final error against effort" in page and "Traces of c001" in page
    with (out / "ranked.csv").open(encoding="utf-8") as f:
        ranked = [r for r in csv.DictReader(f) if r["metric"] == "rms_input_rate"]
    means = [float(r["mean"]) for r in ranked]
    assert len(set(means)) == 2 and means == sorted(means)  # the gains fly differently: no tie
    assert {r["worst_scenario"] for r in ranked} <= {"offset", "field"}


@pytest.mark.parametrize(("combo", "scenario"), [("c001", "field"), ("c000", "offset")])
def test_flights_equal_simulate_of_the_same_settings(
    swept: tuple[Path, list[dict[str, str]]], tmp_path: Path, combo: str, scenario: str
) -> None:
    from pvreplay.commands.simulate import simulate
    from pvreplay.settings.simulate import load_sim_config

    out, rows = swept
    (row,) = [r for r in rows if r["combination"] == combo and r["scenario"] == scenario]
    toml = out / "flights" / combo / f"{scenario}-{row['seed']}.toml"
    cfg = load_sim_config(toml)
    simulate(cfg, tmp_path / "f.mcap", "mcap")
    state, labels, heights = _read(tmp_path / "f.mcap")
    from pvreplay.pipeline.replay import STATUSES

    def col(name: str) -> np.ndarray:
        return np.array([s[1 + labels.index(name)] for s in state])

    status = [STATUSES[int(i)] for i in col("status")]
    flight_rows = [
        SimpleNamespace(err_r=a, err_theta=b, err_vx=math.nan, u=math.nan, status=s)
        for a, b, s in zip(col("err_r"), col("err_theta"), status, strict=True)
    ]
    cmd = np.stack([col(f"cmd_{c}") for c in "uvwr"], axis=1)
    t = np.array([(int(s[0]) - int(state[0][0])) / 1e9 for s in state])  # the log's stamps: integer ns
    pipe = cfg.pipeline.load()
    flight = SimpleNamespace(rows=flight_rows, t_s=t, height_m=np.array(heights), commands=cmd)
    from_log = outcomes(flight, pipe.servo.vx_max, pipe.nmpc.x_max[2])
    for key in (
        "frames", "duration_s", "settling_r_s", "settling_theta_s", "final_abs_r_max", "final_abs_theta_max",
        "max_height_m", "no_lines_share", "rms_input", "max_abs_input", "rms_input_rate",
        "max_abs_input_rate", "solver_failures",
    ):  # fmt: skip
        swept_value = float(row[key]) if row[key] != "" else math.nan
        timed = key in (
            "duration_s",
            "settling_r_s",
            "settling_theta_s",
            "rms_input_rate",
            "max_abs_input_rate",
        )
        assert swept_value == pytest.approx(from_log[key], rel=1e-7 if timed else 1e-12, nan_ok=True), key


def _numbers(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def test_workers_and_dask_fly_the_same_flights(
    swept: tuple[Path, list[dict[str, str]]], tmp_path: Path
) -> None:
    from pvreplay.commands.sweep_closed import sweep_closed

    _, serial = swept
    args = (_write(tmp_path, "g.toml", GRID), _write(tmp_path, "s.toml", SCENARIOS))
    sim = _write(tmp_path, "sim.toml", SIM)
    sweep_closed(*args, tmp_path / "w", sim_config=sim, workers=2)
    dask = pytest.importorskip("dask.distributed")
    with dask.LocalCluster(
        processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None
    ) as cluster:
        sweep_closed(*args, tmp_path / "d", sim_config=sim, scheduler=cluster.scheduler_address)
    for name in ("w", "d"):
        with (tmp_path / name / "sweep.csv").open(encoding="utf-8") as f:
            assert _numbers(list(csv.DictReader(f))) == _numbers(serial), name


def test_a_flight_shorter_than_the_final_window_is_named(caplog: pytest.LogCaptureFixture) -> None:
    """Its "final" maxima would be the start's errors, the same for every combination."""
    from pvreplay.commands.sweep_closed import _warn_short

    def job(name: str, duration: float) -> SimpleNamespace:
        return SimpleNamespace(
            scenario=name, config=SimpleNamespace(flight=SimpleNamespace(duration_s=duration))
        )

    with caplog.at_level(logging.WARNING):
        _warn_short([job("long", 12.0), job("short", 4.0), job("short", 4.0)])
    assert [r.getMessage().split(":")[0] for r in caplog.records] == ["scenario short"]
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        _warn_short([job("long", 12.0)])
    assert caplog.records == []


def test_combinations_that_lost_the_array_are_ranked_not_tied() -> None:
    """Fewer lost scenarios first, then the mean over the kept ones; the first lost one is named."""
    from pvreplay.report.closed_sweep import METRICS, ranked

    def row(combo: str, scen: str, final: float) -> dict[str, object]:
        return {"combination": combo, "scenario": scen, "status": "ok", "final_abs_r_max": final}

    nan = math.nan
    rows = [
        row("a", "s1", 0.30), row("a", "s2", nan), row("a", "s3", nan),
        row("b", "s1", 0.20), row("b", "s2", nan), row("b", "s3", 0.40),
        row("c", "s1", 0.05), row("c", "s2", nan), row("c", "s3", 0.10),
        row("d", "s1", 0.50), row("d", "s2", 0.50), row("d", "s3", 0.50),
    ]  # fmt: skip
    combos = [{"combination": c} for c in "abcd"]
    table = ranked(rows, METRICS[0], [], combos)
    assert [r["combination"] for r in table] == ["d", "c", "b", "a"]
    assert [r["n_scenarios"] for r in table] == [3, 2, 2, 1]
    assert [r["worst_scenario"] for r in table] == ["s1", "s2", "s2", "s2"]
    assert math.isfinite(table[0]["mean"]) and all(math.isnan(r["mean"]) for r in table[1:])
