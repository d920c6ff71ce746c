"""Message definitions from outside a log: ``--msg-path`` folders, a sourced ROS workspace, pvreplay's own.

A log that stores no definitions (a Humble sqlite3 bag, an MCAP written without schemas)
can still be decoded when the definition of each type is found somewhere else. Where to
look, in order (the log itself comes first, in ``typestore``):

1. ``--msg-path DIR`` (repeatable) and ``PVREPLAY_MSG_PATH`` (``os.pathsep``-separated):
   folders of ``<package>/msg/<Name>.msg``; what the user names wins over everything else.
2. a sourced ROS workspace: ``AMENT_PREFIX_PATH`` entries' ``share/<package>/msg`` for CDR
   (ROS 2) logs, ``ROS_PACKAGE_PATH`` entries' ``<package>/msg`` for ROS 1 logs.
3. the definitions pvreplay ships (``definitions/``, see its ``SOURCES.md``) for the
   platforms it has profiles for, and rosbags' default stores for the standard packages.

A package whose layout changed between releases (``px4_msgs``) ships one folder per
layout; ``shipped_definitions`` returns them all and the type store picks the one whose
type hash the log records, else the one the log's messages fit (refusing when several
do), never the newest by default.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from importlib.resources import files
from importlib.resources.abc import Traversable
from pathlib import Path

from pvreplay.errors import InputError

#: Where a topic's definition came from, as ``pvreplay info`` names it.
SOURCES = ("log", "--msg-path", "workspace", "shipped", "missing")
#: The environment variable ``--msg-path`` is passed on in (worker processes inherit it).
MSG_PATH_ENV = "PVREPLAY_MSG_PATH"
#: The release whose layout the top-level shipped folder of a package holds; the others are
#: ``definitions/releases/<platform>-<release>/<package>/msg``.
PRIMARY_RELEASE: dict[str, str] = {"px4_msgs": "v1.16"}


@dataclass(frozen=True, slots=True)
class MsgFile:
    """One ``.msg`` definition found outside the log.

    Attributes:
        msgtype: the ROS 2 spelling of the type, ``px4_msgs/msg/VehicleOdometry``.
        text: the ``.msg`` text.
        source: ``--msg-path``, ``workspace`` or ``shipped``.
        origin: the file it was read from.
        release: for a shipped package with several layouts, the release this one is (``v1.15``).
    """

    msgtype: str
    text: str
    source: str
    origin: str
    release: str | None = None


def split_msgtype(msgtype: str) -> tuple[str, str] | None:
    """``px4_msgs/msg/VehicleOdometry`` or ``px4_msgs/VehicleOdometry`` -> (package, name); else None."""
    parts = msgtype.strip("/").split("/")
    if len(parts) == 3 and parts[1] == "msg":
        parts = [parts[0], parts[2]]
    if len(parts) != 2 or not all(parts):
        return None
    return parts[0], parts[1]


def _read(path: Path | Traversable) -> str | None:
    try:
        return path.read_text(encoding="utf-8") if path.is_file() else None
    except (OSError, UnicodeDecodeError):
        return None


def _in_root(root: Path | Traversable, package: str, name: str) -> tuple[str, str] | None:
    """The text and path of ``<root>/<package>/msg/<name>.msg``, if there."""
    path = root / package / "msg" / f"{name}.msg"
    text = _read(path)
    return None if text is None else (text, str(path))


def shipped_root() -> Traversable:
    """The folder of pvreplay's own definitions (package data, found through ``importlib.resources``)."""
    return files("pvreplay.io.messages.definitions")


def _release_roots() -> list[tuple[str, Traversable]]:
    """``(release, root)`` of every ``definitions/releases/<platform>-<release>`` folder, newest first."""
    releases = shipped_root() / "releases"
    if not releases.is_dir():
        return []
    found = [(entry.name.split("-", 1)[-1], entry) for entry in releases.iterdir() if entry.is_dir()]
    return sorted(found, key=lambda item: _release_key(item[0]), reverse=True)


def _release_key(release: str) -> tuple[int, ...]:
    digits = [int(p) for p in release.lstrip("v").split(".") if p.isdigit()]
    return tuple(digits)


def shipped_definitions(msgtype: str) -> tuple[MsgFile, ...]:
    """Every layout pvreplay ships for ``msgtype``: the newest release first; empty when none.

    >>> [f.release for f in shipped_definitions("px4_msgs/msg/VehicleOdometry")]
    ['v1.16', 'v1.15', 'v1.14', 'v1.13']
    """
    split = split_msgtype(msgtype)
    if split is None:
        return ()
    package, name = split
    full = f"{package}/msg/{name}"
    out: list[MsgFile] = []
    found = _in_root(shipped_root(), package, name)
    if found is not None:
        out.append(MsgFile(full, found[0], "shipped", found[1], PRIMARY_RELEASE.get(package)))
    for release, root in _release_roots():
        found = _in_root(root, package, name)
        if found is not None:
            out.append(MsgFile(full, found[0], "shipped", found[1], release))
    return tuple(out)


