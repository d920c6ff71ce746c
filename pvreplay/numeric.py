"""Order statistics for every layer, without the module ``np.median`` pulls in.

``np.median`` imports ``numpy.ma`` on first use (numpy 2.4: about 25 ms, a tenth of a second
on a slow machine), and ``pvreplay run`` needs only a few medians of small arrays (the frame
period, stream offsets, the run-time table). ``median`` gives the same float, to the bit.
"""

from __future__ import annotations

import numpy as np


def median(values: np.ndarray) -> float:
    """``np.median`` of a non-empty 1-D array as a float (the mean of the middle two for an even count)."""
    s = np.sort(np.asarray(values, dtype=np.float64).ravel())
    if s.size == 0:
        raise ValueError("median of an empty array")
    mid = s.size // 2
    if s.size % 2:
        return float(s[mid])
    return float(s[mid - 1 : mid + 1].mean())
