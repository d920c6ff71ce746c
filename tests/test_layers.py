"""Dependencies point one way (DESIGN "Layout", docs/architecture.md): checked on the source.

``cli -> commands -> {io, pipeline, sim, report} -> records/errors``; the schemas in
``settings`` sit beside the commands (``sim`` reads its own), on the one mechanism
``config``, which needs nothing but ``errors``.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "pvreplay"

_TOP = ("pvreplay.cli", "pvreplay.console", "pvreplay.commands")
_CONFIG = ("pvreplay.config", "pvreplay.settings")
FORBIDDEN = {
    "pipeline": (*_TOP, *_CONFIG, "pvreplay.io", "pvreplay.sim", "pvreplay.report"),
    "io": (*_TOP, *_CONFIG, "pvreplay.pipeline", "pvreplay.sim", "pvreplay.report"),
    "report": (*_TOP, *_CONFIG, "pvreplay.sim", "pvreplay.io"),
    "sim": (*_TOP, "pvreplay.report"),
    "settings": (*_TOP, "pvreplay.sim", "pvreplay.report"),
    "commands": ("pvreplay.cli", "pvreplay.console"),
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_layers_import_downwards_only() -> None:
    problems = []
    for layer, forbidden in FORBIDDEN.items():
        for path in sorted((PACKAGE / layer).rglob("*.py")):
            for name in _imports(path):
                if name.startswith(forbidden):
                    problems.append(f"{path.relative_to(PACKAGE)} imports {name}")
    assert problems == []


def test_the_config_mechanism_needs_only_errors() -> None:
    assert _pvreplay_names(PACKAGE / "config.py") <= {"pvreplay.errors"}


def _pvreplay_names(path: Path) -> set[str]:
    return {n for n in _imports(path) if n.startswith("pvreplay")}


def test_cli_reaches_the_work_only_through_commands() -> None:
    """``cli.py`` parses, prints and maps exit codes; what a command does is in ``commands/``."""
    allowed = ("pvreplay.commands", "pvreplay.settings", "pvreplay.console", "pvreplay.errors")
    names = _pvreplay_names(PACKAGE / "cli.py") - {"pvreplay"}
    assert sorted(n for n in names if not n.startswith(allowed)) == []


def test_each_command_has_its_module() -> None:
    """A newcomer finds ``pvreplay X`` in ``pvreplay/commands/X.py``."""
    from pvreplay.cli import app

    names = {c.name or (c.callback.__name__ if c.callback else "") for c in app.registered_commands}
    assert names and all((PACKAGE / "commands" / f"{n}.py").is_file() for n in names), names


def test_shared_records_depend_on_nothing_of_pvreplay() -> None:
    for module in ("records.py", "errors.py"):
        assert not any(n.startswith("pvreplay") for n in _imports(PACKAGE / module)), module


def test_cli_help_does_not_import_heavy_modules() -> None:
    code = (
        "import sys; from pvreplay.cli import app; "
        "names = ('cv2', 'casadi', 'matplotlib', 'pandas', 'rosbags', 'mcap'); "
        "heavy = [m for m in names if m in sys.modules]; "
        "print(','.join(heavy))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert out == ""
