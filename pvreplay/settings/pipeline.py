"""The configuration of the replay pipeline (``run``, ``identify``, a closed-loop ``simulate``).

Declarations only: one frozen dataclass per section (``extract``, ``kalman``, ``features``,
``servo``, ``nmpc``, ``sync``, ``camera``), each key with its default (paper Table 2 and
DESIGN) and its rule (type, range, choices) side by side; the checking, TOML, overrides
and printing are ``pvreplay.config``'s. **A new key is one line in its section here**
(plus its use in the section's ``params()`` when the pipeline reads it).

Precedence, lowest first: the preset (``real`` or ``sim``: HSV/area thresholds and
``vx_max``), the TOML file (``--config``), explicit overrides (CLI flags). Every value is
checked before any frame is read, so a typo or an out-of-range gain is one ``ConfigError``
naming the key (``servo.K: expected 2 positive numbers``) instead of a failure deep inside
a solver. The upper bounds are what makes sense for a 640x480 to 4K image and a Matrice
100-class UAV, so a slip of the keyboard (``dilate_height = 100000000``) is refused instead
of exhausting memory. ``to_dict()`` is what ``summary.json`` records and ``to_toml()`` what
``--print-config`` prints, so a printed configuration can be loaded back.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pvreplay import config as mechanism
from pvreplay.config import BOOL, INTERNAL, check, choice, num, text, vec
from pvreplay.errors import ConfigError

PRESETS: tuple[str, ...] = ("real", "sim", "authors")
#: The authors' identified Matrice 100 parameters X1..X19 (DESIGN step 8).
AUTHORS_X: tuple[float, ...] = (
    *(0.6756, 1.0, 0.6344, 1.0, 0.4080, 1.0, 1.0, 1.0, 0.2953, 0.5941),
    *(-0.8109, 1.0, 0.3984, 0.7040, 1.0, 0.9365, 1.0, 1.0, 0.9752),
)
_INF = math.inf
# Upper bounds shared by several keys: a 4K image (3840 x 2160 px), morphology kernels up
# to half its height, a D435i's 16-bit depth in metres, a field a few km across, speeds of a
# Matrice 100 (17 m/s top speed), gains and weights far beyond any tuning the paper uses.
_COLS, _ROWS = 3840, 2160
_PIXELS = float(_COLS * _ROWS)
_KERNEL = _ROWS // 2
_DEPTH_M = 65.535
_FIELD_M = 10_000.0
_SPEED = 20.0
_GAIN = 1e4
_WEIGHT = 1e9


@dataclass(frozen=True, slots=True)
class ExtractConfig:
    """Algorithm 3 (DESIGN step 1): the implementation and every threshold of ``ExtractParams``."""

    impl: str = field(default="fast", metadata=choice("fast", "reference"))
    v_min: int = field(default=250, metadata=num(0, 255, integer=True))
    s_max: int = field(default=100, metadata=num(0, 255, integer=True))
    area_min: float = field(default=800.0, metadata=num(0, _PIXELS))
    contour_thickness: int = field(default=2, metadata=num(1, 100, integer=True))
    dilate_width: int = field(default=3, metadata=num(1, _KERNEL, integer=True))
    dilate_height: int = field(default=50, metadata=num(1, _KERNEL, integer=True))
    rgb_row_margin: int = field(default=100, metadata=num(0, _ROWS, integer=True))
    depth_row_start: int = field(default=15, metadata=num(0, _ROWS, integer=True))
    depth_row_stop: int = field(default=200, metadata=num(1, _ROWS, integer=True))
    strip_col_start: int = field(default=15, metadata=num(0, _COLS, integer=True))
    strip_col_stop: int = field(default=70, metadata=num(1, _COLS, integer=True))
    ground_offset_mm: float = field(default=1000.0, metadata=num(0, 65535))
    close_size: int = field(default=7, metadata=num(1, _KERNEL, integer=True))
    robust_ground: bool = field(default=True, metadata=BOOL)
    angle_min_deg: float = field(default=45.0, metadata=num(0, 90))
    angle_max_deg: float = field(default=135.0, metadata=num(90, 180))
    fit_reps: float = field(default=0.01, metadata=num(0, 10, lo_open=True))
    fit_aeps: float = field(default=0.01, metadata=num(0, 1, lo_open=True))
    line_fit: str = field(default="huber", metadata=choice("huber", "l1", "l2"))

    def params(self) -> Any:
        """The pipeline's ``ExtractParams`` (imported here: it pulls in OpenCV)."""
        from pvreplay.pipeline.extract import ExtractParams

        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "impl"}
        return ExtractParams(**values)

    def cross_check(self) -> None:
        """Rules between keys that the per-key rules cannot express."""
        if self.depth_row_stop <= self.depth_row_start:
            raise ConfigError("extract.depth_row_stop: must be > extract.depth_row_start")
        if self.strip_col_stop <= self.strip_col_start:
            raise ConfigError("extract.strip_col_stop: must be > extract.strip_col_start")


