"""Typed configuration of ``pvreplay simulate``, loaded from TOML with explicit overrides.

The defaults describe the paper's field (80 panels of 2.0 m x 1.0 m, array 2.0 m wide,
surface 1.3 m above ground) seen by a D435i from 3 m over the array. A TOML file has one
table per section (``[scene]``, ``[camera]``, ``[noise]``, ``[flight]``, ``[output]``,
``[pipeline]``) plus top-level ``seed``; unknown keys and wrong types are ``ConfigError``
so a typo never passes silently. Overrides use dotted keys (``flight.duration_s``,
``pipeline.servo.eta_zd``), the way CLI flags map onto the file.

``[pipeline]`` configures the pipeline that flies ``flight.mode = "closed-loop"``: a
``pvreplay run`` preset (``sim`` by default: the authors' simulator thresholds and
``vx_max`` 1 m/s), an optional ``pvreplay run`` TOML (``config``, relative to this file) and
any ``pvreplay run`` key as a dotted override (``servo.eta_zd = 5.0``). It is checked with
``pvreplay.config`` when the configuration is built, so a bad key fails before rendering.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pvreplay.config import PRESETS, Config, load_config
from pvreplay.errors import ConfigError

MODES = ("manual", "scripted", "closed-loop")
FPS_CHOICES = (15, 30)
#: Closed-loop controllers: the NMPC's ``nu_ref`` (the paper's proposal) or the servo's
#: ``nu_c`` applied directly (the paper's "visual servoing alone").
CONTROLLERS = ("vs-nmpc", "vs")


@dataclass(frozen=True, slots=True)
class SceneConfig:
    """The PV field: one straight array along world x by default, plus the hard-case options.

    Lengths in metres, angles in degrees. ``panel_length_m`` runs along the array,
    ``panel_width_m`` across it (so the array is ``panel_width_m`` wide).
    """

    n_panels: int = 80
    panel_length_m: float = 1.0
    panel_width_m: float = 2.0
    gap_m: float = 0.02
    surface_height_m: float = 1.3
    tilt_deg: float = 0.0
    frame_width_m: float = 0.04
    cells_along: int = 6
    cells_across: int = 10
    start_x_m: float = -5.0
    y_m: float = 0.0
    heading_deg: float = 0.0
    texel_m: float = 0.01
    second_array: bool = False
    second_array_spacing_m: float = 5.0
    curve_deg: float = 0.0
    curve_at_panel: int = 40
    curve_segments: int = 4
    gap_at_panel: int = -1
    gap_panels: int = 0
    glare: bool = False
    glare_patches: int = 12
    brightness_changes: bool = False
    brightness_amplitude: float = 0.35
    brightness_period_s: float = 12.0
    ground_texel_m: float = 0.02


@dataclass(frozen=True, slots=True)
class CameraConfig:
    """Intrinsics (a preset, or explicit values that override it) and the extrinsics of DESIGN."""

    preset: str = "d435i"
    width: int = 640
    height: int = 480
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    frame_id: str = "camera_color_optical_frame"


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

    depth_sigma_at_3m_m: float = 0.01
    depth_noise_block_px: int = 4
    depth_subpixel: float = 1.0 / 32.0
    depth_baseline_m: float = 0.05
    depth_focal_px: float = 385.0
    depth_dropout: float = 0.002
    depth_edge_dropout: float = 0.5
    color_sigma: float = 1.5
    odom_position_sigma_m: float = 0.005
    odom_yaw_sigma_rad: float = 0.005
    odom_velocity_sigma_mps: float = 0.001


@dataclass(frozen=True, slots=True)
class FlightConfig:
    """How the UAV moves: a manual pilot, a CSV of velocity references, or the pipeline (closed loop).

    ``controller`` applies to ``mode = "closed-loop"`` only. The initial offsets
    (``lateral_offset_m``, ``yaw_offset_deg``, ``height_over_array_m``) are where a closed
    loop starts from, so convergence from an offset can be flown.
    """

    mode: str = "manual"
    trajectory: str | None = None
    controller: str = "vs-nmpc"
    duration_s: float = 30.0
    fps: int = 15
    odom_hz: int = 50
    height_over_array_m: float = 3.0
    start_along_m: float = 0.0
    lateral_offset_m: float = 0.0
    yaw_offset_deg: float = 0.0
    manual_forward_mps: float = 0.5
    manual_lateral_mps: float = 0.35
    manual_vertical_mps: float = 0.25
    manual_yaw_rate_rps: float = 0.25
    dynamics_model: str | None = None


@dataclass(frozen=True, slots=True)
class OutputConfig:
    """Topic names (DESIGN reference names) and compression of the written log."""

    compress: bool = False
    jpeg_quality: int = 85
    png_level: int = 1
    color_topic: str = "/camera/color/image_raw"
    depth_topic: str = "/camera/aligned_depth_to_color/image_raw"
    camera_info_topic: str = "/camera/color/camera_info"
    odom_topic: str = "/dji_sdk/odometry"
    cmd_topic: str = "/m100/velocityControl"
    truth_pose_topic: str = "/pvreplay/truth/pose"
    truth_features_topic: str = "/pvreplay/truth/features"
    closed_loop_topic: str = "/pvreplay/closed_loop/state"
    start_time_ns: int = 1_700_000_000_000_000_000


@dataclass(frozen=True, slots=True)
class PipelineConfig:
    """The ``pvreplay run`` configuration of the pipeline in the loop (``flight.mode = "closed-loop"``).

    ``preset`` always applies (it beats a ``preset`` line inside ``config``), so a closed loop
    over the simulator gets the simulator thresholds unless ``real`` is asked for here.
    ``overrides`` are ``(dotted key, value)`` pairs in file order, lists frozen to tuples,
    so the whole ``SimConfig`` stays immutable and hashable.
    """

    preset: str = "sim"
    config: str | None = None
    overrides: tuple[tuple[str, Any], ...] = ()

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

    seed: int = 0
    scene: SceneConfig = field(default_factory=SceneConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    flight: FlightConfig = field(default_factory=FlightConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)

    def __post_init__(self) -> None:
        validate(self)


def validate(cfg: SimConfig) -> None:
    """Range checks that types alone cannot express; raise ``ConfigError`` naming the key."""
    f, s = cfg.flight, cfg.scene
    if f.mode not in MODES:
        raise ConfigError(f"flight.mode must be one of {', '.join(MODES)}, got {f.mode!r}")
    if f.mode == "scripted" and not f.trajectory:
        raise ConfigError("flight.mode = scripted needs flight.trajectory (a CSV with t_s,u,v,w,r)")
    if f.controller not in CONTROLLERS:
        raise ConfigError(f"flight.controller must be one of {', '.join(CONTROLLERS)}, got {f.controller!r}")
    if f.fps not in FPS_CHOICES:
        raise ConfigError(f"flight.fps must be 15 or 30, got {f.fps}")
    if f.odom_hz != 50:
        raise ConfigError(f"flight.odom_hz must be 50 (the simulation grid is 1/300 s), got {f.odom_hz}")
    if not f.duration_s > 0:
        raise ConfigError(f"flight.duration_s must be > 0, got {f.duration_s}")
    if s.n_panels < 1 or s.panel_length_m <= 0 or s.panel_width_m <= 0 or s.texel_m <= 0:
        raise ConfigError("scene: n_panels, panel_length_m, panel_width_m and texel_m must be positive")
    if not 0 <= s.gap_m < s.panel_length_m:
        raise ConfigError(f"scene.gap_m must be in [0, panel_length_m), got {s.gap_m}")
    if not -60 < s.tilt_deg < 60:
        raise ConfigError(f"scene.tilt_deg must be within (-60, 60), got {s.tilt_deg}")
    if s.curve_segments < 1:
        raise ConfigError("scene.curve_segments must be >= 1")
    if cfg.camera.width < 16 or cfg.camera.height < 16:
        raise ConfigError("camera.width and camera.height must be at least 16 px")
    if not 1 <= cfg.output.jpeg_quality <= 100:
        raise ConfigError("output.jpeg_quality must be in [1, 100]")
    if not 0 <= cfg.output.png_level <= 9:
        raise ConfigError("output.png_level must be in [0, 9]")
    if cfg.noise.depth_noise_block_px < 1:
        raise ConfigError("noise.depth_noise_block_px must be >= 1")
    cfg.pipeline.load()


_SECTIONS: dict[str, type] = {
    "scene": SceneConfig,
    "camera": CameraConfig,
    "noise": NoiseConfig,
    "flight": FlightConfig,
    "output": OutputConfig,
}


def _coerce(where: str, value: Any, annotation: Any) -> Any:
    """Check one TOML value against a dataclass field type (ints accepted for floats)."""
    kinds = typing.get_args(annotation) if isinstance(annotation, types.UnionType) else (annotation,)
    if value is None and type(None) in kinds:
        return None
    for kind in kinds:
        if kind is bool and isinstance(value, bool):
            return value
        if kind is int and isinstance(value, int) and not isinstance(value, bool):
            return value
        if kind is float and isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        if kind is str and isinstance(value, str | Path):
            return str(value)
    names = " or ".join(getattr(k, "__name__", str(k)) for k in kinds)
    raise ConfigError(f"{where} must be {names}, got {value!r}")


def _build(section: str, cls: type, values: Mapping[str, Any]) -> Any:
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(f"unknown key {section}.{unknown[0]} (known: {', '.join(sorted(known))})")
    return cls(**{k: _coerce(f"{section}.{k}", v, hints[k]) for k, v in values.items()})


def _freeze(value: Any) -> Any:
    """TOML arrays as tuples, so override values are hashable like the rest of the config."""
    if isinstance(value, list | tuple):
        return tuple(_freeze(v) for v in value)
    return value


def _flatten(prefix: str, values: Mapping[str, Any]) -> list[tuple[str, Any]]:
    """Nested tables to dotted keys (``{"servo": {"eta_zd": 5}}`` -> ``servo.eta_zd``)."""
    out: list[tuple[str, Any]] = []
    for key, value in values.items():
        dotted = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            out += _flatten(dotted, value)
        else:
            out.append((dotted, _freeze(value)))
    return out


def _build_pipeline(values: Mapping[str, Any]) -> PipelineConfig:
    """``[pipeline]``: ``preset`` and ``config`` are its own keys, everything else a dotted override."""
    rest = dict(values)
    preset = _coerce("pipeline.preset", rest.pop("preset", "sim"), str)
    config = _coerce("pipeline.config", rest.pop("config", None), str | None)
    return PipelineConfig(preset=preset, config=config, overrides=tuple(_flatten("", rest)))


def from_dict(data: Mapping[str, Any]) -> SimConfig:
    """Build a ``SimConfig`` from nested mappings (a parsed TOML document)."""
    unknown = sorted(set(data) - {"seed", "pipeline", *_SECTIONS})
    if unknown:
        raise ConfigError(f"unknown key {unknown[0]} (known: seed, {', '.join(_SECTIONS)}, pipeline)")
    kwargs: dict[str, Any] = {}
    if "seed" in data:
        kwargs["seed"] = _coerce("seed", data["seed"], int)
    for name, cls in _SECTIONS.items():
        section = data.get(name, {})
        if not isinstance(section, Mapping):
            raise ConfigError(f"[{name}] must be a table, got {section!r}")
        kwargs[name] = _build(name, cls, section)
    pipeline = data.get("pipeline", {})
    if not isinstance(pipeline, Mapping):
        raise ConfigError(f"[pipeline] must be a table, got {pipeline!r}")
    kwargs["pipeline"] = _build_pipeline(pipeline)
    return SimConfig(**kwargs)


def to_dict(cfg: SimConfig) -> dict[str, Any]:
    """The config as plain nested dicts (for summaries and for re-running a simulation)."""
    out = dataclasses.asdict(cfg)
    out["pipeline"]["overrides"] = dict(cfg.pipeline.overrides)
    return out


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
    if path is not None:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError as exc:
            raise ConfigError("config file not found", path=p) from exc
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise ConfigError(f"cannot read config: {exc}", path=p) from exc
        for section, key in (("flight", "trajectory"), ("pipeline", "config")):
            table = data.get(section)
            if not isinstance(table, dict):
                continue
            ref = table.get(key)
            if isinstance(ref, str) and not Path(ref).is_absolute():
                table[key] = str(p.parent / ref)  # relative to the TOML file
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        parts = key.split(".")
        if len(parts) > 2 and parts[0] != "pipeline":
            raise ConfigError(f"override key {key!r} must be 'key' or 'section.key'")
        target = data
        for part in parts[:-1]:  # pipeline.servo.eta_zd nests one table deeper
            target = target.setdefault(part, {})
            if not isinstance(target, dict):
                raise ConfigError(f"[{part}] must be a table")
        target[parts[-1]] = value
    try:
        return from_dict(data)
    except ConfigError as exc:
        if path is not None and exc.path is None:
            raise ConfigError(exc.message, path=path, hint=exc.hint) from exc
        raise
