"""Issue 19, round 3 of "nothing lost": hostile files and paths that lost data or wrote where they must not.

Each test builds its hostile fixture in ``tmp_path`` (pvreplay's own writers, then byte
surgery or planted links) and checks that nothing outside ``--out`` changes, that a refusal is
one clear ``error:`` line, and that every colour frame is accounted for.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import pytest

from pvreplay.commands._outputs import OutputClaim
from pvreplay.errors import InputError
from tests.conftest import run_cli
from tests.test_runner import write_log


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# -- 1. the lock file is never opened through a link ----------------------------------------------


@pytest.mark.parametrize("dangling", [False, True], ids=["to-a-file", "dangling"])
def test_planted_lock_link_is_refused(tmp_path: Path, dangling: bool) -> None:
    log = write_log(tmp_path / "flight.mcap", 3, broken=False)
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / ("created-by-link" if dangling else "victim.txt")
    if not dangling:
        victim.write_text("precious\n")
    (out / ".flight.lock").symlink_to(victim)
    r = run_cli("run", str(log), "--out", str(out))
    assert r.code == 2, r.err
    assert "symbolic link" in r.err and r.err.count("error:") == 1
    if dangling:
        assert not victim.exists()
    else:
        assert victim.read_text() == "precious\n"
    assert not (out / "flight").exists()


def test_lock_that_is_a_hard_link_is_refused(tmp_path: Path) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    out = tmp_path / "out"
    out.mkdir()
    os.link(victim, out / ".flight.lock")
    with pytest.raises(InputError, match="hard link"):
        OutputClaim(out / "flight", force=False).acquire()
    assert victim.read_text() == "precious\n"


def test_sweep_refuses_a_planted_lock_link(tmp_path: Path) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / ".sweep.lock").symlink_to(victim)
    with pytest.raises(InputError, match="symbolic link"):
        OutputClaim(out / "sweep", force=False, command="sweep").acquire()
    assert victim.read_text() == "precious\n"


# -- 3. an interrupted run removes only its own temporary folders ---------------------------------


def test_discard_temps_leaves_another_outputs_temporaries(tmp_path: Path) -> None:
    with OutputClaim(tmp_path / "x", force=False) as mine, OutputClaim(tmp_path / "x.y", force=False) as other:
        theirs = other.temp_dir()
        (theirs / "frames.csv").write_text("t_ns\n1\n")
        own = mine.temp_dir()
        worker = OutputClaim(tmp_path / "x", force=False, lock=False, token=mine.token).temp_dir()
        stranger = OutputClaim(tmp_path / "x", force=False, lock=False).temp_dir()  # another holder's
        mine.discard_temps()
        assert not own.exists() and not worker.exists()
        assert (theirs / "frames.csv").read_text() == "t_ns\n1\n"
        assert stranger.exists()


# -- 5. --mcap-out never names the input, nor lies inside a run folder ----------------------------


def test_mcap_out_naming_the_input_is_refused_even_with_force(tmp_path: Path) -> None:
    log = write_log(tmp_path / "flight.mcap", 3, broken=False)
    before = _digest(log)
    link = tmp_path / "link.mcap"
    link.symlink_to(log)
    for target in (log, link):
        r = run_cli("run", str(log), "--out", str(tmp_path / "out"), "--mcap-out", str(target), "--force")
        assert r.code == 2 and "input log" in r.err, r.err
    assert _digest(log) == before
    assert not (tmp_path / "out" / "flight").exists()


def test_mcap_out_inside_the_run_folder_is_refused_up_front(tmp_path: Path) -> None:
    log = write_log(tmp_path / "flight.mcap", 3, broken=False)
    out = tmp_path / "out"
    r = run_cli("run", str(log), "--out", str(out), "--mcap-out", str(out / "flight" / "a.mcap"), "--force")
    assert r.code == 2 and "inside the run's output folder" in r.err, r.err
    assert not (out / "flight").exists()


# -- 2. simulate --force replaces only a bag folder pvreplay wrote ---------------------------------


def _tiny_bag(path: Path, fmt: str, text: str, *, overwrite: bool = False) -> None:
    from pvreplay.io.write.logs import open_writer

    with open_writer(path, fmt, overwrite=overwrite) as w:
        w.add_message("/a", "std_msgs/msg/String", 1_000, {"data": text})


@pytest.mark.parametrize("fmt", ["ros2", "ros2-mcap"])
def test_force_never_deletes_a_folder_of_recordings_or_configs(tmp_path: Path, fmt: str) -> None:
    from pvreplay.io.write.logs import open_writer

    recordings = tmp_path / "recordings"
    recordings.mkdir()
    write_log(recordings / "a.mcap", 2, broken=False)
    write_log(recordings / "b.mcap", 2, broken=False)
    configs = tmp_path / "configs"
    configs.mkdir()
    (configs / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (configs / "grid.yaml").write_text("a: 1\n")
    for folder in (recordings, configs):
        before = {p.name: _digest(p) for p in folder.iterdir()}
        with pytest.raises(InputError, match="not a ROS 2 bag pvreplay wrote"):
            open_writer(folder, fmt, overwrite=True)
        assert {p.name: _digest(p) for p in folder.iterdir()} == before


@pytest.mark.parametrize("fmt", ["ros2", "ros2-mcap"])
def test_force_replaces_its_own_bag_but_not_one_with_a_stranger_inside(tmp_path: Path, fmt: str) -> None:
    from pvreplay.io.formats.open import open_log
    from pvreplay.io.write.logs import open_writer

    bag = tmp_path / "bag"
    _tiny_bag(bag, fmt, "old")
    _tiny_bag(bag, fmt, "new", overwrite=True)  # its own bag: replaced
    with open_log(bag) as reader:
        assert [bytes(m.data)[-4:-1] for m in reader.messages()] == [b"new"]
    (bag / "notes.txt").write_text("mine\n")
    with pytest.raises(InputError, match="not a ROS 2 bag pvreplay wrote"):
        open_writer(bag, fmt, overwrite=True)
    assert (bag / "notes.txt").read_text() == "mine\n" and (bag / "metadata.yaml").is_file()


def test_simulate_force_refuses_a_folder_of_mcap_files(tmp_path: Path) -> None:
    folder = tmp_path / "flights"
    folder.mkdir()
    write_log(folder / "a.mcap", 2, broken=False)
    before = _digest(folder / "a.mcap")
    r = run_cli("simulate", "--out", str(folder), "--format", "ros2", "--force", "--duration", "0.2")
    assert r.code == 2 and "not a ROS 2 bag pvreplay wrote" in r.err, (r.code, r.err)
    assert _digest(folder / "a.mcap") == before
