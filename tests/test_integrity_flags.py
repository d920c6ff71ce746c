"""``--no-crc`` and ``--[no-]check-db``: the integrity checks a user can turn off (or on), per command.

Truth: damage written into the fixtures where only that check can see it (bytes flipped
inside an uncompressed MCAP chunk: only its CRC notices; a damaged page of a table the
replay never reads: only sqlite's quick_check notices).
"""

from __future__ import annotations

import json
import sqlite3
import struct
from pathlib import Path
from typing import Any

import pytest

from pvreplay.errors import InputError
from tests.conftest import run_cli
from tests.test_damage import FRAMES, _write
from tests.test_warnings_once import damaged  # noqa: F401  (the fixture)


def test_run_no_crc_reads_what_the_crc_would_skip(damaged: dict[str, Path], tmp_path: Path) -> None:  # noqa: F811
    checked = run_cli("run", str(damaged["mcap"]), "--out", str(tmp_path / "a"), "--json")
    assert checked.code == 0, checked.err
    assert "fails its CRC check" in checked.err
    fast = run_cli("run", str(damaged["mcap"]), "--out", str(tmp_path / "b"), "--json", "--no-crc")
    assert fast.code == 0, fast.err
    assert "CRC" not in fast.err
    a, b = json.loads(checked.out), json.loads(fast.out)
    # both give every frame a row: with the CRC the damaged chunk's frame is a decode_error
    # (its time from the chunk's message index, issue 19); without, it is read, unnoticed
    assert a["frames"] == b["frames"] == FRAMES
    assert a["counts"]["decode_error"] >= 1
    assert a["input"]["damaged_chunks"] == 1 and b["input"]["damaged_chunks"] == 0
    assert a["config"]["sync"]["validate_crcs"] is True and b["config"]["sync"]["validate_crcs"] is False


def test_info_no_crc(damaged: dict[str, Path]) -> None:  # noqa: F811
    checked, fast = (
        run_cli("info", str(damaged["mcap"]), "--json"),
        run_cli("info", str(damaged["mcap"]), "--json", "--no-crc"),
    )
    assert checked.code == fast.code == 0
    assert checked.json()["warnings"] and fast.json()["warnings"] == [] and fast.err == ""


@pytest.mark.parametrize("command", ["info", "run", "identify", "sweep"])
def test_every_reading_command_passes_the_flags_to_the_reader(
    command: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The reader is opened with what the flags say (spied, then stopped with an input error)."""
    seen: list[dict[str, Any]] = []

    def spy(path: Any, **kwargs: Any) -> Any:
        seen.append(kwargs)
        raise InputError("stopped by the test", path=path)

    monkeypatch.setattr("pvreplay.io.stream.frames.open_log", spy)
    monkeypatch.setattr("pvreplay.commands.info.open_log", spy)
    log = tmp_path / "x.mcap"
    log.write_bytes(b"\x89MCAP0\r\n")
    grid = tmp_path / "grid.toml"
    grid.write_text("[servo]\neta_zd = [4.0, 5.0]\n")
    args = {
        "info": ["info", str(log)],
        "run": ["run", str(log), "--out", str(tmp_path / "r")],
        "identify": ["identify", str(log), "--out", str(tmp_path / "i")],
        "sweep": ["sweep", str(log), "--grid", str(grid), "--out", str(tmp_path / "s"), "--force"],
    }[command]
    for flags, want in (
        ([], {"validate_crcs": True, "check_db": True}),  # the defaults: every check on
        (["--no-crc"], {"validate_crcs": False, "check_db": True}),
        (["--no-check-db"], {"validate_crcs": True, "check_db": False}),
        (["--no-crc", "--no-check-db", "--check-db"], {"validate_crcs": False, "check_db": True}),
    ):
        seen.clear()
        r = run_cli(*args, *flags)
        assert "stopped by the test" in r.err + r.out, (r.code, r.err)
        assert seen and all(kw == want for kw in seen), (flags, seen)


@pytest.fixture(scope="module")
def bad_metadata_page(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A ROS 2 sqlite3 bag whose ``metadata`` table page is damaged: no message row is affected."""
    root = tmp_path_factory.mktemp("checkdb")
    bag = _write(root, "ros2")
    db = next(bag.glob("*.db3"))
    with sqlite3.connect(f"file:{db}?mode=ro&immutable=1", uri=True) as con:
        pages = dict(con.execute("SELECT name, rootpage FROM sqlite_master WHERE type = 'table'").fetchall())
    blob = bytearray(db.read_bytes())
    size = struct.unpack_from(">H", blob, 16)[0]
    blob[(pages["metadata"] - 1) * size] ^= 0x55  # the page's b-tree type byte
    db.write_bytes(bytes(blob))
    return bag


def test_check_db_finds_damage_a_read_does_not_touch(bad_metadata_page: Path, tmp_path: Path) -> None:
    """On by default: the damage is a warning (once, naming the bag), and nothing is lost."""
    unchecked = run_cli("info", str(bad_metadata_page), "--json", "--no-check-db")
    assert unchecked.code == 0, unchecked.err
    assert unchecked.json()["warnings"] == [] and unchecked.err == ""  # the replay's reads never see it
    checked = run_cli("info", str(bad_metadata_page), "--json")
    assert checked.code == 0, checked.err
    [warning] = checked.json()["warnings"]
    assert "quick_check finds damage" in warning
    lines = [line for line in checked.err.splitlines() if "quick_check" in line]
    assert len(lines) == 1 and lines[0].startswith(f"warning: {bad_metadata_page}: ")
    assert checked.json()["message_count"] == unchecked.json()["message_count"]  # not fatal
    r = run_cli("run", str(bad_metadata_page), "--out", str(tmp_path / "out"), "--json")
    assert r.code == 0, r.err
    assert sum("quick_check" in line for line in r.err.splitlines()) == 1
    summary = json.loads(r.out)
    assert summary["frames"] == FRAMES and any("quick_check" in w for w in summary["input"]["warnings"])


def test_check_db_is_quiet_on_a_sound_bag(tmp_path: Path) -> None:
    bag = _write(tmp_path, "ros2")
    r = run_cli("info", str(bag), "--json")
    assert r.code == 0 and r.json()["warnings"] == [] and r.err == ""
