"""One simulated flight as a stream of sensor events, written to a log or consumed in memory.

``Simulation`` owns what a flight is made of (scene, renderer, sensor noise, UAV, and a
pilot or the pipeline in the loop) and ``events()`` advances it on the 300 Hz grid,
yielding one ``OdomEvent`` per odometry tick and one ``CameraEvent`` per camera frame, in
time order. ``pvreplay simulate`` writes those events as a log; the experiments of
``pvreplay reproduce`` keep only the pipeline's rows and the true states (``fly``), which
skips encoding and writing. Both see the very same flight: the random streams are drawn in
the same order whatever the consumer does with the events.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pvreplay.pipeline.dynamics import DynamicsParams
from pvreplay.settings.simulate import SimConfig
from pvreplay.sim.camera import SensorNoise, intrinsics
from pvreplay.sim.field import FieldConditions
from pvreplay.sim.flight import initial_state, make_pilot
from pvreplay.sim.render import Renderer
from pvreplay.sim.scene import Scene, build_scene
from pvreplay.sim.uav import GRID_HZ, Uav, load_dynamics, tick_ns

if TYPE_CHECKING:
    from pvreplay.pipeline.replay import FrameResult
    from pvreplay.records import CameraIntrinsics
    from pvreplay.sim.closed_loop import ClosedLoop, LoopStep


@dataclass(frozen=True, slots=True, eq=False)
class OdomEvent:
    """An odometry tick: the measured state and, in the open-loop modes, the pilot's new reference."""

    tick: int
    t_ns: int
    measured: np.ndarray
    command: np.ndarray | None


@dataclass(frozen=True, slots=True, eq=False)
class CameraEvent:
    """A camera frame: the true state it was rendered from, the noisy images, the loop's step.

    ``tick`` is the capture's tick, ``t_ns`` the time the frame reaches the pipeline (the
    capture plus ``disturbance.camera_latency_s``) and ``stamp_ns`` its header stamp (the
    capture on the camera's clock, ``disturbance.camera_clock_offset_s`` ahead); without
    field disturbances all three agree.
    """

    tick: int
    t_ns: int
    index: int
    state: np.ndarray
    bgr: np.ndarray
    depth_mm: np.ndarray
    step: LoopStep | None  # closed loop only
    stamp_ns: int = -1

    @property
    def stamp(self) -> int:
        """The header stamp (``t_ns`` when none was set)."""
        return self.t_ns if self.stamp_ns < 0 else self.stamp_ns


def plant_dynamics(cfg: SimConfig) -> DynamicsParams:
    """The simulated UAV's parameters: ``flight.dynamics_model`` with ``flight.dynamics_scale`` applied.

    Kept apart from the NMPC's model (``pipeline.nmpc.X``), so a plant that differs from the
    model the controller predicts with can be flown.
    """
    base = load_dynamics(cfg.flight.dynamics_model)
    scale = cfg.flight.dynamics_scale
    if all(s == 1.0 for s in scale):
        return base
    return DynamicsParams(tuple(x * s for x, s in zip(base.X, scale, strict=True)), base.a, base.b)


