"""``numeric.median`` is ``np.median`` to the bit, on the arrays the run feeds it."""

from __future__ import annotations

import numpy as np
import pytest

from pvreplay.numeric import median


@pytest.mark.parametrize("n", [1, 2, 3, 10, 11, 150, 1801])
def test_median_is_numpys_to_the_bit(n: int) -> None:
    rng = np.random.default_rng(n)
    for values in (
        rng.normal(size=n) * 1e3,
        rng.integers(-(2**40), 2**40, size=n),  # int64 stamps and offsets
        np.round(rng.uniform(0.0, 5.0, size=n), 3),  # ties
        np.full(n, 0.1),
    ):
        assert median(values) == float(np.median(values))


def test_median_of_nothing_is_an_error() -> None:
    with pytest.raises(ValueError):
        median(np.array([]))
