"""Which paths are not files to read: a FIFO, a socket or a device, for every layer.

Reading a FIFO waits for a writer for ever and a device may never end, so every input that is
read whole (a model, a trajectory, an ``identify`` input) is refused when it is one.
"""

from __future__ import annotations

from pathlib import Path


def is_special_file(path: Path) -> bool:
    """Whether ``path`` exists and is neither a regular file nor a folder."""
    return path.exists() and not path.is_file() and not path.is_dir()