class Simulation:
    """A flight described by one ``SimConfig``; ``events()`` flies it once.

    Args:
        config: the whole simulation.
        scene: the scene built from ``config.scene`` and ``config.seed`` (to reuse one across
            flights of the same field; None builds it).
    """

    def __init__(self, config: SimConfig, scene: Scene | None = None) -> None:
        cfg = config
        fl = cfg.flight
        self.config = cfg
        self.scene = scene if scene is not None else build_scene(cfg.scene, cfg.seed)
        self.camera = intrinsics(cfg.camera)
        self.renderer = Renderer(self.scene, self.camera)
        self.noise = SensorNoise(cfg.noise, self.camera.width, self.camera.height, cfg.seed)
        self.params = plant_dynamics(cfg)
        self.loop = _closed_loop(cfg, self.camera)
        self.pilot = make_pilot(fl, self.scene, cfg.seed) if self.loop is None else None
        self.field = FieldConditions(cfg, self.scene, self.params)
        self.uav = Uav(
            initial_state(fl, self.scene), self.params, self.field.air, cfg.disturbance.autopilot_wind_tau_s
        )
        self.n_ticks = round(fl.duration_s * GRID_HZ)
        self.odom_every, self.cam_every = GRID_HZ // fl.odom_hz, GRID_HZ // fl.fps
        self.n_frames = len(range(0, self.n_ticks, self.cam_every))
        self.render_s = 0.0

    @property
    def duration_s(self) -> float:
        return self.n_ticks / GRID_HZ

    def events(self) -> Iterator[OdomEvent | CameraEvent]:
        """Fly: odometry and camera events in time order (odometry first on a shared tick).

        A camera frame is captured (rendered) at its tick and reaches the pipeline
        ``field.latency_ticks`` later; dropped odometry and frames are drawn but never
        yielded (the pipeline keeps its last odometry, the UAV its last command).
        """
        cfg, uav, noise, fc = self.config, self.uav, self.noise, self.field
        start_ns = cfg.output.start_time_ns
        captures = range(0, self.n_ticks, self.cam_every)
        arrivals = (t + fc.latency_ticks for t in captures)
        ticks = sorted(
            set(range(0, self.n_ticks, self.odom_every))
            | set(captures)
            | {t for t in arrivals if t < self.n_ticks}
        )
        nu_ref = np.zeros(4)
        odom = None  # the latest odometry the pipeline can have (closed loop)
        pending: deque[tuple[int, int, np.ndarray, np.ndarray, np.ndarray]] = deque()
        frames = 0
        last = 0
        for tick in ticks:
            uav.advance(nu_ref, tick - last)
            last = tick
            t_ns = tick_ns(tick, start_ns)
            t_s = tick / GRID_HZ
            if tick % self.odom_every == 0:
                command = None
                if self.pilot is not None:
                    nu_ref = np.asarray(self.pilot.reference(t_s, uav.x), dtype=np.float64)
                    command = nu_ref
                meas = noise.odometry(uav.x)
                if not fc.odom_lost():
                    if self.loop is not None:
                        odom = self.loop.odometry(t_ns, meas)
                    yield OdomEvent(tick, t_ns, meas, command)
            if tick % self.cam_every == 0:
                t0 = time.perf_counter()
                bgr, depth_m = fc.render(self.renderer, uav.x, self.scene.brightness(t_s))
                bgr = noise.color(bgr)
                depth_mm = noise.depth(depth_m)
                self.render_s += time.perf_counter() - t0
                if not fc.camera_lost():
                    pending.append((tick + fc.latency_ticks, tick, uav.x.copy(), bgr, depth_mm))
            while pending and pending[0][0] == tick:
                _, captured, state, bgr, depth_mm = pending.popleft()
                stamp = tick_ns(captured, start_ns) + fc.clock_offset_ns
                step = None
                if self.loop is not None:
                    step = self.loop.step(stamp, frames, bgr, depth_mm, odom)
                    nu_ref = step.command
                yield CameraEvent(captured, t_ns, frames, state, bgr, depth_mm, step, stamp)
                frames += 1


def _closed_loop(cfg: SimConfig, k: CameraIntrinsics) -> ClosedLoop | None:
    """The pipeline in the loop for ``flight.mode = "closed-loop"`` (imported lazily: OpenCV, CasADi)."""
    if cfg.flight.mode != "closed-loop":
        return None
    from pvreplay.sim.closed_loop import ClosedLoop

    return ClosedLoop(cfg, k)


@dataclass(frozen=True, slots=True, eq=False)
class LoopFlight:
    """A closed-loop flight kept in memory: the pipeline's row and the truth at every frame.

    ``states`` are the true ``[x, y, z, psi, u, v, w, r]`` each frame was rendered from,
    ``height_m`` the true height over the array surface under the UAV, ``commands`` the
    ``(u, v, w, r)`` applied until the next frame and ``valid`` whether it came from the
    controller (else hover).
    """

    rows: tuple[FrameResult, ...]
    t_s: np.ndarray
    states: np.ndarray
    height_m: np.ndarray
    commands: np.ndarray
    valid: np.ndarray
    wall_s: float


def fly(config: SimConfig, scene: Scene | None = None) -> LoopFlight:
    """Fly a ``flight.mode = "closed-loop"`` configuration without writing a log."""
    if config.flight.mode != "closed-loop":
        raise ValueError(f"fly() needs flight.mode = closed-loop, got {config.flight.mode!r}")
    t0 = time.perf_counter()
    sim = Simulation(config, scene)
    rows: list[FrameResult] = []
    t_s, states, heights, commands, valid = [], [], [], [], []
    for ev in sim.events():
        if isinstance(ev, CameraEvent) and ev.step is not None:
            rows.append(ev.step.row)
            t_s.append(ev.tick / GRID_HZ)
            states.append(ev.state)
            heights.append(float(ev.state[2]) - sim.scene.nearest_primary(ev.state[:2])[0].height)
            commands.append(ev.step.command)
            valid.append(ev.step.valid)
    return LoopFlight(
        rows=tuple(rows),
        t_s=np.array(t_s),
        states=np.array(states).reshape(-1, 8),
        height_m=np.array(heights),
        commands=np.array(commands).reshape(-1, 4),
        valid=np.array(valid, dtype=bool),
        wall_s=time.perf_counter() - t0,
    )
