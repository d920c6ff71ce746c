"""Kalman models converted to another frame interval, kept in the private cache.

Why: ``kalman.convert_dt`` needs scipy's ``logm``/``expm``, and importing ``scipy.linalg``
costs about 0.3 s, more than the conversion itself and a sixth of a short run. A real
camera's log at 30 fps replayed with the default model (identified at 15 fps) paid it on
every run. The converted ``A`` and ``B`` are stored once per model, pair of intervals and
scipy version, as JSON (floats round-trip exactly), so later runs read them back without
scipy.

The cache is data, not code, but it decides the filter's matrices, so it is used only where
``nmpc_native`` would load compiled code from: a folder of this user that no one else can
write. A file that cannot be read or does not hold the expected shapes is ignored (and
written again); a folder that cannot be written is no error.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

#: Part of every key: raise it when ``convert_dt``'s arithmetic changes.
CONVERSION_VERSION = 1


def _scipy_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("scipy")
    except PackageNotFoundError:
        return "unknown"


def _entry(A: np.ndarray, B: np.ndarray, dt_from: float, dt_to: float) -> Path | None:
    """The cache file of this conversion, or None where there is no private cache folder."""
    from pvreplay.pipeline.nmpc_native import _unsafe, cache_dir

    h = hashlib.sha256()
    for part in (
        str(CONVERSION_VERSION),
        _scipy_version(),
        repr(float(dt_from)),
        repr(float(dt_to)),
        repr(A.shape),
        repr(B.shape),
    ):
        h.update(part.encode() + b"\0")
    h.update(np.ascontiguousarray(A, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(B, dtype="<f8").tobytes())
    try:
        folder = cache_dir() / "models"
        folder.mkdir(parents=True, exist_ok=True, mode=0o700)
        if _unsafe(folder) is not None or _unsafe(folder.parent) is not None:
            return None
    except OSError:
        return None
    return folder / f"dt_{h.hexdigest()[:32]}.json"


def cached_conversion(
    A: np.ndarray, B: np.ndarray, dt_from: float, dt_to: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """``(A, B)`` converted from ``dt_from`` to ``dt_to`` as stored before, or None."""
    entry = _entry(A, B, dt_from, dt_to)
    if entry is None:
        return None
    try:
        data = json.loads(entry.read_text(encoding="utf-8"))
        a, b = np.array(data["A"], dtype=np.float64), np.array(data["B"], dtype=np.float64)
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if a.shape != A.shape or b.shape != B.shape or not (np.isfinite(a).all() and np.isfinite(b).all()):
        return None
    return a, b


def store_conversion(
    A: np.ndarray, B: np.ndarray, dt_from: float, dt_to: float, A_new: np.ndarray, B_new: np.ndarray
) -> None:
    """Keep a conversion for later runs (written whole or not at all)."""
    entry = _entry(A, B, dt_from, dt_to)
    if entry is None:
        return
    try:
        fd, tmp = tempfile.mkstemp(dir=entry.parent, suffix=".tmp")
    except OSError:
        return
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump({"A": A_new.tolist(), "B": B_new.tolist()}, fh)
        Path(tmp).replace(entry)
    except OSError:
        with contextlib.suppress(OSError):
            Path(tmp).unlink()
