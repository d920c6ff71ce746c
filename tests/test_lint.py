"""The code stays ruff clean (lint and format) and mypy clean, checked in CI with the tests."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.conftest import REPO

TARGETS = ["pvreplay", "tests", "benchmarks"]


@pytest.mark.parametrize("args", [["check"], ["format", "--check"]], ids=["lint", "format"])
def test_ruff_is_clean(args: list[str]) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "ruff", *args, *TARGETS], cwd=REPO, capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_mypy_is_clean() -> None:
    """``[tool.mypy]`` in pyproject.toml names the files and the settings."""
    proc = subprocess.run(
        [sys.executable, "-m", "mypy"], cwd=REPO, capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
