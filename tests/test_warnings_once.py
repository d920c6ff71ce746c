"""Every warning is printed once per command, though the command opens the log several times.

Issue 8: ``info`` printed a reader warning on stderr and again under its tables, and ``run``
printed the damage of a ROS 1 bag twice (the replay's reader and the truth reader each
found it). Truth here: the damage written into the fixture, one damaged chunk per log.
"""

from __future__ import annotations

import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

from tests.conftest import run_cli
from tests.test_damage import FRAMES, T0, _mcap_parts, _ros1_parts, _set, _write


@pytest.fixture(scope="module")
def damaged(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """An MCAP with one chunk's bytes flipped (its CRC fails) and a ROS 1 bag with one bad data_len."""
    root = tmp_path_factory.mktemp("once")
    out = {}
    (root / "m").mkdir()
    mcap = _write(root / "m", "mcap")
    blob = bytearray(mcap.read_bytes())
    part = _mcap_parts(bytes(blob))[0][2]
    blob[(part.start + part.end) // 2] ^= 0x5A
    out["mcap"] = root / "crc.mcap"
    out["mcap"].write_bytes(bytes(blob))
    (root / "b").mkdir()
    bag = _write(root / "b", "ros1")
    blob = bytearray(bag.read_bytes())
    times = [T0 + i * 33_000_000 for i in range(FRAMES)]
    at, width = _ros1_parts(bag, bytes(blob), times)[1][2 * 3 + 1]  # the third chunk's data_len
    _set(blob, at, width, 0x7FFFFFF0)
    out["ros1"] = root / "len.bag"
    out["ros1"].write_bytes(bytes(blob))
    return out


def _warnings(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("warning:")]


def _assert_once(out: str, err: str, log: Path) -> None:
    lines = _warnings(err)
    repeated = {line: n for line, n in Counter(lines).items() if n > 1}
    assert not repeated, repeated
    damage = [line for line in lines if "damaged chunk at byte" in line]
    assert len(damage) == 1 and str(log) in damage[0], lines
    detail = damage[0].split("damaged chunk at byte", 1)[1]
    assert detail not in out  # not repeated under the tables / in the summary


@pytest.mark.parametrize("fmt", ["mcap", "ros1"])
def test_info_prints_each_warning_once(damaged: dict[str, Path], fmt: str) -> None:
    r = run_cli("info", str(damaged[fmt]))
    assert r.code == 0, r.err
    _assert_once(r.out, r.err, damaged[fmt])
    n = len(_warnings(r.err))
    assert f"{n} (on stderr)" in r.out  # the tables say how many there were
    r = run_cli("info", str(damaged[fmt]), "--json")
    _assert_once("", r.err, damaged[fmt])
    assert len(r.json()["warnings"]) == n


@pytest.mark.parametrize("fmt", ["mcap", "ros1"])
def test_run_prints_each_warning_once(damaged: dict[str, Path], tmp_path: Path, fmt: str) -> None:
    r = run_cli("run", str(damaged[fmt]), "--out", str(tmp_path / "out"))
    assert r.code == 0, r.err
    _assert_once(r.out, r.err, damaged[fmt])


def test_run_with_workers_prints_each_warning_once(damaged: dict[str, Path], tmp_path: Path) -> None:
    """Pool workers print their own warnings: the same rule holds there."""
    proc = subprocess.run(
        [sys.executable, "-m", "pvreplay", "run", str(damaged["mcap"]), str(damaged["ros1"]),
         "--workers", "2", "--out", str(tmp_path / "out")],
        capture_output=True, text=True, check=False, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    # the reader's warnings, which name their log (a pipeline note such as the model's dt is
    # one per log, and each worker prints its own log's)
    lines = [line for line in _warnings(proc.stderr) if any(str(log) in line for log in damaged.values())]
    assert not {line for line, n in Counter(lines).items() if n > 1}, lines
    for log in damaged.values():
        assert sum(1 for line in lines if "damaged chunk at byte" in line and str(log) in line) == 1, lines
