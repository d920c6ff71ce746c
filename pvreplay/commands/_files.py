"""What several commands do with their files: fingerprint an input, refuse to overwrite outputs."""

from __future__ import annotations

import hashlib
import time
from collections.abc import Sequence
from pathlib import Path

from pvreplay.errors import InputError
from pvreplay.private_cache import load_json, private_folder, store_json

#: A file modified this recently (ns) is not cached: within a coarse timestamp's tick it could
#: change again without its stat changing.
RACY_NS = 2_000_000_000


def input_digest(path: Path, *, cache: bool = True) -> tuple[int, str]:
    """Size in bytes and sha256 of a log; for a bag directory, over its files in name order.

    sha256 runs at ~270 MB/s on a slow core: a 1.8 GB bag costs 7 s of every run of it. With
    ``cache`` a digest is kept per file identity (path, size, mtime, ctime, inode: as git's
    index and ccache do; ctime changes with every write and cannot be set back) in the
    private cache folder (``private_cache``), so replaying a log again, as sweeps
    and re-runs do, does not hash it again. Without a usable private folder nothing is cached.
    """
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    entry = _cache_entry(path, files) if cache else None
    if entry is not None:
        got = load_json(entry)
        try:
            return int(got["size"]), str(got["sha256"])
        except (ValueError, KeyError, TypeError):
            pass
    value = _hash_files(path, files)
    if entry is not None:
        store_json(entry, {"size": value[0], "sha256": value[1]})
    return value


def _cache_entry(path: Path, files: Sequence[Path]) -> Path | None:
    """The cache file for this exact state of ``files`` (None: no private cache folder)."""
    try:
        identity = [str(path.resolve())]
        for f in files:
            st = f.stat()
            if time.time_ns() - st.st_mtime_ns < RACY_NS:  # may still be written (racy git)
                return None
            identity.append(f"{f}:{st.st_size}:{st.st_mtime_ns}:{st.st_ctime_ns}:{st.st_ino}:{st.st_dev}")
    except OSError:
        return None
    folder = private_folder("digests")  # a digest others could write is no fingerprint
    if folder is None:
        return None
    key = hashlib.sha256("\0".join(identity).encode()).hexdigest()
    return folder / f"{key}.json"


def _hash_files(path: Path, files: Sequence[Path]) -> tuple[int, str]:
    h = hashlib.sha256()
    size = 0
    for f in files:
        if path.is_dir():
            h.update(str(f.relative_to(path)).encode() + b"\0")
        with f.open("rb") as fh:
            while chunk := fh.read(1 << 20):
                h.update(chunk)
                size += len(chunk)
    return size, h.hexdigest()


class DigestInBackground:
    """``input_digest`` of a log computed on a helper thread while the log is replayed.

    Why: sha256 runs at ~100-500 MB/s, so a 1.8 GB bag costs seconds of a run's wall time if
    hashed after the replay; hashlib releases the GIL, so the hash overlaps the frames.
    """

    def __init__(self, path: Path) -> None:
        import threading

        self._path = path
        self._value: tuple[int, str] | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._work, name="pvreplay-digest", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        try:
            self._value = input_digest(self._path)
        except BaseException as exc:  # handed to the caller of result()
            self._error = exc

    def result(self) -> tuple[int, str]:
        """Size and sha256, as ``input_digest`` returns them (its error, if it failed)."""
        self._thread.join()
        if self._error is not None:
            raise self._error
        assert self._value is not None
        return self._value


def check_outputs(out_dir: Path, names: Sequence[str], force: bool, command: str) -> None:
    """``--out`` is a folder, and none of the command's own ``names`` in it is replaced without ``force``.

    Only the named files count, so ``--out`` may hold other things (another command's outputs).
    """
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("--out is a file, not a folder", path=out_dir)
    refuse_links(out_dir, names)
    existing = [n for n in names if (out_dir / n).exists()]
    if existing and not force:
        raise InputError(
            f"{command} output exists ({', '.join(existing)})",
            path=out_dir,
            hint="use --force to replace it, or another --out",
        )


def refuse_links(out_dir: Path, names: Sequence[str]) -> None:
    """Refuse, ``--force`` or not, an output name in ``out_dir`` that is a symbolic link.

    Why: a file written by name follows a link planted in its place, so ``--force`` would
    overwrite whatever file the link names (and a linked folder would receive the plots).
    pvreplay never writes through a link; the link is the user's to remove.
    """
    for name in names:
        path = out_dir / name
        if path.is_symlink():
            raise InputError(
                "output is a symbolic link; pvreplay never writes through a link, --force or not",
                path=path,
                hint="remove the link, or choose another --out",
            )
