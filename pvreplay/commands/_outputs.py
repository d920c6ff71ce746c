"""Output folders a command owns: an exclusive claim, a manifest, a ``--force`` that removes only its files.

Why: two ``pvreplay run`` into one ``--out`` must not both succeed with the later silently
replacing the earlier, and ``--force`` must never delete files pvreplay did not write. So
``OUT/<stem>`` is claimed with a lock file (``OUT/.<stem>.lock``, ``flock``: released by the
kernel when the process dies, so a killed run leaves no stale claim) for as long as the folder
is written; the folder is built in a temporary sibling and renamed when complete; and it gets
a manifest (``.pvreplay-manifest.json``) listing the files written, the only files
``--force`` will remove later.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import secrets
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType

from pvreplay.commands._output_paths import apply_umask, make_dirs, open_lock_file, remove_empty
from pvreplay.errors import InputError
from pvreplay.version import __version__

MANIFEST = ".pvreplay-manifest.json"
_EXISTS_HINT = "use --force to replace it, or another --out"


def _listed(folder: Path) -> list[Path]:
    """The manifest's files as paths inside ``folder``; entries that point outside are dropped."""
    try:
        data = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
        names = data["files"] if isinstance(data, dict) else []
    except (OSError, ValueError, KeyError, TypeError):
        return []
    root = folder.resolve()
    files = []
    for name in names if isinstance(names, list) else []:
        if not isinstance(name, str) or not name or Path(name).is_absolute() or ".." in Path(name).parts:
            continue
        p = folder / name
        if p.parent.resolve() == root or root in p.parent.resolve().parents:
            files.append(p)
    return files


def owned_by_pvreplay(folder: Path) -> bool:
    return (folder / MANIFEST).is_file()


def check_replaceable(target: Path, force: bool) -> None:
    """Refuse an existing ``target`` without ``force``, and with it one pvreplay did not write."""
    if not (target.exists() or target.is_symlink()):
        return
    if not force:
        raise InputError("output folder exists", path=target, hint=_EXISTS_HINT)
    if target.is_symlink() or not target.is_dir():
        raise InputError("output exists and is not a folder; --force does not remove it", path=target)
    if not owned_by_pvreplay(target) and any(target.iterdir()):
        raise InputError(
            f"output folder was not written by pvreplay (no {MANIFEST}); "
            "--force removes only pvreplay's files",
            path=target,
            hint="remove or rename it yourself, or choose another --out",
        )


def remove_owned(target: Path) -> None:
    """Delete the files the manifest lists, folders left empty, the manifest, ``target`` if empty."""
    files = _listed(target)
    folders: set[Path] = set()
    for f in files:
        if f.is_symlink() or f.is_file():
            f.unlink(missing_ok=True)
        parent = f.parent
        while parent != target and target in parent.parents:
            folders.add(parent)
            parent = parent.parent
    for d in sorted(folders, key=lambda p: len(p.parts), reverse=True):
        with contextlib.suppress(OSError):
            d.rmdir()
    (target / MANIFEST).unlink(missing_ok=True)
    with contextlib.suppress(OSError):
        target.rmdir()


def write_manifest(folder: Path, command: str) -> None:
    """List every file under ``folder`` (relative, sorted) in its manifest; written last."""
    files = sorted(
        str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file() and p.name != MANIFEST
    )
    data = {"tool": "pvreplay", "version": __version__, "command": command, "files": files}
    (folder / MANIFEST).write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")


def _merge(src: Path, dst: Path) -> None:
    """Move ``src``'s entries into the existing ``dst`` (folders merged), the manifest last."""
    for entry in sorted(src.iterdir(), key=lambda p: p.name == MANIFEST):
        dest = dst / entry.name
        if entry.is_dir() and dest.is_dir() and not dest.is_symlink():
            _merge(entry, dest)
        elif dest.is_dir() and not dest.is_symlink():
            raise InputError("a folder stands where pvreplay writes a file; not replaced", path=dest)
        else:
            entry.replace(dest)


