"""``pvreplay simulate``: fly the UAV, render the camera, write a log with ground truth.

``simulate()`` is the library function behind the command: it ties the simulator's parts
(``pvreplay.sim``: scene, renderer, sensor noise, UAV, pilot, closed loop) to a log writer
(``pvreplay.io.write.logs``). Everything is driven by one
``SimConfig`` and its seed: the scene, the pilot's excitation and every noise stream are
seeded from it, and stamps are integer ticks, so the same config gives the same bytes.

In the open-loop modes a pilot gives a reference at every odometry tick (50 Hz, each one
logged); in ``closed-loop`` the pipeline gives one per camera frame, from the frame and the
latest odometry, logged at the frame's stamp together with the loop's state topic
(``sim.closed_loop``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pvreplay.errors import InputError
from pvreplay.progress import ProgressBar
from pvreplay.settings.simulate import SimConfig, to_dict
from pvreplay.sim.camera import camera_pose, quaternion_xyzw
from pvreplay.sim.engine import OdomEvent, Simulation
from pvreplay.sim.truth import LABELS, features
from pvreplay.sim.uav import dji_twist


@dataclass(frozen=True)
class SimResult:
    """What a simulation wrote: where, how much, and how long it took."""

    path: Path
    format: str
    frames: int
    odometry: int
    commands: int
    duration_s: float
    topics: dict[str, int]
    wall_s: float
    render_s: float
    config: dict[str, Any] = field(repr=False)

    @property
    def frames_per_s(self) -> float:
        """End-to-end simulated frames per wall-clock second (render, noise, encode, write)."""
        return self.frames / self.wall_s if self.wall_s > 0 else float("inf")


def topic_names(cfg: SimConfig) -> dict[str, str]:
    """Topic of each stream, with image_transport's suffixes when compressed."""
    o = cfg.output
    return {
        "color": o.color_topic + ("/compressed" if o.compress else ""),
        "depth": o.depth_topic + ("/compressedDepth" if o.compress else ""),
        "camera_info": o.camera_info_topic,
        "odom": o.odom_topic,
        "cmd": o.cmd_topic,
        "truth_pose": o.truth_pose_topic,
        "truth_features": o.truth_features_topic,
        "closed_loop": o.closed_loop_topic,
    }


def simulate(
    config: SimConfig,
    out: str | Path,
    fmt: str,
    *,
    progress: bool = False,
    overwrite: bool = False,
    ros2_distro: str = "humble",
) -> SimResult:
    """Simulate a flight and write it as a log.

    Args:
        config: the whole simulation (see ``pvreplay.settings.simulate``).
        out: output file (``ros1``, ``mcap``) or bag directory (``ros2``, ``ros2-mcap``).
        fmt: one of ``pvreplay.io.write.logs.FORMATS``.
        progress: show a progress bar (the CLI passes True on a terminal).
        overwrite: replace an existing output.
        ros2_distro: ROS 2 distribution that must read a ROS 2 / MCAP log (``humble``: rosbag2
            metadata v5, read by all later ones; ``jazzy``: v9).

    Returns:
        A ``SimResult`` with the message counts per topic.

    Raises:
        ConfigError: a bad trajectory CSV or dynamics model.
        InputError: an unknown ``fmt``, or the output exists (without ``overwrite``) or
            cannot be written.
    """
    from pvreplay.io.write.logs import FORMATS, open_writer

    if fmt not in FORMATS:
        raise InputError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")

    t_start = time.perf_counter()
    cfg = config
    sim = Simulation(cfg)
    k, params = sim.camera, sim.params
    topics = topic_names(cfg)
    counts = {"frames": 0, "odom": 0, "cmd": 0}
    labels = sim.loop.labels if sim.loop is not None else ()
    every = cfg.output.frame_every
    bar = ProgressBar(progress, len(range(0, sim.n_frames, every)), "simulating")
    try:
        writer = open_writer(
            out,
            fmt,
            overwrite=overwrite,
            jpeg_quality=cfg.output.jpeg_quality,
            png_level=cfg.output.png_level,
            ros2_distro=ros2_distro,
        )
        with writer as w:
            for ev in sim.events():
                t_ns = ev.t_ns
                if isinstance(ev, OdomEvent):
                    if ev.command is not None:
                        w.add_twist(topics["cmd"], t_ns, ev.command[:3], (0.0, 0.0, ev.command[3]))
                        counts["cmd"] += 1
                    meas = ev.measured
                    lin, ang = dji_twist(meas, params)
                    w.add_odometry(
                        topics["odom"], t_ns, position=meas[:3], yaw=meas[3], linear=lin, angular=ang
                    )
                    counts["odom"] += 1
                    continue
                recorded = ev.index % every == 0  # else seen by the loop only (output.frame_every)
                if recorded:  # at the header stamp: the capture, on the camera's clock
                    stamp = ev.stamp
                    _write_frame(w, cfg, topics, stamp, ev.bgr, ev.depth_mm, k)
                    R, C = camera_pose(ev.state)
                    w.add_pose(topics["truth_pose"], stamp, C, quaternion_xyzw(R))
                    w.add_float_array(
                        topics["truth_features"], stamp, features(sim.scene, ev.state, k), LABELS
                    )
                if ev.step is not None:  # the loop's command and state when the frame reached it
                    nu_ref = ev.step.command
                    w.add_twist(topics["cmd"], t_ns, nu_ref[:3], (0.0, 0.0, nu_ref[3]))
                    w.add_float_array(topics["closed_loop"], t_ns, ev.step.state_values(), labels)
                    counts["cmd"] += 1
                if recorded:
                    counts["frames"] += 1
                    bar.advance()
            written = dict(w.counts)
    finally:
        bar.stop()
    return SimResult(
        path=Path(out),
        format=fmt,
        frames=counts["frames"],
        odometry=counts["odom"],
        commands=counts["cmd"],
        duration_s=sim.duration_s,
        topics=written,
        wall_s=time.perf_counter() - t_start,
        render_s=sim.render_s,
        config=to_dict(cfg),
    )


def _write_frame(
    w: Any, cfg: SimConfig, topics: dict[str, str], t_ns: int, bgr: np.ndarray, depth_mm: np.ndarray, k: Any
) -> None:
    """Color, aligned depth and camera info of one camera frame (same stamp, same frame id)."""
    fid = cfg.camera.frame_id
    compress = cfg.output.compress
    w.add_color(topics["color"], t_ns, bgr, frame_id=fid, compressed="jpeg" if compress else None)
    w.add_depth(topics["depth"], t_ns, depth_mm, frame_id=fid, compressed=compress)
    w.add_camera_info(
        topics["camera_info"],
        t_ns,
        width=k.width,
        height=k.height,
        fx=k.fx,
        fy=k.fy,
        cx=k.cx,
        cy=k.cy,
        frame_id=fid,
    )


def format_result(result: SimResult) -> str:
    """The line ``pvreplay simulate`` prints."""
    flight = result.config["flight"]
    loop = f", closed loop under {flight['controller']}" if flight["mode"] == "closed-loop" else ""
    return (
        f"wrote {result.path} ({result.format}): {result.frames} frames, {result.odometry} odometry, "
        f"{result.commands} commands over {result.duration_s:.1f} s in {result.wall_s:.1f} s{loop}"
    )
