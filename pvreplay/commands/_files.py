"""What several commands do with their files: fingerprint an input, refuse to overwrite outputs."""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

from pvreplay.errors import InputError


def input_digest(path: Path) -> tuple[int, str]:
    """Size in bytes and sha256 of a log; for a bag directory, over its files in name order."""
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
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
    existing = [n for n in names if (out_dir / n).exists()]
    if existing and not force:
        raise InputError(
            f"{command} output exists ({', '.join(existing)})",
            path=out_dir,
            hint="use --force to replace it, or another --out",
        )
