"""The shared Line record: state round trip and anchoring the point along the line."""

from __future__ import annotations

import math

import numpy as np

from pvreplay.pipeline.lines import Line


def test_anchored_keeps_the_line_and_fixes_the_point() -> None:
    line = Line(math.sin(0.3), math.cos(0.3), 210.0, 57.0)
    moved = line.anchored(239.5)
    assert moved.y0 == 239.5
    assert (moved.vx, moved.vy) == (line.vx, line.vy)
    # same line: the old point is still on it (zero cross product with the direction)
    cross = (line.x0 - moved.x0) * moved.vy - (line.y0 - moved.y0) * moved.vx
    assert abs(cross) < 1e-9
    assert moved.anchored(239.5) == moved


def test_from_state_normalises_direction_sign_and_length() -> None:
    line = Line.from_state(np.array([-0.2, -0.4, 10.0, 20.0]))
    assert line.vy > 0 and math.isclose(math.hypot(line.vx, line.vy), 1.0)
    assert np.allclose(line.state()[2:], [10.0, 20.0])
    assert 0 <= line.angle_deg() < 180
