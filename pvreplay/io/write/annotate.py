"""The ``--mcap-out`` writer: the replay as an MCAP that Foxglove and PlotJuggler open natively.

Topics (``TOPICS``), every message stamped with the color frame's time so an overlay, the
image and the plots line up (and line up with the input log opened beside it):

- ``/pvreplay/color``: the input color message passed through: same type (``Image`` or
  ``CompressedImage``), same ``encoding``/``format`` and the same data bytes; nothing is
  re-encoded (without the input message, the decoded image as a lossless ``bgr8`` Image);
- ``/pvreplay/camera_info`` (``sensor_msgs/CameraInfo``): the intrinsics the pipeline used;
- ``/pvreplay/mask/rgb``, ``/pvreplay/mask/depth`` (``CompressedImage``, png mono8): the
  dilated white mask and the closed depth mask the row scans saw;
- ``/pvreplay/annotations`` (``foxglove_msgs/ImageAnnotations``): the edge points (points),
  the raw, filtered and centre lines (line strips, ``COLORS``), ``zeta1``/``zeta2`` (circles),
  the status and the errors (text), in Foxglove's image coordinates (origin at the top-left
  corner of the top-left pixel, so a pixel centre ``(u, v)`` is ``(u + 0.5, v + 0.5)``);
  a layer the Image panel toggles and styles, readable back as numbers;
- ``/pvreplay/state`` (``pvreplay_msgs/FrameState``): the ``frames.csv`` row with named
  fields (``/pvreplay/state.err_r`` in a Plot panel, ``/pvreplay/state/err_r`` in PlotJuggler);
- ``/pvreplay/nu_c``, ``/pvreplay/nu_ref`` (``geometry_msgs/TwistStamped``, body frame): the
  servo command and the NMPC's first control (``(u, v, w)`` and yaw rate ``r``);
- ``/tf`` (``tf2_msgs/TFMessage``): world -> body from the odometry at the frame (position
  and yaw, the state of DESIGN), body -> camera from the configured extrinsics;
- with ``full`` (``--mcap-out-full``), the inputs the pipeline was fed, so one file holds the
  whole replay: ``/pvreplay/input/depth`` (16UC1 millimetres, each depth image once),
  ``/pvreplay/input/odom`` (the odometry at the color stamp) and ``/pvreplay/input/cmd``
  (each logged command once).

Every channel carries ``offered_qos_profiles`` (the MCAP ``ros2`` profile) in the
serialization of ``ros2_distro``; the custom types carry their full ``ros2msg`` definitions
(``annotate_msgs``), so any reader decodes the file without installing a package.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from pvreplay.io.write.annotate_msgs import DEFINITIONS, INT_COLUMNS, TEXT_COLUMNS, schema_text
from pvreplay.io.write.logs import Finishing, LogWriter, open_writer
from pvreplay.records import FRAME_COLUMNS, seconds_from_start

TOPICS: dict[str, str] = {
    "color": "/pvreplay/color",
    "camera_info": "/pvreplay/camera_info",
    "mask_rgb": "/pvreplay/mask/rgb",
    "mask_depth": "/pvreplay/mask/depth",
    "annotations": "/pvreplay/annotations",
    "state": "/pvreplay/state",
    "nu_c": "/pvreplay/nu_c",
    "nu_ref": "/pvreplay/nu_ref",
    "tf": "/tf",
    "depth": "/pvreplay/input/depth",
    "odom": "/pvreplay/input/odom",
    "cmd": "/pvreplay/input/cmd",
}
#: Topics written only with ``full``.
FULL_TOPICS: tuple[str, ...] = ("depth", "odom", "cmd")

#: RGBA (0..1) of each annotation; the lines have distinct colours.
COLORS: dict[str, tuple[float, float, float, float]] = {
    "points": (1.0, 0.5, 0.0, 1.0),
    "fit": (1.0, 0.86, 0.0, 1.0),
    "filtered": (0.0, 0.8, 0.0, 1.0),
    "centre": (0.0, 1.0, 1.0, 1.0),
    "zeta1": (1.0, 0.0, 0.0, 1.0),
    "zeta2": (1.0, 0.0, 1.0, 1.0),
    "text": (1.0, 1.0, 1.0, 1.0),
    "text_background": (0.0, 0.0, 0.0, 0.6),
}
_TRANSPARENT = {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.0}
_POINTS, _LINE_STRIP = 1, 3  # foxglove_msgs/PointsAnnotation types
_CAMERA_FRAME = "camera_color_optical_frame"
_ANNOTATIONS = "foxglove_msgs/msg/ImageAnnotations"
_STATE = "pvreplay_msgs/msg/FrameState"


def _finite(*values: Any) -> bool:
    return all(isinstance(v, int | float) and math.isfinite(v) for v in values)


def _color(name: str) -> dict[str, float]:
    r, g, b, a = COLORS[name]
    return {"r": r, "g": g, "b": b, "a": a}


def _line_points(line: Any, height: int) -> list[dict[str, float]] | None:
    """A line ``(vx, vy, x0, y0)`` from the top row to the bottom row (lines are never horizontal)."""
    if line is None or not _finite(line.vx, line.vy, line.x0, line.y0) or abs(line.vy) < 1e-9:
        return None
    rows = (0.0, float(height - 1))
    us = [line.x0 + (v - line.y0) * line.vx / line.vy for v in rows]
    if max(abs(u) for u in us) > 1e6:
        return None
    return [{"x": u + 0.5, "y": v + 0.5} for u, v in zip(us, rows, strict=True)]


class _Centre:
    """The centre line as a ``(vx, vy, x0, y0)`` line."""

    def __init__(self, c: Any) -> None:
        self.vx, self.vy, self.x0, self.y0 = c.dx, c.dy, c.u_o, c.v_o


def image_annotations(row: Any, detail: Any, t_ns: int) -> dict[str, Any]:
    """The ``ImageAnnotations`` of one frame as a mapping (every item stamped ``t_ns``)."""
    height = int(detail.image.shape[0]) if detail is not None and detail.image is not None else 0
    points: list[dict[str, Any]] = []
    circles: list[dict[str, Any]] = []

    def strip(
        pts: list[dict[str, float]] | None, color: str, thickness: float, kind: int = _LINE_STRIP
    ) -> None:
        if pts:
            points.append(
                {
                    "timestamp": t_ns,
                    "type": kind,
                    "points": pts,
                    "outline_color": _color(color),
                    "fill_color": _color(color) if kind == _POINTS else _TRANSPARENT,
                    "thickness": thickness,
                }
            )

    ex = detail.extraction if detail is not None else None
    if ex is not None:
        for side in (ex.left_points, ex.right_points):
            uv = np.asarray(side, dtype=np.float64).reshape(-1, 2) + 0.5
            strip([{"x": float(u), "y": float(v)} for u, v in uv], "points", 3.0, _POINTS)
        strip(_line_points(ex.left_fit, height), "fit", 1.0)
        strip(_line_points(ex.right_fit, height), "fit", 1.0)
    if detail is not None:
        strip(_line_points(detail.left_filtered, height), "filtered", 2.0)
        strip(_line_points(detail.right_filtered, height), "filtered", 2.0)
        feats, cam = detail.features, detail.camera
        if feats is not None and cam is not None:
            strip(_line_points(_Centre(feats.centre), height), "centre", 1.0)
            for (zu, zv), name in ((feats.zeta1, "zeta1"), (feats.zeta2, "zeta2")):
                if _finite(zu, zv) and abs(zu) < 1e5 and abs(zv) < 1e5:
                    circles.append(
                        {
                            "timestamp": t_ns,
                            "position": {"x": zu + cam.cx + 0.5, "y": zv + cam.cy + 0.5},
                            "diameter": 12.0,
                            "thickness": 2.0,
                            "fill_color": _TRANSPARENT,
                            "outline_color": _color(name),
                        }
                    )
    status = f"#{row.frame} {row.status}"
    if _finite(row.r_px, row.theta_rad):
        status += f"  r={row.r_px:.1f} px  theta={row.theta_rad:.3f} rad"
    if _finite(row.eta_z):
        status += f"  h={row.eta_z:.2f} m"
    errors = "  ".join(
        f"{label}={value:+.4g} {unit}"
        for label, value, unit in (
            ("r~", row.err_r, "px"),
            ("theta~", row.err_theta, "rad"),
            ("vx~", row.err_vx, "m/s"),
        )
        if _finite(value)
    )
    texts = [
        {
            "timestamp": t_ns,
            "position": {"x": 8.0, "y": y},
            "text": text,
            "font_size": 14.0,
            "text_color": _color("text"),
            "background_color": _color("text_background"),
        }
        for text, y in ((status, 20.0), (errors or "errors: not computed", 40.0))
    ]
    return {"circles": circles, "points": points, "texts": texts}


def frame_state(row: Any, t_ns: int, frame_id: str, t0_ns: int) -> dict[str, Any]:
    """The ``FrameState`` of one row: every ``frames.csv`` column under its own name.

    ``t0_ns`` is the first frame's stamp, for ``t_s`` (which the row does not hold).
    """
    out: dict[str, Any] = {"header": {"stamp": t_ns, "frame_id": frame_id}}
    derived = {"t_s": seconds_from_start(t_ns, t0_ns)}
    for name in FRAME_COLUMNS:
        value = derived[name] if name in derived else getattr(row, name, None)
        if name in TEXT_COLUMNS:
            out[name] = "" if value is None else str(value)
        elif name in INT_COLUMNS:
            out[name] = 0 if value is None else int(value)
        else:
            out[name] = math.nan if value is None else float(value)
    return out


def _yaw_quaternion(yaw: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(0.5 * yaw), "w": math.cos(0.5 * yaw)}


def _matrix_quaternion(R: np.ndarray) -> dict[str, float]:
    """Unit quaternion of a rotation matrix (Shepperd's method: stable for every rotation)."""
    m = np.asarray(R, dtype=np.float64)
    tr = float(np.trace(m))
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], 1e-300))
        v = [0.0, 0.0, 0.0]
        v[i] = 0.25 * s
        v[j] = (m[j, i] + m[i, j]) / s
        v[k] = (m[k, i] + m[i, k]) / s
        q = ((m[k, j] - m[j, k]) / s, v[0], v[1], v[2])
    w, x, y, z = (float(c) for c in q)
    return {"x": x, "y": y, "z": z, "w": w}


