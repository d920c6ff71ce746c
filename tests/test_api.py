"""The Python API, called as a notebook would: against what the CLI writes and known models.

The truths: ``pvreplay run``'s ``frames.csv`` for ``replay`` (the same pipeline, written by
another route), the synchroniser through ``FrameSource`` for ``read_frames``, a known line
model for ``identify``, ``pvreplay report``'s CSVs for ``report``; and the README's API block
runs as written.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import pvreplay
from pvreplay.errors import ConfigError
from tests.conftest import run_cli
from tests.test_identification import _frames_csv, _rel, _truth
from tests.test_runner import write_log

REPO = Path(__file__).resolve().parents[1]
#: Columns that differ between two replays of one log by nature: the measured stage times.
TIMING = re.compile(r"^t_(decode|extract|kalman|servo|nmpc|total)_ms$")


def _files(root: Path) -> set[Path]:
    return {p for p in root.rglob("*")}


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_log(tmp_path_factory.mktemp("api") / "flight.mcap", broken=False)


def test_exports_are_documented_and_typed() -> None:
    for name in (
        "replay",
        "read_frames",
        "identify",
        "report",
        "load_config",
        "sample",
        "Model",
        "ReportTables",
    ):
        assert name in pvreplay.__all__ and getattr(pvreplay, name).__doc__, name
    assert pvreplay.replay.__annotations__["return"] == "pd.DataFrame"
    assert (REPO / "pvreplay" / "py.typed").is_file()


def test_replay_returns_the_run_rows_and_writes_nothing(
    flight: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    before = _files(flight.parent) | _files(tmp_path)
    df = pvreplay.replay(flight)
    assert _files(flight.parent) | _files(tmp_path) == before
    r = run_cli("run", str(flight), "--out", str(tmp_path / "out"))
    assert r.code == 0, r.err
    csv = pd.read_csv(tmp_path / "out" / "flight" / "frames.csv", keep_default_na=False, na_values=[""])
    assert list(df.columns) == list(csv.columns) and len(df) == len(csv) == 12
    same = [c for c in df.columns if not TIMING.match(c)]
    pd.testing.assert_frame_equal(df[same], csv[same], check_dtype=False, rtol=1e-12)
    assert (df["status"] == "ok").any()


def test_replay_overrides_config_keys_and_refuses_unknown_ones(flight: Path) -> None:
    ipopt = pvreplay.replay(flight, nmpc__solver="ipopt", end=0.3)
    assert len(ipopt) == 5  # frames at 0, 66.7, ..., 266.7 ms
    cfg = pvreplay.load_config(preset="sim", overrides={"nmpc.solver": "ipopt"})
    assert cfg.preset == "sim" and cfg.nmpc.solver == "ipopt"
    assert pvreplay.load_config(cfg, overrides={"servo__vx_max": 0.3}).servo.vx_max == 0.3
    with pytest.raises(ConfigError):
        pvreplay.replay(flight, nmpc__no_such_key=1)


def test_replay_out_writes_the_run_folder(flight: Path, tmp_path: Path) -> None:
    df = pvreplay.replay(flight, out=tmp_path / "run")  # as --out: the parent of OUT/<stem>
    assert (tmp_path / "run" / flight.stem / "summary.json").is_file() and len(df) == 12
    assert df.attrs["run_dir"] == tmp_path / "run" / flight.stem


def test_read_frames_streams_synchronised_frames(flight: Path) -> None:
    frames = list(pvreplay.read_frames(flight))
    assert len(frames) == 12 and all(f.color is not None and f.odom is not None for f in frames)
    cut = list(pvreplay.read_frames(flight, start=0.1, end=0.5))
    t0 = frames[0].record_ns
    assert [f.record_ns for f in cut] == [
        f.record_ns for f in frames if t0 + 100_000_000 <= f.record_ns <= t0 + 500_000_000
    ]


def test_identify_returns_the_known_model_and_saves_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    a, b = _truth()
    csv = _frames_csv(tmp_path / "frames.csv", a, b)
    monkeypatch.chdir(tmp_path)
    before = _files(tmp_path)
    model = pvreplay.identify(csv, estimate_noise=True)
    assert _files(tmp_path) == before
    assert _rel(model.A, a) < 1e-3 and _rel(model.B, b) < 1e-3
    # identify estimates both noises (DESIGN step 2); this system is noise-free, so both are tiny
    assert model.Q is not None and model.Q.shape == (4, 4)
    assert model.R is not None and model.R.shape == (4, 4)
    assert model.report["lines"]["pooled"]["stable"]
    saved = model.save(tmp_path / "model.json")
    from pvreplay.pipeline.kalman import load_model

    assert np.array_equal(load_model(saved).A, model.A)


def test_report_tables_equal_the_report_csvs(flight: Path, tmp_path: Path) -> None:
    pvreplay.replay(flight, out=tmp_path / "runs" / "a")
    pvreplay.replay(flight, out=tmp_path / "runs" / "b", start=0.2)
    before = _files(tmp_path)
    tables = pvreplay.report([tmp_path / "runs"])
    assert _files(tmp_path) == before
    assert tables.runs == ("a/flight", "b/flight")  # replay(out=) writes out/<stem>/, as --out
    r = run_cli("report", str(tmp_path / "runs"), "--out", str(tmp_path / "report"))
    assert r.code == 0, r.err
    for name, got in (
        ("per_run", tables.per_run),
        ("across_runs", tables.across),
        ("runtime", tables.runtime),
    ):
        want = pd.read_csv(tmp_path / "report" / f"{name}.csv")
        assert list(got.columns) == list(want.columns), name
        num = want.select_dtypes("number").columns
        np.testing.assert_allclose(
            got[num].to_numpy(float), want[num].to_numpy(float), rtol=1e-9, err_msg=name
        )
    assert tables.save(tmp_path / "again").joinpath("report.html").is_file()


def _readme_api_block() -> str:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    section = text.split("## Python API", 1)[1]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match, "the README's Python API section has no python block"
    return match.group(1)


def test_the_readme_api_block_runs_as_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    code = _readme_api_block()
    namespace: dict[str, object] = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert isinstance(namespace["df"], pd.DataFrame) and len(namespace["df"]) == 46  # 2.0 .. 5.0 s at 15 fps
    assert (tmp_path / "my_model.json").is_file() and (
        tmp_path / "runs" / "inspection" / "frames.csv"
    ).is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["my_model.json", "runs"]  # what it said it writes
