"""The in-memory ``frames.csv`` columns equal what reading the written file gives (pandas as the reader)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from pvreplay.csvsafe import csv_cell
from pvreplay.report.frame_table import TABLE_COLUMNS, FrameTable, read_frame_table
from pvreplay.report.run_plots import decimate


def _rows(n: int, seed: int = 5) -> tuple[list[str], list[dict[str, object]]]:
    rng = np.random.default_rng(seed)
    columns = ["t_ns", "frame", *(c for c in TABLE_COLUMNS if c != "t_ns"), "nmpc_status"]
    rows = []
    for i in range(n):
        row: dict[str, object] = {}
        for c in columns:
            if c == "t_ns":
                row[c] = 1_700_000_000_000_000_000 + i * 33_333_333
            elif c == "frame":
                row[c] = i
            elif c == "status":
                row[c] = str(rng.choice(["ok", "no_lines", "no_depth"]))
            elif c in ("flags", "nmpc_status"):
                row[c] = "" if rng.random() < 0.5 else "no_depth|decode_error:short"
            else:  # full-precision doubles, some not computed (NaN), some numpy scalars
                v = rng.normal() * 10.0 ** rng.integers(-6, 6)
                row[c] = float("nan") if rng.random() < 0.1 else (np.float64(v) if i % 2 else v)
        rows.append(row)
    return columns, rows


def test_table_equals_the_written_csv_read_back(tmp_path: Path) -> None:
    pd = pytest.importorskip("pandas")
    columns, rows = _rows(60)
    table = FrameTable(columns)
    path = tmp_path / "frames.csv"
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for row in rows:
            w.writerow([csv_cell(row[c]) for c in columns])
            table.add(row)
    df = pd.read_csv(path, keep_default_na=False, na_values=[""])
    from_file = read_frame_table(path)
    assert list(table) == list(from_file) == [c for c in TABLE_COLUMNS if c in columns]
    assert table.rows == 60
    for name in table:
        if name in ("status", "flags"):
            expected = ["" if isinstance(v, float) else v for v in df[name].tolist()]
            assert table[name].tolist() == expected == from_file[name].tolist()
        else:
            np.testing.assert_array_equal(table[name], df[name].to_numpy())  # bit for bit, NaN = NaN
            np.testing.assert_array_equal(from_file[name], df[name].to_numpy())
    assert table["t_ns"].dtype == np.int64


def test_a_log_without_commands_has_no_command_columns() -> None:
    table = FrameTable(["t_ns", "status", "err_r"])
    table.add({"t_ns": 5, "status": "ok", "err_r": 0.5})
    assert list(table) == ["t_ns", "status", "err_r"] and "cmd_vx" not in table
    with pytest.raises(KeyError):
        table["cmd_vx"]


def test_decimation_keeps_every_bucket_extreme() -> None:
    """Short series untouched; long ones: original points, in order, with each window's min and max."""
    rng = np.random.default_rng(2)
    t = np.arange(10_003) / 30.0
    y = np.cumsum(rng.normal(size=t.size))
    y[500:900] = np.nan  # a gap stays a gap
    y[4321] = 1e3  # a one-frame spike survives
    td, yd = decimate(t, y, limit=2000)
    assert td.size <= 2000 and np.all(np.diff(td) > 0)
    index = np.searchsorted(t, td)
    np.testing.assert_array_equal(t[index], td)
    np.testing.assert_array_equal(y[index], yd)
    assert np.nanmax(yd) == 1e3 and np.nanmin(yd) == np.nanmin(y)
    k = -(-t.size // 1000)
    for start in range(0, t.size, k):
        window = y[start : start + k]
        inside = yd[(td >= t[start]) & (td <= t[min(start + k, t.size) - 1])]
        if np.isfinite(window).any():
            assert np.nanmax(inside) == np.nanmax(window) and np.nanmin(inside) == np.nanmin(window)
        else:
            assert np.isnan(inside).all()
    short_t, short_y = t[:1500], y[:1500]
    same_t, same_y = decimate(short_t, short_y, limit=2000)
    assert same_t is short_t and same_y is short_y