class OutputClaim:
    """The exclusive right to write ``target`` (``OUT/<stem>``) until ``release``.

    ``lock=False`` skips the lock file for a worker whose parent holds the claim (a lock is
    per process: the worker would collide with its own parent).
    """

    def __init__(
        self, target: Path, *, force: bool, command: str = "run", lock: bool = True, token: str | None = None
    ) -> None:
        self.target = target
        self.force = force
        self.command = command
        self.lock = lock
        #: Names this claim's temporary folders (``temp_dir``): a worker given its parent's
        #: token makes folders the parent's ``discard_temps`` finds, and no one else's.
        self.token = token or secrets.token_hex(8)
        self._temps: list[Path] = []
        self._fd: int | None = None
        self._created: list[Path] = []
        self._committed = False

    @property
    def lock_path(self) -> Path:
        return self.target.parent / f".{self.target.name}.lock"

    def acquire(self) -> OutputClaim:
        """Take the lock and check the folder; raises ``InputError`` (exit 2) when either fails."""
        self._created = make_dirs(self.target.parent)
        try:
            if self.lock:
                self._lock()
            check_replaceable(self.target, self.force)
        except BaseException:
            self.release()
            raise
        return self

    def _lock(self) -> None:
        while True:
            fd = open_lock_file(self.lock_path)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                raise InputError(
                    "another pvreplay process is writing this output folder",
                    path=self.target,
                    hint="wait for it to finish, or choose another --out",
                ) from None
            try:  # the holder before us may have removed the file after we opened it: retry
                same = os.fstat(fd).st_ino == self.lock_path.lstat().st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
                self._fd = fd
                return
            os.close(fd)

    def temp_dir(self) -> Path:
        """A fresh hidden sibling ``.<stem>.pvreplay-<token>-XXXXXXXX.tmp`` to build the folder in."""
        tmp = Path(tempfile.mkdtemp(prefix=self._temp_prefix, suffix=".tmp", dir=self.target.parent))
        self._temps.append(tmp)
        return tmp

    @property
    def _temp_prefix(self) -> str:
        return f".{self.target.name}.pvreplay-{self.token}-"

    def discard_temps(self) -> None:
        """Remove this claim's temporary folders: those it made, and those its workers made.

        Why not a glob on the stem: ``.x.*.tmp`` also matches the temporaries of another
        run's ``OUT/x.y``. A folder counts as ours only with this claim's random token right
        after the stem and nothing but ``mkdtemp``'s 8 random characters after it.
        """
        ours = re.compile(re.escape(self._temp_prefix) + r"[A-Za-z0-9_]{8}\.tmp")
        found = [p for p in self.target.parent.iterdir() if ours.fullmatch(p.name)]
        for p in {*self._temps, *found}:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
        self._temps.clear()

    @contextlib.contextmanager
    def building(self) -> Iterator[Path]:
        """A fresh ``temp_dir`` to build the folder in: committed when the block ends, removed on a raise."""
        tmp = self.temp_dir()
        try:
            yield tmp
            self.commit(tmp)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def commit(self, tmp: Path) -> None:
        """Write the manifest into ``tmp`` and put it in place of ``target`` (only pvreplay's files go)."""
        write_manifest(tmp, self.command)
        check_replaceable(self.target, self.force)
        if self.target.exists():
            remove_owned(self.target)
        apply_umask(tmp)
        if not self.target.exists():
            tmp.replace(self.target)
        else:  # the old folder keeps files pvreplay did not write: move ours in beside them
            _merge(tmp, self.target)
            shutil.rmtree(tmp, ignore_errors=True)
        self._committed = True

    def release(self) -> None:
        """Drop the lock (the file goes too) and the folders created for nothing."""
        if self._fd is not None:
            with contextlib.suppress(OSError):
                self.lock_path.unlink()
            os.close(self._fd)
            self._fd = None
        if not self._committed:
            remove_empty(self._created)

    def __enter__(self) -> OutputClaim:
        return self.acquire()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.release()


def claimed_token(claimed: bool | str) -> str | None:
    """The holder's token of ``run_log(claimed=...)``: a string is one, ``True``/``False`` none."""
    return claimed if isinstance(claimed, str) and claimed else None


@contextlib.contextmanager
def claim_all(targets: list[Path], force: bool, command: str = "run") -> Iterator[list[OutputClaim]]:
    """Claim every target before any work starts (all or none), release them all at the end."""
    claims: list[OutputClaim] = []
    try:
        for t in targets:
            claims.append(OutputClaim(t, force=force, command=command).acquire())
        yield claims
    finally:
        for c in reversed(claims):
            c.release()


def run_name(log_path: Path) -> str:
    """The log's run folder name: its stem, a bag directory's own name (``.`` resolved).

    A name that would step out of ``OUT`` or be ``OUT`` itself (``..mcap`` has the stem
    ``.``; a directory ``..``) becomes ``log``.
    """
    name = log_path.name if log_path.is_dir() else log_path.stem
    if name in ("", ".", "..") and log_path.is_dir():
        name = log_path.resolve().name
    return "log" if name in ("", ".", "..") else name