class AnnotatedWriter(Finishing):
    """Writes one replay as an annotated MCAP; a context manager (a failed run leaves no file).

    Args:
        path: the ``.mcap`` to write.
        overwrite: replace an existing file.
        full: also write the inputs (depth, odometry, commands): ``--mcap-out-full``.
        ros2_distro: the QoS serialization of the channels (``write.open_writer``).
        decoder: the log's ``MessageDecoder``, to read the fields of the input color message
            that is passed through (None: the decoded image is written as ``bgr8``).
        extrinsics: the camera pose in the body frame (``R_bc``, ``t_bc``) for ``/tf``.
        commands: with ``full``, every logged command of the replayed range
            (``FrameSource.commands``), written at ``close`` where no frame carried it;
            without it only the commands matched to frames are written.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        overwrite: bool = False,
        full: bool = False,
        ros2_distro: str = "humble",
        decoder: Any = None,
        extrinsics: Any = None,
        commands: Callable[[], Iterable[Any]] | None = None,
    ) -> None:
        self.path = Path(path)
        self._commands = commands
        self._cmd_written: set[int] = set()
        self.full = bool(full)
        self._decoder = decoder
        self._ext = extrinsics
        self._w: LogWriter = open_writer(self.path, "mcap", overwrite=overwrite, ros2_distro=ros2_distro)
        try:
            for msgtype, (definition, _) in DEFINITIONS.items():
                self._w.register_msg(msgtype, definition, schema=schema_text(msgtype))
        except BaseException:
            self._w.abort()
            raise
        self.frames = 0
        self._last_depth: int | None = None
        self._last_cmd: int | None = None
        self._t0: int | None = None

    # -- one frame -----------------------------------------------------------------------

    def add(self, row: Any, detail: Any, frame: Any = None) -> None:
        """Write everything there is for one frame (images only when the color was decoded)."""
        w, t = self._w, int(row.t_ns)
        self._t0 = t if self._t0 is None else self._t0
        color = getattr(frame, "color", None)
        cam = detail.camera if detail is not None else None
        cam_frame = (
            (color.frame_id if color is not None else "") or getattr(cam, "frame_id", "") or _CAMERA_FRAME
        )
        image = detail.image if detail is not None else None
        if image is not None:
            self._color(t, color, image, cam_frame)
            ex = detail.extraction
            if ex is not None:
                self._mask(TOPICS["mask_rgb"], t, ex.rgb_mask, cam_frame)
                if ex.depth_mask is not None:
                    self._mask(TOPICS["mask_depth"], t, ex.depth_mask, cam_frame)
            w.add_message(TOPICS["annotations"], _ANNOTATIONS, t, image_annotations(row, detail, t))
        if cam is not None:
            dist = tuple(cam.distortion) or (0.0,) * 5
            w.add_camera_info(
                TOPICS["camera_info"],
                t,
                width=cam.width,
                height=cam.height,
                fx=cam.fx,
                fy=cam.fy,
                cx=cam.cx,
                cy=cam.cy,
                frame_id=cam_frame,
                distortion=dist,
                distortion_model=cam.distortion_model or None,
            )
        w.add_message(TOPICS["state"], _STATE, t, frame_state(row, t, cam_frame, self._t0))
        nu_c = (row.nu_c_vx, row.nu_c_vy, row.nu_c_vz, row.nu_c_wx, row.nu_c_wy, row.nu_c_wz)
        if _finite(*nu_c):
            w.add_twist(TOPICS["nu_c"], t, nu_c[:3], nu_c[3:])
        nu_ref = (row.nu_ref_u, row.nu_ref_v, row.nu_ref_w, row.nu_ref_r)
        if _finite(*nu_ref):
            w.add_twist(TOPICS["nu_ref"], t, nu_ref[:3], (0.0, 0.0, nu_ref[3]))
        odom = getattr(frame, "odom", None)
        self._tf(t, row, odom, cam_frame)
        if self.full and frame is not None:
            self._inputs(t, frame, odom, cam_frame)
        self.frames += 1

    def _color(self, t: int, color: Any, image: np.ndarray, frame_id: str) -> None:
        """The input color message, its encoding and data bytes unchanged; restamped to ``t``."""
        raw = getattr(color, "raw", None)
        topic = TOPICS["color"]
        if raw is not None and self._decoder is not None:
            if "CompressedImage" in raw.msgtype:
                c = self._decoder.compressed_fields(raw)
                self._w.add_compressed_bytes(topic, t, c.format, bytes(c.data), frame_id=frame_id)
            else:
                f = self._decoder.image_fields(raw)
                self._w.add_image_bytes(
                    topic,
                    t,
                    height=f.height,
                    width=f.width,
                    encoding=f.encoding,
                    step=f.step,
                    data=f.data,
                    is_bigendian=f.is_bigendian,
                    frame_id=frame_id,
                )
            return
        self._w.add_color(topic, t, np.ascontiguousarray(image), frame_id=frame_id)

    def _mask(self, topic: str, t: int, mask: np.ndarray, frame_id: str) -> None:
        """A ``CompressedImage`` png mono8 with ``format`` exactly ``png`` (Foxglove's schema)."""
        import cv2

        ok, buf = cv2.imencode(".png", np.ascontiguousarray(mask), [cv2.IMWRITE_PNG_COMPRESSION, 1])
        if not ok:
            raise ValueError(f"OpenCV could not encode a {mask.shape} mask as png")
        self._w.add_compressed_bytes(topic, t, "png", buf.tobytes(), frame_id=frame_id)

    def _tf(self, t: int, row: Any, odom: Any, cam_frame: str) -> None:
        world = getattr(odom, "frame_id", "") or "world"
        body = getattr(odom, "child_frame_id", "") or "base_link"
        transforms = []
        if _finite(row.x, row.y, row.z, row.psi):
            transforms.append(
                {
                    "header": {"stamp": t, "frame_id": world},
                    "child_frame_id": body,
                    "transform": {
                        "translation": {"x": row.x, "y": row.y, "z": row.z},
                        "rotation": _yaw_quaternion(row.psi),
                    },
                }
            )
        if self._ext is not None:
            tx, ty, tz = (float(v) for v in np.asarray(self._ext.t_bc).reshape(3))
            transforms.append(
                {
                    "header": {"stamp": t, "frame_id": body},
                    "child_frame_id": cam_frame,
                    "transform": {
                        "translation": {"x": tx, "y": ty, "z": tz},
                        "rotation": _matrix_quaternion(self._ext.R_bc),
                    },
                }
            )
        if transforms:
            self._w.add_message(TOPICS["tf"], "tf2_msgs/msg/TFMessage", t, {"transforms": transforms})

    def _inputs(self, t: int, frame: Any, odom: Any, cam_frame: str) -> None:
        depth = frame.depth
        if depth is not None and depth.t_ns != self._last_depth:
            self._last_depth = depth.t_ns
            self._w.add_depth(
                TOPICS["depth"], depth.t_ns, depth.depth_mm, frame_id=depth.frame_id or cam_frame
            )
        if odom is not None and odom.finite:
            self._w.add_odometry(
                TOPICS["odom"],
                t,
                position=(odom.x, odom.y, odom.z),
                yaw=odom.yaw,
                linear=(odom.u, odom.v, odom.w),
                angular=(odom.p, odom.q, odom.r),
                frame_id=odom.frame_id or "world",
                child_frame_id=odom.child_frame_id or "base_link",
            )
        cmd = frame.cmd
        if cmd is not None and cmd.t_ns != self._last_cmd:
            self._last_cmd = cmd.t_ns
            self._command(cmd)

    def _command(self, cmd: Any) -> None:
        """One logged command on ``/pvreplay/input/cmd``, once per stamp."""
        if cmd.t_ns in self._cmd_written or not _finite(*cmd.as_array().tolist()):
            return
        self._cmd_written.add(cmd.t_ns)
        self._w.add_twist(TOPICS["cmd"], cmd.t_ns, (cmd.vx, cmd.vy, cmd.vz), (cmd.wx, cmd.wy, cmd.wz))

    # -- lifecycle -------------------------------------------------------------------------

    def close(self) -> None:
        """Finish the file; with ``full``, first the logged commands no frame carried."""
        if self.full and self._commands is not None:
            for cmd in self._commands():
                self._command(cmd)
        self._w.close()

    def abort(self) -> None:
        self._w.abort()
