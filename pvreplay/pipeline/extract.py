"""Algorithm 3 of the paper: white-edge and depth masks, edge points and the two edge lines.

One interface, two implementations selected by name (``EXTRACTORS``): ``reference``
follows DESIGN step 1 literally and is the baseline; ``fast`` (default) gives the same
points several times faster, and fits them with ``params.line_fit`` (default ``huber``; with
``l1`` its lines are the reference's too). Build an extractor once with
``make_extractor`` and call it per frame to reuse its buffers; ``extract`` does that for
you with a per-thread cache.
"""

from __future__ import annotations

import inspect
import threading

import numpy as np

from pvreplay.errors import ConfigError
from pvreplay.pipeline.extract_common import (
    DEPTH_ROW_START,
    DEPTH_ROW_STOP,
    RGB_ROW_MARGIN,
    STRIP_COL_START,
    STRIP_COL_STOP,
    Extraction,
    Extractor,
    ExtractParams,
    ground_distance_mm,
)
from pvreplay.pipeline.extract_fast import FastExtractor
from pvreplay.pipeline.extract_reference import ReferenceExtractor

__all__ = [
    "DEPTH_ROW_START",
    "DEPTH_ROW_STOP",
    "EXTRACTORS",
    "RGB_ROW_MARGIN",
    "STRIP_COL_START",
    "STRIP_COL_STOP",
    "ExtractParams",
    "Extraction",
    "Extractor",
    "FastExtractor",
    "ReferenceExtractor",
    "extract",
    "ground_distance_mm",
    "make_extractor",
]

EXTRACTORS: dict[str, type[FastExtractor] | type[ReferenceExtractor]] = {
    "reference": ReferenceExtractor,
    "fast": FastExtractor,
}

_cache = threading.local()


def make_extractor(impl: str = "fast", params: ExtractParams | None = None, **options: bool) -> Extractor:
    """Build the named implementation for ``params``.

    Args:
        impl: a key of ``EXTRACTORS``.
        params: thresholds; the real-footage defaults when None.
        **options: implementation options, e.g. ``parallel_fit=True`` for ``fast``.

    Raises:
        ConfigError: ``impl`` is not a key of ``EXTRACTORS``, or an option it does not take.
    """
    try:
        cls = EXTRACTORS[impl]
    except KeyError:
        raise ConfigError(
            f"extract.impl = {impl!r} is not an extractor (choose from {', '.join(sorted(EXTRACTORS))})"
        ) from None
    try:
        inspect.signature(cls).bind(params, **options)
    except TypeError:
        raise ConfigError(f"extractor {impl!r} takes no option among {sorted(options)}") from None
    return cls(params, **options)


def extract(
    color_bgr: np.ndarray,
    depth_mm: np.ndarray | None,
    params: ExtractParams | None = None,
    impl: str = "fast",
) -> Extraction:
    """Run Algorithm 3 on one frame.

    Args:
        color_bgr: ``HxWx3`` uint8 BGR image.
        depth_mm: ``HxW`` uint16 depth in millimetres aligned to the color image, or
            ``None`` to use the RGB branch only.
        params: thresholds; ``ExtractParams()`` (the authors' real-footage values) when None.
        impl: ``"fast"`` or ``"reference"``.

    Returns:
        The edge points, masks, ground distance and, when both are valid, the two lines.
    """
    params = params if params is not None else ExtractParams()
    extractors: dict[tuple[str, ExtractParams], Extractor] = getattr(_cache, "extractors", None) or {}
    _cache.extractors = extractors
    key = (impl, params)
    extractor = extractors.get(key)
    if extractor is None:
        if len(extractors) >= 8:
            extractors.clear()
        extractor = extractors[key] = make_extractor(impl, params)
    return extractor(color_bgr, depth_mm)
