"""``--scenario-from LOG``: the situation of a recorded flight, fitted from what its pipeline saw.

The truth is the simulator's: a closed-loop log flown from a known start over an array laid at a
known heading, height and place (not world x, so the line fit is tested in a turned world); the
fitted centre line, surface height and start must match it. Logs that cannot give a situation
are one error naming what is missing.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from pvreplay.errors import InputError
from tests.test_runner import write_log


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from pvreplay.commands.simulate import simulate
    from pvreplay.settings.simulate import load_sim_config

    over = {
        "flight.mode": "closed-loop", "camera.preset": "webots", "flight.fps": 15, "flight.duration_s": 2.0,
        "flight.start_along_m": 3.0, "flight.lateral_offset_m": -0.4, "flight.yaw_offset_deg": -8.0,
        "flight.height_over_array_m": 2.8, "scene.heading_deg": 30.0, "scene.start_x_m": 4.0,
        "scene.y_m": -2.0, "scene.surface_height_m": 1.1, "seed": 3,
    }  # fmt: skip
    path = tmp_path_factory.mktemp("from") / "flight.mcap"
    simulate(load_sim_config(overrides=over), path, "mcap")
    return path


def test_the_situation_of_a_simulated_flight(flown: Path) -> None:
    from pvreplay.commands.scenario_from import scenario_from_log

    scenario, report = scenario_from_log(flown, preset="sim")
    start = report["start"]
    assert start["lateral_offset_m"] == pytest.approx(-0.4, abs=0.03)
    assert start["yaw_offset_deg"] == pytest.approx(-8.0, abs=1.0)
    assert start["height_over_array_m"] == pytest.approx(2.8, abs=0.03)
    assert report["surface_z_m"] == pytest.approx(1.1, abs=0.02)
    assert report["centre_line"]["heading_deg"] == pytest.approx(30.0, abs=1.0)
    # the line through the start of the array at (4, -2) along 30 deg
    x, y = report["centre_line"]["through_xy"]
    h = math.radians(30.0)
    assert abs(-(x - 4.0) * math.sin(h) + (y + 2.0) * math.cos(h)) < 0.03
    assert report["residuals"]["line_rms_m"] < 0.05 and report["residuals"]["surface_rms_m"] < 0.05
    plant = report["plant"]
    assert plant["model"] == "fitted" or plant["reason"]  # the authors' model only with a reason
    settings = dict(scenario.settings)
    assert settings["flight.lateral_offset_m"] == start["lateral_offset_m"]
    cfg = scenario.sim_config({}, 0, {})
    assert cfg.flight.mode == "closed-loop" and cfg.flight.height_over_array_m == pytest.approx(2.8, abs=0.03)


def test_a_log_without_odometry_or_lines_is_one_error(tmp_path: Path) -> None:
    from pvreplay.commands.scenario_from import scenario_from_log

    with pytest.raises(InputError, match="no odometry"):
        scenario_from_log(write_log(tmp_path / "a.mcap", n=3, broken=False, odom=False))
    with pytest.raises(InputError, match="no frame with both lines"):
        scenario_from_log(write_log(tmp_path / "b.mcap", n=3, broken=False, all_broken=True))


def test_sweep_flies_the_situation(flown: Path, tmp_path: Path) -> None:
    from pvreplay.commands.sweep_closed import sweep_closed

    grid = tmp_path / "g.toml"
    grid.write_text("servo.K = [[300, 0.8]]\n", encoding="utf-8")
    sim = tmp_path / "sim.toml"
    sim.write_text('[camera]\npreset = "webots"\n[flight]\nfps = 15\nduration_s = 1.0\n', encoding="utf-8")
    res = sweep_closed(grid, None, tmp_path / "out", scenario_from=[flown], sim_config=sim, preset="sim")
    assert [r["scenario"] for r in res.rows] == ["from-flight"] and res.rows[0]["status"] == "ok"
    (sit,) = json.loads((tmp_path / "out" / "situations.json").read_text(encoding="utf-8"))
    assert sit["scenario"] == "from-flight" and "residuals" in sit
