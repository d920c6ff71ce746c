"""Kalman models converted to another frame interval, kept in the private cache.

Why: ``kalman.convert_dt`` needs scipy's ``logm``/``expm``, and importing ``scipy.linalg``
costs about 0.3 s, more than the conversion itself and a sixth of a short run. A real
camera's log at 30 fps replayed with the default model (identified at 15 fps) paid it on
every run. The converted ``A`` and ``B`` are stored once per model, pair of intervals and
scipy version, as JSON (floats round-trip exactly), so later runs read them back without
scipy.

The cache is data, not code, but it decides the filter's matrices, so it is used only in a
folder of this user that no one else can write (``private_cache``). A file that cannot be
read or does not hold the expected shapes is ignored (and written again); a folder that
cannot be written is no error.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from pvreplay.private_cache import load_json, private_folder, store_json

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
    folder = private_folder("models")
    if folder is None:
        return None
    return folder / f"dt_{h.hexdigest()[:32]}.json"


_Pair = tuple[np.ndarray, np.ndarray]


def converted(
    A: np.ndarray, B: np.ndarray, dt_from: float, dt_to: float, convert: Callable[..., _Pair]
) -> _Pair:
    """``convert(A, B, dt_from, dt_to)``, read from the cache where it was stored before.

    A result computed here is stored for later runs; one ``convert`` refuses (it raises) is not.
    """
    entry = _entry(A, B, dt_from, dt_to)
    if entry is not None:
        data = load_json(entry)
        try:
            a, b = np.array(data["A"], dtype=np.float64), np.array(data["B"], dtype=np.float64)
        except (ValueError, KeyError, TypeError):
            pass
        else:
            if a.shape == A.shape and b.shape == B.shape and np.isfinite(a).all() and np.isfinite(b).all():
                return a, b
    a, b = convert(A, B, dt_from, dt_to)
    if entry is not None:
        store_json(entry, {"A": a.tolist(), "B": b.tolist()})
    return a, b