@dataclass(frozen=True, slots=True)
class KalmanConfig:
    """The line filter (DESIGN step 2); ``model`` is a ``model.json`` path, ``default`` or ``authors``.

    ``default`` is the model ``pvreplay identify`` fitted on the bundled manual-flight sample
    (``pvreplay/data/default_model.json``) when it is installed, else the authors' preset.
    ``Q``/``R``/``P0`` are diagonals; unset, ``noise`` picks the model's identified Q, R
    (``model``, when the model file has them) or the authors' (``authors``).
    """

    model: str = field(default="default", metadata=text())
    #: ``dmd``: the paper's ``A s + B nu``; ``interaction``: the lines moved by the camera's
    #: motion (point interaction matrix and depth, ``pipeline.kalman_interaction``).
    prediction: str = field(default="interaction", metadata=choice("dmd", "interaction"))
    noise: str = field(default="model", metadata=choice("model", "authors"))
    Q: tuple[float, ...] | None = field(default=None, metadata=vec(4, "positive", bound=_GAIN, optional=True))
    R: tuple[float, ...] | None = field(default=None, metadata=vec(4, "positive", bound=_GAIN, optional=True))
    P0: tuple[float, ...] = field(default=(1.0, 1.0, 1.0, 1.0), metadata=vec(4, "positive", bound=_GAIN))
    max_coast: int = field(default=5, metadata=num(0, 1000, integer=True))
    #: How the odometry twist reaches the model's input (docs/authors-code.md): ``body`` (the
    #: paper: the body twist of the odometry record); ``authors``: the message's twist times
    #: ``blockdiag(R, R)`` as their node computes it (kalman_filter_panelLines.cpp:215-223,
    #: Eigen's column-major single-index reads make ``Rt^T`` hold ``R``); ``world``: times
    #: ``blockdiag(R^T, R^T)``, what that line's comment means (the whole twist, angular rates
    #: included, taken as world-frame).
    twist_rotation: str = field(default="body", metadata=choice("body", "authors", "world"))


@dataclass(frozen=True, slots=True)
class FeaturesConfig:
    """Steps 3-5: feature points, the depth in ``J_f`` and the height over the array."""

    depth_mode: str = field(default="measured", metadata=choice("measured", "constant"))
    depth_constant_m: float = field(default=1.0, metadata=num(0, _DEPTH_M, lo_open=True))
    height_source: str = field(default="depth", metadata=choice("depth", "odometry"))
    array_width_m: float = field(default=2.0, metadata=num(0, 50, lo_open=True))
    array_z_m: float = field(default=0.0, metadata=num(-_FIELD_M, _FIELD_M))
    d_desired_px: float | None = field(default=None, metadata=num(0, _COLS, lo_open=True, optional=True))
    r_d: float = field(default=0.0, metadata=num(-_COLS, _COLS))
    theta_d: float = field(default=0.0, metadata=num(-math.pi, math.pi))


