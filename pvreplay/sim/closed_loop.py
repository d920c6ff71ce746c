"""Closed loop: every camera frame goes through the pipeline, and its command flies the UAV.

This is how the paper's simulation experiments (Sec. III) ran, with Webots and DJI
Assistant replaced by our renderer and UAV model: the rendered colour and aligned depth
and the latest (noisy) odometry are one ``pvreplay.records.Frame``; ``ReplayPipeline.step``
turns it into the servo command ``nu_c`` and the NMPC's ``nu_ref``; the chosen command is
held (zero-order hold, as the autopilot sees it) until the next frame.

* ``vs-nmpc`` (the proposal) applies ``nu_ref = (u, v, w, r)``;
* ``vs`` ("visual servoing alone") applies ``nu_c``'s ``(vx, vy, vz, wz)`` directly, clipped
  to the same input bounds ``nmpc.u_max``, so the two differ only in the NMPC.

A frame without a valid command (``no_lines``, ``solver_fail`` for ``vs-nmpc``, no odometry
yet, ...) commands zero, i.e. hover, as the authors' code did. The pipeline sees the raw
sensor images (what the onboard computer gets); the log may store them JPEG-compressed,
so ``pvreplay run`` on the log reproduces the in-loop numbers closely but not exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pvreplay.pipeline.replay import STATUSES, FrameResult, ReplayPipeline
from pvreplay.records import CameraIntrinsics, ColorImage, DepthImage, Frame, Odometry
from pvreplay.settings.simulate import CONTROLLERS, SimConfig

STATE_TOPIC = "/pvreplay/closed_loop/state"
"""Per-frame record of what the in-loop pipeline computed and what was applied."""

STATE_LABELS: tuple[str, ...] = (
    "status",
    "valid",
    "err_r",
    "err_theta",
    "r_px",
    "theta_rad",
    "eta_z",
    "depth_m",
    "nu_c_vx",
    "nu_c_vy",
    "nu_c_vz",
    "nu_c_wx",
    "nu_c_wy",
    "nu_c_wz",
    "nu_d_vx",
    "nu_d_vz",
    "nu_ref_u",
    "nu_ref_v",
    "nu_ref_w",
    "nu_ref_r",
    "nmpc_z_max",
    "cmd_u",
    "cmd_v",
    "cmd_w",
    "cmd_r",
)
"""Labels of ``STATE_TOPIC``; ``status`` is the index of the frame's status in
``pvreplay.pipeline.replay.STATUSES`` (a Float64MultiArray holds numbers only), ``valid`` is
1 when the command came from the controller and 0 when it is the hover fallback. Wall-clock
stage timings are left out on purpose: they would break "same seed, same bytes"."""

#: Statuses whose output may drive the UAV, per controller. ``solver_fail`` spoils only the
#: NMPC's output: the servo command of such a frame is still valid for ``vs``.
_VALID: dict[str, frozenset[str]] = {
    "vs-nmpc": frozenset({"ok", "no_depth"}),
    "vs": frozenset({"ok", "no_depth", "solver_fail"}),
}
_COMMAND_FIELDS: dict[str, tuple[str, str, str, str]] = {
    "vs-nmpc": ("nu_ref_u", "nu_ref_v", "nu_ref_w", "nu_ref_r"),
    "vs": ("nu_c_vx", "nu_c_vy", "nu_c_vz", "nu_c_wz"),
}


@dataclass(frozen=True, slots=True)
class LoopStep:
    """One frame of the loop: the pipeline's row and the command ``(u, v, w, r)`` held until the next."""

    row: FrameResult
    command: np.ndarray
    valid: bool

    def state_values(self) -> tuple[float, ...]:
        """The ``STATE_LABELS`` values of this frame (NaN where the pipeline computed nothing)."""
        row = self.row
        head = (float(STATUSES.index(row.status)), 1.0 if self.valid else 0.0)
        middle = tuple(float(getattr(row, name)) for name in STATE_LABELS[2:21])
        return head + middle + tuple(float(c) for c in self.command)


def odometry_record(t_ns: int, measured: np.ndarray) -> Odometry:
    """The pipeline's ``Odometry`` for a measured state ``[x, y, z, psi, u, v, w, r]``.

    The log carries the DJI convention (world-frame linear twist); a reader converts it back
    to body velocities with the measured yaw, which gives exactly these ``u, v, w``.
    """
    m = [float(v) for v in measured]
    return Odometry(
        t_ns=t_ns,
        record_ns=t_ns,
        x=m[0],
        y=m[1],
        z=m[2],
        yaw=m[3],
        u=m[4],
        v=m[5],
        w=m[6],
        p=0.0,
        q=0.0,
        r=m[7],
        twist_frame_in="world",
        frame_id="world",
        child_frame_id="base_link",
    )


class ClosedLoop:
    """The pipeline in the loop, with the controller choice and the hover fallback.

    Args:
        config: the simulation; ``flight.controller`` and ``[pipeline]`` are used.
        camera: the simulated camera's intrinsics (the pipeline must use the rendering camera's,
            as it would from the log's ``CameraInfo``).
    """

    def __init__(self, config: SimConfig, camera: CameraIntrinsics) -> None:
        controller = config.flight.controller
        if controller not in CONTROLLERS:  # SimConfig validates this; kept for direct callers
            raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, got {controller!r}")
        self.controller = controller
        self.camera = camera
        self.pipeline_config = config.pipeline.load()
        self.pipeline = ReplayPipeline(self.pipeline_config, camera, frame_dt=1.0 / config.flight.fps)
        self.u_max = np.array(self.pipeline_config.nmpc.u_max, dtype=np.float64)
        self.frame_id = config.camera.frame_id
        self.labels = STATE_LABELS

    @staticmethod
    def odometry(t_ns: int, measured: np.ndarray) -> Odometry:
        """See ``odometry_record``; the loop keeps the latest one, as a ROS subscriber would."""
        return odometry_record(t_ns, measured)

    def step(
        self, t_ns: int, index: int, bgr: np.ndarray, depth_mm: np.ndarray, odom: Odometry | None
    ) -> LoopStep:
        """Run the pipeline on one rendered frame and choose the command to apply."""
        frame = Frame(
            t_ns=t_ns,
            index=index,
            color=ColorImage(t_ns, t_ns, self.frame_id, bgr, "bgr8"),
            depth=DepthImage(t_ns, t_ns, self.frame_id, depth_mm, "16UC1"),
            odom=odom,
            cmd=None,
            camera=self.camera,
            record_ns=t_ns,
            depth_dt_ns=0,
            odom_dt_ns=None if odom is None else odom.t_ns - t_ns,
        )
        row = self.pipeline.step(frame)
        command = np.array([getattr(row, name) for name in _COMMAND_FIELDS[self.controller]])
        valid = row.status in _VALID[self.controller] and all(math.isfinite(c) for c in command)
        if not valid:
            command = np.zeros(4)
        return LoopStep(row, np.clip(command, -self.u_max, self.u_max), valid)
