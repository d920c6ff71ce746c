"""The ``--mcap-out`` writer: the replay as an MCAP a user scrubs in Foxglove.

Only standard ROS 2 types (cdr), which Foxglove displays without extra schemas:

- ``/pvreplay/color`` (``sensor_msgs/CompressedImage``, jpeg): the input color image;
- ``/pvreplay/mask/rgb``, ``/pvreplay/mask/depth`` (``CompressedImage``, png mono8): the
  dilated white mask and the closed depth mask the row scans saw;
- ``/pvreplay/overlay`` (jpeg): the input with the edge points, the fitted lines (thin,
  yellow), the filtered lines (green), the centre line (cyan), ``zeta1``/``zeta2`` (red /
  magenta) and the status, ``r`` and ``theta`` as text;
- ``/pvreplay/nu_c`` and ``/pvreplay/nu_ref`` (``geometry_msgs/TwistStamped``, body frame):
  the servo command and the NMPC's first control (``(u, v, w)`` and yaw rate ``r``);
- ``/pvreplay/features`` (``std_msgs/Float64MultiArray``, labelled): r, theta, errors,
  depth, height; ``/pvreplay/status`` (``std_msgs/String``).

Every message is stamped with the frame's time, so the topics line up with the input log
when both are opened together. Compressed images carry the plain ``format`` ``jpeg`` /
``png`` that Foxglove's schema documents (image_transport's ``"bgr8; jpeg compressed bgr8"``
is not accepted by every viewer).
"""

from __future__ import annotations

import math
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from pvreplay.io.write import LogWriter, open_writer

TOPICS: dict[str, str] = {
    "color": "/pvreplay/color",
    "mask_rgb": "/pvreplay/mask/rgb",
    "mask_depth": "/pvreplay/mask/depth",
    "overlay": "/pvreplay/overlay",
    "nu_c": "/pvreplay/nu_c",
    "nu_ref": "/pvreplay/nu_ref",
    "features": "/pvreplay/features",
    "status": "/pvreplay/status",
}
FEATURE_LABELS: tuple[str, ...] = ("r_px", "theta_rad", "err_r", "err_theta", "depth_m", "eta_z", "err_vx")

# BGR colours of the overlay.
_FIT = (0, 220, 255)
_FILTERED = (0, 200, 0)
_CENTRE = (255, 255, 0)
_ZETA1 = (0, 0, 255)
_ZETA2 = (255, 0, 255)
_POINTS = (255, 128, 0)


def _finite(*values: float) -> bool:
    return all(isinstance(v, int | float) and math.isfinite(v) for v in values)


def _draw_line(img: np.ndarray, line: Any, color: tuple[int, int, int], thickness: int) -> None:
    """Draw an image line ``(vx, vy, x0, y0)`` across the whole height (lines are never horizontal)."""
    import cv2

    if line is None or not _finite(line.vx, line.vy, line.x0, line.y0) or abs(line.vy) < 1e-9:
        return
    h = img.shape[0]
    p0 = (round(line.u_at(0.0)), 0)
    p1 = (round(line.u_at(float(h - 1))), h - 1)
    if max(abs(p0[0]), abs(p1[0])) > 1e6:
        return
    cv2.line(img, p0, p1, color, thickness, cv2.LINE_AA)