@dataclass(frozen=True, slots=True)
class ServoConfig:
    """The visual-servoing law (step 6, Table 2); ``K`` and ``W`` are diagonals."""

    K: tuple[float, ...] = field(default=(150.0, 0.5), metadata=vec(2, "positive", bound=_GAIN))
    W: tuple[float, ...] = field(
        default=(1.0, 1.0, 1.0, 50.0, 50.0, 1.0), metadata=vec(6, "positive", bound=_GAIN)
    )
    k1: float = field(default=10.0, metadata=num(0, _GAIN))
    k2: float = field(default=10.0, metadata=num(0, _GAIN))
    vx_max: float = field(default=0.5, metadata=num(0, _SPEED))
    eta_zd: float = field(default=3.0, metadata=num(0, _DEPTH_M, lo_open=True))
    eta_zd_dot: float = field(default=0.0, metadata=num(-_SPEED, _SPEED))
    xi_d_dot: tuple[float, ...] = field(default=(0.0, 0.0), metadata=vec(2, "finite", bound=_GAIN))
    #: ``none`` (default): eq. 6 as DESIGN step 6 and the paper print it (perfect tracking
    #: assumed); ``measured``: the task is realised for the vertical speed the odometry
    #: measures, not the one eq. 6 asks for (``pipeline.servo_realised``; at the NMPC's height
    #: bound they differ, and eq. 6's lateral command then drives the array out of the image).
    vz_feedback: str = field(default="none", metadata=choice("none", "measured"))
    #: ``paper``: eq. 7's ``nu_d``; ``authors``: their null-space vector
    #: ``[vx_max / (1 + |xi~|), 0, lambda7 (d_panel - d_desired), 0, 0, 0]``
    #: (visual_servo_space_null.cpp:597-602; ``k1``, ``k2``, ``eta_zd_dot`` unused), ``d_panel`` the
    #: edge lines' distance in pixels, ``d_desired`` ``features.d_desired_px`` (else the width at ``eta_zd``).
    law: str = field(default="paper", metadata=choice("paper", "authors"))
    lambda7: float = field(default=0.0025, metadata=num(0, _GAIN))
    #: ``paper``: ``J = J_l J_f T^-1`` (DESIGN step 5); ``authors``: their ``J_sal`` as written
    #: (visual_servo_space_null.cpp:447-559: ``lx``/``ly`` mixed, the lever arm as an
    #: element-wise product ``Rdc.cwiseProduct(ntc)``, the error from their ``r``, ``ang_theta``).
    jacobian: str = field(default="paper", metadata=choice("paper", "authors"))
    #: Servo updates per second; 0: every frame (the paper). Their node publishes at 20 Hz
    #: (visual_servo_space_null.cpp:751-827): a tick publishes the newest frame's command
    #: computed before it, held until the next tick (pipeline/rate.py).
    rate_hz: float = field(default=0.0, metadata=num(0, 1000))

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
            law=self.law,
            lambda7=self.lambda7,
        )


