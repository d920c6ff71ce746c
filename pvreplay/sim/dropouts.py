"""Message drops of a sensor stream: independent (Bernoulli) or in bursts (Gilbert's two-state chain).

A wireless link or a busy USB bus loses messages in runs, not one at a time. Gilbert's
chain has a good state (nothing lost) and a bad one (everything lost); it leaves the bad
state with probability ``1 / burst`` per message, so bursts last ``burst`` messages on
average (geometrically distributed), and enters it with ``rate / (burst (1 - rate))``, so
the long-run share lost is ``rate``. ``burst = 1`` is the independent case: each message is
lost with probability ``rate`` whatever happened to the one before.
"""

from __future__ import annotations

import numpy as np


class Dropouts:
    """Seeded drop decisions, one per message in order: ``lost()`` is True for a dropped one."""

    def __init__(self, rate: float, burst: float, rng: np.random.Generator) -> None:
        if not 0.0 <= rate < 1.0:
            raise ValueError(f"drop rate must be in [0, 1), got {rate}")
        if burst < 1.0:
            raise ValueError(f"mean burst length must be >= 1, got {burst}")
        self.rate, self.burst = rate, burst
        self._rng = rng
        self._leave = 1.0 / burst
        self._enter = rate * self._leave / (1.0 - rate) if burst > 1.0 else 0.0
        if self._enter > 1.0:
            raise ValueError(f"bursts of mean length {burst} cannot lose a share {rate}")
        self._bad = bool(rng.random() < rate) if burst > 1.0 and rate > 0 else False

    def lost(self) -> bool:
        """Whether the next message is lost."""
        if self.rate == 0.0:
            return False
        if self.burst == 1.0:
            return bool(self._rng.random() < self.rate)
        bad = self._bad
        u = self._rng.random()
        self._bad = u >= self._leave if bad else u < self._enter
        return bad
