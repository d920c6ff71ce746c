"""``pvreplay report`` end to end: two simulated + replayed flights, the HTML page, the error cases."""

from __future__ import annotations

import base64
import csv
import json
import math
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from pvreplay.commands.report import OUTPUTS, ReportOptions, write_report
from tests.conftest import run_cli
from tests.test_report_batch import write_run

SIGNALS = ("err_r", "err_theta", "err_vx")


@pytest.fixture(scope="module")
def replayed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``OUT`` of ``pvreplay run`` over two 3 s simulated flights with different seeds."""
    root = tmp_path_factory.mktemp("flights")
    logs = []
    for k in (1, 2):
        log = root / f"flight{k}.mcap"
        r = run_cli("simulate", "--out", str(log), "--duration", "3", "--seed", str(k))
        assert r.code == 0, r.err
        logs.append(str(log))
    r = run_cli("run", *logs, "--out", str(root / "out"), "--preset", "sim")
    assert r.code == 0, r.err
    return root / "out"


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def num(text: str) -> float:
    return math.nan if text == "" else float(text)


def test_cli_end_to_end_on_two_replayed_runs(replayed: Path, tmp_path: Path) -> None:
    out = tmp_path / "rep"
    r = run_cli("report", str(replayed), "--out", str(out))
    assert r.code == 0, r.err
    assert "2 runs found: flight1, flight2" in r.out
    for name in OUTPUTS:
        assert (out / name).is_file()
        assert f"wrote {out / name}" in r.out
    assert "feature_extraction" in r.out and "18.1" in r.out

    per_run = {row["run"]: row for row in read_csv(out / "per_run.csv")}
    assert set(per_run) == {"flight1", "flight2"}
    first_abs: dict[str, list[float]] = {s: [] for s in SIGNALS}
    for name, row in per_run.items():
        frames = read_csv(replayed / name / "frames.csv")
        ok = [f for f in frames if f["status"] == "ok"]
        assert int(row["frames"]) == len(frames) and int(row["n_ok"]) == len(ok) > 10
        for s in SIGNALS:  # recomputed here from frames.csv with the paper's formulas
            a = np.abs([float(f[s]) for f in ok if f[s] != ""])
            assert num(row[f"{s}_mean"]) == pytest.approx(a.sum() / a.size, rel=1e-12)
            std = math.sqrt(((a - a.mean()) ** 2).sum() / (a.size - 1))
            assert num(row[f"{s}_std"]) == pytest.approx(std, rel=1e-9)
            first_abs[s].append(abs(float(ok[0][s])))
        summary = json.loads((replayed / name / "summary.json").read_text())
        if summary["counts"]["ok"] == summary["frames"]:  # then the runner's statistics are the same set
            assert num(row["err_r_mean"]) == pytest.approx(summary["statistics"]["err_r"]["mean"], rel=1e-12)

    across = read_csv(out / "across_runs.csv")
    assert list(across[0]) == ["t_s"] + [f"{s}_{k}" for s in SIGNALS for k in ("mean", "std", "n_runs")]
    assert num(across[1]["t_s"]) == pytest.approx(0.05)
    for s in SIGNALS:  # t = 0 is each run's first ok frame
        assert int(across[0][f"{s}_n_runs"]) == 2
        assert num(across[0][f"{s}_mean"]) == pytest.approx(np.mean(first_abs[s]), rel=1e-12)
    runtime = {row["stage"]: row for row in read_csv(out / "runtime.csv")}
    assert num(runtime["nmpc"]["paper_jetson_ms"]) == 3.0
    assert int(runtime["total"]["n"]) == sum(int(row["frames"]) for row in per_run.values())


class _Refs(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.refs: list[tuple[str, str, str]] = []
        self.tags: set[str] = set()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.add(tag)
        for k, v in attrs:
            if k in ("src", "href") and v is not None:
                self.refs.append((tag, k, v))


def test_html_is_self_contained(replayed: Path, tmp_path: Path) -> None:
    result = write_report([replayed], tmp_path / "rep")
    text = result.files["report.html"].read_text(encoding="utf-8")
    assert "http" not in text  # no network reference of any kind
    parser = _Refs()
    parser.feed(text)
    assert not parser.tags & {"link", "script", "iframe", "object"}
    srcs = [v for tag, k, v in parser.refs if k == "src"]
    assert len(srcs) == 2 and len(parser.refs) == 2  # the two figures and nothing else
    for v in srcs:
        assert v.startswith("data:image/png;base64,")
        png = base64.b64decode(v.split(",", 1)[1], validate=True)
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
    embedded = {base64.b64decode(v.split(",", 1)[1]) for v in srcs}
    assert embedded == {
        (tmp_path / "rep" / n).read_bytes() for n in ("errors_across_runs.png", "runtime.png")
    }
    assert "flight1" in text and "18.1" in text


def test_existing_output_needs_force(replayed: Path, tmp_path: Path) -> None:
    out = tmp_path / "rep"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert run_cli("report", str(replayed / "flight1"), "--out", str(out)).code == 0
    assert (
        "1 run found: flight1"
        in run_cli("report", str(replayed / "flight1"), "--out", str(out), "--force").out
    )
    r = run_cli("report", str(replayed / "flight1"), "--out", str(out))
    assert r.code == 2
    assert r.err.startswith("error: ") and "report output exists" in r.err and "--force" in r.err
    assert len(r.err.strip().splitlines()) == 1
    assert (out / "notes.txt").read_text() == "mine"  # --force replaced only the report's own files
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary folder left


def test_error_cases_are_one_line_exit_2(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    r = run_cli("report", str(empty), "--out", str(tmp_path / "o1"))
    assert r.code == 2 and "no runs found" in r.err and str(empty) in r.err
    bad = write_run(tmp_path / "bad", [0, 1], ["ok", "ok"], err_r=[0.0, 1.0])
    r = run_cli("report", str(bad), "--out", str(tmp_path / "o2"))
    assert r.code == 2 and "lacks the column(s) err_theta, err_vx" in r.err and "frames.csv" in r.err
    r = run_cli("report", str(tmp_path / "nope"), "--out", str(tmp_path / "o3"))
    assert r.code == 2 and "no such folder" in r.err
    r = run_cli("report", str(bad), "--out", str(tmp_path / "o4"), "--signals", "err_r", "--grid-s", "0")
    assert r.code == 2 and "--grid-s" in r.err
    assert len(r.err.strip().splitlines()) == 1
    old = run_cli("report", str(bad), "--out", str(tmp_path / "o4"), "--signals", "err_r", "--grid", "0")
    assert (
        old.code == 2
        and old.err.splitlines()[0] == "warning: report --grid is deprecated: use --grid-s (seconds)"
    )
    assert not (tmp_path / "o1").exists() and not (tmp_path / "o2").exists()


def test_no_valid_frame_anywhere_fails_with_exit_1_but_writes_tables(tmp_path: Path) -> None:
    dead = write_run(tmp_path / "runs" / "dead", [0, 10**8], ["no_lines", "no_odom"], err_r=[1.0, 2.0])
    r = run_cli("report", str(dead.parent), "--out", str(tmp_path / "o"), "--signals", "err_r")
    assert r.code == 1 and "no run has a frame with status ok" in r.err
    rows = read_csv(tmp_path / "o" / "per_run.csv")
    assert rows[0]["n_no_lines"] == "1" and rows[0]["valid"] == "0"


def test_library_options_signals_and_valid_statuses(tmp_path: Path) -> None:
    p = write_run(
        tmp_path / "runs" / "r", [0, 10**8, 2 * 10**8], ["ok", "no_depth", "ok"], err_r=[1.0, -3.0, 2.0]
    )
    res = write_report(
        [p.parent],
        tmp_path / "o",
        ReportOptions(signals=("err_r",), valid_statuses=("ok", "no_depth"), grid_s=0.1),
    )
    assert res.grid_steps == 3 and res.runs == ("r",)
    rows = read_csv(tmp_path / "o" / "across_runs.csv")
    assert [num(r["err_r_mean"]) for r in rows] == [1.0, 3.0, 2.0]
    assert [r["err_r_std"] for r in rows] == ["", "", ""]  # one run: no spread
    assert res.per_run[0]["err_r_mean"] == pytest.approx(2.0)
