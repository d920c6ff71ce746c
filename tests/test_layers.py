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
    # the identification work (segments, fits, noise, scores): pure, below the commands
    "identification": (*_TOP, *_CONFIG, "pvreplay.report", "pvreplay.api"),
    # reproduce's experiments: simulator flights (settings keys) and their scores (report)
    "experiments": (*_TOP, "pvreplay.api"),
}
#: io's rooms: readers and decoders know no stream or writer; stream and writers not each other.
_IO_ROOMS = ("pvreplay.io.stream", "pvreplay.io.write")
FORBIDDEN_ROOMS = {
    "io/formats": _IO_ROOMS,
    "io/messages": _IO_ROOMS,
    "io/stream": ("pvreplay.io.write",),
    "io/write": ("pvreplay.io.stream",),
}
#: The floors that must not reach the package's face (``pvreplay/__init__.py`` imports ``api``).
BELOW_THE_FACE = ("commands", "experiments", "io", "identification", "pipeline", "sim", "report", "settings")
#: A command module reads inputs, calls the library and writes outputs: it stays short.
COMMAND_LINES = 300
#: Being moved into the library, one command per commit.
_STILL_LONG: set[str] = set()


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


def test_io_rooms_import_one_way() -> None:
    """``io/formats`` and ``io/messages`` sit under ``io/stream``; ``io/write`` stands apart."""
    assert {r.split("/")[1] for r in FORBIDDEN_ROOMS} == {
        p.name for p in (PACKAGE / "io").iterdir() if (p / "__init__.py").is_file()
    }
    problems = []
    for room, forbidden in FORBIDDEN_ROOMS.items():
        for path in sorted((PACKAGE / room).rglob("*.py")):
            problems += [
                f"{path.relative_to(PACKAGE)} imports {n}" for n in _imports(path) if n.startswith(forbidden)
            ]
    assert problems == []


def test_every_package_has_its_rule() -> None:
    """A new package under ``pvreplay/`` gets a row in ``FORBIDDEN`` (or it would go unchecked)."""
    packages = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()}
    assert packages - set(FORBIDDEN) == set()


def _face_imports(path: Path) -> list[str]:
    """``import pvreplay`` and ``from pvreplay import X`` where X is not a submodule: the face."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names if a.name == "pvreplay"]
        elif isinstance(node, ast.ImportFrom) and node.module == "pvreplay" and node.level == 0:
            found += [
                f"pvreplay.{a.name}"
                for a in node.names
                if not ((PACKAGE / f"{a.name}.py").is_file() or (PACKAGE / a.name / "__init__.py").is_file())
            ]
    return found


def test_the_floors_below_do_not_import_the_package_face() -> None:
    problems = [
        f"{path.relative_to(PACKAGE)} imports {name}"
        for floor in BELOW_THE_FACE
        for path in sorted((PACKAGE / floor).rglob("*.py"))
        for name in _face_imports(path)
    ]
    assert problems == []


def test_the_face_rule_sees_a_face_import(tmp_path: Path) -> None:
    probe = tmp_path / "probe.py"
    probe.write_text(
        "import pvreplay\nfrom pvreplay import __version__, config\nfrom pvreplay.version import x\n"
    )
    assert _face_imports(probe) == ["pvreplay", "pvreplay.__version__"]


def test_command_modules_stay_short() -> None:
    """A command orchestrates; the work it calls lives in the library (``identification``, ``sim``, ...)."""
    long = {
        p.name: n
        for p in sorted((PACKAGE / "commands").glob("*.py"))
        if (n := len(p.read_text().splitlines())) > COMMAND_LINES
    }
    assert set(long) == _STILL_LONG, long


def test_the_config_mechanism_needs_only_errors() -> None:
    assert _pvreplay_names(PACKAGE / "config.py") <= {"pvreplay.errors"}


def _pvreplay_names(path: Path) -> set[str]:
    return {n for n in _imports(path) if n.startswith("pvreplay")}


def test_cli_reaches_the_work_only_through_commands() -> None:
    """``cli.py`` parses, prints and maps exit codes; what a command does is in ``commands/``."""
    allowed = (
        "pvreplay.commands",
        "pvreplay.settings",
        "pvreplay.console",
        "pvreplay.errors",
        "pvreplay.version",
    )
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
