"""Typed configuration of ``pvreplay run``: defaults from paper Table 2 and DESIGN, TOML on top.

One frozen dataclass per section (``extract``, ``kalman``, ``features``, ``servo``, ``nmpc``,
``sync``, ``camera``). Precedence, lowest first: the preset (``real`` or ``sim``: HSV/area
thresholds and ``vx_max``), the TOML file (``--config``), explicit overrides (CLI flags).
Every value is checked here, before any frame is read, so a typo or an out-of-range gain is
one ``ConfigError`` naming the key (``servo.K: expected 2 positive numbers``) instead of a
failure deep inside a solver. ``to_dict()`` is what ``summary.json`` records and
``to_toml()`` what ``--print-config`` prints, so a printed configuration can be loaded back.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pvreplay.errors import ConfigError

PRESETS: tuple[str, ...] = ("real", "sim")
#: The authors' identified Matrice 100 parameters X1..X19 (DESIGN step 8).
AUTHORS_X: tuple[float, ...] = (
    *(0.6756, 1.0, 0.6344, 1.0, 0.4080, 1.0, 1.0, 1.0, 0.2953, 0.5941),
    *(-0.8109, 1.0, 0.3984, 0.7040, 1.0, 0.9365, 1.0, 1.0, 0.9752),
)
_INF = math.inf

# --- field specifications ----------------------------------------------------------------
# Each field carries metadata describing what it accepts; one generic checker reads it.


def _num(
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    integer: bool = False,
    optional: bool = False,
) -> dict[str, Any]:
    return {"kind": "num", "lo": lo, "hi": hi, "lo_open": lo_open, "integer": integer, "optional": optional}


def _vec(n: int, sign: str = "any", *, optional: bool = False) -> dict[str, Any]:
    """``sign``: ``positive`` (> 0), ``nonneg`` (>= 0) or ``any`` (inf allowed only with ``any``)."""
    return {"kind": "vec", "n": n, "sign": sign, "optional": optional}


def _choice(*options: str) -> dict[str, Any]:
    return {"kind": "choice", "options": options}


def _str(optional: bool = False) -> dict[str, Any]:
    return {"kind": "str", "optional": optional}


_BOOL: dict[str, Any] = {"kind": "bool"}


@dataclass(frozen=True, slots=True)
class ExtractConfig:
    """Algorithm 3 (DESIGN step 1): the implementation and every threshold of ``ExtractParams``."""

    impl: str = field(default="fast", metadata=_choice("fast", "reference"))
    v_min: int = field(default=250, metadata=_num(0, 255, integer=True))
    s_max: int = field(default=100, metadata=_num(0, 255, integer=True))
    area_min: float = field(default=800.0, metadata=_num(0))
    contour_thickness: int = field(default=2, metadata=_num(1, integer=True))
    dilate_width: int = field(default=3, metadata=_num(1, integer=True))
    dilate_height: int = field(default=50, metadata=_num(1, integer=True))
    rgb_row_margin: int = field(default=100, metadata=_num(0, integer=True))
    depth_row_start: int = field(default=15, metadata=_num(0, integer=True))
    depth_row_stop: int = field(default=200, metadata=_num(1, integer=True))
    strip_col_start: int = field(default=15, metadata=_num(0, integer=True))
    strip_col_stop: int = field(default=70, metadata=_num(1, integer=True))
    ground_offset_mm: float = field(default=1000.0, metadata=_num(0))
    close_size: int = field(default=7, metadata=_num(1, integer=True))
    robust_ground: bool = field(default=True, metadata=_BOOL)
    angle_min_deg: float = field(default=45.0, metadata=_num(0, 90))
    angle_max_deg: float = field(default=135.0, metadata=_num(90, 180))
    fit_reps: float = field(default=0.01, metadata=_num(0, lo_open=True))
    fit_aeps: float = field(default=0.01, metadata=_num(0, lo_open=True))

    def params(self) -> Any:
        """The pipeline's ``ExtractParams`` (imported here: it pulls in OpenCV)."""
        from pvreplay.pipeline.extract import ExtractParams

        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "impl"}
        return ExtractParams(**values)


