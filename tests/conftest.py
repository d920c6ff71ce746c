"""Shared test helpers: the conformance corpus location and an in-process CLI runner."""

from __future__ import annotations

import contextlib
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from hypothesis import settings

# CI explores the same examples every run (a red CI must be reproducible); local runs explore anew.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

REPO = Path(__file__).resolve().parents[1]
CONFORMANCE = REPO.parent / "shared" / "conformance"


@dataclass
class CliResult:
    code: int
    out: str
    err: str

    def json(self) -> Any:
        return json.loads(self.out)


def run_cli(*args: str) -> CliResult:
    """Run ``pvreplay ARGS`` in this process through the real entry point (exit-code mapping included)."""
    from pvreplay.cli import main

    out, err = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            result = main(list(args))
            code = int(result or 0)
        except SystemExit as exc:
            code = int(exc.code or 0) if not isinstance(exc.code, str) else 1
    return CliResult(code, out.getvalue(), err.getvalue())


def conformance_manifest() -> list[dict[str, Any]]:
    """The corpus manifest, or an empty list when the shared folder is absent (tests then skip)."""
    manifest = CONFORMANCE / "manifest.json"
    if not manifest.is_file():
        return []
    return json.loads(manifest.read_text())


def require_conformance() -> Path:
    if not (CONFORMANCE / "manifest.json").is_file():
        pytest.skip(
            f"conformance corpus not found at {CONFORMANCE} (it lives in ../shared beside the checkout)"
        )
    return CONFORMANCE
