"""``pvreplay simulate`` as a user runs it, read back through ``pvreplay info``."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import run_cli


@pytest.mark.parametrize(
    ("fmt", "name"), [("ros1", "f.bag"), ("ros2", "bag2"), ("ros2-mcap", "bag3"), ("mcap", "f.mcap")]
)
def test_simulate_then_info(tmp_path: Path, fmt: str, name: str) -> None:
    out = tmp_path / name
    result = run_cli(
        "simulate", "--out", str(out), "--format", fmt, "--duration", "1", "--fps", "15", "--seed", "3"
    )
    assert result.code == 0, result.err
    assert "15 frames" in result.out
    info = run_cli("info", "--json", str(out)).json()
    counts = {t["name"]: t["count"] for t in info["topics"]}
    assert counts["/dji_sdk/odometry"] == 50
    assert counts["/m100/velocityControl"] == 50
    assert counts["/pvreplay/truth/features"] == 15
    assert info["selected"]["odom"] == "/dji_sdk/odometry"
    assert info["selected"]["cmd"] == "/m100/velocityControl"
    assert info["selected"]["color"] is not None and info["selected"]["depth"] is not None
    assert counts[info["selected"]["color"]] == counts[info["selected"]["depth"]] == 15


def test_simulate_refuses_to_overwrite_and_rejects_bad_options(tmp_path: Path) -> None:
    out = tmp_path / "f.mcap"
    assert run_cli("simulate", "--out", str(out), "--duration", "0.5").code == 0
    again = run_cli("simulate", "--out", str(out), "--duration", "0.5")
    assert again.code == 2 and "--force" in again.err
    assert run_cli("simulate", "--out", str(out), "--duration", "0.5", "--force").code == 0
    bad = run_cli("simulate", "--out", str(tmp_path / "x"), "--format", "rosbag9")
    assert (
        bad.code == 2 and bad.err.startswith("error: invalid value for '--format'") and "'rosbag9'" in bad.err
    )
    neg = run_cli("simulate", "--out", str(tmp_path / "y.mcap"), "--duration", "-1")
    assert neg.code == 2 and "duration" in neg.err


def test_simulate_print_config_round_trips(tmp_path: Path) -> None:
    """``--print-config`` prints the TOML ``--config`` reads back to the same configuration."""
    from pvreplay.settings.simulate import load_sim_config

    flags = {"flight.mode": "closed-loop", "flight.duration_s": 4.0, "seed": 3, "pipeline.preset": "real"}
    r = run_cli(
        "simulate",
        "--print-config",
        "--mode",
        "closed-loop",
        "--duration",
        "4",
        "--seed",
        "3",
        "--preset",
        "real",
    )
    assert r.code == 0, r.err
    printed = tmp_path / "printed.toml"
    printed.write_text(r.out)
    assert load_sim_config(printed) == load_sim_config(None, flags)
    r = run_cli("simulate")
    assert r.code == 2 and "--out" in r.err