@dataclass(frozen=True, slots=True)
class NmpcConfig:
    """The OCP of step 7 and the dynamics of step 8 (authors' M100 parameters ``X``)."""

    solver: str = field(default="rti", metadata=choice("rti", "ipopt"))
    N: int = field(default=10, metadata=num(1, 200, integer=True))
    dt: float = field(default=0.05, metadata=num(0, 1, lo_open=True))
    Q: tuple[float, ...] = field(default=(1.0, 1.0, 1.0, 1.0), metadata=vec(4, "nonneg", bound=_WEIGHT))
    R: tuple[float, ...] = field(default=(1.4, 1.4, 1.4, 1.4), metadata=vec(4, "positive", bound=_WEIGHT))
    u_max: tuple[float, ...] = field(default=(2.0, 2.0, 2.0, 1.5), metadata=vec(4, "positive", bound=_SPEED))
    x_min: tuple[float, ...] = field(
        default=(-_INF, -_INF, 0.0, -math.pi, -2.0, -2.0, -2.0, -1.5), metadata=vec(8, bound=_FIELD_M)
    )
    x_max: tuple[float, ...] = field(
        default=(_INF, _INF, 4.5, math.pi, 2.0, 2.0, 2.0, 1.5), metadata=vec(8, bound=_FIELD_M)
    )
    X: tuple[float, ...] = field(default=AUTHORS_X, metadata=vec(19, "finite", bound=_GAIN))
    a: float = field(default=0.0, metadata=num(-_GAIN, _GAIN))
    b: float = field(default=0.0, metadata=num(-_GAIN, _GAIN))
    #: Soft state bounds (exact L1 penalty): a recorded state outside the bounds (a pilot
    #: flying 6 m high) still gets a solution that steers back instead of ``solver_fail``.
    soft_state_bounds: bool = field(default=True, metadata=BOOL)
    slack_l1: float = field(default=1e3, metadata=num(0, _WEIGHT, lo_open=True))
    slack_l2: float = field(default=1.0, metadata=num(0, _WEIGHT, lo_open=True))
    input_cost: str = field(default="rate", metadata=choice("rate", "steady_state", "absolute"))
    #: ``paper``: eq. mpc:5 (stages 0..N, Q on the velocity errors); ``authors``: their cost
    #: (S_UAV_simple_acados.py:317-341): stages 0..N-1, the w weight times ``1 - barrier(z0)``,
    #: plus ``barrier_weight * exp(-(z - barrier_z_max)^barrier_n / barrier_az)`` per stage, z the
    #: odometry's, and the previous iterate reused unshifted (acados' RTI, l.601-616).
    formulation: str = field(default="paper", metadata=choice("paper", "authors"))
    #: NMPC iterations per second; 0: one per frame (the paper). Theirs runs at 30 Hz (l.484, 567).
    rate_hz: float = field(default=0.0, metadata=num(0, 1000))
    #: The servo command times this is the NMPC's reference (theirs: 1.575, l.586-590).
    ref_scale: float = field(default=1.0, metadata=num(0, 100))
    barrier_weight: float = field(default=5.0, metadata=num(0, _WEIGHT))
    barrier_z_max: float = field(default=4.3, metadata=num(-_FIELD_M, _FIELD_M))
    barrier_n: int = field(default=2, metadata=num(1, 8, integer=True))
    barrier_az: float = field(default=0.1, metadata=num(0, _GAIN, lo_open=True))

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
            formulation=self.formulation,
            barrier=(self.barrier_weight, self.barrier_z_max, float(self.barrier_n), self.barrier_az),
        )

    def cross_check(self) -> None:
        """Each lower state bound is at most its upper bound."""
        for i, (lo, hi) in enumerate(zip(self.x_min, self.x_max, strict=True)):
            if lo > hi:
                raise ConfigError(f"nmpc.x_min: element {i} ({lo}) exceeds nmpc.x_max ({hi})")


@dataclass(frozen=True, slots=True)
class SyncConfig:
    """How the log is read: depth and odometry matched to each color frame (milliseconds, for
    people), and which integrity checks run (``--no-crc``, ``--no-check-db``)."""

    depth_slop_ms: float = field(default=20.0, metadata=num(0, 1000))
    odom_mode: str = field(default="interpolate", metadata=choice("interpolate", "nearest"))
    odom_max_gap_ms: float = field(default=200.0, metadata=num(0, 10_000))
    odom_twist_frame: str = field(default="auto", metadata=choice("auto", "world", "body"))
    #: MCAP chunk and data-section CRCs; false is faster, but damage then goes undetected.
    validate_crcs: bool = field(default=True, metadata=BOOL)
    #: sqlite's PRAGMA quick_check on ROS 2 .db3 storage: reads every page at ~2 GB/s, no measurable
    #: cost on a read (``benchmarks/bench_read.py --checks``).
    check_db: bool = field(default=True, metadata=BOOL)
    #: The largest image decoded, in megapixels (width x height from the PNG/JPEG header or the
    #: Image fields, before decoding): a larger one is a ``decode_error``, so a small PNG
    #: claiming 30000 x 30000 pixels cannot take gigabytes.
    max_image_mpx: float = field(default=50.0, metadata=num(0, 1000, lo_open=True))