@dataclass(frozen=True, slots=True)
class KalmanConfig:
    """The line filter (DESIGN step 2); ``model`` is a ``model.json`` path, ``default`` or ``authors``.

    ``default`` is the model ``pvreplay identify`` fitted on the bundled manual-flight sample
    (``pvreplay/data/default_model.json``) when it is installed, else the authors' preset.
    ``Q``/``R``/``P0`` are diagonals; unset, the model's own or the authors' values apply.
    """

    model: str = field(default="default", metadata=_str())
    Q: tuple[float, ...] | None = field(default=None, metadata=_vec(4, "positive", optional=True))
    R: tuple[float, ...] | None = field(default=None, metadata=_vec(4, "positive", optional=True))
    P0: tuple[float, ...] = field(default=(1.0, 1.0, 1.0, 1.0), metadata=_vec(4, "positive"))
    max_coast: int = field(default=5, metadata=_num(0, integer=True))


@dataclass(frozen=True, slots=True)
class FeaturesConfig:
    """Steps 3-5: feature points, the depth in ``J_f`` and the height over the array."""

    depth_mode: str = field(default="measured", metadata=_choice("measured", "constant"))
    depth_constant_m: float = field(default=1.0, metadata=_num(0, lo_open=True))
    height_source: str = field(default="depth", metadata=_choice("depth", "odometry"))
    array_width_m: float = field(default=2.0, metadata=_num(0, lo_open=True))
    array_z_m: float = field(default=0.0, metadata=_num())
    d_desired_px: float | None = field(default=None, metadata=_num(0, lo_open=True, optional=True))
    r_d: float = field(default=0.0, metadata=_num())
    theta_d: float = field(default=0.0, metadata=_num(-math.pi, math.pi))


@dataclass(frozen=True, slots=True)
class ServoConfig:
    """The visual-servoing law (step 6, Table 2); ``K`` and ``W`` are diagonals."""

    K: tuple[float, ...] = field(default=(150.0, 0.5), metadata=_vec(2, "positive"))
    W: tuple[float, ...] = field(default=(1.0, 1.0, 1.0, 50.0, 50.0, 1.0), metadata=_vec(6, "positive"))
    k1: float = field(default=10.0, metadata=_num(0))
    k2: float = field(default=10.0, metadata=_num(0))
    vx_max: float = field(default=0.5, metadata=_num(0))
    eta_zd: float = field(default=3.0, metadata=_num(0, lo_open=True))
    eta_zd_dot: float = field(default=0.0, metadata=_num())
    xi_d_dot: tuple[float, ...] = field(default=(0.0, 0.0), metadata=_vec(2, "finite"))

    def params(self) -> Any:
        """The pipeline's ``ServoParams``."""
        import numpy as np

        from pvreplay.pipeline.servo import ServoParams

        return ServoParams(
            K=np.array(self.K, dtype=np.float64),
            W=np.array(self.W, dtype=np.float64),
            k1=self.k1,
            k2=self.k2,
            vx_max=self.vx_max,
            eta_zd=self.eta_zd,
            eta_zd_dot=self.eta_zd_dot,
        )