def draw_overlay(image: np.ndarray, row: Any, detail: Any) -> np.ndarray:
    """The overlay image of one frame (a new BGR array; the input is not modified)."""
    import cv2

    out = np.array(image, dtype=np.uint8, copy=True)
    ex = detail.extraction if detail is not None else None
    if ex is not None:
        for pts in (ex.left_points, ex.right_points):
            for u, v in np.asarray(pts).reshape(-1, 2)[::4]:
                cv2.circle(out, (int(u), int(v)), 1, _POINTS, -1)
        _draw_line(out, ex.left_fit, _FIT, 1)
        _draw_line(out, ex.right_fit, _FIT, 1)
    if detail is not None:
        _draw_line(out, detail.left_filtered, _FILTERED, 2)
        _draw_line(out, detail.right_filtered, _FILTERED, 2)
        feats, cam = detail.features, detail.camera
        if feats is not None and cam is not None:
            _draw_line(out, _CentreAsLine(feats.centre), _CENTRE, 1)
            for (zu, zv), color, name in ((feats.zeta1, _ZETA1, "z1"), (feats.zeta2, _ZETA2, "z2")):
                if _finite(zu, zv) and abs(zu) < 1e5 and abs(zv) < 1e5:
                    p = (round(zu + cam.cx), round(zv + cam.cy))
                    cv2.circle(out, p, 6, color, 2, cv2.LINE_AA)
                    cv2.putText(out, name, (p[0] + 8, p[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5, color, 1)
    text = f"#{row.frame} {row.status}"
    if _finite(row.r_px, row.theta_rad):
        text += f"  r={row.r_px:.1f}px  theta={row.theta_rad:.3f}rad"
    if _finite(row.eta_z):
        text += f"  h={row.eta_z:.2f}m"
    cv2.putText(out, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
    return out


class _CentreAsLine:
    """Adapter so the centre line draws like a ``Line``."""

    def __init__(self, c: Any) -> None:
        self.vx, self.vy, self.x0, self.y0 = c.dx, c.dy, c.u_o, c.v_o

    def u_at(self, v: float) -> float:
        return self.x0 + (v - self.y0) * self.vx / self.vy


class AnnotatedWriter:
    """Writes one replay as an annotated MCAP; a context manager (a failed run leaves no file)."""

    def __init__(self, path: str | Path, *, overwrite: bool = False, jpeg_quality: int = 80) -> None:
        self.path = Path(path)
        self._w: LogWriter = open_writer(self.path, "mcap", overwrite=overwrite)
        self.jpeg_quality = int(jpeg_quality)
        self.frames = 0

    def _image(self, topic: str, t_ns: int, img: np.ndarray, codec: str) -> None:
        """A ``sensor_msgs/CompressedImage`` with ``format`` exactly ``jpeg`` or ``png``."""
        import cv2

        if codec == "jpeg":
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        else:
            ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        if not ok:
            raise ValueError(f"OpenCV could not encode a {img.shape} image as {codec}")
        msg = {
            "header": {"stamp": t_ns, "frame_id": "camera_color_optical_frame"},
            "format": codec,
            "data": np.frombuffer(buf.tobytes(), np.uint8),
        }
        self._w.add_message(topic, "sensor_msgs/msg/CompressedImage", t_ns, msg)

    def add(self, row: Any, detail: Any) -> None:
        """Write everything there is for one frame (images only when the color was decoded)."""
        w, t = self._w, int(row.t_ns)
        image = detail.image if detail is not None else None
        if image is not None:
            self._image(TOPICS["color"], t, image, "jpeg")
            ex = detail.extraction
            if ex is not None:
                self._image(TOPICS["mask_rgb"], t, np.ascontiguousarray(ex.rgb_mask), "png")
                if ex.depth_mask is not None:
                    self._image(TOPICS["mask_depth"], t, np.ascontiguousarray(ex.depth_mask), "png")
            self._image(TOPICS["overlay"], t, draw_overlay(image, row, detail), "jpeg")
        nu_c = (row.nu_c_vx, row.nu_c_vy, row.nu_c_vz, row.nu_c_wx, row.nu_c_wy, row.nu_c_wz)
        if _finite(*nu_c):
            w.add_twist(TOPICS["nu_c"], t, nu_c[:3], nu_c[3:])
        nu_ref = (row.nu_ref_u, row.nu_ref_v, row.nu_ref_w, row.nu_ref_r)
        if _finite(*nu_ref):
            w.add_twist(TOPICS["nu_ref"], t, nu_ref[:3], (0.0, 0.0, nu_ref[3]))
        w.add_float_array(
            TOPICS["features"], t, [float(getattr(row, k)) for k in FEATURE_LABELS], FEATURE_LABELS
        )
        w.add_message(TOPICS["status"], "std_msgs/msg/String", t, {"data": row.status})
        self.frames += 1

    def close(self) -> None:
        self._w.close()

    def abort(self) -> None:
        self._w.abort()

    def __enter__(self) -> AnnotatedWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
