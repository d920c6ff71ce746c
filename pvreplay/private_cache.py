"""The per-user folder of what pvreplay derives: compiled NMPC steps, input digests, converted models.

What is read back from it decides results (and compiled code is run from it), so a folder
that another user owns or that others can write is not used (``unsafe``). Writes are whole
or nothing (a temporary file renamed), and a cache that cannot be read or written is never
an error: the caller computes the value again.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import stat
import tempfile
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)


def cache_dir() -> Path:
    """``$PVREPLAY_CACHE_DIR``, else ``$XDG_CACHE_HOME/pvreplay`` (``~/.cache/pvreplay``).

    Without a home (``HOME`` unset and a uid with no passwd entry, as in some containers)
    it is ``<temp>/pvreplay-<uid>``: used only if this user made it (``unsafe`` decides).
    """
    env = os.environ.get("PVREPLAY_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME")
    if base:
        return Path(base) / "pvreplay"
    try:
        return Path.home() / ".cache" / "pvreplay"
    except (RuntimeError, KeyError, OSError):  # no home directory to be found
        return Path(tempfile.gettempdir()) / f"pvreplay-{os.getuid()}"


def unsafe(folder: Path) -> str | None:
    """Why ``folder`` must not hold what this process reads back (None: it is private to this user)."""
    st = folder.stat()
    if not stat.S_ISDIR(st.st_mode):
        return "it is not a folder"
    if st.st_uid != os.getuid():
        return "it belongs to another user"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return "others can write to it"
    return None


def private_folder(name: str) -> Path | None:
    """``cache_dir() / name``, made (0700) where missing; None unless it and the cache are private."""
    root = cache_dir()
    try:
        root.mkdir(parents=True, exist_ok=True, mode=0o700)
        if unsafe(root) is not None:  # nothing is made in a folder others could write
            return None
        folder = root / name
        folder.mkdir(exist_ok=True, mode=0o700)
        if unsafe(folder) is not None:
            return None
    except OSError:
        return None
    return folder


def load_json(entry: Path) -> Any:
    """The JSON value stored in ``entry``; None when it is missing or cannot be read."""
    try:
        value = json.loads(entry.read_text(encoding="utf-8"))
    except FileNotFoundError:
        log.debug("cache miss: %s", entry)
        return None
    except (OSError, ValueError, RecursionError):
        log.debug("cache entry unreadable, computed again: %s", entry)
        return None
    log.debug("cache hit: %s", entry)
    return value


def store_json(entry: Path, value: Any) -> None:
    """Write ``value`` to ``entry`` whole or not at all; a cache that cannot be written is no error."""
    try:
        fd, tmp = tempfile.mkstemp(dir=entry.parent, suffix=".tmp")
    except OSError:
        return
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(value, fh)
        Path(tmp).replace(entry)
    except OSError:
        with contextlib.suppress(OSError):
            Path(tmp).unlink()
