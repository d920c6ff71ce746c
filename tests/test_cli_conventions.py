"""CLI habits: global options anywhere, choices from their sources, flags as flags, --json, info width."""

from __future__ import annotations

import dataclasses
import json
import re
import subprocess
import sys
import typing
from pathlib import Path

import pytest

from pvreplay import cli
from tests.conftest import run_cli
from tests.test_runner import write_log

REPO = Path(__file__).resolve().parents[1]


def _choices(schema: type, section: str, key: str) -> tuple:
    table = next(f for f in dataclasses.fields(schema) if f.name == section)
    sub = table.default_factory()  # type: ignore[misc]
    field = next(f for f in dataclasses.fields(sub) if f.name == key)
    return tuple(field.metadata["options"])


def test_choice_types_match_their_sources() -> None:
    from pvreplay.io.write.backends import ROS2_DISTROS
    from pvreplay.io.write.logs import FORMATS
    from pvreplay.pipeline.extract import EXTRACTORS
    from pvreplay.pipeline.kalman import INPUT_FRAMES
    from pvreplay.pipeline.nmpc import NMPC_SOLVERS
    from pvreplay.settings import pipeline as sp
    from pvreplay.settings import simulate as ss

    args = typing.get_args
    assert args(cli.Preset) == sp.PRESETS
    assert set(args(cli.NmpcSolver)) == set(NMPC_SOLVERS) == set(_choices(sp.Config, "nmpc", "solver"))
    assert set(args(cli.ExtractorImpl)) == set(EXTRACTORS) == set(_choices(sp.Config, "extract", "impl"))
    assert set(args(cli.TwistFrame)) == set(INPUT_FRAMES)
    assert args(cli.LogFormat) == FORMATS
    assert args(cli.FlightMode) == ss.MODES and args(cli.Controller) == ss.CONTROLLERS
    assert set(args(cli.CameraPreset)) == set(_choices(ss.SimConfig, "camera", "preset"))
    assert set(args(cli.Ros2Distro)) == set(ROS2_DISTROS)


def _help(*args: str) -> str:
    r = run_cli(*args, "--help")
    assert r.code == 0, r.err
    return r.out


def test_help_lists_choices_and_shows_flags_without_a_type() -> None:
    text = _help("run")
    assert "real|sim" in text and "rti|ipopt" in text and "fast|reference" in text and "humble|jazzy" in text
    assert "<bool>" not in text and "<bool>" not in _help("identify") and "<bool>" not in _help("simulate")
    assert "<ros1|ros2|ros2-mcap|" in _help("simulate")  # the rest is folded onto the next line at 80 columns
    assert "--install-completion" in _help()  # shell completion is on
    bad = run_cli("run", "--nmpc", "fastest")
    assert bad.code == 2 and "fastest" in bad.err


def test_global_options_after_the_command(tmp_path: Path) -> None:
    args = ["info", "a.mcap", "--debug", "-vv", "--log-file", "x.log", "--", "-q"]
    assert cli.hoist_global_options(args) == [
        "--debug",
        "-vv",
        "--log-file",
        "x.log",
        "info",
        "a.mcap",
        "--",
        "-q",
    ]
    log = write_log(tmp_path / "f.mcap", n=3, broken=False)
    log_file = tmp_path / "pvreplay.log"
    r = run_cli("info", str(log), "--json", "-q", "--log-file", str(log_file), "-v")
    assert r.code == 0, r.err
    assert json.loads(r.out)["format"] == "mcap" and log_file.is_file()
    damaged = tmp_path / "cut.mcap"
    damaged.write_bytes(log.read_bytes()[: log.stat().st_size // 2])
    loud = run_cli("info", str(damaged), "--json")
    quiet = run_cli("info", str(damaged), "--json", "-q")
    assert "warning:" in loud.err and "warning:" not in quiet.err
    debug = run_cli("info", "missing.mcap", "--debug")  # after the command: still the traceback
    assert debug.code == 2 and "Traceback" in debug.err and "InputError" in debug.err


def test_json_errors_are_one_object_on_stdout(tmp_path: Path) -> None:
    for args in (
        ["run", str(tmp_path / "missing.mcap"), "--json"],
        ["identify", str(tmp_path / "missing.csv"), "--json"],
        ["report", str(tmp_path), "--json", "--out", str(tmp_path / "r")],
        ["run", "--preset", "bogus", "--json"],
    ):
        r = run_cli(*args)
        assert r.code == 2, (args, r.out, r.err)
        lines = r.out.strip().splitlines()
        assert len(lines) == 1, (args, r.out)
        obj = json.loads(lines[0])
        assert set(obj) == {"error", "file", "hint", "exit_code"} and obj["exit_code"] == 2
        assert "error:" not in r.err
    assert json.loads(run_cli("run", str(tmp_path / "missing.mcap"), "--json").out)["file"].endswith(
        "missing.mcap"
    )


def test_run_identify_report_json(tmp_path: Path) -> None:
    logs = [write_log(tmp_path / f"{name}.mcap", n=6, broken=False) for name in ("a", "b")]
    out = tmp_path / "out"
    r = run_cli("run", *map(str, logs), "--out", str(out), "--json")
    assert r.code == 0, r.err
    lines = r.out.strip().splitlines()
    assert len(lines) == 2
    for line, name in zip(lines, ("a", "b"), strict=True):
        assert json.loads(line) == json.loads((out / name / "summary.json").read_text())
    rep = run_cli("report", str(out), "--out", str(tmp_path / "rep"), "--json")
    assert rep.code == 0, rep.err
    obj = json.loads(rep.out)
    assert obj["runs"] == ["a", "b"] and Path(obj["files"]["report.html"]).is_file()
    from tests.test_identification import _frames_csv, _truth

    csv = _frames_csv(tmp_path / "frames.csv", *_truth(), m=400)
    ident = run_cli("identify", str(csv), "--out", str(tmp_path / "id"), "--json", "--no-plots")
    assert ident.code == 0, ident.err
    assert json.loads(ident.out) == json.loads((tmp_path / "id" / "identify_report.json").read_text())


def test_info_piped_never_breaks_a_topic_name(tmp_path: Path) -> None:
    from pvreplay.io.write.logs import open_writer

    topic = "/a/very/long/namespace/of/the/drone/camera/color/image_raw_with_a_long_suffix"
    log = tmp_path / "long.mcap"
    with open_writer(log, "mcap") as w:
        import numpy as np

        w.add_color(topic, 1_000_000_000, np.zeros((4, 4, 3), np.uint8))
    r = subprocess.run(
        [sys.executable, "-m", "pvreplay.cli", "info", str(log)],
        capture_output=True,
        text=True,
        cwd=REPO,
        env={"COLUMNS": "60", "PATH": "/usr/bin:/bin"},
        check=False,
    )
    assert r.returncode == 0, r.stderr
    rows = [line for line in r.stdout.splitlines() if topic in line]
    assert len(rows) == 2, r.stdout  # the topics table and the selection table, whole on one line each
    assert not re.search(r"image_raw_with_a_lo\s*│\s*$", r.stdout, re.M)


@pytest.mark.parametrize("flag", ["--version"])
def test_version_comes_from_the_distribution(flag: str) -> None:
    from importlib.metadata import version

    import pvreplay

    assert pvreplay.__version__ == version("pvreplay")
    assert run_cli(flag).out.strip() == f"pvreplay {version('pvreplay')}"
