"""``pvreplay sweep``: grid checking, rows identical to separate runs, shared work, failures, Ctrl-C, Dask."""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from pvreplay.commands import sweep as sweeper
from pvreplay.commands.run import run_log
from pvreplay.errors import ConfigError, WorkFailedError
from pvreplay.settings.pipeline import load_config
from tests.conftest import run_cli
from tests.test_runner import write_log

N_FRAMES = 5
GRID = """
servo.K = [[150, 0.5], [300, 0.8]]
extract.line_fit = ["huber", "l1"]
"""
TIMING = re.compile(r"^t_\w+_ms$")


def _grid(tmp: Path, text: str = GRID) -> Path:
    path = tmp / "grid.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _frames(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        return list(reader.fieldnames or []), list(reader)


@pytest.fixture(scope="module")
def swept(tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    root = tmp_path_factory.mktemp("sweep")
    a = write_log(root / "a.mcap", n=N_FRAMES, broken=False)
    b = write_log(root / "b.mcap", n=N_FRAMES + 1, broken=True)
    calls = {"extract": 0}
    from pvreplay.pipeline.replay import ReplayPipeline

    original = ReplayPipeline.extract

    def counting(self: ReplayPipeline, frame: object) -> object:
        calls["extract"] += 1
        return original(self, frame)  # type: ignore[arg-type]

    ReplayPipeline.extract = counting  # type: ignore[method-assign]
    try:
        result = sweeper.sweep([a, b], _grid(root), root / "out")
    finally:
        ReplayPipeline.extract = original  # type: ignore[method-assign]
    return SimpleNamespace(root=root, logs=(a, b), result=result, calls=calls, out=root / "out")


def test_every_row_equals_a_separate_run(swept: SimpleNamespace) -> None:
    rows = swept.result.rows
    assert len(rows) == 4 * 2
    for combo in swept.result.combinations:
        for log in swept.logs:
            row = next(r for r in rows if r["combination"] == combo.name and r["log"] == log.stem)
            run = run_log(log, swept.root / "runs" / combo.name / log.stem, combo.config)
            summary = json.loads(run.summary_json.read_text())
            assert row["status"] == "ok" and row["frames"] == summary["frames"]
            for status, n in summary["counts"].items():
                assert row[f"n_{status}"] == n
            for sig in ("err_r", "err_theta", "err_vx"):
                for k in ("mean", "std", "max", "n"):
                    expected = summary["statistics"][sig][k]
                    assert row[f"{sig}_{k}"] == (math.nan if expected is None else expected) or (
                        expected is None and math.isnan(row[f"{sig}_{k}"])
                    )
            for source, axes in summary["divergence"].items():
                if source in ("threshold", "max_lag_s"):
                    continue
                for axis, metrics in axes.items():
                    for metric, value in metrics.items():
                        got = row[f"div_{source}_{axis}_{metric}"]
                        assert (value is None and math.isnan(got)) or got == value
            # the frames.csv of the sweep equals the run's, apart from the timing columns
            cols, mine = _frames(swept.out / "runs" / combo.name / log.stem / "frames.csv")
            run_cols, theirs = _frames(run.frames_csv)
            assert cols == run_cols
            keep = [c for c in cols if not TIMING.match(c)]
            assert [[r[c] for c in keep] for r in mine] == [[r[c] for c in keep] for r in theirs]


def test_extraction_is_shared_among_downstream_settings(swept: SimpleNamespace) -> None:
    frames = N_FRAMES + (N_FRAMES + 1)
    # two extract settings (line_fit), each run once per frame; not once per combination (4)
    assert swept.calls["extract"] == 2 * frames
    assert {r["extractions"] for r in swept.result.rows} == {2}
    assert {r["unit_pairs"] for r in swept.result.rows} == {4}


def test_divergence_recomputed_from_frames(swept: SimpleNamespace) -> None:
    row = swept.result.rows[0]
    _, frames = _frames(swept.out / "runs" / row["combination"] / row["log"] / "frames.csv")

    def col(name: str) -> np.ndarray:
        return np.array([float(r[name]) if r[name] else np.nan for r in frames])

    d = col("nu_ref_u") - col("cmd_vx")
    d = d[np.isfinite(d)]
    assert row["div_nu_ref_u_n"] == d.size > 0
    assert row["div_nu_ref_u_rms"] == pytest.approx(float(np.sqrt(np.mean(d**2))), rel=1e-12)
    assert row["div_nu_ref_u_max"] == pytest.approx(float(np.max(np.abs(d))), rel=1e-12)
    assert row["div_nu_ref_u_over_share"] == pytest.approx(float(np.mean(np.abs(d) > 0.1)))


def test_outputs(swept: SimpleNamespace) -> None:
    out = swept.out
    with (out / "sweep.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8
    assert {r["servo.K"] for r in rows} == {"[150, 0.5]", "[300, 0.8]"}
    assert {r["extract.line_fit"] for r in rows} == {"huber", "l1"}
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["completed"] == doc["pairs"] == 8 and not doc["interrupted"]
    # ranked by what the settings change (command divergence), never by the log's feature errors
    assert set(doc["ranked"]) >= {"div_nu_ref_u_rms", "div_nu_ref_r_rms"}
    assert not {"err_r_mean", "err_theta_mean", "err_vx_mean"} & set(doc["ranked"])
    ranks = [r for r in doc["ranked"]["div_nu_ref_u_rms"]]
    assert [r["mean"] for r in ranks] == sorted(r["mean"] for r in ranks)
    with (out / "ranked.csv").open(newline="") as fh:
        assert {r["metric"] for r in csv.DictReader(fh)} == set(doc["ranked"])
    assert sorted(p.name for p in (out / "plots").iterdir()) == ["extract.line_fit.png", "servo.K.png"]
    page = (out / "sweep.html").read_text()
    assert all(src.startswith("data:image/png;base64,") for src in re.findall(r'src="([^"]*)"', page))
    assert page.count("<img") == 2
    assert "are not ranked" in page and "sweep --closed-loop" in page
    assert not re.search(r"<(link|script)\b", page)
    assert not list(out.parent.glob(".out.*"))  # no temporary folder left


def test_grid_errors_name_the_key_and_file_before_any_work(tmp_path: Path) -> None:
    log = write_log(tmp_path / "a.mcap", n=1, broken=False)
    cases = {
        "servo.Kx = [[1, 2]]\n": "servo.Kx: unknown key",
        "servo.K = [[150, -1]]\n": "servo.K: expected 2 positive numbers",
        "servo.K = [150, 0.5]\n": "servo.K: expected 2 positive numbers",
        "extract.line_fit = []\n": "extract.line_fit: expected a non-empty list",
        "extract.line_fit = 'huber'\n": "extract.line_fit: expected a non-empty list",
        "bogus.key = [1]\n": "bogus.key: unknown configuration key",
        "extract.line_fit = ['huber', 'huber']\n": "are the same configuration",
    }
    for text, message in cases.items():
        grid = _grid(tmp_path, text)
        with pytest.raises(ConfigError) as err:
            sweeper.sweep([log], grid, tmp_path / "out")
        assert message in err.value.message, text
        assert str(grid) in err.value.line()
        assert not (tmp_path / "out").exists()
    r = run_cli("sweep", str(log), "--grid", str(_grid(tmp_path, "servo.Kx = [[1, 2]]\n")))
    assert r.code == 2 and r.err.startswith("error: ") and "servo.Kx" in r.err


def test_explicit_combinations(tmp_path: Path) -> None:
    from pvreplay.commands.sweep_grid import combinations

    grid = _grid(
        tmp_path,
        "servo.vx_max = [0.3, 0.4]\n"
        "[[combination]]\nnmpc.N = 5\n[[combination]]\nnmpc.N = 8\nnmpc.dt = 0.1\n",
    )
    combos = combinations(grid)
    assert [(c.config.nmpc.N, c.config.nmpc.dt, c.config.servo.vx_max) for c in combos] == [
        (5, 0.05, 0.3),
        (5, 0.05, 0.4),
        (8, 0.1, 0.3),
        (8, 0.1, 0.4),
    ]
    expected = load_config(overrides={"nmpc.N": 8, "nmpc.dt": 0.1, "servo.vx_max": 0.3})
    assert combos[2].config.to_toml() == expected.to_toml()


def test_a_failing_pair_does_not_stop_the_others(tmp_path: Path) -> None:
    good = write_log(tmp_path / "good.mcap", n=2, broken=False)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not a log at all")
    grid = _grid(tmp_path, "servo.vx_max = [0.3, 0.4]\n")
    out = str(tmp_path / "o")
    r = run_cli("sweep", str(good), str(bad), "--grid", str(grid), "--out", out, "--workers", "2")
    assert r.code == 1, r.err
    assert "2 of 4 pairs failed" in r.err
    with (tmp_path / "o" / "sweep.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(x["log"], x["status"]) for x in rows] == [
        ("good", "ok"),
        ("bad", "failed"),
        ("good", "ok"),
        ("bad", "failed"),
    ]
    assert all(x["error"] for x in rows if x["status"] == "failed")


def test_ctrl_c_keeps_only_complete_pairs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    a = write_log(tmp_path / "a.mcap", n=2, broken=False)
    b = tmp_path / "b.mcap"
    shutil.copy(a, b)
    real = sweeper.replay_unit
    seen: list[Path] = []

    def interrupted(unit: sweeper.Unit) -> list[sweeper.PairResult]:
        seen.append(unit.log)
        if len(seen) == 2:
            raise KeyboardInterrupt
        return real(unit)

    monkeypatch.setattr(sweeper, "replay_unit", interrupted)
    with pytest.raises(KeyboardInterrupt):
        sweeper.sweep([a, b], _grid(tmp_path, "servo.vx_max = [0.3, 0.4]\n"), tmp_path / "o")
    doc = json.loads((tmp_path / "o" / "sweep.json").read_text())
    assert doc["interrupted"] and doc["completed"] == 2 and doc["pairs"] == 4
    assert {r["log"] for r in doc["rows"]} == {"a"}
    assert sorted(p.parent.name for p in (tmp_path / "o" / "runs").rglob("frames.csv")) == ["a", "a"]
    assert not list(tmp_path.glob(".o.*"))


def test_existing_output_needs_force(tmp_path: Path) -> None:
    log = write_log(tmp_path / "a.mcap", n=1, broken=False)
    (tmp_path / "o").mkdir()
    with pytest.raises(Exception, match="output folder exists"):
        sweeper.sweep([log], _grid(tmp_path, "servo.vx_max = [0.3]\n"), tmp_path / "o")


def test_all_pairs_failing_is_work_failed(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n garbage")
    with pytest.raises(WorkFailedError):
        sweeper.sweep([bad], _grid(tmp_path, "servo.vx_max = [0.3]\n"), tmp_path / "o", keep_frames=False)
    assert (tmp_path / "o" / "sweep.csv").is_file()


def test_on_a_dask_cluster_equals_local(tmp_path: Path, swept: SimpleNamespace) -> None:
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None
    ) as cluster:
        result = sweeper.sweep(
            swept.logs,
            _grid(tmp_path),
            tmp_path / "o",
            scheduler=cluster.scheduler_address,
            keep_frames=False,
        )
    assert not (tmp_path / "o" / "runs").exists()
    keep = [k for k in result.rows[0] if not k.startswith(("t_", "unit_wall"))]
    assert [[r[k] for k in keep] for r in result.rows] == [[r[k] for k in keep] for r in swept.result.rows]


def test_workers_split_a_single_log(tmp_path: Path) -> None:
    from pvreplay.commands.sweep_grid import combinations
    from pvreplay.commands.sweep_worker import split_units

    combos = combinations(_grid(tmp_path))
    pairs = [(c.index, c.config) for c in combos]
    assert len(split_units([tmp_path / "a.mcap"], pairs, 1, {}, True)) == 1
    units = split_units([tmp_path / "a.mcap"], pairs, 2, {}, True)
    assert len(units) == 2
    # each half keeps one extractor setting, so each unit extracts once per frame
    assert [{c.extract.line_fit for _, c in u.combos} for u in units] == [{"huber"}, {"l1"}]
    assert len(split_units([tmp_path / "a.mcap", tmp_path / "b.mcap"], pairs, 2, {}, True)) == 2


def test_report_across_runs_shows_divergence(tmp_path: Path) -> None:
    from pvreplay.commands.report import write_report

    log = write_log(tmp_path / "a.mcap", n=4, broken=False)
    run = run_log(log, tmp_path / "runs" / "a", load_config())
    summary = json.loads(run.summary_json.read_text())
    assert (run.out_dir / "plots" / "divergence.png").is_file()
    result = write_report([tmp_path / "runs"], tmp_path / "report")
    row = result.per_run[0]
    assert row["div_nu_ref_u_rms"] == summary["divergence"]["nu_ref"]["u"]["rms"]
    assert "Command divergence" in (tmp_path / "report" / "report.html").read_text()


def test_stage_keys_follow_what_each_stage_reads() -> None:
    from pvreplay.commands.sweep_grid import stage_keys

    base = stage_keys(load_config())
    for key, value in {
        "servo.vx_max": 0.3,
        "nmpc.N": 5,
        "kalman.max_coast": 2,
        "camera.t_bc": (0, 0, 0),
    }.items():
        assert stage_keys(load_config(overrides={key: value})) == base, key
    assert stage_keys(load_config(overrides={"extract.line_fit": "l1"}))[0] == base[0]
    assert stage_keys(load_config(overrides={"extract.line_fit": "l1"}))[1] != base[1]
    assert stage_keys(load_config(overrides={"sync.depth_slop_ms": 5.0}))[0] != base[0]
    assert stage_keys(load_config(preset="sim")) != base