@dataclass(frozen=True, slots=True)
class CameraConfig:
    """Intrinsics preset (a ``CameraInfo`` topic in the log wins) and the camera-on-body extrinsics."""

    preset: str = field(default="d435i", metadata=choice("d435i", "webots"))
    R_bc: tuple[float, ...] = field(
        default=(0.0, -1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0),
        metadata=vec(9, "finite"),  # a rotation: cross_check
    )
    t_bc: tuple[float, ...] = field(default=(0.11, 0.0325, -0.03), metadata=vec(3, "finite", bound=10.0))

    def intrinsics(self) -> Any:
        from pvreplay.pipeline.camera import intrinsics_preset

        return intrinsics_preset(self.preset)

    def extrinsics(self) -> Any:
        import numpy as np

        from pvreplay.pipeline.camera import Extrinsics

        return Extrinsics(R_bc=np.array(self.R_bc).reshape(3, 3), t_bc=np.array(self.t_bc))

    def cross_check(self) -> None:
        """``R_bc`` is a rotation (checked by the pipeline's ``Extrinsics``)."""
        try:
            self.extrinsics()
        except ConfigError as exc:
            raise ConfigError(f"camera.R_bc/t_bc: {exc.message}") from None


@dataclass(frozen=True, slots=True)
class DivergenceConfig:
    """Computed against flown commands (``summary.json``, ``pvreplay sweep``): what counts as departing.

    ``threshold`` is in the axis's unit (m/s for u, v, w; rad/s for r): a frame whose
    ``|computed - flown|`` exceeds it counts in ``over_share``. It only reads the outputs,
    so it never changes a replayed frame.
    """

    threshold: float = field(default=0.1, metadata=num(0, _SPEED))


#: The keys of ``[topics.odom]`` (stored flat as ``odom_<key>`` so ``--print-config`` reads back).
_ODOM_MAP_KEYS = (
    "position",
    "orientation",
    "linear",
    "angular",
    "position_frame",
    "orientation_frame",
    "linear_frame",
    "angular_frame",
)


