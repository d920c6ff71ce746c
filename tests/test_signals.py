"""SIGINT and SIGTERM stop ``pvreplay run`` within 2 s, serial and with ``--workers 2``, leaving
no worker, no temporary file or folder, and only complete outputs (docs/guarantees.md)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.test_runner import write_log

REPO = Path(__file__).resolve().parents[1]
#: The promise of docs/guarantees.md: all work stopped within this time of the signal.
STOP_S = 2.0
#: Bound on waiting for the run to be mid-way (a loaded machine replays slowly).
START_TIMEOUT_S = 240.0
LOGS = ("a", "b", "c", "d")


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    root = tmp_path_factory.mktemp("signal_logs")
    first = write_log(root / "a.mcap", n=16, broken=False)
    paths = [first]
    for name in LOGS[1:]:
        paths.append(Path(shutil.copy(first, root / f"{name}.mcap")))
    return paths


def _descendants(pid: int) -> set[int]:
    """Child processes (recursively) of ``pid``, from /proc (psutil is not a dependency)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(entry.name))
    found, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            if c not in found:
                found.add(c)
                todo.append(c)
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait_mid_run(proc: subprocess.Popen[bytes], out: Path, workers: int) -> None:
    """Until a replay is writing (a temporary folder exists) and, with workers, the pool is up."""
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(
                f"the run ended before the signal: {proc.stderr.read().decode() if proc.stderr else ''}"
            )
        busy = out.is_dir() and any(out.glob(".*.tmp"))
        if busy and len(_descendants(proc.pid)) >= (workers if workers > 1 else 0):
            return
        time.sleep(0.05)
    pytest.fail("the run did not start replaying in time")


def _check_outputs(out: Path) -> list[str]:
    """Each OUT/<stem> absent or complete: the manifest and every file it lists; nothing hidden left."""
    if not out.exists():
        return []
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []  # no .tmp, no .lock
    complete = []
    for folder in sorted(out.iterdir()):
        manifest = json.loads((folder / ".pvreplay-manifest.json").read_text())
        assert {"frames.csv", "summary.json"} <= set(manifest["files"])
        assert all((folder / f).is_file() for f in manifest["files"])
        summary = json.loads((folder / "summary.json").read_text())
        rows = (folder / "frames.csv").read_text().splitlines()
        assert len(rows) - 1 == summary["frames"] == 16
        complete.append(folder.name)
    return complete


@pytest.mark.parametrize("workers", [1, 2], ids=["serial", "workers2"])
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_stops_everything_cleanly(logs: list[Path], tmp_path: Path, signum: int, workers: int) -> None:
    tmpdir = tmp_path / "tmpdir"
    tmpdir.mkdir()
    out = tmp_path / "out"
    env = {**os.environ, "TMPDIR": str(tmpdir), "PYTHONPATH": str(REPO)}
    cmd = [sys.executable, "-m", "pvreplay.cli", "run", *map(str, logs), "--out", str(out)]
    cmd += ["--workers", str(workers), "--mcap-out", str(tmp_path / "annotated.mcap")]
    proc = subprocess.Popen(
        cmd, env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    try:
        _wait_mid_run(proc, out, workers)
        family = _descendants(proc.pid)
        t0 = time.monotonic()
        if signum == signal.SIGINT:
            os.killpg(proc.pid, signum)  # Ctrl-C: the terminal signals the whole process group
        else:
            proc.send_signal(signum)  # kill PID: the CLI process alone
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            pytest.fail("the run did not stop within 30 s of the signal")
        stopped = time.monotonic() - t0
        err = proc.stderr.read().decode() if proc.stderr else ""
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    print(f"stopped {stopped:.2f} s after the signal")
    assert stopped < STOP_S, (stopped, err)
    assert proc.returncode == 128 + signum, err
    assert err.strip().splitlines()[-1].startswith("error: interrupted"), err
    assert "Traceback" not in err, err
    time.sleep(0.2)  # a killed worker's entry in /proc goes with its reaping
    assert [p for p in family | _descendants(proc.pid) if _alive(p)] == []
    assert sorted(p.name for p in tmpdir.iterdir()) == []
    done = _check_outputs(out)
    assert len(done) < len(LOGS)  # it was interrupted: not everything was written
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".") or p.name.endswith(".partial")]
    assert leftovers == []
    annotated = {p.name for p in tmp_path.glob("annotated_*.mcap")}
    assert {f"annotated_{s}.mcap" for s in done} <= annotated  # no half one: no .partial above


def test_workers_do_not_outlive_a_killed_cli(logs: list[Path], tmp_path: Path) -> None:
    """SIGKILL cannot be handled: the workers notice their parent is gone and exit by themselves."""
    out = tmp_path / "out"
    env = {**os.environ, "TMPDIR": str(tmp_path), "PYTHONPATH": str(REPO)}
    cmd = [sys.executable, "-m", "pvreplay.cli", "run", *map(str, logs), "--out", str(out), "--workers", "2"]
    proc = subprocess.Popen(cmd, env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        _wait_mid_run(proc, out, 2)
        family = _descendants(proc.pid)
        proc.kill()
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    deadline = time.monotonic() + 5.0  # the watchdog looks twice a second; cleanup, then exit
    while time.monotonic() < deadline and [p for p in family if _alive(p)]:
        time.sleep(0.1)
    survivors = [p for p in family if _alive(p)]
    for p in survivors:
        os.kill(p, signal.SIGKILL)
    assert survivors == []
