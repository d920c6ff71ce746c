"""``report.stats.percentile`` is numpy's linear percentile to the bit (without importing ``numpy.ma``)."""

from __future__ import annotations

import numpy as np
import pytest

from pvreplay.report.stats import percentile, timing_row


@pytest.mark.parametrize("q", [0.0, 5.0, 50.0, 95.0, 99.0, 100.0])
def test_equals_numpy(q: float) -> None:
    rng = np.random.default_rng(11)
    for n in [*range(1, 120), 1799, 1800, 5001]:
        a = rng.lognormal(size=n) * 10.0 ** float(rng.integers(-3, 3))
        assert percentile(a, q) == float(np.percentile(a, q)), n


def test_timing_row_p95() -> None:
    v = np.array([3.0, np.nan, 1.0, 2.0, 10.0, np.inf])
    assert timing_row(v)["p95"] == float(np.percentile([1.0, 2.0, 3.0, 10.0], 95)) and timing_row(v)["n"] == 4
