"""Which recordings a LOG folder holds, and when a folder is one ROS 2 bag.

Why: a folder of storage files without ``metadata.yaml`` was read as one split bag, so two
flights ``a.mcap`` and ``b.mcap`` became one interleaved replay (and a ``.bag`` beside them
was skipped without a word). The rule, the same for every command that takes a LOG:

- a folder with ``metadata.yaml`` is the bag it describes (files it does not list are
  named in a warning, never read);
- without it, a folder is one bag only when it holds exactly one storage file (``.db3``,
  ``.mcap``, their ``.zstd``), or several named as rosbag2 names the files of a split bag
  (``<folder>_0.db3``, ``<folder>_1.db3``, ... numbered from 0 without a gap); a folder
  whose one recording is a ROS 1 ``.bag`` is that bag;
- any other folder of recordings (several unrelated files, or a ROS 1 ``.bag`` among them)
  is refused with an error naming them: pass each file as its own LOG, as ``run`` takes
  several LOGs (each its own ``OUT/<stem>``).
"""

from __future__ import annotations

import re
from pathlib import Path

from pvreplay.errors import LogFormatError

STORAGE_SUFFIXES = (".db3", ".mcap", ".db3.zstd", ".mcap.zstd")
#: Recordings that are never part of a ROS 2 bag but are logs of their own.
OTHER_LOG_SUFFIXES = (".bag",)
#: How many file names an error lists before "and N more".
_NAMED = 6


def natural_key(path: Path) -> list[object]:
    """Sort ``bag_2.db3`` before ``bag_10.db3``."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


def _suffix(name: str) -> str:
    return next((s for s in sorted(STORAGE_SUFFIXES, key=len, reverse=True) if name.endswith(s)), "")


def split_index(folder: Path, file: Path) -> int | None:
    """``i`` of a file named ``<folder>_<i>.<ext>`` as rosbag2 names a split bag's files, else None."""
    stem = file.name[: -len(_suffix(file.name))] if _suffix(file.name) else None
    if stem is None or not stem.startswith(folder.name + "_"):
        return None
    index = stem[len(folder.name) + 1 :]
    return int(index) if index.isdigit() else None


def is_split_bag(folder: Path, files: list[Path]) -> bool:
    """Whether ``files`` are the numbered parts ``0..n-1`` of one split bag named after ``folder``."""
    indices = [split_index(folder, f) for f in files]
    suffixes = {_suffix(f.name).removesuffix(".zstd") for f in files}
    return None not in indices and sorted(indices) == list(range(len(files))) and len(suffixes) == 1  # type: ignore[type-var]


def _names(files: list[Path]) -> str:
    names = [f.name for f in files[:_NAMED]]
    more = len(files) - len(names)
    return ", ".join(names) + (f" and {more} more" if more > 0 else "")


def storage_files_without_metadata(folder: Path) -> list[Path]:
    """The storage files of a bag folder that has no ``metadata.yaml``, by the rule above.

    Raises:
        LogFormatError: the folder holds no recording, or several that are not one bag.
    """
    entries = sorted((p for p in folder.iterdir() if p.is_file()), key=natural_key)
    storage = [p for p in entries if p.name.endswith(STORAGE_SUFFIXES)]
    others = [p for p in entries if p.name.endswith(OTHER_LOG_SUFFIXES)]
    if not storage and not others:
        raise LogFormatError(
            "directory holds no metadata.yaml, .db3 or .mcap files",
            path=folder,
            hint="pass a ROS 2 bag directory, a .bag, .db3 or .mcap file",
        )
    if not others and (len(storage) == 1 or is_split_bag(folder, storage)):
        return storage
    logs = storage + others
    raise LogFormatError(
        f"folder has no metadata.yaml and holds {len(logs)} recordings ({_names(logs)}), not one ROS 2 bag",
        path=folder,
        hint=f"pass each file as its own LOG, e.g. {folder}/{logs[0].name}",
    )


def lone_ros1_bag(folder: Path) -> Path | None:
    """The one ``.bag`` of a folder without metadata.yaml that holds nothing else to read, else None.

    A folder holding exactly one recording is that recording, a ROS 1 bag included.
    """
    if (folder / "metadata.yaml").is_file():
        return None
    files = [
        p for p in folder.iterdir() if p.is_file() and p.name.endswith(STORAGE_SUFFIXES + OTHER_LOG_SUFFIXES)
    ]
    return files[0] if len(files) == 1 and files[0].name.endswith(OTHER_LOG_SUFFIXES) else None


def unlisted_recordings(folder: Path, listed: list[Path]) -> list[Path]:
    """Recordings in a bag folder that its ``metadata.yaml`` does not list (named in a warning)."""
    known = {p.name for p in listed}
    return [
        p
        for p in sorted(folder.iterdir(), key=natural_key)
        if p.is_file()
        and p.name.endswith(STORAGE_SUFFIXES + OTHER_LOG_SUFFIXES)
        and p.name not in known
        and p.name.removesuffix(".zstd") not in known
        and p.name + ".zstd" not in known
    ]
