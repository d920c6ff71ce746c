"""``pvreplay info --config``: the configuration's ``[topics.odom]`` mapping chooses the odometry info shows.

Without it, info showed the profile it recognised by itself where ``run --config`` replays
another robot's mapped odometry: info must show what ``run`` would use.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pvreplay.io.stream.frames import FrameSource
from pvreplay.settings.pipeline import load_config
from tests.conftest import run_cli
from tests.platform_logs import write_platform
from tests.test_platforms import _known_flight

TOPIC = "/fmu/out/vehicle_odometry"
MAPPING = f"""
[topics.odom]
position = "{TOPIC}.position"
orientation = "{TOPIC}.q"
linear = "{TOPIC}.velocity"
angular = "{TOPIC}.angular_velocity"
position_frame = "ned"
orientation_frame = "frd_ned"
linear_frame = "ned"
angular_frame = "frd"
"""


def test_info_shows_the_mapped_odometry_run_would_use(tmp_path: Path) -> None:
    log = write_platform(_known_flight(), "px4", tmp_path / "px4.mcap")
    config = tmp_path / "robot.toml"
    config.write_text(MAPPING, encoding="utf-8")

    plain = run_cli("info", "--json", str(log))
    assert plain.code == 0, plain.err
    assert plain.json()["profile"]["key"] == "px4"  # recognised by itself without the mapping

    got = run_cli("info", "--json", "--config", str(config), "--preset", "sim", str(log))
    assert got.code == 0, got.err
    info = got.json()
    with FrameSource(log, load_config(config).read_options()) as source:
        sel = source.selection
    assert sel.profile == "mapping"
    assert info["profile"]["key"] == sel.profile
    assert info["profile"]["odom_topics"] == list(sel.odom_topics) == [TOPIC]
    assert info["selected"] == sel.as_dict()
    assert info["reasons"]["odom"] == sel.reasons["odom"]
    assert info["profile"]["providers"] == sel.recognition.providers  # type: ignore[union-attr]


def test_info_checks_the_configuration_as_run_does(tmp_path: Path) -> None:
    """A bad ``[topics.odom]`` is the same one ``error:`` line (exit 2) in info as in run."""
    log = write_platform(_known_flight(), "px4", tmp_path / "px4.mcap")
    config = tmp_path / "bad.toml"
    config.write_text('[topics.odom]\nposition = "/a.pose.position"\n', encoding="utf-8")
    got = run_cli("info", "--config", str(config), str(log))
    assert got.code == 2
    assert got.err.startswith("error:") and "all four or none" in got.err
    assert got.err.count("\n") == 1


def test_identify_dynamics_reads_the_mapped_odometry(tmp_path: Path) -> None:
    """``identify --dynamics`` takes ``[topics.odom]`` as ``run`` does (it had chosen the profile)."""
    from pvreplay.identification.inputs import read_dynamics_log
    from pvreplay.identification.options import IdentifyOptions

    log = write_platform(_known_flight(), "px4", tmp_path / "px4.mcap")
    # the mapping makes the odometry only: the command is named, as for any robot
    options = IdentifyOptions(dynamics=True, cmd_topic="/fmu/in/trajectory_setpoint")
    right = tmp_path / "right.toml"
    right.write_text(MAPPING, encoding="utf-8")
    # the same paths with the linear velocity declared world ENU: read through the mapping, it must differ
    wrong = tmp_path / "wrong.toml"
    wrong.write_text(MAPPING.replace('linear_frame = "ned"', 'linear_frame = "world"'), encoding="utf-8")
    plain = read_dynamics_log(log, 0, options, load_config(None))
    mapped = read_dynamics_log(log, 0, options, load_config(right))
    misread = read_dynamics_log(log, 0, options, load_config(wrong))
    assert mapped["topics"] == plain["topics"]
    assert np.allclose(mapped["odom"], plain["odom"], atol=1e-6)  # the mapping says what PX4's profile says
    assert not np.allclose(misread["odom"], plain["odom"], atol=1e-3)
