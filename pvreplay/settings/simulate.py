"""The configuration of ``pvreplay simulate``: declarations only (checking is ``pvreplay.config``'s).

A new key is one ``field(default=..., metadata=<rule>)`` line in its section here.

The defaults describe the paper's field (80 panels of 2.0 m x 1.0 m, array 2.0 m wide,
surface 1.3 m above ground) seen by a D435i from 3 m over the array. A TOML file has one
table per section (``[scene]``, ``[camera]``, ``[noise]``, ``[flight]``, ``[output]``,
``[pipeline]``, ``[disturbance]``) plus top-level ``seed``; unknown keys and wrong types are ``ConfigError``
so a typo never passes silently; every number has a range. Overrides use dotted keys (``flight.duration_s``,
``pipeline.servo.eta_zd``), the way CLI flags map onto the file.

``[pipeline]`` configures the pipeline that flies ``flight.mode = "closed-loop"``: a
``pvreplay run`` preset (``sim`` by default: the authors' simulator thresholds and
``vx_max`` 1 m/s), an optional ``pvreplay run`` TOML (``config``, relative to this file) and
any ``pvreplay run`` key as a dotted override (``servo.eta_zd = 5.0``). It is checked with
``pvreplay.settings.pipeline`` when the configuration is built, so a bad key fails before rendering.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pvreplay import config as mechanism
from pvreplay.config import (
    BOOL,
    INTERNAL,
    build,
    check,
    check_instance,
    choice,
    flatten,
    num,
    read_toml,
    set_dotted,
    text,
    toml_value,
    vec,
)
from pvreplay.errors import ConfigError
from pvreplay.settings.pipeline import PRESETS, Config, load_config

MODES = ("manual", "scripted", "closed-loop")
FPS_CHOICES = (15, 30)
#: Closed-loop controllers: the NMPC's ``nu_ref`` (the paper's proposal) or the servo's
#: ``nu_c`` applied directly (the paper's "visual servoing alone").
CONTROLLERS = ("vs-nmpc", "vs")
#: How far the scene may reach from the world origin (m).
_FIELD_M = 10_000.0


@dataclass(frozen=True, slots=True)
class SceneConfig:
    """The PV field: one straight array along world x by default, plus the hard-case options.

    Lengths in metres, angles in degrees. ``panel_length_m`` runs along the array,
    ``panel_width_m`` across it (so the array is ``panel_width_m`` wide).
    """

    n_panels: int = field(default=80, metadata=num(1, 10_000, integer=True))
    panel_length_m: float = field(default=1.0, metadata=num(0, 10, lo_open=True))
    panel_width_m: float = field(default=2.0, metadata=num(0, 10, lo_open=True))
    gap_m: float = field(default=0.02, metadata=num(0, 10))
    surface_height_m: float = field(default=1.3, metadata=num(0, 100))
    tilt_deg: float = field(default=0.0, metadata=num(-60, 60, lo_open=True, hi_open=True))
    frame_width_m: float = field(default=0.04, metadata=num(0, 1))
    cells_along: int = field(default=6, metadata=num(1, 100, integer=True))
    cells_across: int = field(default=10, metadata=num(1, 100, integer=True))
    start_x_m: float = field(default=-5.0, metadata=num(-_FIELD_M, _FIELD_M))
    y_m: float = field(default=0.0, metadata=num(-_FIELD_M, _FIELD_M))
    heading_deg: float = field(default=0.0, metadata=num(-360, 360))
    texel_m: float = field(default=0.01, metadata=num(0.001, 1))
    second_array: bool = field(default=False, metadata=BOOL)
    second_array_spacing_m: float = field(default=5.0, metadata=num(0, 1000))
    curve_deg: float = field(default=0.0, metadata=num(-90, 90))
    curve_at_panel: int = field(default=40, metadata=num(0, 10_000, integer=True))
    curve_segments: int = field(default=4, metadata=num(1, 100, integer=True))
    gap_at_panel: int = field(default=-1, metadata=num(-1, 10_000, integer=True))
    gap_panels: int = field(default=0, metadata=num(0, 10_000, integer=True))
    glare: bool = field(default=False, metadata=BOOL)
    glare_patches: int = field(default=12, metadata=num(0, 1000, integer=True))
    brightness_changes: bool = field(default=False, metadata=BOOL)
    brightness_amplitude: float = field(default=0.35, metadata=num(0, 1))
    brightness_period_s: float = field(default=12.0, metadata=num(0, 3600, lo_open=True))
    ground_texel_m: float = field(default=0.02, metadata=num(0.001, 1))

    def cross_check(self) -> None:
        """The gap between panels is shorter than a panel."""
        if not self.gap_m < self.panel_length_m:
            raise ConfigError(f"scene.gap_m must be in [0, panel_length_m), got {self.gap_m}")


@dataclass(frozen=True, slots=True)
class CameraConfig:
    """Intrinsics (a preset, or explicit values that override it) and the extrinsics of DESIGN."""

    preset: str = field(default="d435i", metadata=choice("d435i", "webots"))
    width: int = field(default=640, metadata=num(16, 3840, integer=True))
    height: int = field(default=480, metadata=num(16, 2160, integer=True))
    fx: float | None = field(default=None, metadata=num(0, 100_000, lo_open=True, optional=True))
    fy: float | None = field(default=None, metadata=num(0, 100_000, lo_open=True, optional=True))
    cx: float | None = field(default=None, metadata=num(-10_000, 10_000, optional=True))
    cy: float | None = field(default=None, metadata=num(-10_000, 10_000, optional=True))
    frame_id: str = field(default="camera_color_optical_frame", metadata=text())


@dataclass(frozen=True, slots=True)
class NoiseConfig:
    """Sensor noise; zero everywhere gives clean truth renders.

    ``depth_sigma_at_3m_m``: D435i-like depth noise, sigma grows with z^2 and is this at 3 m.
    ``depth_noise_block_px``: the noise is correlated over blocks of this size (stereo
    matching windows). ``depth_subpixel``: disparity step of the stereo matcher (px; the
    D4xx uses 1/32 px) with its ``depth_baseline_m`` and ``depth_focal_px``; 0 turns the
    quantisation off.
    ``odom_position_sigma_m`` / ``odom_velocity_sigma_mps``: the paper's N(-0.005, 0.005)
    and N(-0.001, 0.001), read as zero-mean Gaussians of that standard deviation
    (the paper's pair is an interval, a bias of -5 mm would make no sense).
    """

    depth_sigma_at_3m_m: float = field(default=0.01, metadata=num(0, 1))
    depth_noise_block_px: int = field(default=4, metadata=num(1, 256, integer=True))
    depth_subpixel: float = field(default=1.0 / 32.0, metadata=num(0, 1))
    depth_baseline_m: float = field(default=0.05, metadata=num(0, 1, lo_open=True))
    depth_focal_px: float = field(default=385.0, metadata=num(0, 100_000, lo_open=True))
    depth_dropout: float = field(default=0.002, metadata=num(0, 1))
    depth_edge_dropout: float = field(default=0.5, metadata=num(0, 1))
    color_sigma: float = field(default=1.5, metadata=num(0, 255))
    odom_position_sigma_m: float = field(default=0.005, metadata=num(0, 10))
    odom_yaw_sigma_rad: float = field(default=0.005, metadata=num(0, math.pi))
    odom_velocity_sigma_mps: float = field(default=0.001, metadata=num(0, 10))


@dataclass(frozen=True, slots=True)
class FlightConfig:
    """How the UAV moves: a manual pilot, a CSV of velocity references, or the pipeline (closed loop).

    ``controller`` applies to ``mode = "closed-loop"`` only. ``dynamics_model`` and
    ``dynamics_scale`` are the simulated UAV's parameters. The initial offsets
    (``lateral_offset_m``, ``yaw_offset_deg``, ``height_over_array_m``) are where a closed
    loop starts from, so convergence from an offset can be flown.
    """

    mode: str = field(default="manual", metadata=choice(*MODES))
    trajectory: str | None = field(default=None, metadata=text(optional=True))
    controller: str = field(default="vs-nmpc", metadata=choice(*CONTROLLERS))
    duration_s: float = field(default=30.0, metadata=num(0, 3600, lo_open=True))
    fps: int = field(default=15, metadata=choice(*FPS_CHOICES))
    odom_hz: int = field(default=50, metadata=choice(50))
    height_over_array_m: float = field(default=3.0, metadata=num(0, 100, lo_open=True))
    start_along_m: float = field(default=0.0, metadata=num(-_FIELD_M, _FIELD_M))
    lateral_offset_m: float = field(default=0.0, metadata=num(-100, 100))
    yaw_offset_deg: float = field(default=0.0, metadata=num(-180, 180))
    manual_forward_mps: float = field(default=0.5, metadata=num(0, 20))
    manual_lateral_mps: float = field(default=0.35, metadata=num(0, 20))
    manual_vertical_mps: float = field(default=0.25, metadata=num(0, 20))
    manual_yaw_rate_rps: float = field(default=0.25, metadata=num(0, 5))
    dynamics_model: str | None = field(default=None, metadata=text(optional=True))
    #: Factors on the plant's X1..X19 (the simulated UAV only, not the NMPC's model
    #: ``pipeline.nmpc.X``): a plant that differs from the controller's model.
    dynamics_scale: tuple[float, ...] = field(default=(1.0,) * 19, metadata=vec(19, "positive", bound=100.0))

    def cross_check(self) -> None:
        """A scripted flight needs its references."""
        if self.mode == "scripted" and not self.trajectory:
            raise ConfigError("flight.mode = scripted needs flight.trajectory (a CSV with t_s,u,v,w,r)")


#: Turbulence settings: off, an intensity of MIL-HDBK-1797 (its wind at 6 m), or sigmas given.
TURBULENCE = ("off", "light", "moderate", "severe", "sigmas")


@dataclass(frozen=True, slots=True)
class DisturbanceConfig:
    """Field disturbances (``[disturbance]``): wind, latency, clock offset, frame drops, motion blur.

    All off by default, so a configuration without this table flies as before, byte for byte.

    Wind (``sim.wind``): ``wind_mps`` is the mean wind in the world frame (x, y, z); the
    turbulence is Dryden's low-altitude form, its intensity ``light|moderate|severe`` (the
    handbook's wind at 6 m: 15, 30, 45 kt, or ``turbulence_wind_6m_mps``) or ``sigmas``
    (``turbulence_sigmas_mps`` along, across, up); its length scales come from
    ``turbulence_height_m`` (unset: the flight's start height above ground) and its time
    scale from ``turbulence_airspeed_mps`` (unset: the mean wind's speed, at least 1 m/s).
    The wind enters the UAV model as air-relative velocity (``sim.uav``); the autopilot,
    holding ground speed with integral action, cancels a steady wind with the time constant
    ``autopilot_wind_tau_s`` (0: it does not, and the UAV drifts with the air).

    Timing: the pipeline gets a camera frame ``camera_latency_s`` after its capture (rounded
    to the 300 Hz grid) and pairs it with the odometry it has then; camera stamps run on a
    clock ``camera_clock_offset_s`` ahead of the odometry's. Drops: a share ``*_drop_rate``
    of the camera frames / odometry messages never arrives (nor is logged), independently
    when ``*_drop_burst`` is 1, else in bursts of that mean length (Gilbert's two-state
    chain). Blur: each colour image averages ``blur_samples`` renders over ``exposure_s``
    centred on its stamp, along the UAV's motion.
    """

    wind_mps: tuple[float, ...] = field(default=(0.0, 0.0, 0.0), metadata=vec(3, "finite", bound=30.0))
    turbulence: str = field(default="off", metadata=choice(*TURBULENCE))
    turbulence_sigmas_mps: tuple[float, ...] | None = field(
        default=None, metadata=vec(3, "nonneg", bound=20.0, optional=True)
    )
    turbulence_wind_6m_mps: float | None = field(default=None, metadata=num(0, 60, optional=True))
    turbulence_height_m: float | None = field(default=None, metadata=num(0, 300, lo_open=True, optional=True))
    turbulence_airspeed_mps: float | None = field(
        default=None, metadata=num(0, 50, lo_open=True, optional=True)
    )
    autopilot_wind_tau_s: float = field(default=2.0, metadata=num(0, 1000))
    camera_latency_s: float = field(default=0.0, metadata=num(0, 1))
    camera_clock_offset_s: float = field(default=0.0, metadata=num(-10, 10))
    camera_drop_rate: float = field(default=0.0, metadata=num(0, 0.9))
    camera_drop_burst: float = field(default=1.0, metadata=num(1, 1000))
    odom_drop_rate: float = field(default=0.0, metadata=num(0, 0.9))
    odom_drop_burst: float = field(default=1.0, metadata=num(1, 1000))
    exposure_s: float = field(default=0.0, metadata=num(0, 0.1))
    blur_samples: int = field(default=5, metadata=num(2, 64, integer=True))

    def cross_check(self) -> None:
        """``sigmas`` needs its sigmas; a burst chain must be able to reach its drop rate."""
        if self.turbulence == "sigmas" and self.turbulence_sigmas_mps is None:
            raise ConfigError("disturbance.turbulence = sigmas needs disturbance.turbulence_sigmas_mps")
        for what in ("camera", "odom"):
            rate, burst = getattr(self, f"{what}_drop_rate"), getattr(self, f"{what}_drop_burst")
            if burst > 1 and rate > burst / (burst + 1):
                raise ConfigError(
                    f"disturbance.{what}_drop_rate: bursts of mean length {burst:g} allow at most "
                    f"{burst / (burst + 1):.3g}, got {rate:g}"
                )

    @property
    def wind_on(self) -> bool:
        """Whether the UAV flies in any wind (mean or turbulence)."""
        return any(v != 0.0 for v in self.wind_mps) or self.turbulence != "off"


@dataclass(frozen=True, slots=True)
class OutputConfig:
    """Topic names (DESIGN reference names) and compression of the written log."""

    compress: bool = field(default=False, metadata=BOOL)
    jpeg_quality: int = field(default=85, metadata=num(1, 100, integer=True))
    png_level: int = field(default=1, metadata=num(0, 9, integer=True))
    #: Write every n-th camera frame (images, camera info, truth), as a recording throttled
    #: below the camera rate does; the pilot or the closed loop still sees every frame at
    #: ``flight.fps``, and a closed loop's commands are written at that rate.
    frame_every: int = field(default=1, metadata=num(1, 100, integer=True))
    color_topic: str = field(default="/camera/color/image_raw", metadata=text())
    depth_topic: str = field(default="/camera/aligned_depth_to_color/image_raw", metadata=text())
    camera_info_topic: str = field(default="/camera/color/camera_info", metadata=text())
    odom_topic: str = field(default="/dji_sdk/odometry", metadata=text())
    cmd_topic: str = field(default="/m100/velocityControl", metadata=text())
    truth_pose_topic: str = field(default="/pvreplay/truth/pose", metadata=text())
    truth_features_topic: str = field(default="/pvreplay/truth/features", metadata=text())
    closed_loop_topic: str = field(default="/pvreplay/closed_loop/state", metadata=text())
    start_time_ns: int = field(default=1_700_000_000_000_000_000, metadata=num(0, 2**63 - 1, integer=True))


@dataclass(frozen=True, slots=True)
class PipelineConfig:
    """The ``pvreplay run`` configuration of the pipeline in the loop (``flight.mode = "closed-loop"``).

    ``preset`` always applies (it beats a ``preset`` line inside ``config``), so a closed loop
    over the simulator gets the simulator thresholds unless ``real`` is asked for here.
    ``overrides`` are ``(dotted key, value)`` pairs in file order, lists frozen to tuples,
    so the whole ``SimConfig`` stays immutable and hashable; they are checked by the
    pipeline's own schema (``pvreplay.settings.pipeline``) in ``load()``.
    """

    preset: str = field(default="sim", metadata=choice(*PRESETS))
    config: str | None = field(default=None, metadata=text(optional=True))
    overrides: tuple[tuple[str, Any], ...] = field(default=(), metadata=INTERNAL)

    @classmethod
    def from_table(cls, values: Mapping[str, Any], where: str | None = None) -> PipelineConfig:
        """``[pipeline]``: ``preset`` and ``config`` are its own keys, every other one a dotted override."""
        if not isinstance(values, Mapping):
            raise ConfigError(f"pipeline: expected a table ([pipeline]), got {values!r}", path=where)
        rest = dict(values)
        meta = {f.name: f.metadata for f in dataclasses.fields(cls)}
        preset = check("pipeline.preset", rest.pop("preset", "sim"), meta["preset"], where)
        config = check("pipeline.config", rest.pop("config", None), meta["config"], where)
        return cls(preset=preset, config=config, overrides=tuple(flatten(rest)))

    def toml_lines(self) -> list[str]:
        """The overrides as dotted keys of the ``[pipeline]`` table (``servo.eta_zd = 5.0``)."""
        return [f"{key} = {toml_value(value)}" for key, value in self.overrides]

    def load(self) -> Config:
        """The effective pipeline ``Config``: preset, then ``config``, then the overrides.

        Raises:
            ConfigError: naming the file for a bad ``config`` file, ``pipeline.<key>`` for a
                bad override.
        """
        if self.preset not in PRESETS:
            raise ConfigError(f"pipeline.preset must be one of {', '.join(PRESETS)}, got {self.preset!r}")
        if self.config is not None:
            load_config(self.config, preset=self.preset)  # errors in the file name the file
        try:
            return load_config(self.config, preset=self.preset, overrides=dict(self.overrides))
        except ConfigError as exc:
            raise ConfigError(f"pipeline.{exc.message}", hint=exc.hint) from None


@dataclass(frozen=True, slots=True)
class SimConfig:
    """Everything ``simulate()`` needs; immutable, so a run is described by its config alone."""

    seed: int = field(default=0, metadata=num(0, 2**63 - 1, integer=True))
    scene: SceneConfig = field(default_factory=SceneConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    flight: FlightConfig = field(default_factory=FlightConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)

    def __post_init__(self) -> None:
        validate(self)


def validate(cfg: SimConfig) -> None:
    """Every key's rule and the pipeline's configuration; ``ConfigError`` naming the key.

    Runs on construction, so a ``SimConfig`` built in Python is checked like one from a file.
    """
    check_instance(cfg)
    cfg.pipeline.load()


def from_dict(data: Mapping[str, Any], where: str | None = None) -> SimConfig:
    """Build a ``SimConfig`` from nested mappings (a parsed TOML document)."""
    cfg: SimConfig = build(SimConfig, data, where)
    return cfg


def to_dict(cfg: SimConfig) -> dict[str, Any]:
    """The config as plain nested dicts (for summaries and for re-running a simulation)."""
    out = mechanism.to_dict(cfg)
    out["pipeline"]["overrides"] = dict(cfg.pipeline.overrides)
    return out


def to_toml(cfg: SimConfig) -> str:
    """TOML text that ``load_sim_config`` reads back to the same configuration (``--print-config``)."""
    return mechanism.to_toml(cfg)


def load_sim_config(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> SimConfig:
    """Read a TOML file (or the defaults) and apply dotted-key overrides on top.

    Args:
        path: TOML file, or None for the defaults.
        overrides: ``{"flight.duration_s": 10, "seed": 3}``; a None value means "not given"
            and is skipped, so CLI options left at None do not erase file values.

    Returns:
        The validated configuration.

    Raises:
        ConfigError: unreadable TOML, unknown keys, wrong types or out-of-range values.
    """
    data: dict[str, Any] = {}
    where = None if path is None else str(Path(path))
    if path is not None:
        p = Path(path)
        data = read_toml(p)
        for section, key in (("flight", "trajectory"), ("pipeline", "config")):
            table = data.get(section)
            if not isinstance(table, dict):
                continue
            ref = table.get(key)
            if isinstance(ref, str) and not Path(ref).is_absolute():
                table[key] = str(p.parent / ref)  # relative to the TOML file
    for key, value in (overrides or {}).items():
        if value is not None:  # pipeline.servo.eta_zd nests one table deeper
            set_dotted(data, key, value, depth=3 if key.startswith("pipeline.") else 2)
    try:
        return from_dict(data, where)
    except ConfigError as exc:
        if where is not None and exc.path is None:
            raise ConfigError(exc.message, path=where, hint=exc.hint) from exc
        raise
