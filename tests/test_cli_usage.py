"""Usage errors and the global options go through the one exit-code mapping of ``cli.main``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from pvreplay import __version__
from tests.conftest import run_cli


def test_missing_argument_is_a_usage_error_exit_2() -> None:
    result = run_cli("info")
    assert result.code == 2
    assert "Missing argument" in result.err
    assert "internal error" not in result.err


def test_unknown_command_and_option_exit_2() -> None:
    assert run_cli("nosuch").code == 2
    assert run_cli("info", "--bogus", "x").code == 2


def test_version_and_help() -> None:
    version = run_cli("--version")
    assert version.code == 0 and version.out.strip() == f"pvreplay {__version__}"
    helped = run_cli("--help")
    assert helped.code == 0
    for command in ("info", "run", "identify", "simulate"):
        assert command in helped.out


def test_console_script_exit_code_through_a_real_process(tmp_path) -> None:  # type: ignore[no-untyped-def]
    empty = tmp_path / "empty.bag"
    empty.write_bytes(b"")
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from pvreplay.cli import main; sys.exit(main())",
            "info",
            str(empty),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"error: {empty}: file is empty (the recording holds no data; record again)"
    ]


def test_python_dash_m_pvreplay_is_the_same_command_line(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """``python -m pvreplay`` failed with "No module named pvreplay.__main__"."""
    import pvreplay

    root = str(Path(pvreplay.__file__).parents[1])  # this checkout's package, not another install
    empty = tmp_path / "empty.bag"
    empty.write_bytes(b"")

    def module(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "pvreplay", *args], capture_output=True, text=True, check=False, cwd=root
        )

    version = module("--version")
    assert version.returncode == 0, version.stderr
    assert version.stdout.strip() == f"pvreplay {__version__}"
    failed = module("info", str(empty))
    assert failed.returncode == 2
    assert failed.stderr.strip().splitlines() == [
        f"error: {empty}: file is empty (the recording holds no data; record again)"
    ]
