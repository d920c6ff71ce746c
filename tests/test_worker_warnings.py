"""Warnings raised in ``run --workers N`` pool processes print as the serial path prints them.

A pool worker is a fresh interpreter: without its own setup a Python warning printed there as
``file:line: RuntimeWarning: ...`` with its source line, a library's log record bare, and an
ESC byte in either raw on the terminal. Each must be one ``warning:`` line, control bytes
escaped, as the CLI prints it in its own process (``cli._setup_logging``).
"""

from __future__ import annotations

import dataclasses
import logging
import warnings
from pathlib import Path
from typing import Any

import pytest

from pvreplay.settings.pipeline import Config, load_config
from tests.test_runner import write_log

RED = "\x1b[31m"
PYTHON_TEXT = f"worker {RED}numpy-like{RED} overflow"
LIBRARY_TEXT = f"{RED}a library's own warning"
OURS_TEXT = f"pvreplay's own warning about {RED}.mcap"


def _warn_in_worker(config: Config) -> Config:
    """Called where a job is unpickled (the worker): warn the three ways a worker warns."""
    warnings.warn(PYTHON_TEXT, RuntimeWarning, stacklevel=1)
    logging.getLogger("matplotlib").warning(LIBRARY_TEXT)
    logging.getLogger("pvreplay.io.test").warning(OURS_TEXT)
    return config


@dataclasses.dataclass(frozen=True, slots=True)
class _WarnsInWorker(Config):
    """The configuration as sent to a worker, warning there as it arrives."""

    def __reduce__(self) -> tuple[Any, ...]:
        plain = Config(**{f.name: getattr(self, f.name) for f in dataclasses.fields(Config)})
        return _warn_in_worker, (plain,)


def test_pool_workers_print_warnings_as_one_escaped_line(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    from pvreplay.commands.run import run_logs

    logs = [write_log(tmp_path / f"{name}.mcap", n=2, broken=False) for name in ("a", "b")]
    base = load_config(preset="sim")
    config = _WarnsInWorker(**{f.name: getattr(base, f.name) for f in dataclasses.fields(Config)})
    capfd.readouterr()
    results = run_logs(logs, tmp_path / "out", config, workers=2)
    err = capfd.readouterr().err
    assert len(results) == 2
    assert "\x1b" not in err, err
    escaped = {text: text.replace(RED, "\\x1b[31m") for text in (PYTHON_TEXT, LIBRARY_TEXT, OURS_TEXT)}
    assert f"warning: {escaped[PYTHON_TEXT]} (RuntimeWarning)\n" in err, err
    assert f"warning: matplotlib: {escaped[LIBRARY_TEXT]}\n" in err, err
    assert f"warning: {escaped[OURS_TEXT]}\n" in err, err
    assert "RuntimeWarning:" not in err and "warnings.warn" not in err, err  # Python's own format
    lines = [line for line in err.splitlines() if any(e in line for e in escaped.values())]
    assert lines and all(line.startswith("warning: ") for line in lines), err
