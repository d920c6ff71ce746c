"""``open_log(path)``: pick the reader from the file's content, not only its name.

Detection order: a directory is a rosbag2 bag (with metadata.yaml, or without it by the rule of
``io.formats.folder``: several unrelated recordings are refused); a file is
recognised by its magic bytes (``#ROSBAG V``, ``\\x89MCAP``, ``SQLite format 3``) and only
then by its extension, so a renamed file still opens and a wrong extension does not
mislead. Readers are registered in ``READERS`` and imported lazily.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from pvreplay.errors import InputError, LogFormatError
from pvreplay.io.formats.base import LogReader
from pvreplay.io.formats.folder import OTHER_LOG_SUFFIXES, STORAGE_SUFFIXES, lone_ros1_bag

ROS1_MAGIC = b"#ROSBAG V"
MCAP_MAGIC = b"\x89MCAP"
SQLITE_MAGIC = b"SQLite format 3\x00"
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"

#: kind -> "module:Class"; kinds are what ``detect_kind`` returns.
READERS: dict[str, str] = {
    "ros1": "pvreplay.io.formats.ros1bag:Ros1BagReader",
    "ros2": "pvreplay.io.formats.ros2bag:Ros2BagReader",
    "mcap": "pvreplay.io.formats.mcapfile:McapFileReader",
}


def _looks_like_bag_dir(path: Path) -> bool:
    """A folder with metadata.yaml or recordings; the reader applies ``io.formats.folder``'s rule."""
    return (path / "metadata.yaml").is_file() or any(
        p.is_file() and p.name.endswith(STORAGE_SUFFIXES + OTHER_LOG_SUFFIXES) for p in path.iterdir()
    )


def detect_kind(path: Path) -> str:
    """Return the ``READERS`` key for ``path`` or raise ``LogFormatError`` saying why none fits."""
    if not path.exists():
        raise InputError("no such file or directory", path=path, hint="check the path")
    if path.is_dir():
        if _looks_like_bag_dir(path):
            return "ros2"
        raise LogFormatError(
            "directory holds no bag files (no metadata.yaml, .db3 or .mcap)",
            path=path,
            hint="pass a ROS 2 bag directory, a .bag, .db3 or .mcap file",
        )
    if not path.is_file():  # opening a FIFO waits for a writer for ever; a device never ends
        raise LogFormatError(
            "is not a regular file (a FIFO, socket or device)",
            path=path,
            hint="pvreplay reads logs from files; save the stream to a file first",
        )
    try:
        with path.open("rb") as stream:
            head = stream.read(16)
    except OSError as exc:
        raise LogFormatError(f"cannot be read: {exc.strerror or exc}", path=path) from exc
    if not head:
        raise LogFormatError("file is empty", path=path, hint="the recording holds no data; record again")
    if head.startswith(ROS1_MAGIC):
        return "ros1"
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(SQLITE_MAGIC):
        return "ros2"
    if head.startswith(ZSTD_MAGIC) and path.name.endswith(".zstd"):
        raise LogFormatError(
            "is a zstd-compressed storage file without its bag directory",
            path=path,
            hint="open the bag directory that holds it and its metadata.yaml",
        )
    raise LogFormatError(
        f"not a ROS 1 bag, ROS 2 bag or MCAP file (starts with {head[:8]!r})",
        path=path,
        hint="pvreplay reads ROS 1 bags v2.0, rosbag2 directories/.db3/.mcap and MCAP files",
    )


def reader_class(kind: str) -> type[LogReader]:
    """Import and return the reader class registered for ``kind``."""
    module_name, _, class_name = READERS[kind].partition(":")
    module = importlib.import_module(module_name)
    cls: type[LogReader] = getattr(module, class_name)
    return cls


def open_log(path: str | Path, *, validate_crcs: bool = True, check_db: bool = True) -> LogReader:
    """Open any supported log; raises ``LogFormatError``/``InputError`` when it cannot be read.

    ``validate_crcs=False`` skips the checksums a format stores (MCAP chunk and data CRCs),
    for speed on trusted logs; damage then shows only where it breaks the framing.
    ``check_db`` runs sqlite's ``PRAGMA quick_check`` on ROS 2 sqlite3 storage as it opens.
    """
    p = Path(path)
    if p.is_dir():
        p = lone_ros1_bag(p) or p  # a folder holding one ROS 1 bag and nothing else is that bag
    kind = detect_kind(p)
    extra = {"check_db": check_db} if kind == "ros2" else {}
    return reader_class(kind)(p, validate_crcs=validate_crcs, **extra)  # type: ignore[call-arg]