@dataclass(frozen=True, slots=True)
class TopicsConfig:
    """``[topics.odom]``: the odometry of a robot no platform profile knows, as message paths.

    ``position``, ``orientation``, ``linear`` and ``angular`` are ``/topic.field.sub[0]``
    paths to a vector (x, y, z or a 3-array), a quaternion (x, y, z, w, a 4-array, or a
    scalar yaw in radians) and two vectors; the ``*_frame`` keys say their frames
    (``enu``/``ned`` world, ``flu_enu``/``frd_ned`` orientation, ``body``/``world``/``frd``/``ned``
    linear velocity, ``flu``/``frd`` rates). The parts may come from different topics, each
    interpolated at the frame (``io.stream.assemble``).
    """

    odom_position: str | None = field(default=None, metadata=text(optional=True))
    odom_orientation: str | None = field(default=None, metadata=text(optional=True))
    odom_linear: str | None = field(default=None, metadata=text(optional=True))
    odom_angular: str | None = field(default=None, metadata=text(optional=True))
    odom_position_frame: str = field(default="enu", metadata=choice("enu", "ned"))
    odom_orientation_frame: str = field(default="flu_enu", metadata=choice("flu_enu", "frd_ned"))
    odom_linear_frame: str = field(default="body", metadata=choice("body", "world", "frd", "ned"))
    odom_angular_frame: str = field(default="flu", metadata=choice("flu", "frd"))

    @classmethod
    def from_table(cls, values: Any, where: str | None) -> TopicsConfig:
        """``[topics.odom]`` (a sub-table) or the flat ``odom_*`` keys ``--print-config`` writes."""
        if not isinstance(values, Mapping):
            raise ConfigError(f"topics: expected a table ([topics.odom]), got {values!r}", path=where)
        flat: dict[str, Any] = {}
        for key, value in values.items():
            if key == "odom":
                if not isinstance(value, Mapping):
                    raise ConfigError(f"topics.odom: expected a table, got {value!r}", path=where)
                for sub, v in value.items():
                    if sub not in _ODOM_MAP_KEYS:
                        raise ConfigError(
                            f"topics.odom.{sub}: unknown key",
                            path=where,
                            hint=f"allowed: {', '.join(_ODOM_MAP_KEYS)}",
                        )
                    flat[f"odom_{sub}"] = v
            else:
                flat[key] = value
        return mechanism.build_section(_FlatTopics, "topics", flat, where).topics()

    def cross_check(self) -> None:
        """All four paths or none; each one ``/topic.field...``."""
        paths = {k: getattr(self, f"odom_{k}") for k in ("position", "orientation", "linear", "angular")}
        given = [k for k, v in paths.items() if v is not None]
        if given and len(given) != 4:
            missing = ", ".join(k for k in paths if paths[k] is None)
            raise ConfigError(f"topics.odom: {', '.join(given)} given but not {missing} (all four or none)")
        for key, path in paths.items():
            if path is not None and (not path.startswith("/") or "." not in path):
                raise ConfigError(
                    f"topics.odom.{key}: {path!r} is not a message path like /topic.field.sub[0]"
                )

    def odom_mapping(self) -> dict[str, str] | None:
        """The mapping for the reader (``io.messages.platforms.mapping``), None when unset."""
        if self.odom_position is None:
            return None
        return {k: getattr(self, f"odom_{k}") for k in _ODOM_MAP_KEYS}


@dataclass(frozen=True, slots=True)
class _FlatTopics(TopicsConfig):
    """``TopicsConfig`` checked key by key (its own ``from_table`` calls this)."""

    from_table = None  # type: ignore[assignment]  # checked key by key by config.build_section

    def topics(self) -> TopicsConfig:
        return TopicsConfig(**{f.name: getattr(self, f.name) for f in dataclasses.fields(TopicsConfig)})


#: What each preset changes from the dataclass defaults (the authors' real / simulator values).
PRESET_VALUES: dict[str, dict[str, dict[str, Any]]] = {
    "real": {"extract": {"v_min": 250, "s_max": 100, "area_min": 800.0}, "servo": {"vx_max": 0.5}},
    "sim": {"extract": {"v_min": 200, "s_max": 30, "area_min": 40.0}, "servo": {"vx_max": 1.0}},
    # Their code as published (docs/authors-code.md has the file and line of each value): the
    # real thresholds and speed, their servo node, Kalman node and NMPC node.
    "authors": {
        "extract": {"v_min": 250, "s_max": 100, "area_min": 800.0},
        "kalman": {"model": "authors", "noise": "authors", "twist_rotation": "authors", "prediction": "dmd"},
        "features": {"depth_mode": "constant", "depth_constant_m": 1.0, "d_desired_px": 300.0},
        "servo": {
            "vx_max": 0.5,
            "K": (150.0, 0.5),
            "W": (1.0, 1.0, 1.0, 50.0, 50.0, 1.0),
            "law": "authors",
            "jacobian": "authors",
            "lambda7": 0.0025,
            "rate_hz": 20.0,
        },
        "nmpc": {
            "formulation": "authors",
            "rate_hz": 30.0,
            "N": 11,
            "dt": (10.0 / 30.0) / 11.0,
            "Q": (1.1, 1.1, 1.0, 1.1),
            "R": (1.3 / 5.0, 1.3 / 5.0, 1.3 / 5.0, 1.3 / 5.0),
            "u_max": (5.0, 5.0, 5.0, 5.0),
            "x_min": (-_INF,) * 8,
            "x_max": (_INF,) * 8,
            "soft_state_bounds": False,
            "input_cost": "absolute",
            "ref_scale": 1.575,
        },
    },
}


