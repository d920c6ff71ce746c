"""The compiled-code cache loads only what this user compiled: a hash beside each object, a private folder."""

from __future__ import annotations

import hashlib
import logging
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

casadi = pytest.importorskip("casadi")
REPO = Path(__file__).resolve().parents[1]


def _function(name: str = "pvreplay_cache_probe") -> Any:
    x = casadi.SX.sym("x", 2)
    return casadi.Function(name, [x], [3 * x + 1])


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    if shutil.which("gcc") is None and shutil.which("cc") is None:
        pytest.skip("no C compiler here")
    folder = tmp_path / "cache"
    folder.mkdir(mode=0o700)
    monkeypatch.setenv("PVREPLAY_CACHE_DIR", str(folder))
    return folder


def _evaluate(native: Any) -> list[float]:
    native.inputs[0][:] = [1.0, 2.0]
    assert native() == 0
    return list(native.outputs[0].tolist())


_COMPILE_BOTH = """
import casadi
from pvreplay.pipeline.nmpc_native import compile_function
for name in ("pvreplay_cache_probe", "pvreplay_cache_other"):
    x = casadi.SX.sym("x", 2)
    print(compile_function(casadi.Function(name, [x], [3 * x + 1])).path)
"""


def test_the_object_is_hashed_at_compile_time_and_checked_before_loading(
    cache: Path, caplog: pytest.LogCaptureFixture
) -> None:
    from pvreplay.pipeline.nmpc_native import compile_function

    # Compiled in another process (a library is loaded once per process and path).
    done = subprocess.run(
        [sys.executable, "-c", _COMPILE_BOTH], capture_output=True, text=True, check=True, cwd=REPO
    )
    so, other = (Path(line) for line in done.stdout.split())
    recorded = (so.parent / (so.name + ".sha256")).read_text().strip()
    assert recorded == hashlib.sha256(so.read_bytes()).hexdigest()
    # Someone puts another object under the expected name: it is not loaded, but compiled again.
    swap = so.with_name("swap")
    shutil.copyfile(other, swap)
    swap.replace(so)
    with caplog.at_level(logging.WARNING, logger="pvreplay"):
        again = compile_function(_function())
    assert again is not None and again.path == so and _evaluate(again) == [4.0, 7.0]
    assert "does not match its recorded sha256" in caplog.text
    assert hashlib.sha256(so.read_bytes()).hexdigest() == recorded


@pytest.mark.parametrize("mode", [0o777, 0o770, 0o722])
def test_a_cache_folder_others_can_write_is_not_used(
    cache: Path, mode: int, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    from pvreplay.pipeline import nmpc_native

    monkeypatch.setattr(nmpc_native, "_private", [])
    cache.chmod(mode)
    with caplog.at_level(logging.WARNING, logger="pvreplay"):
        native = nmpc_native.compile_function(_function())
    assert native is not None and _evaluate(native) == [4.0, 7.0]
    assert cache not in native.path.parents and list(cache.iterdir()) == []
    assert "others can write to it" in caplog.text
    assert (native.path.parent.stat().st_mode & 0o077) == 0  # the stand-in is private


def test_a_cache_folder_is_created_private(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from pvreplay.pipeline.nmpc_native import usable_cache_dir

    monkeypatch.setenv("PVREPLAY_CACHE_DIR", str(tmp_path / "new" / "cache"))
    assert usable_cache_dir() == tmp_path / "new" / "cache"
    assert ((tmp_path / "new" / "cache").stat().st_mode & 0o077) == 0
