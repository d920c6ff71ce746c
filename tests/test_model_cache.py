"""Converted Kalman models come back from the private cache, exactly, without importing scipy."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pvreplay.pipeline.kalman import convert_dt, load_model

DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "pvreplay" / "data" / "default_model.json"

_CONVERT = """
import json, sys
from pvreplay.pipeline.kalman import convert_dt, load_model
m = convert_dt(load_model(sys.argv[1]), float(sys.argv[2]))
print(json.dumps({"scipy": "scipy" in sys.modules, "A": m.A.tolist(), "B": m.B.tolist()}))
"""


def _convert_in_a_process(cache: Path, dt: float) -> dict[str, object]:
    env = {**os.environ, "PVREPLAY_CACHE_DIR": str(cache)}
    out = subprocess.run(
        [sys.executable, "-c", _CONVERT, str(DEFAULT_MODEL), repr(dt)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    result: dict[str, object] = json.loads(out.stdout)
    return result


def test_a_second_run_reads_the_conversion_back_without_scipy(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    first = _convert_in_a_process(cache, 1 / 30)
    second = _convert_in_a_process(cache, 1 / 30)
    assert first["scipy"] is True and second["scipy"] is False
    assert second["A"] == first["A"] and second["B"] == first["B"]  # bit for bit
    assert len(list((cache / "models").glob("*.json"))) == 1
    third = _convert_in_a_process(cache, 0.05)  # another interval: its own entry
    assert third["scipy"] is True and third["A"] != first["A"]
    assert len(list((cache / "models").glob("*.json"))) == 2


def test_a_damaged_entry_is_computed_again(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PVREPLAY_CACHE_DIR", str(tmp_path / "cache"))
    model = load_model(DEFAULT_MODEL)
    good = convert_dt(model, 1 / 30)
    (entry,) = (tmp_path / "cache" / "models").glob("*.json")
    for damage in ("{not json", json.dumps({"A": [[1.0]], "B": [[2.0]]}), json.dumps({"A": "x"})):
        entry.write_text(damage)
        again = convert_dt(model, 1 / 30)
        np.testing.assert_array_equal(again.A, good.A)
        np.testing.assert_array_equal(again.B, good.B)
        assert json.loads(entry.read_text())["A"] == good.A.tolist()  # written again


def test_a_cache_others_can_write_is_not_used(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cache = tmp_path / "cache"
    (cache / "models").mkdir(parents=True)
    cache.chmod(0o777)
    monkeypatch.setenv("PVREPLAY_CACHE_DIR", str(cache))
    model = load_model(DEFAULT_MODEL)
    a, b = convert_dt(model, 1 / 30), convert_dt(model, 1 / 30)
    np.testing.assert_array_equal(a.A, b.A)
    assert list((cache / "models").iterdir()) == []
