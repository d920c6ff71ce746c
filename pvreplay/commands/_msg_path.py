"""``--msg-path``: checked once, and passed on to every reader the command opens.

The folders travel in ``PVREPLAY_MSG_PATH`` (``io.messages.msgpath.MSG_PATH_ENV``) for the
command's duration: ``run``, ``identify`` and ``sweep`` open their logs deep inside (and in
worker processes, which inherit the environment), and every ``MessageDecoder`` reads it.
A Dask worker (``--scheduler``) does not inherit the client's environment: ``forwarded``
gives the folders to send with each task (``ReadOptions.msg_paths``), so it resolves the
same definitions as a local worker.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence
from pathlib import Path

from pvreplay.io.messages.msgpath import MSG_PATH_ENV, check_msg_paths


def forwarded() -> tuple[str, ...]:
    """This process's ``--msg-path`` folders (``PVREPLAY_MSG_PATH``), absolute: what a task carries.

    Absolute, because a worker elsewhere has its own working folder (the folders must be on a
    file system it shares, as the logs are).
    """
    value = os.environ.get(MSG_PATH_ENV) or ""
    return tuple(str(Path(p).expanduser().absolute()) for p in value.split(os.pathsep) if p)


@contextlib.contextmanager
def msg_paths(paths: Sequence[Path] | None) -> Iterator[tuple[Path, ...]]:
    """The checked folders, ahead of any ``PVREPLAY_MSG_PATH`` already set; restored on leaving.

    Raises:
        InputError: a folder that is missing or holds no ``<package>/msg/*.msg``.
    """
    checked = check_msg_paths(paths or ())
    old = os.environ.get(MSG_PATH_ENV)
    if checked:
        os.environ[MSG_PATH_ENV] = os.pathsep.join([*(str(p) for p in checked), *([old] if old else [])])
    try:
        yield checked
    finally:
        if checked:
            if old is None:
                os.environ.pop(MSG_PATH_ENV, None)
            else:
                os.environ[MSG_PATH_ENV] = old
