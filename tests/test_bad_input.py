"""DESIGN "Bad input" end to end: broken files give one error line and exit 2, damage inside a
readable log is a warning, and no byte pattern makes pvreplay raise anything but its own errors.
"""

from __future__ import annotations

import contextlib
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pvreplay.errors import PvreplayError
from pvreplay.io.formats.open import open_log
from pvreplay.io.write.logs import open_writer
from tests.conftest import run_cli

COLOR = "/camera/color/image_raw"
DEPTH = "/camera/aligned_depth_to_color/image_raw"
ODOM = "/dji_sdk/odometry"
SUFFIX = {"ros1": ".bag", "ros2": "", "ros2-mcap": "", "mcap": ".mcap"}


def write_small_log(
    path: Path, fmt: str, frames: int = 6, *, compressed: bool = False, size: tuple[int, int] = (24, 32)
) -> Path:
    """A tiny RGB-D flight with odometry, in ``fmt``."""
    rng = np.random.default_rng(1)
    with open_writer(path, fmt, overwrite=True) as writer:
        for i in range(frames):
            t = 1_000_000_000 + i * 33_000_000
            color = rng.integers(0, 255, size=(*size, 3), dtype=np.uint8)
            depth = rng.integers(400, 5000, size=size, dtype=np.uint16)
            writer.add_color(COLOR, t, color, compressed="jpeg" if compressed else None)
            writer.add_depth(DEPTH, t, depth, compressed=compressed)
            writer.add_odometry(ODOM, t, position=(i, 0, 3), yaw=0.1, linear=(1, 0, 0), angular=(0, 0, 0))
    return path


def storage_file(path: Path) -> Path:
    """The one file holding the messages (a bag directory's storage file, or the file itself)."""
    if path.is_dir():
        return next(p for p in sorted(path.iterdir()) if p.suffix in (".db3", ".mcap"))
    return path


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("error: ")]
    assert len(errors) == 1, lines
    assert "Traceback" not in err
    return errors[0]


@pytest.mark.parametrize(
    ("content", "needle"),
    [(b"", "file is empty"), (b"\x00" * 64, "not a ROS 1 bag"), (b"#ROSBAG V1.2\n" + b"\x00" * 64, "1.2")],
)
def test_broken_files_exit_2_with_one_line(tmp_path: Path, content: bytes, needle: str) -> None:
    path = tmp_path / "broken.bag"
    path.write_bytes(content)
    result = run_cli("info", str(path))
    assert result.code == 2
    line = one_error_line(result.err)
    assert str(path) in line and needle in line


def test_directory_without_bag_files(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("hello")
    result = run_cli("info", str(tmp_path))
    assert result.code == 2
    assert "holds no bag files" in one_error_line(result.err)


def test_missing_file_and_bad_topic_override(tmp_path: Path) -> None:
    assert run_cli("info", str(tmp_path / "nope.bag")).code == 2
    log = write_small_log(tmp_path / "ok.mcap", "mcap")
    result = run_cli("info", str(log), "--color-topic", "/nope")
    assert result.code == 2
    line = one_error_line(result.err)
    assert "/nope" in line and COLOR in line  # lists the topics that exist


@pytest.mark.parametrize("fmt", ["ros1", "ros2", "ros2-mcap", "mcap"])
def test_info_json_on_generated_logs(tmp_path: Path, fmt: str) -> None:
    log = write_small_log(tmp_path / f"flight{SUFFIX[fmt]}", fmt, compressed=fmt == "mcap")
    result = run_cli("info", "--json", str(log))
    assert result.code == 0, result.err
    info = result.json()
    counts = {t["name"]: t["count"] for t in info["topics"]}
    assert counts[ODOM] == 6
    color = COLOR + "/compressed" if fmt == "mcap" else COLOR
    assert info["selected"]["odom"] == ODOM
    assert info["truncated"] is False
    assert info["start_ns"] == 1_000_000_000 and info["end_ns"] == 1_000_000_000 + 5 * 33_000_000
    assert sum(counts.values()) == info["message_count"] == 18
    assert info["selected"]["color"] in (COLOR, color)


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_truncated_log_is_read_up_to_the_damage(tmp_path: Path, fmt: str) -> None:
    # images large enough that the log spans several chunks, so a cut keeps some of them
    log = write_small_log(tmp_path / f"flight{SUFFIX[fmt]}", fmt, frames=40, size=(240, 320))
    data = log.read_bytes()
    cut = tmp_path / f"cut{SUFFIX[fmt]}"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    result = run_cli("info", "--json", str(cut))
    assert result.code == 0, result.err
    info = result.json()
    assert info["truncated"] is True
    assert 0 < info["message_count"] < 120
    assert "warning:" in result.err


def _mutate(data: bytes, cut: float, flips: list[tuple[float, int]]) -> bytes:
    buf = bytearray(data[: max(1, int(len(data) * cut))])
    for where, value in flips:
        buf[int(where * (len(buf) - 1))] ^= value or 1
    return bytes(buf)


def _read_everything(path: Path) -> None:
    with open_log(path) as reader:
        reader.topics()
        reader.time_range()
        for _ in reader.messages():
            pass


@pytest.fixture(scope="module")
def templates(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("templates")
    return {
        fmt: write_small_log(root / f"t_{fmt.replace('-', '_')}{SUFFIX[fmt]}", fmt, frames=3)
        for fmt in ("ros1", "ros2", "ros2-mcap", "mcap")
    }


@pytest.mark.parametrize("fmt", ["ros1", "ros2", "ros2-mcap", "mcap"])
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    cut=st.floats(0.0, 1.0),
    flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)), max_size=4),
)
def test_damaged_logs_raise_only_pvreplay_errors(
    templates: dict[str, Path], tmp_path_factory: pytest.TempPathFactory, fmt: str, cut: float, flips: list
) -> None:
    source = templates[fmt]
    work = tmp_path_factory.mktemp("damaged")
    if source.is_dir():
        target = work / source.name
        shutil.copytree(source, target)
        victim = storage_file(target)
    else:
        target = victim = work / source.name
        shutil.copy(source, target)
    victim.write_bytes(_mutate(storage_file(source).read_bytes(), cut, flips))
    with contextlib.suppress(PvreplayError):  # anything else fails the test
        _read_everything(target)
