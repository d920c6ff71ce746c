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


# --- compile_cached: keyed by what determines the code, so a hit generates nothing -----------


def _never_built() -> Any:
    raise AssertionError("a cache hit must not build the Function")


def test_a_cache_hit_builds_and_generates_nothing(cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from pvreplay.pipeline import nmpc_native

    built: list[str] = []

    def build() -> Any:
        built.append("f")
        return _function("pvreplay_cache_keyed")

    first = nmpc_native.compile_cached("pvreplay_cache_keyed", "probe v1", build)
    assert first is not None and built == ["f"] and _evaluate(first) == [4.0, 7.0]
    recorded = (first.path.parent / (first.path.name + ".sha256")).read_text().strip()
    assert recorded == hashlib.sha256(first.path.read_bytes()).hexdigest()
    monkeypatch.setattr(nmpc_native, "_generate", _never_built)
    again = nmpc_native.compile_cached("pvreplay_cache_keyed", "probe v1", _never_built)
    assert again is not None and again.path == first.path and _evaluate(again) == [4.0, 7.0]


def test_another_description_is_another_object(cache: Path) -> None:
    from pvreplay.pipeline.nmpc_native import compile_cached

    a = compile_cached("pvreplay_cache_keyed", "probe v1", lambda: _function("pvreplay_cache_keyed"))
    b = compile_cached("pvreplay_cache_keyed", "probe v2", lambda: _function("pvreplay_cache_keyed"))
    assert a is not None and b is not None and a.path != b.path


def test_a_built_function_with_another_name_is_refused(cache: Path) -> None:
    from pvreplay.pipeline.nmpc_native import compile_cached

    with pytest.raises(ValueError, match="called 'pvreplay_cache_other'"):
        compile_cached("pvreplay_cache_keyed", "probe v3", lambda: _function("pvreplay_cache_other"))


_COMPILE_KEYED = """
import casadi, sys
from pvreplay.pipeline.nmpc_native import compile_cached
x = casadi.SX.sym("x", 2)
name = sys.argv[1]
print(compile_cached(name, "swap probe", lambda: casadi.Function(name, [x], [3 * x + 1])).path)
"""


def test_a_swapped_object_is_not_loaded_on_a_hit(cache: Path, caplog: pytest.LogCaptureFixture) -> None:
    from pvreplay.pipeline.nmpc_native import compile_cached

    paths = []
    for name in ("pvreplay_cache_keyed", "pvreplay_cache_other"):  # in other processes: not loaded here
        done = subprocess.run(
            [sys.executable, "-c", _COMPILE_KEYED, name], capture_output=True, text=True, check=True, cwd=REPO
        )
        paths.append(Path(done.stdout.split()[-1]))
    so, other = paths
    recorded = (so.parent / (so.name + ".sha256")).read_text().strip()
    swap = so.with_name("swap")
    shutil.copyfile(other, swap)
    swap.replace(so)
    built: list[str] = []

    def build() -> Any:
        built.append("f")
        return _function("pvreplay_cache_keyed")

    with caplog.at_level(logging.WARNING, logger="pvreplay"):
        again = compile_cached("pvreplay_cache_keyed", "swap probe", build)
    assert "does not match its recorded sha256" in caplog.text
    assert built == ["f"]  # compiled again from the Function, not loaded
    assert again is not None and again.path == so and _evaluate(again) == [4.0, 7.0]
    assert hashlib.sha256(so.read_bytes()).hexdigest() == recorded


def test_a_keyed_object_is_not_loaded_from_a_folder_others_can_write(
    cache: Path, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    from pvreplay.pipeline import nmpc_native

    monkeypatch.setattr(nmpc_native, "_private", [])
    cache.chmod(0o777)
    with caplog.at_level(logging.WARNING, logger="pvreplay"):
        native = nmpc_native.compile_cached(
            "pvreplay_cache_keyed", "probe v1", lambda: _function("pvreplay_cache_keyed")
        )
    assert native is not None and cache not in native.path.parents and list(cache.iterdir()) == []
    assert "others can write to it" in caplog.text


def test_buffer_sizes_are_read_from_the_object(cache: Path) -> None:
    """Sparse and matrix inputs and outputs: the object's own patterns give CasADi's non-zeros."""
    from pvreplay.pipeline.nmpc_native import NativeFunction, compile_function

    x = casadi.SX.sym("x", 2)
    m = casadi.SX.sym("m", casadi.Sparsity.diag(3))
    y = casadi.SX.sym("y", 3, 2)
    f = casadi.Function(
        "pvreplay_cache_sizes", [x, m, y], [casadi.mtimes(m, y), casadi.diag(casadi.vertcat(x, 1)), x[0]]
    )
    native = compile_function(f)
    assert native is not None
    by_name = NativeFunction(native.path, "pvreplay_cache_sizes")
    assert [b.size for b in by_name.inputs] == [f.nnz_in(i) for i in range(f.n_in())] == [2, 3, 6]
    assert [b.size for b in by_name.outputs] == [f.nnz_out(i) for i in range(f.n_out())]
    assert f.nnz_out(1) < f.size1_out(1) * f.size2_out(1)  # a sparse output is covered too


def test_the_rti_description_follows_the_generator_source(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from pvreplay.pipeline import nmpc as nmpc_mod
    from pvreplay.pipeline.nmpc_ocp import NmpcParams

    module = tmp_path / "pvreplay_generator_probe.py"
    module.write_text("A = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(nmpc_mod, "_GENERATOR_MODULES", ("pvreplay_generator_probe",))
    nmpc_mod._generator_digest.cache_clear()
    try:
        before = nmpc_mod.step_description(NmpcParams(), False)
        assert nmpc_mod.step_description(NmpcParams(), True) != before
        assert nmpc_mod.step_description(NmpcParams(N=12), False) != before
        module.write_text("A = 2\n")
        nmpc_mod._generator_digest.cache_clear()
        assert nmpc_mod.step_description(NmpcParams(), False) != before
    finally:
        nmpc_mod._generator_digest.cache_clear()


def test_rti_on_a_cache_hit_builds_no_step(monkeypatch: pytest.MonkeyPatch) -> None:
    """The RTI solver's compiled steps come from the cache without the symbolic step being built."""
    import numpy as np

    from pvreplay.pipeline import nmpc as nmpc_mod
    from pvreplay.pipeline.nmpc import RtiNmpc

    if shutil.which("gcc") is None and shutil.which("cc") is None:
        pytest.skip("no C compiler here")
    x0, nu = np.array([0, 0, 3.0, 0, 0, 0, 0, 0]), np.array([0.5, 0, 0, 0])
    first = RtiNmpc()  # compiled now or found in the cache
    assert first.is_compiled
    monkeypatch.setattr(nmpc_mod, "_NATIVE_CACHE", {})
    monkeypatch.setattr(nmpc_mod, "_cached_step", lambda *a, **k: _never_built())
    again = RtiNmpc()
    assert again.is_compiled
    np.testing.assert_array_equal(again.solve(x0, nu).u_pred, first.solve(x0, nu).u_pred)
