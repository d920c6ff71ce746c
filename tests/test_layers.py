"""Dependencies point one way (DESIGN "Layout"): checked on the source, not by convention."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "pvreplay"

FORBIDDEN = {
    "pipeline": ("pvreplay.io", "pvreplay.cli", "pvreplay.sim", "pvreplay.report", "pvreplay.console"),
    "io": ("pvreplay.pipeline", "pvreplay.cli", "pvreplay.sim", "pvreplay.report", "pvreplay.console"),
    "sim": ("pvreplay.cli", "pvreplay.report", "pvreplay.console"),
    "report": ("pvreplay.cli", "pvreplay.sim", "pvreplay.io", "pvreplay.console"),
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
