"""The field conditions of one flight (``[disturbance]``): wind, timing, drops and motion blur.

Each disturbance draws from its own seeded stream (``[seed, tag]``), never from the sensor
noise's or the pilot's, so turning one on changes nothing else of the flight, and a
configuration without disturbances flies exactly as before.
"""

from __future__ import annotations

import math

import numpy as np

from pvreplay.pipeline.dynamics import DynamicsParams, kinematic_matrix
from pvreplay.settings.simulate import DisturbanceConfig, SimConfig
from pvreplay.sim.dropouts import Dropouts
from pvreplay.sim.render import Renderer
from pvreplay.sim.scene import Scene
from pvreplay.sim.uav import GRID_HZ
from pvreplay.sim.wind import AirMass, DrydenScales, low_altitude_scales

_WIND, _CAM_DROP, _ODOM_DROP = 0x817D, 0xCD0, 0x0DD0


def dryden_scales(d: DisturbanceConfig, start_height_m: float) -> DrydenScales | None:
    """The turbulence of ``d`` (None when off), at ``turbulence_height_m`` or the flight's start height."""
    if d.turbulence == "off":
        return None
    height = d.turbulence_height_m if d.turbulence_height_m is not None else start_height_m
    airspeed = d.turbulence_airspeed_mps
    if airspeed is None:
        airspeed = max(math.sqrt(sum(v * v for v in d.wind_mps)), 1.0)
    if d.turbulence == "sigmas":
        assert d.turbulence_sigmas_mps is not None  # cross_check
        lengths = low_altitude_scales(height, w20_mps=0.0, airspeed_mps=airspeed).length
        sigma = d.turbulence_sigmas_mps
        return DrydenScales(sigma=(sigma[0], sigma[1], sigma[2]), length=lengths, airspeed=airspeed)
    return low_altitude_scales(
        height, intensity=d.turbulence, w20_mps=d.turbulence_wind_6m_mps, airspeed_mps=airspeed
    )


class FieldConditions:
    """What ``[disturbance]`` does to one flight, for ``sim.engine.Simulation``."""

    def __init__(self, cfg: SimConfig, scene: Scene, params: DynamicsParams) -> None:
        d = cfg.disturbance
        self.config = d
        self.params = params
        start_height = scene.primary()[0].height + cfg.flight.height_over_array_m - scene.ground_z
        self.scales = dryden_scales(d, start_height)
        self.air = (
            AirMass(d.wind_mps, self.scales, 1.0 / GRID_HZ, np.random.default_rng([cfg.seed, _WIND]))
            if d.wind_on
            else None
        )
        self.latency_ticks = round(d.camera_latency_s * GRID_HZ)
        self.clock_offset_ns = round(d.camera_clock_offset_s * 1e9)
        self._cam = Dropouts(
            d.camera_drop_rate, d.camera_drop_burst, np.random.default_rng([cfg.seed, _CAM_DROP])
        )
        self._odom = Dropouts(
            d.odom_drop_rate, d.odom_drop_burst, np.random.default_rng([cfg.seed, _ODOM_DROP])
        )

    def camera_lost(self) -> bool:
        """Whether the frame just captured is dropped."""
        return self._cam.lost()

    def odom_lost(self) -> bool:
        """Whether the odometry message of this tick is dropped."""
        return self._odom.lost()

    def render(
        self, renderer: Renderer, state: np.ndarray, brightness: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The clean colour and depth of a frame; with ``exposure_s``, the colour blurred by the motion.

        The colour is the mean of ``blur_samples`` renders at poses spread evenly over the
        exposure, centred on the stamp, moved at the state's velocity (``J_b(psi) nu``; the
        velocity is constant over a few milliseconds). Depth is the centre render's: the
        D435i's depth comes from its own short, global-shutter infrared exposure.
        """
        d = self.config
        bgr, depth = renderer.render(state, brightness=brightness)
        if d.exposure_s <= 0:
            return bgr, depth
        eta_dot = kinematic_matrix(float(state[3]), self.params) @ state[4:8]
        n = d.blur_samples
        acc = np.zeros(bgr.shape, dtype=np.float32)
        for k in range(n):
            tau = d.exposure_s * (k / (n - 1) - 0.5)
            moved = np.array(state, dtype=np.float64)
            moved[:4] += eta_dot * tau
            acc += renderer.render(moved, brightness=brightness)[0]
        return np.clip(np.rint(acc / n), 0, 255).astype(np.uint8), depth
