"""The ``reference`` extractor: DESIGN step 1 / paper Alg. 3 followed literally.

Whole-image masks and per-row Python scans, as the authors wrote it. It is the baseline
the ``fast`` extractor is measured against and must agree with point for point, so it
favours obviousness over speed.
"""

from __future__ import annotations

import cv2
import numpy as np

from pvreplay.pipeline.extract_common import (
    Extraction,
    ExtractParams,
    check_inputs,
    depth_rows,
    finish,
    ground_distance_mm,
    panel_upper_mm,
    rgb_rows,
)


def scan_rows_literal(mask: np.ndarray, rows: range) -> tuple[np.ndarray, np.ndarray]:
    """For each row, the first set pixel from the left edge and from the right edge towards the centre."""
    width = mask.shape[1]
    centre = width // 2
    left: list[tuple[int, int]] = []
    right: list[tuple[int, int]] = []
    for v in rows:
        for u in range(centre):
            if mask[v, u]:
                left.append((u, v))
                break
        for u in range(width - 1, centre - 1, -1):
            if mask[v, u]:
                right.append((u, v))
                break
    return (np.array(left, dtype=np.int32).reshape(-1, 2), np.array(right, dtype=np.int32).reshape(-1, 2))


class ReferenceExtractor:
    """Literal Algorithm 3 over full images; stateless apart from its parameters."""

    def __init__(self, params: ExtractParams | None = None) -> None:
        self.params = params if params is not None else ExtractParams()

    def rgb_mask(self, color_bgr: np.ndarray) -> np.ndarray:
        """White HSV pixels -> large external contours drawn thick -> tall vertical dilation."""
        p = self.params
        hsv = cv2.cvtColor(color_bgr, cv2.COLOR_BGR2HSV)
        white = cv2.inRange(hsv, (0, 0, p.v_min), (180, p.s_max, 255))
        contours, _ = cv2.findContours(white, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        drawn = np.zeros(white.shape, dtype=np.uint8)
        for contour in contours:
            if cv2.contourArea(contour) > p.area_min:
                cv2.drawContours(drawn, [contour], -1, 255, p.contour_thickness)
        kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (p.dilate_width, p.dilate_height))
        return cv2.dilate(drawn, kernel)

    def depth_masks(self, depth_mm: np.ndarray) -> tuple[float | None, np.ndarray, np.ndarray]:
        """Ground distance, the thresholded panel mask, and that mask closed."""
        p = self.params
        ground = ground_distance_mm(depth_mm, p)
        panel = np.zeros(depth_mm.shape, dtype=np.uint8)
        if ground is not None:
            keep = (depth_mm > 0) & ~(depth_mm > ground - p.ground_offset_mm)
            panel[keep] = 255
        kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (p.close_size, p.close_size))
        return ground, panel, cv2.morphologyEx(panel, cv2.MORPH_CLOSE, kernel)

    def __call__(self, color_bgr: np.ndarray, depth_mm: np.ndarray | None) -> Extraction:
        check_inputs(color_bgr, depth_mm)
        height = color_bgr.shape[0]
        dilated = self.rgb_mask(color_bgr)
        r0, r1 = rgb_rows(height, self.params)
        rgb_left, rgb_right = scan_rows_literal(dilated, range(r0, r1))
        rgb_seen = np.zeros_like(dilated)
        rgb_seen[r0:r1] = dilated[r0:r1]

        ground: float | None = None
        depth_seen = panel = None
        upper: int | None = None
        depth_left = depth_right = np.zeros((0, 2), dtype=np.int32)
        if depth_mm is not None:
            ground, panel, closed = self.depth_masks(depth_mm)
            upper = 0 if ground is None else max(panel_upper_mm(ground, self.params), 0)
            d0, d1 = depth_rows(height, self.params)
            depth_left, depth_right = scan_rows_literal(closed, range(d0, d1))
            depth_seen = np.zeros_like(closed)
            depth_seen[d0:d1] = closed[d0:d1]
        return finish(
            self.params,
            rgb_left,
            rgb_right,
            depth_left,
            depth_right,
            ground,
            rgb_seen,
            depth_seen,
            panel,
            panel_upper=upper,
        )