@dataclass(frozen=True, slots=True)
class NmpcConfig:
    """The OCP of step 7 and the dynamics of step 8 (authors' M100 parameters ``X``)."""

    solver: str = field(default="rti", metadata=_choice("rti", "ipopt"))
    N: int = field(default=10, metadata=_num(1, 200, integer=True))
    dt: float = field(default=0.05, metadata=_num(0, lo_open=True))
    Q: tuple[float, ...] = field(default=(1.0, 1.0, 1.0, 1.0), metadata=_vec(4, "nonneg"))
    R: tuple[float, ...] = field(default=(1.4, 1.4, 1.4, 1.4), metadata=_vec(4, "positive"))
    u_max: tuple[float, ...] = field(default=(2.0, 2.0, 2.0, 1.5), metadata=_vec(4, "positive"))
    x_min: tuple[float, ...] = field(
        default=(-_INF, -_INF, 0.0, -math.pi, -2.0, -2.0, -2.0, -1.5), metadata=_vec(8)
    )
    x_max: tuple[float, ...] = field(default=(_INF, _INF, 4.5, math.pi, 2.0, 2.0, 2.0, 1.5), metadata=_vec(8))
    X: tuple[float, ...] = field(default=AUTHORS_X, metadata=_vec(19, "finite"))
    a: float = field(default=0.0, metadata=_num())
    b: float = field(default=0.0, metadata=_num())
    #: Soft state bounds (exact L1 penalty): a recorded state outside the bounds (a pilot
    #: flying 6 m high) still gets a solution that steers back instead of ``solver_fail``.
    soft_state_bounds: bool = field(default=True, metadata=_BOOL)
    slack_l1: float = field(default=1e3, metadata=_num(0, lo_open=True))
    slack_l2: float = field(default=1.0, metadata=_num(0, lo_open=True))
    input_cost: str = field(default="rate", metadata=_choice("rate", "steady_state", "absolute"))

    def params(self) -> Any:
        """The pipeline's ``NmpcParams``."""
        from pvreplay.pipeline.dynamics import DynamicsParams
        from pvreplay.pipeline.nmpc import NmpcParams

        return NmpcParams(
            N=self.N,
            dt=self.dt,
            Q=self.Q,
            R=self.R,
            u_max=self.u_max,
            x_min=self.x_min,
            x_max=self.x_max,
            dynamics=DynamicsParams(X=self.X, a=self.a, b=self.b),
            soft_state_bounds=self.soft_state_bounds,
            slack_l1=self.slack_l1,
            slack_l2=self.slack_l2,
            input_cost=self.input_cost,
        )


@dataclass(frozen=True, slots=True)
class SyncConfig:
    """How depth and odometry are matched to each color frame (milliseconds, for people)."""

    depth_slop_ms: float = field(default=20.0, metadata=_num(0))
    odom_mode: str = field(default="interpolate", metadata=_choice("interpolate", "nearest"))
    odom_max_gap_ms: float = field(default=200.0, metadata=_num(0))
    odom_twist_frame: str = field(default="auto", metadata=_choice("auto", "world", "body"))


@dataclass(frozen=True, slots=True)
class CameraConfig:
    """Intrinsics preset (a ``CameraInfo`` topic in the log wins) and the camera-on-body extrinsics."""

    preset: str = field(default="d435i", metadata=_choice("d435i", "webots"))
    R_bc: tuple[float, ...] = field(
        default=(0.0, -1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0), metadata=_vec(9, "finite")
    )
    t_bc: tuple[float, ...] = field(default=(0.11, 0.0325, -0.03), metadata=_vec(3, "finite"))

    def intrinsics(self) -> Any:
        from pvreplay.pipeline.camera import intrinsics_preset

        return intrinsics_preset(self.preset)

    def extrinsics(self) -> Any:
        import numpy as np

        from pvreplay.pipeline.camera import Extrinsics

        return Extrinsics(R_bc=np.array(self.R_bc).reshape(3, 3), t_bc=np.array(self.t_bc))


_SECTIONS: dict[str, type] = {
    "extract": ExtractConfig,
    "kalman": KalmanConfig,
    "features": FeaturesConfig,
    "servo": ServoConfig,
    "nmpc": NmpcConfig,
    "sync": SyncConfig,
    "camera": CameraConfig,
}

#: What each preset changes from the dataclass defaults (the authors' real / simulator values).
PRESET_VALUES: dict[str, dict[str, dict[str, Any]]] = {
    "real": {"extract": {"v_min": 250, "s_max": 100, "area_min": 800.0}, "servo": {"vx_max": 0.5}},
    "sim": {"extract": {"v_min": 200, "s_max": 30, "area_min": 40.0}, "servo": {"vx_max": 1.0}},
}


