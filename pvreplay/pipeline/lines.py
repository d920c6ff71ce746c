"""The fitted image line shared by the extractor, the Kalman filter and the features.

Kept in its own dependency-free module so that each pipeline stage can import it
without importing the others.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class Line:
    """An image line ``(vx, vy, x0, y0)`` as ``cv2.fitLine`` returns it, in pixels (u right, v down).

    ``(vx, vy)`` is a unit direction normalised to ``vy > 0``; ``(x0, y0)`` a point on
    the line. This 4-vector is also the Kalman state ``s`` of DESIGN step 2.
    """

    vx: float
    vy: float
    x0: float
    y0: float

    @classmethod
    def from_state(cls, s: np.ndarray | tuple[float, float, float, float]) -> Line:
        """Build from a state vector, re-normalising the direction (the filter does not keep it unit)."""
        vx, vy, x0, y0 = (float(v) for v in s)
        norm = math.hypot(vx, vy)
        if norm > 0.0:
            vx, vy = vx / norm, vy / norm
        if vy < 0.0:
            vx, vy = -vx, -vy
        return cls(vx, vy, x0, y0)

    def state(self) -> np.ndarray:
        return np.array([self.vx, self.vy, self.x0, self.y0], dtype=np.float64)

    def u_at(self, v: float) -> float:
        """Column where the line crosses image row ``v`` (the line is never horizontal when valid)."""
        return self.x0 + (v - self.y0) * self.vx / self.vy

    def anchored(self, v: float) -> Line:
        """The same line with its point moved along it to row ``v``.

        ``cv2.fitLine`` with the L1 distance returns as ``(x0, y0)`` the weighted mean of
        its last iteration, which lands anywhere along the line and jumps between frames.
        Anchoring the point at a fixed row makes ``(vx, vy, x0, y0)`` a well-defined state
        for the Kalman filter and DMDc without changing the line.
        """
        if abs(self.vy) < 1e-9:
            return self
        return Line(self.vx, self.vy, self.u_at(v), float(v))

    def angle_deg(self) -> float:
        """Angle to the image horizontal in degrees, in [0, 180)."""
        return math.degrees(math.atan2(self.vy, self.vx)) % 180.0