@dataclass(frozen=True, slots=True)
class Config:
    """The whole effective configuration of a run; immutable and picklable (sent to workers)."""

    preset: str = field(default="real", metadata=choice(*PRESETS))
    source: str | None = field(default=None, metadata=INTERNAL)
    extract: ExtractConfig = field(default_factory=ExtractConfig)
    kalman: KalmanConfig = field(default_factory=KalmanConfig)
    features: FeaturesConfig = field(default_factory=FeaturesConfig)
    servo: ServoConfig = field(default_factory=ServoConfig)
    nmpc: NmpcConfig = field(default_factory=NmpcConfig)
    sync: SyncConfig = field(default_factory=SyncConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    divergence: DivergenceConfig = field(default_factory=DivergenceConfig)
    topics: TopicsConfig = field(default_factory=TopicsConfig)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able mapping (tuples as lists, inf as the strings ``inf``/``-inf``)."""
        return mechanism.to_dict(self)

    def to_mapping(self) -> dict[str, Any]:
        """The mapping ``from_mapping`` builds this configuration again from (no TOML text between)."""
        return mechanism.to_mapping(self)

    def to_toml(self) -> str:
        """TOML text that ``load_config`` reads back to the same configuration."""
        return mechanism.to_toml(self)

    def read_options(self, overrides: Mapping[str, str | None] | None = None) -> Any:
        """The reader's ``ReadOptions`` for this configuration and the CLI's topic overrides."""
        from pvreplay.io.stream.frames import ReadOptions

        s = self.sync
        return ReadOptions(
            depth_slop_ns=round(s.depth_slop_ms * 1e6),
            odom_mode=s.odom_mode,
            odom_max_gap_ns=round(s.odom_max_gap_ms * 1e6),
            odom_twist_frame=s.odom_twist_frame,
            validate_crcs=s.validate_crcs,
            check_db=s.check_db,
            max_image_px=round(s.max_image_mpx * 1e6),
            overrides={k: v for k, v in (overrides or {}).items() if v},
            odom_mapping=self.topics.odom_mapping(),
        )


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
    values = dict(data)
    file_preset = values.pop("preset", None)
    chosen = preset if preset is not None else (file_preset if file_preset is not None else "real")
    check(
        "--preset" if preset is not None else "preset", chosen, dataclasses.fields(Config)[0].metadata, where
    )
    merged: dict[str, Any] = {}
    mechanism.merge(merged, PRESET_VALUES[chosen])
    for name, table in values.items():
        if isinstance(table, Mapping) and isinstance(merged.get(name), dict):
            merged[name].update(table)
        else:
            merged[name] = table
    tables = mechanism.sections(Config)
    for dotted, value in (overrides or {}).items():
        if value is None:
            continue
        name, _, key = dotted.partition(".")
        if name not in tables or not key or "." in key:
            raise ConfigError(f"{dotted}: unknown configuration key")
        mechanism.set_dotted(merged, dotted, value)
    cfg: Config = mechanism.build(Config, merged, where, preset=chosen, source=where)
    return cfg


def load_config(
    path: str | Path | None = None,
    *,
    preset: str | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> Config:
    """Load the effective configuration: preset, then the TOML file at ``path``, then ``overrides``."""
    if path is None:
        return from_mapping({}, preset=preset, overrides=overrides)
    data = mechanism.read_toml(path)
    return from_mapping(data, preset=preset, overrides=overrides, where=str(Path(path)))
