"""docs/guarantees.md, each promise checked: outputs are claimed, complete and removed only when
pvreplay wrote them; untrusted text stays text; a wrong scheduler is one error line."""

from __future__ import annotations

import json
import os
import socket
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from pvreplay.commands._outputs import MANIFEST, OutputClaim
from pvreplay.csvsafe import csv_cell
from tests.conftest import run_cli
from tests.test_runner import write_log

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_log(tmp_path_factory.mktemp("g") / "flight.mcap", n=3, broken=False)


# --- output folders ------------------------------------------------------------------------------


def test_force_removes_only_the_files_pvreplay_wrote(flight: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert run_cli("run", str(flight), "--out", str(out)).code == 0
    folder = out / "flight"
    listed = json.loads((folder / MANIFEST).read_text())["files"]
    assert {"frames.csv", "summary.json"} <= set(listed) and any(f.startswith("plots/") for f in listed)
    (folder / "notes.txt").write_text("mine")
    (folder / "plots" / "mine.png").write_bytes(b"mine")
    r = run_cli("run", str(flight), "--out", str(out), "--force")
    assert r.code == 0, r.err
    assert (folder / "notes.txt").read_text() == "mine"
    assert (folder / "plots" / "mine.png").read_bytes() == b"mine"
    assert set(json.loads((folder / MANIFEST).read_text())["files"]) == set(listed)
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_force_refuses_a_folder_pvreplay_did_not_write(flight: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    (out / "flight").mkdir(parents=True)
    (out / "flight" / "thesis.tex").write_text("years of work")
    r = run_cli("run", str(flight), "--out", str(out), "--force")
    assert r.code == 2 and r.err.count("\n") == 1, r.err
    assert "not written by pvreplay" in r.err and "remove or rename it yourself" in r.err
    assert (out / "flight" / "thesis.tex").read_text() == "years of work"
    (out / "flight" / "thesis.tex").unlink()  # an empty folder is no one's work: replaced
    assert run_cli("run", str(flight), "--out", str(out), "--force").code == 0


def test_a_manifest_cannot_make_force_delete_outside_the_folder(tmp_path: Path) -> None:
    from pvreplay.commands._outputs import remove_owned

    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "frames.csv").write_text("x")
    files = ["frames.csv", "../victim.txt", str(victim)]
    (folder / MANIFEST).write_text(json.dumps({"files": files}))
    remove_owned(folder)
    assert victim.read_text() == "keep" and not folder.exists()


def test_a_second_run_into_a_claimed_folder_refuses(flight: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    with OutputClaim(out / "flight", force=False):  # as another pvreplay process mid-run holds it
        r = run_cli("run", str(flight), "--out", str(out), "--force")
    assert r.code == 2 and "another pvreplay process is writing" in r.err, r.err
    assert not (out / "flight").exists()
    assert not out.exists()  # the lock file and the folder made for it went with the claim


def test_two_runs_at_once_one_refuses_nothing_is_lost(flight: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cmds = [
        [sys.executable, "-m", "pvreplay.cli", "run", str(flight), "--out", str(out), "--nmpc", nmpc]
        for nmpc in ("rti", "ipopt")
    ]
    procs = [subprocess.Popen(c, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE) for c in cmds]
    results = [(p.wait(timeout=600), p.stderr.read().decode() if p.stderr else "") for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 2], results
    winner = next(cmds[i][-1] for i, (code, _) in enumerate(results) if code == 0)
    loser_err = next(err for code, err in results if code == 2)
    assert "another pvreplay process is writing" in loser_err or "output folder exists" in loser_err
    summary = json.loads((out / "flight" / "summary.json").read_text())
    assert summary["config"]["nmpc"]["solver"] == winner  # the winner's results, whole
    rows = (out / "flight" / "frames.csv").read_text().splitlines()
    assert len(rows) - 1 == summary["frames"] == 3
    assert sorted(p.name for p in out.iterdir()) == ["flight"]


def test_output_folders_follow_the_umask(flight: Path, tmp_path: Path) -> None:
    old = os.umask(0o027)
    try:
        assert run_cli("run", str(flight), "--out", str(tmp_path / "o")).code == 0
    finally:
        os.umask(old)
    for folder in (tmp_path / "o", tmp_path / "o" / "flight", tmp_path / "o" / "flight" / "plots"):
        assert stat.S_IMODE(folder.stat().st_mode) == 0o750, folder


def test_out_that_is_a_file_is_exit_2(flight: Path, tmp_path: Path) -> None:
    f = tmp_path / "out"
    f.write_text("x")
    r = run_cli("run", str(flight), "--out", str(f))
    assert r.code == 2 and "is a file, not a folder" in r.err and "internal error" not in r.err


def test_a_failed_run_leaves_no_empty_folder(flight: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "blocker"
    blocker.write_text("x")  # the annotated MCAP's folder cannot be made: the run fails mid-way
    r = run_cli(
        "run", str(flight), "--out", str(tmp_path / "new" / "o"), "--mcap-out", str(blocker / "a.mcap")
    )
    assert r.code == 2, r.err
    assert not (tmp_path / "new").exists()


def test_a_failed_identify_leaves_no_empty_folder(tmp_path: Path) -> None:
    log = write_log(tmp_path / "rgb.mcap", n=2, broken=False, odom=False)
    r = run_cli("identify", str(log), "--out", str(tmp_path / "new" / "ident"), "--no-plots")
    assert r.code == 2, r.err
    assert not (tmp_path / "new").exists()


# --- identify --dynamics on an autopilot log ----------------------------------------------------


def test_dynamics_from_a_log_without_camera(tmp_path: Path) -> None:
    from tests.test_identify_dynamics import _true_params, _write_dynamics_log

    log = _write_dynamics_log(tmp_path / "autopilot.mcap", _true_params(5), n=1500)
    r = run_cli("identify", str(log), "--dynamics", "--no-plots", "--out", str(tmp_path / "id"))
    assert r.code == 0, r.err
    assert "no image topic" in r.err and "dynamics only" in r.err
    report = json.loads((tmp_path / "id" / "identify_report.json").read_text())
    assert "lines" not in report and "DMDc" in report["inputs"][0]["lines"]
    assert report["dynamics"]["validation"]["beats_authors"]
    assert (tmp_path / "id" / "dynamics.json").is_file() and not (tmp_path / "id" / "model.json").exists()


# --- reports over damaged runs ------------------------------------------------------------------


def test_report_names_the_counts_of_a_cut_frames_csv(tmp_path: Path) -> None:
    log = write_log(tmp_path / "cut.mcap", n=8, broken=False)
    assert run_cli("run", str(log), "--out", str(tmp_path / "o")).code == 0
    csv_path = tmp_path / "o" / "cut" / "frames.csv"
    lines = csv_path.read_text().splitlines(keepends=True)
    csv_path.write_text("".join(lines[:6]) + lines[6][: len(lines[6]) // 2])  # 5 rows and half a row
    r = run_cli("report", str(tmp_path / "o"), "--out", str(tmp_path / "rep"))
    assert r.code == 0, r.err
    assert "last row is incomplete" in r.err
    assert "has 5 complete rows but summary.json counts 8 frames" in r.err
    per_run = (tmp_path / "rep" / "per_run.csv").read_text().splitlines()
    header, row = per_run[0].split(","), per_run[1].split(",")
    assert row[header.index("frames")] == "5"


# --- untrusted text --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("value", "cell"),
    [
        ("=cmd|calc!A0", "'=cmd|calc!A0"),
        ("+1+1", "'+1+1"),
        ("-x", "'-x"),
        ("@SUM(A1)", "'@SUM(A1)"),
        ("\t=1", "'\t=1"),
        ("\r1", "'\r1"),
        ("-1.5", "-1.5"),  # a number written as text stays a number
        ("-inf", "-inf"),
        ("ok", "ok"),
        (-1.5, "-1.5"),
        (float("nan"), ""),
        (-3, -3),
    ],
)
def test_csv_cells_are_never_formulas(value: object, cell: object) -> None:
    assert csv_cell(value) == cell


def test_a_log_named_like_a_formula_is_text_in_the_report(tmp_path: Path) -> None:
    log = write_log(tmp_path / "=cmd|calc!A0 x.mcap", n=3, broken=False)
    assert run_cli("run", str(log), "--out", str(tmp_path / "o")).code == 0
    r = run_cli("report", str(tmp_path / "o"), "--out", str(tmp_path / "rep"))
    assert r.code == 0, r.err
    import csv

    with (tmp_path / "rep" / "per_run.csv").open(newline="") as fh:
        cells = [c for row in csv.reader(fh) for c in row]
    assert "'=cmd|calc!A0 x" in cells
    assert not [c for c in cells if c[:1] in ("=", "+", "@", "\t", "\r")]
    numeric = [c for c in cells if c.startswith("-")]
    assert all(float(c) < 0 for c in numeric)  # negative numbers untouched


def test_info_shows_names_literally(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COLUMNS", "1000")  # one table row per line, however long the path
    folder = tmp_path / "a["
    folder.mkdir()
    log = write_log(folder / "]run_[test]\x1b[31m.mcap", n=1, broken=False)
    r = run_cli("info", str(log))
    assert r.code == 0, r.err
    assert "run_[test]\\x1b[31m.mcap" in r.out
    assert "\x1b" not in r.out
    assert "a[/]run_[test]" in r.out  # the path's [/] is not markup


def test_errors_show_control_characters_escaped(tmp_path: Path) -> None:
    r = run_cli("info", str(tmp_path / "no\x1b]0;owned\x07.mcap"))
    assert r.code == 2
    assert "\x1b" not in r.err and "\x07" not in r.err and "no\\x1b]0;owned\\x07.mcap" in r.err


# --- --scheduler ----------------------------------------------------------------------------------


@pytest.fixture
def garbage_server() -> str:
    """A plain TCP server on 127.0.0.1 that answers every connection with bytes that are not Dask."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen()
    srv.settimeout(0.2)
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            try:
                conn, _ = srv.accept()
            except OSError:
                continue
            with conn:
                conn.settimeout(1.0)
                try:
                    conn.recv(4096)
                    conn.sendall(b"\xff" * 64 + b"HTTP/1.0 200 OK\r\n\r\nhello")
                except OSError:
                    pass

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    stop.set()
    thread.join(2)
    srv.close()


def test_a_scheduler_that_is_not_dask_is_one_error_line(
    flight: Path, tmp_path: Path, garbage_server: str
) -> None:
    pytest.importorskip("dask.distributed")
    t0 = time.monotonic()
    r = run_cli("run", str(flight), "--out", str(tmp_path / "o"), "--scheduler", garbage_server)
    assert time.monotonic() - t0 < 30  # bounded: the probe times out, never waits on the garbage
    assert r.code == 2, r.err
    assert r.err.startswith("error: cannot reach the Dask scheduler") and r.err.count("\n") == 1, r.err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "address", ["tls://127.0.0.1:8786", "http://127.0.0.1:8786", "tcp://host", "tcp://:1"]
)
def test_a_scheduler_address_pvreplay_cannot_use_is_exit_2(
    flight: Path, tmp_path: Path, address: str
) -> None:
    r = run_cli("run", str(flight), "--out", str(tmp_path / "o"), "--scheduler", address)
    assert r.code == 2 and r.err.startswith("error: --scheduler") and r.err.count("\n") == 1, r.err


def test_plain_tcp_off_this_host_is_warned(caplog: pytest.LogCaptureFixture) -> None:
    from pvreplay.commands._scheduler import checked_scheduler

    with caplog.at_level("WARNING", logger="pvreplay"):
        assert checked_scheduler("tcp://127.0.0.1:8786") == "tcp://127.0.0.1:8786"
        assert checked_scheduler("localhost:8786") == "tcp://localhost:8786"
    assert caplog.records == []
    with caplog.at_level("WARNING", logger="pvreplay"):
        checked_scheduler("tcp://10.1.2.3:8786")
    assert len(caplog.records) == 1 and "not encrypted" in caplog.records[0].getMessage()


def test_the_progress_bar_shows_a_log_name_literally() -> None:
    code = (
        "from pvreplay.progress import ProgressBar\n"
        "b = ProgressBar(True, 1, 'run_[/]x[test]\\x1b[31m.mcap'); b.advance(); b.stop()\n"
    )
    env = {**os.environ, "FORCE_COLOR": "1", "PYTHONPATH": str(REPO), "COLUMNS": "200"}
    proc = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 0, proc.stderr
    assert "run_[/]x[test]\\x1b[31m.mcap" in proc.stdout + proc.stderr