def shipped_definition(msgtype: str, release: str | None = None) -> MsgFile | None:
    """The shipped definition of ``msgtype`` (of ``release``, e.g. ``v1.14``, when given); None if none."""
    for candidate in shipped_definitions(msgtype):
        if release is None or candidate.release == release:
            return candidate
    return None


def shipped_releases(msgtype: str) -> tuple[str, ...]:
    """The releases whose layout of ``msgtype`` pvreplay ships (``()`` for a single unversioned one)."""
    return tuple(f.release for f in shipped_definitions(msgtype) if f.release is not None)


def check_msg_paths(paths: Iterable[str | Path]) -> tuple[Path, ...]:
    """The ``--msg-path`` folders, each checked to hold ``<package>/msg/*.msg``.

    Raises:
        InputError: a folder that does not exist or holds no ``<package>/msg/*.msg``
            (with a hint when it is itself a package, whose parent was meant).
    """
    out = []
    for raw in paths:
        path = Path(raw).expanduser()
        if not path.is_dir():
            raise InputError("is not a folder; --msg-path takes a folder of <package>/msg/*.msg", path=path)
        if not any(path.glob("*/msg/*.msg")):
            hint = (
                f"it is a package itself: pass its parent, --msg-path {path.parent}"
                if any(path.glob("msg/*.msg"))
                else "--msg-path takes a folder of <package>/msg/*.msg"
            )
            raise InputError("holds no <package>/msg/*.msg definitions", path=path, hint=hint)
        out.append(path)
    return tuple(out)


def _entries(value: str | None) -> tuple[Path, ...]:
    return tuple(Path(p) for p in (value or "").split(os.pathsep) if p)


@dataclass(frozen=True, slots=True)
class DefinitionSearch:
    """Where definitions the log lacks are looked for, in order (see the module docstring).

    Attributes:
        msg_paths: ``--msg-path`` folders (then ``PVREPLAY_MSG_PATH``'s), each ``<package>/msg/*.msg``.
        ament: ``AMENT_PREFIX_PATH`` entries (ROS 2 workspaces: ``share/<package>/msg``), for CDR logs.
        ros_package_path: ``ROS_PACKAGE_PATH`` entries (ROS 1: ``<package>/msg``), for ROS 1 logs.
        shipped: whether pvreplay's own definitions are used.
        releases: package -> the release to take among several shipped layouts (``{"px4_msgs": "v1.15"}``),
            for a caller that knows it (a profile that saw PX4 1.16's ``_v1`` topic names).
    """

    msg_paths: tuple[Path, ...] = ()
    ament: tuple[Path, ...] = ()
    ros_package_path: tuple[Path, ...] = ()
    shipped: bool = True
    releases: Mapping[str, str] = field(default_factory=dict)

    @classmethod
    def from_environment(
        cls,
        msg_paths: Iterable[str | Path] = (),
        environ: Mapping[str, str] | None = None,
        releases: Mapping[str, str] | None = None,
    ) -> DefinitionSearch:
        """The given ``msg_paths``, then ``PVREPLAY_MSG_PATH``, the sourced workspace, the shipped ones."""
        env = os.environ if environ is None else environ
        given = tuple(Path(p) for p in msg_paths)
        extra = tuple(p for p in _entries(env.get(MSG_PATH_ENV)) if p not in given)
        return cls(
            msg_paths=given + extra,
            ament=_entries(env.get("AMENT_PREFIX_PATH")),
            ros_package_path=_entries(env.get("ROS_PACKAGE_PATH")),
            releases=dict(releases or {}),
        )

    def from_msg_path(self, msgtype: str) -> MsgFile | None:
        """The first ``--msg-path`` folder's definition of ``msgtype``."""
        split = split_msgtype(msgtype)
        if split is None:
            return None
        for root in self.msg_paths:
            found = _in_root(root, *split)
            if found is not None:
                return MsgFile(f"{split[0]}/msg/{split[1]}", found[0], "--msg-path", found[1])
        return None

    def from_workspace(self, msgtype: str, encoding: str) -> MsgFile | None:
        """The sourced workspace's definition: ament prefixes for ``cdr``, ROS_PACKAGE_PATH for ``ros1``."""
        split = split_msgtype(msgtype)
        if split is None:
            return None
        roots = [p / "share" for p in self.ament] if encoding == "cdr" else list(self.ros_package_path)
        for root in roots:
            found = _in_root(root, *split)
            if found is not None:
                return MsgFile(f"{split[0]}/msg/{split[1]}", found[0], "workspace", found[1])
        return None

    def from_shipped(self, msgtype: str) -> tuple[MsgFile, ...]:
        """pvreplay's layouts of ``msgtype`` (only the chosen release's when ``releases`` names one)."""
        if not self.shipped:
            return ()
        candidates = shipped_definitions(msgtype)
        split = split_msgtype(msgtype)
        wanted = self.releases.get(split[0]) if split else None
        if wanted is not None:
            return tuple(c for c in candidates if c.release == wanted)
        return candidates
