"""The wheel, installed into a fresh venv, works without the repository: sample, version, API.

Slow (~30-60 s): it builds the wheel without build isolation and installs it with
``--no-deps`` into a fresh venv that sees this venv's packages (``--system-site-packages`` and
a ``.pth`` line), so nothing is downloaded. The build needs ``build-system.requires`` here (setuptools>=77 and
wheel, in the ``dev`` extra); without them the test is skipped and says why.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _backend_missing() -> str | None:
    try:
        import wheel  # noqa: F401
    except ImportError:
        return "the wheel package is not installed (pip install -e '.[dev]')"
    try:
        have = tuple(int(x) for x in version("setuptools").split(".")[:2])
    except PackageNotFoundError:
        return "setuptools is not installed"
    return None if have >= (77, 0) else f"setuptools {version('setuptools')} < 77 (build-system.requires)"


def _run(args: list[str], cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    r = subprocess.run(args, cwd=cwd, capture_output=True, text=True, env=env, check=False, timeout=300)
    assert r.returncode == 0, f"{' '.join(args)}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    missing = _backend_missing()
    if missing:
        pytest.skip(f"cannot build the wheel offline: {missing}")
    root = tmp_path_factory.mktemp("pkg")
    src = root / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(REPO / name, src / name)
    # A copy of the package (links resolved: the sample becomes a file), as an sdist would hold it.
    shutil.copytree(REPO / "pvreplay", src / "pvreplay", ignore=shutil.ignore_patterns("__pycache__"))
    dist = root / "dist"
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "--no-input"]
    _run([*pip, "wheel", "--no-deps", "--no-build-isolation", "--no-index", str(src), "-w", str(dist)], root)
    wheel_file = next(dist.glob("pvreplay-*.whl"))
    venv = root / "venv"
    _run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], root)
    py = venv / "bin" / "python"
    # ``--system-site-packages`` from inside a venv sees the base interpreter's packages, not
    # this venv's: a .pth line adds this venv's (only its paths; its .pth files, such as an
    # editable pvreplay's finder, are not run), after the new venv's own site-packages.
    purelib = _run([str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], root)
    ours = [p for p in sys.path if p.endswith("site-packages") and Path(p).is_dir()]
    (Path(purelib.stdout.strip()) / "_test_venv.pth").write_text("\n".join(ours) + "\n")
    _run(
        [str(py), "-m", "pip", "install", "--no-deps", "--no-index", "--ignore-installed", str(wheel_file)],
        root,
    )
    return venv


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return {**env, "MPLBACKEND": "Agg"}


def test_the_installed_package_is_the_wheel_not_the_checkout(installed: Path, tmp_path: Path) -> None:
    py = installed / "bin" / "python"
    r = _run(
        [str(py), "-c", "import pvreplay; print(pvreplay.__file__); print(pvreplay.__version__)"],
        tmp_path,
        _env(),
    )
    where, ver = r.stdout.split()
    assert Path(where).is_relative_to(installed) and REPO not in Path(where).parents
    assert ver == tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    out = _run([str(installed / "bin" / "pvreplay"), "--version"], tmp_path, _env()).stdout.strip()
    assert out == f"pvreplay {ver}"


def test_run_without_a_log_replays_the_packaged_sample(installed: Path, tmp_path: Path) -> None:
    r = _run([str(installed / "bin" / "pvreplay"), "run", "--end", "1.0", "--out", "out"], tmp_path, _env())
    assert "bundled inspection sample" in r.stdout
    sample = Path(r.stdout.split("bundled inspection sample ", 1)[1].split()[0])
    assert sample.is_relative_to(installed) and sample.is_file() and not sample.is_symlink()
    summary = tmp_path / "out" / "inspection" / "summary.json"
    assert summary.is_file() and '"time_range"' in summary.read_text()


def test_the_wheel_carries_the_shipped_message_definitions(installed: Path, tmp_path: Path) -> None:
    code = (
        "from pvreplay.io.messages import msgpath as m\n"
        "print(m.shipped_root())\n"
        "print(','.join(m.shipped_releases('px4_msgs/msg/VehicleOdometry')))\n"
        "print(m.shipped_definition('mavros_msgs/msg/PositionTarget').origin)\n"
        "print(len(list((m.shipped_root() / 'SOURCES.md').read_text().splitlines())) > 10)\n"
    )
    r = _run([str(installed / "bin" / "python"), "-c", code], tmp_path, _env())
    root, releases, origin, sources = r.stdout.split()
    assert Path(root).is_relative_to(installed) and Path(origin).is_relative_to(installed)
    assert releases == "v1.16,v1.15,v1.14,v1.13" and sources == "True"


def test_the_wheel_carries_the_license(installed: Path) -> None:
    import zipfile

    wheel_file = next((installed.parent / "dist").glob("pvreplay-*.whl"))
    with zipfile.ZipFile(wheel_file) as whl:
        licenses = [n for n in whl.namelist() if n.endswith("/LICENSE") and ".dist-info/" in n]
        assert licenses, whl.namelist()
        assert whl.read(licenses[0]) == (REPO / "LICENSE").read_bytes()
        metadata = whl.read(next(n for n in whl.namelist() if n.endswith(".dist-info/METADATA"))).decode()
    assert "License-Expression: MIT" in metadata and "License-File: LICENSE" in metadata