@dataclass(frozen=True, slots=True)
class Config:
    """The whole effective configuration of a run; immutable and picklable (sent to workers)."""

    preset: str = "real"
    extract: ExtractConfig = field(default_factory=ExtractConfig)
    kalman: KalmanConfig = field(default_factory=KalmanConfig)
    features: FeaturesConfig = field(default_factory=FeaturesConfig)
    servo: ServoConfig = field(default_factory=ServoConfig)
    nmpc: NmpcConfig = field(default_factory=NmpcConfig)
    sync: SyncConfig = field(default_factory=SyncConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    source: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able mapping (tuples as lists, inf as the strings ``inf``/``-inf``)."""
        out: dict[str, Any] = {"preset": self.preset, "source": self.source}
        for name in _SECTIONS:
            section = getattr(self, name)
            out[name] = {f.name: _jsonable(getattr(section, f.name)) for f in dataclasses.fields(section)}
        return out

    def to_toml(self) -> str:
        """TOML text that ``load_config`` reads back to the same configuration."""
        lines = [f"preset = {_toml_value(self.preset)}"]
        for name in _SECTIONS:
            section = getattr(self, name)
            lines += ["", f"[{name}]"]
            for f in dataclasses.fields(section):
                value = getattr(section, f.name)
                if value is None:
                    lines.append(f"# {f.name} = (unset)")
                else:
                    lines.append(f"{f.name} = {_toml_value(value)}")
        return "\n".join(lines) + "\n"

    def read_options(self, overrides: Mapping[str, str | None] | None = None) -> Any:
        """The reader's ``ReadOptions`` for this configuration and the CLI's topic overrides."""
        from pvreplay.io.frames import ReadOptions

        s = self.sync
        return ReadOptions(
            depth_slop_ns=round(s.depth_slop_ms * 1e6),
            odom_mode=s.odom_mode,
            odom_max_gap_ns=round(s.odom_max_gap_ms * 1e6),
            odom_twist_frame=s.odom_twist_frame,
            overrides={k: v for k, v in (overrides or {}).items() if v},
        )


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return value


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, float):
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    return str(value)


# --- checking ------------------------------------------------------------------------------


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _check(key: str, value: Any, spec: Mapping[str, Any], where: str | None) -> Any:
    """Validate and normalise one value against its field spec; ``ConfigError`` naming ``key``."""
    kind = spec["kind"]
    if value is None and spec.get("optional"):
        return None
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}", path=where)
        return value
    if kind == "str":
        if not isinstance(value, str) or not value:
            raise ConfigError(f"{key}: expected a non-empty string, got {value!r}", path=where)
        return value
    if kind == "choice":
        if value not in spec["options"]:
            raise ConfigError(
                f"{key}: expected one of {', '.join(spec['options'])}, got {value!r}", path=where
            )
        return value
    if kind == "num":
        return _check_num(key, value, spec, where)
    if kind == "vec":
        return _check_vec(key, value, spec, where)
    raise AssertionError(kind)  # pragma: no cover - a spec typo in this module


def _check_num(key: str, value: Any, spec: Mapping[str, Any], where: str | None) -> float | int:
    lo, hi = spec["lo"], spec["hi"]
    if spec["integer"]:
        what = "an integer"
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        what = "a number"
        ok = _is_number(value) and math.isfinite(value)
    if lo is not None or hi is not None:
        lo_txt = "" if lo is None else (f"> {lo}" if spec["lo_open"] else f">= {lo}")
        hi_txt = "" if hi is None else f"<= {hi}"
        what += " " + " and ".join(t for t in (lo_txt, hi_txt) if t)
    if ok:
        v = float(value)
        if lo is not None and (v < lo or (spec["lo_open"] and v == lo)):
            ok = False
        if hi is not None and v > hi:
            ok = False
    if not ok:
        raise ConfigError(f"{key}: expected {what}, got {value!r}", path=where)
    return int(value) if spec["integer"] else float(value)


def _check_vec(key: str, value: Any, spec: Mapping[str, Any], where: str | None) -> tuple[float, ...]:
    n, sign = spec["n"], spec["sign"]
    words = {"positive": "positive numbers", "nonneg": "non-negative numbers", "finite": "finite numbers"}
    what = f"{n} {words.get(sign, 'numbers')}"
    values = list(value) if isinstance(value, list | tuple) else None
    if values and all(isinstance(row, list | tuple) for row in values):
        values = [v for row in values for v in row]  # a matrix written as rows, e.g. R_bc
    ok = values is not None and len(values) == n and all(_is_number(v) for v in values)
    if ok and values is not None:
        floats = [float(v) for v in values]
        bad = (
            any(math.isnan(v) for v in floats)
            or (sign != "any" and not all(math.isfinite(v) for v in floats))
            or (sign == "positive" and min(floats) <= 0.0)
            or (sign == "nonneg" and min(floats) < 0.0)
        )
        ok = not bad
    if not ok or values is None:
        raise ConfigError(f"{key}: expected {what}, got {value!r}", path=where)
    return tuple(float(v) for v in values)


def _build_section(name: str, values: Mapping[str, Any], where: str | None) -> Any:
    cls = _SECTIONS[name]
    known = {f.name: f for f in dataclasses.fields(cls)}
    checked: dict[str, Any] = {}
    for key, value in values.items():
        if key not in known:
            raise ConfigError(
                f"{name}.{key}: unknown key", path=where, hint=f"allowed: {', '.join(sorted(known))}"
            )
        checked[key] = _check(f"{name}.{key}", value, known[key].metadata, where)
    section = cls(**checked)
    _cross_checks(name, section, where)
    return section


def _cross_checks(name: str, s: Any, where: str | None) -> None:
    """Rules between keys of one section that the per-key specs cannot express."""
    if name == "extract":
        if s.depth_row_stop <= s.depth_row_start:
            raise ConfigError("extract.depth_row_stop: must be > extract.depth_row_start", path=where)
        if s.strip_col_stop <= s.strip_col_start:
            raise ConfigError("extract.strip_col_stop: must be > extract.strip_col_start", path=where)
    elif name == "nmpc":
        for i, (lo, hi) in enumerate(zip(s.x_min, s.x_max, strict=True)):
            if lo > hi:
                raise ConfigError(f"nmpc.x_min: element {i} ({lo}) exceeds nmpc.x_max ({hi})", path=where)
    elif name == "camera":
        try:
            s.extrinsics()
        except ConfigError as exc:
            raise ConfigError(f"camera.R_bc/t_bc: {exc.message}", path=where) from None


def _merge(base: dict[str, dict[str, Any]], extra: Mapping[str, Mapping[str, Any]]) -> None:
    for section, values in extra.items():
        base.setdefault(section, {}).update(values)


def from_mapping(
    data: Mapping[str, Any],
    *,
    preset: str | None = None,
    overrides: Mapping[str, Any] | None = None,
    where: str | None = None,
) -> Config:
    """Build a ``Config`` from parsed TOML ``data``, a preset and dotted-key ``overrides``.

    ``preset`` (the CLI's ``--preset``) beats the file's top-level ``preset``; ``overrides``
    such as ``{"nmpc.solver": "ipopt"}`` beat both (explicit flags win over the file).
    """
    top = dict(data)
    file_preset = top.pop("preset", None)
    chosen = preset if preset is not None else (file_preset if file_preset is not None else "real")
    if chosen not in PRESETS:
        key = "--preset" if preset is not None else "preset"
        raise ConfigError(f"{key}: expected one of {', '.join(PRESETS)}, got {chosen!r}", path=where)
    values: dict[str, dict[str, Any]] = {}
    _merge(values, PRESET_VALUES[chosen])
    for name, section in top.items():
        if name not in _SECTIONS:
            raise ConfigError(
                f"{name}: unknown section or key",
                path=where,
                hint=f"allowed: preset, {', '.join(_SECTIONS)}",
            )
        if not isinstance(section, Mapping):
            raise ConfigError(f"{name}: expected a table ([{name}]), got {section!r}", path=where)
        values.setdefault(name, {}).update(section)
    for dotted, value in (overrides or {}).items():
        if value is None:
            continue
        name, _, key = dotted.partition(".")
        if name not in _SECTIONS or not key:
            raise ConfigError(f"{dotted}: unknown configuration key")
        values.setdefault(name, {})[key] = value
    sections = {name: _build_section(name, values.get(name, {}), where) for name in _SECTIONS}
    return Config(preset=chosen, source=where, **sections)


def load_config(
    path: str | Path | None = None,
    *,
    preset: str | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> Config:
    """Load the effective configuration: preset, then the TOML file at ``path``, then ``overrides``."""
    if path is None:
        return from_mapping({}, preset=preset, overrides=overrides)
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"cannot read the configuration: {exc.strerror or exc}", path=p) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", path=p) from None
    except UnicodeDecodeError:
        raise ConfigError("not a UTF-8 text file", path=p) from None
    return from_mapping(data, preset=preset, overrides=overrides, where=str(p))
