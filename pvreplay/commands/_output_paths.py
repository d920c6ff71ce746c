"""Output paths that must not lead where pvreplay may not write: a lock file planted as a link,
an annotated MCAP naming the input or a run folder. Both are refused before any work. And the
folders made for an output: created as ``mkdir -p`` (undone when nothing is written), given
the mode a plain ``mkdir`` would have."""

from __future__ import annotations

import contextlib
import errno
import os
import stat
from collections.abc import Sequence
from pathlib import Path

from pvreplay.errors import InputError


def open_lock_file(path: Path) -> int:
    """Open (or create) the lock file ``path`` without following a link planted in its place.

    Why: the lock file sits in ``--out``, which others may be able to write; opened through a
    symbolic link, our PID would be written into whatever file the link names (or a new file
    created wherever it points). ``O_NOFOLLOW`` refuses a link as the last component, and a
    file that is not a plain file of one name (a FIFO, a device, a hard link to another
    file) is refused too: a lock file is only ever one pvreplay created.
    """
    flags = os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW | os.O_NONBLOCK
    try:  # a device is not even opened (opening one can act: a tape rewinds)
        mode = path.lstat().st_mode
    except FileNotFoundError:
        mode = stat.S_IFREG
    except OSError as exc:
        raise InputError(f"cannot create the lock file: {exc.strerror}", path=path) from exc
    if not (stat.S_ISREG(mode) or stat.S_ISLNK(mode)):
        raise InputError(
            "the lock file is not a plain file; pvreplay does not write into it",
            path=path,
            hint="remove it (it is not pvreplay's), or choose another --out",
        )
    try:
        fd = os.open(path, flags, 0o666)
    except OSError as exc:
        if exc.errno == errno.ELOOP or path.is_symlink():
            raise InputError(
                "the lock file is a symbolic link; pvreplay never writes through a link",
                path=path,
                hint="remove the link (it is not pvreplay's), or choose another --out",
            ) from None
        raise InputError(f"cannot create the lock file: {exc.strerror}", path=path) from exc
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1:
        os.close(fd)
        what = "not a plain file" if not stat.S_ISREG(st.st_mode) else "a hard link to another file"
        raise InputError(
            f"the lock file is {what}; pvreplay does not write into it",
            path=path,
            hint="remove it (it is not pvreplay's), or choose another --out",
        )
    return fd


def check_mcap_out(mcap_out: Path | None, logs: Sequence[Path], targets: Sequence[Path]) -> None:
    """Refuse an annotated-MCAP path that is an input log or lies where a run folder will stand.

    Why: ``--mcap-out`` naming the input (a link or hard link to it included) would, with
    ``--force``, replace the recording being replayed; one inside ``OUT/<stem>/`` is written
    before that folder is put in place, so the finished replay would then find a folder it
    did not write and be thrown away. Both are refused up front, before any work, even with
    ``--force``.
    """
    if mcap_out is None:
        return
    where = Path(os.path.realpath(mcap_out))
    for log in logs:
        real = Path(os.path.realpath(log))
        same = where == real
        with contextlib.suppress(OSError):
            same = same or (mcap_out.exists() and mcap_out.samefile(log))
        if same or real in where.parents:
            raise InputError(
                "--mcap-out names the input log" + ("" if same else "'s folder") + f" {log}; "
                "pvreplay never writes over or into its input",
                path=mcap_out,
                hint="choose another --mcap-out",
            )
    for target in targets:
        real = Path(os.path.realpath(target))
        lock = Path(os.path.realpath(target.parent)) / f".{target.name}.lock"
        if where == lock:
            raise InputError(
                f"--mcap-out names the lock file of {target}", path=mcap_out, hint="choose another --mcap-out"
            )
        if where == real or real in where.parents:
            raise InputError(
                f"--mcap-out lies inside the run's output folder {target}, which pvreplay "
                "replaces whole with the finished replay",
                path=mcap_out,
                hint=f"write it beside that folder, e.g. {target.parent / (target.name + '.mcap')}",
            )


def current_umask() -> int:
    """The process umask (read by setting and restoring it: there is no getter)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def apply_umask(folder: Path) -> None:
    """Give a folder made by ``mkdtemp`` (always 0700) the mode a plain ``mkdir`` would have."""
    with contextlib.suppress(OSError):
        folder.chmod(0o777 & ~current_umask())


def make_dirs(folder: Path) -> list[Path]:
    """``mkdir -p`` that returns the folders it created, outermost first (to undo on failure)."""
    missing: list[Path] = []
    p = folder
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    if p.exists() and not p.is_dir():
        raise InputError("is a file, not a folder", path=p, hint="choose another --out")
    created = []
    for d in reversed(missing):
        try:
            d.mkdir()
        except FileExistsError:
            continue
        except OSError as exc:
            raise InputError(f"cannot create the folder: {exc.strerror}", path=d) from exc
        created.append(d)
    return created


def remove_empty(folders: list[Path]) -> None:
    """Remove the folders (innermost first) that are still empty; what holds files stays."""
    for d in reversed(folders):
        with contextlib.suppress(OSError):
            d.rmdir()
