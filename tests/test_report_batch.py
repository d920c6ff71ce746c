"""Across-run statistics against hand computation on small synthetic ``frames.csv`` files.

Three runs with different start times, lengths and sample rates, an invalid first frame
(alignment), an invalid frame in the middle carrying a finite value (must be a gap, not a
sample), and a thin tail with one run present (``n_runs``, std NaN).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from pvreplay.errors import InputError
from pvreplay.report import batch

S = 1_000_000_000  # ns per second


def write_run(folder: Path, t_ns: Sequence[int], status: Sequence[str], **cols: Sequence[float]) -> Path:
    """A minimal run folder: frames.csv (NaN as an empty cell, as the runner writes) + summary.json."""
    folder.mkdir(parents=True)
    names = ["t_ns", "frame", "status", *cols]
    with (folder / "frames.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for k, (t, s) in enumerate(zip(t_ns, status, strict=True)):
            vals = ["" if math.isnan(float(c[k])) else repr(float(c[k])) for c in cols.values()]
            w.writerow([t, k, s, *vals])
    (folder / "summary.json").write_text(json.dumps({"input": {"path": f"/logs/{folder.name}.mcap"}}))
    return folder


@pytest.fixture
def three_runs(tmp_path: Path) -> list[Path]:
    nan = math.nan
    a = write_run(
        tmp_path / "runs" / "a",
        [5 * S + k * S // 10 for k in range(6)],
        ["no_lines", "ok", "ok", "ok", "ok", "ok"],
        err_r=[nan, 1, -2, 3, -4, 5],
        err_vx=[9, 1, 1, 1, 1, 1],
    )
    b = write_run(
        tmp_path / "runs" / "b",
        [100 * S + k * S // 10 for k in range(4)],
        ["ok", "ok", "no_lines", "ok"],
        err_r=[-3, 0, 99, 2],
        err_vx=[2, 2, 99, 2],
    )
    c = write_run(
        tmp_path / "runs" / "c",
        [7 * S, 7 * S + 2 * S // 10],
        ["ok", "ok"],
        err_r=[1, 3],
        err_vx=[0, 0],
    )
    return [a, b, c]


def test_across_runs_against_hand_computation(three_runs: list[Path]) -> None:
    runs = [batch.load_run(p, ("err_r", "err_vx")) for p in three_runs]
    acr = batch.across_runs(runs, ("err_r", "err_vx"), step_s=0.1)
    assert acr.grid_ns.tolist() == [0, S // 10, 2 * S // 10, 3 * S // 10, 4 * S // 10]
    # |A| on the grid: 1 2 3 4 5 (aligned at its 2nd frame); |B|: 3 0 gap 2; |C|: 1 2(interp) 3
    np.testing.assert_allclose(acr.mean["err_r"], [5 / 3, 4 / 3, 3, 3, 5])
    r43 = math.sqrt(4 / 3)
    np.testing.assert_allclose(acr.std["err_r"], [r43, r43, 0.0, math.sqrt(2), np.nan])
    assert acr.n_runs["err_r"].tolist() == [3, 3, 2, 2, 1]
    # the invalid frames' finite 9 and 99 never enter: |vx| = 1, 2, 0 where present
    np.testing.assert_allclose(acr.mean["err_vx"], [1, 1, 0.5, 1.5, 1])
    assert acr.n_runs["err_vx"].tolist() == [3, 3, 2, 2, 1]
    row = acr.rows()[3]
    assert row["t_s"] == pytest.approx(0.3)
    assert row["err_r_n_runs"] == 2 and row["err_r_mean"] == pytest.approx(3.0)


def test_abs_stats_across_match_the_single_signal_definition() -> None:
    rng = np.random.default_rng(3)
    m = rng.normal(size=(5, 7))
    m[rng.random(m.shape) < 0.3] = np.nan
    mean, std, n = batch.abs_stats_across(m)
    for k in range(m.shape[1]):
        col = m[:, k][np.isfinite(m[:, k])]
        a = np.abs(col)
        assert n[k] == a.size
        if a.size:
            assert mean[k] == pytest.approx(a.sum() / a.size)
        if a.size > 1:
            assert std[k] == pytest.approx(math.sqrt(((a - a.mean()) ** 2).sum() / (a.size - 1)))
        else:
            assert math.isnan(std[k])


def test_alignment_at_the_first_valid_frame(three_runs: list[Path]) -> None:
    a = batch.load_run(three_runs[0], ("err_r",))
    assert batch.first_valid_ns(a) == 5 * S + S // 10
    assert batch.first_valid_ns(a, ("ok", "no_lines")) == 5 * S
    none = batch.Run("x", Path("x"), np.array([1, 2]), np.array(["no_odom", "no_lines"]), {}, {})
    assert batch.first_valid_ns(none) is None


def test_run_without_valid_frame_is_left_out(three_runs: list[Path], tmp_path: Path) -> None:
    d = write_run(tmp_path / "dead", [0, S], ["no_lines", "no_lines"], err_r=[1.0, 1.0], err_vx=[1.0, 1.0])
    runs = [batch.load_run(p, ("err_r",)) for p in [*three_runs, d]]
    acr = batch.across_runs(runs, ("err_r",), step_s=0.1)
    assert acr.skipped == ("dead",)
    assert acr.runs == ("a", "b", "c")
    assert acr.n_runs["err_r"].max() == 3


def test_resample_equals_numpy_interp_inside_and_is_nan_outside() -> None:
    rng = np.random.default_rng(7)
    t = np.cumsum(rng.integers(20_000_000, 70_000_000, size=40)).astype(np.int64)
    x = rng.normal(size=t.size)
    grid = np.arange(0, int(t[-1]) + 200_000_000, 10_000_000, dtype=np.int64)
    got = batch.resample_gapped(t, x, np.ones(t.size, bool), grid)
    inside = (grid >= t[0]) & (grid <= t[-1])
    np.testing.assert_allclose(got[inside], np.interp(grid[inside], t, x), rtol=0, atol=1e-12)
    assert np.isnan(got[~inside]).all()  # no extrapolation either side


def test_resample_never_bridges_an_invalid_frame() -> None:
    t = np.array([0, 100, 200, 300, 400], dtype=np.int64)
    x = np.array([0.0, 1.0, 50.0, 3.0, 4.0])
    valid = np.array([True, True, False, True, True])
    got = batch.resample_gapped(t, x, valid, np.arange(0, 401, 50, dtype=np.int64))
    expected = [0.0, 0.5, 1.0, np.nan, np.nan, np.nan, 3.0, 3.5, 4.0]
    np.testing.assert_allclose(got, expected)
    # a NaN value is a gap too, whatever the status
    x2 = x.copy()
    x2[2] = np.nan
    got2 = batch.resample_gapped(t, x2, np.ones(5, bool), np.array([150, 250], dtype=np.int64))
    assert np.isnan(got2).all()


def test_backwards_stamp_is_not_a_valid_sample() -> None:
    run = batch.Run("r", Path("r"), np.array([0, 10, 5, 20]), np.array(["ok"] * 4), {}, {})
    assert batch.valid_mask(run).tolist() == [True, True, False, True]


def test_grid_is_integer_nanoseconds_and_checks_the_step() -> None:
    g = batch.grid_for([1 * S], 0.05)
    assert g.dtype == np.int64 and g[-1] == S and g.size == 21
    with pytest.raises(InputError):
        batch.grid_for([S], 0.0)


def test_per_run_row_against_hand_computation(three_runs: list[Path]) -> None:
    a = batch.load_run(three_runs[0], ("err_r", "err_vx"))
    row = batch.per_run_row(a, ("err_r", "err_vx"), final_window_s=0.15, known_statuses=("ok", "solver_fail"))
    assert (row["frames"], row["valid"], row["n_ok"], row["n_no_lines"], row["n_solver_fail"]) == (
        6,
        5,
        5,
        1,
        0,
    )
    assert row["log"] == "a.mcap"
    assert row["err_r_mean"] == pytest.approx(3.0)
    assert row["err_r_std"] == pytest.approx(math.sqrt(10 / 4))
    assert row["err_r_n"] == 5
    assert row["first_valid_s"] == pytest.approx(0.1)
    assert row["duration_s"] == pytest.approx(0.5)
    # last 0.15 s before the last valid frame: -4 and 5
    assert row["err_r_final_mean"] == pytest.approx(4.5)
    assert row["err_r_final_max"] == pytest.approx(5.0)
    assert row["err_vx_mean"] == pytest.approx(1.0)  # the no_lines frame's 9 is not counted


def test_runtime_rows_pool_all_frames_and_carry_the_paper(tmp_path: Path) -> None:
    nan = math.nan
    p = write_run(
        tmp_path / "t1", [0, S, 2 * S], ["ok"] * 3,
        err_r=[0, 0, 0], t_extract_ms=[1.0, 2.0, nan], t_kalman_ms=[0.5, 0.5, 0.5], t_total_ms=[2, 3, 1],
    )  # fmt: skip
    q = write_run(
        tmp_path / "t2", [0], ["ok"], err_r=[0], t_extract_ms=[3.0], t_kalman_ms=[1.0], t_total_ms=[4]
    )
    rows = {r["stage"]: r for r in batch.runtime_rows([batch.load_run(x, ("err_r",)) for x in (p, q)])}
    assert rows["extract"]["n"] == 3 and rows["extract"]["mean"] == pytest.approx(2.0)
    assert rows["feature_extraction"]["mean"] == pytest.approx((1.5 + 2.5 + 4.0) / 3)
    assert rows["feature_extraction"]["paper_jetson_ms"] == 13.9
    assert rows["total"]["median"] == pytest.approx(2.5) and rows["total"]["paper_jetson_ms"] == 18.1
    assert rows["servo"]["n"] == 0 and rows["servo"]["paper_jetson_ms"] == 1.2
    assert math.isnan(rows["decode"]["paper_jetson_ms"])


def test_find_runs_expands_parents_skips_hidden_and_dedupes(three_runs: list[Path]) -> None:
    parent = three_runs[0].parent
    write_run(parent / ".c.x1.tmp", [0], ["ok"], err_r=[0.0])  # a run being written
    assert batch.find_runs([parent]) == three_runs
    assert batch.find_runs([three_runs[1], parent]) == [three_runs[1], three_runs[0], three_runs[2]]


def test_names_are_made_unique_with_the_parent(tmp_path: Path) -> None:
    x = write_run(tmp_path / "day1" / "flight", [0], ["ok"], err_r=[0.0])
    y = write_run(tmp_path / "day2" / "flight", [0], ["ok"], err_r=[0.0])
    assert [r.name for r in batch.load_runs([x, y], ("err_r",))] == ["day1/flight", "day2/flight"]


def test_load_errors_name_the_file_and_the_problem(tmp_path: Path) -> None:
    bad = write_run(tmp_path / "bad", [0], ["ok"], something=[1.0])
    with pytest.raises(InputError, match=r"lacks the column.*err_r"):
        batch.load_run(bad)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match="no runs found"):
        batch.find_runs([empty])
    with pytest.raises(InputError, match="no such folder"):
        batch.find_runs([tmp_path / "missing"])
