"""Line-state Kalman filter (DESIGN step 2) and the ``model.json`` that carries its ``A``, ``B``.

The state is the fitted line ``s = (vx, vy, x0, y0)``, ``s_k+1 = A s_k + B nu_k`` with the
6-D twist ``nu`` in the frame the model was identified in (``camera`` per the paper,
``body`` as the authors' code did), measured directly (``H = I4``). The filter coasts on the
model through short losses of the lines and re-initialises from the first measurement
after a longer one, because a stale state is worse than none.

The prediction of frame k uses the twist of frame k-1: DMDc fits ``s_k+1`` on ``(s_k, nu_k)``,
so that is the pairing ``A``, ``B`` were identified with (DESIGN step 2, "Kalman noise").
A model identified at another frame interval is converted to the log's (``convert_dt``):
``[[A, B], [0, I]]`` is the transition of the state augmented with the held input, so its
matrix logarithm scaled by the ratio of the intervals and exponentiated again is the same
continuous system sampled at the new interval with a zero-order hold on ``nu``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np

from pvreplay.errors import ConfigError
from pvreplay.pipeline.camera import DEFAULT_EXTRINSICS, Extrinsics, body_twist_to_camera
from pvreplay.pipeline.lines import Line
from pvreplay.special_files import is_special_file

InputFrame = Literal["camera", "body"]
INPUT_FRAMES: tuple[str, ...] = ("camera", "body")
MODEL_KEYS: frozenset[str] = frozenset(
    {"A", "B", "input_frame", "dt", "Q", "R", "Q_interaction", "rank", "dynamics", "provenance"}
)
#: Covariance steps a filter remembers (see ``LineKalmanFilter``); a settled filter needs a few.
_MEMO_SIZE = 64
#: The authors' noise (DESIGN step 2).
DEFAULT_Q = 100.0 * np.eye(4)
DEFAULT_R = 0.01 * np.diag([10.0, 10.0, 100.0, 100.0])
DEFAULT_P0 = np.eye(4)
#: Relative difference between the model's ``dt`` and the log's frame interval that is converted.
DT_TOLERANCE = 0.10
#: ``kalman.noise``: the model's identified Q, R (``model``) or the authors' (``authors``).
NOISE_CHOICES: tuple[str, ...] = ("model", "authors")
for _m in (DEFAULT_Q, DEFAULT_R, DEFAULT_P0):
    _m.setflags(write=False)


def _matrix(
    key: str, value: Any, shape: tuple[int, int], path: str | None, *, diag_ok: bool = False
) -> np.ndarray:
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"model key {key!r}: not a numeric matrix", path=path) from None
    if diag_ok and a.shape == (shape[0],) and shape[0] == shape[1]:
        a = np.diag(a)
    if a.shape != shape:
        raise ConfigError(f"model key {key!r}: expected shape {shape}, got {a.shape}", path=path)
    if not np.isfinite(a).all():
        raise ConfigError(f"model key {key!r}: contains NaN or inf", path=path)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class LinearModel:
    """``s_k+1 = A s_k + B nu_k`` for a line state, with the frame of ``nu`` and optional noise.

    ``dt`` is the sampling period the model was fitted at (None: unknown). ``Q``/``R``, when
    present, replace the filter's defaults; ``Q_interaction`` is the process noise of the
    camera-motion prediction (``kalman.prediction = interaction``), identified beside them.
    ``dynamics`` is the UAV dynamic-parameter block
    ``pvreplay identify --dynamics`` writes next to ``A``, ``B``; kept as read, not used here.
    """

    A: np.ndarray
    B: np.ndarray
    input_frame: InputFrame = "camera"
    dt: float | None = None
    Q: np.ndarray | None = None
    R: np.ndarray | None = None
    provenance: dict[str, Any] = field(default_factory=dict)
    rank: int | None = None
    dynamics: dict[str, Any] | None = None
    Q_interaction: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "A", _matrix("A", self.A, (4, 4), None))
        object.__setattr__(self, "B", _matrix("B", self.B, (4, 6), None))
        for key in ("Q", "R", "Q_interaction"):
            if getattr(self, key) is not None:
                object.__setattr__(self, key, _matrix(key, getattr(self, key), (4, 4), None, diag_ok=True))
        if self.input_frame not in INPUT_FRAMES:
            raise ConfigError(
                f"model key 'input_frame': must be 'camera' or 'body', got {self.input_frame!r}"
            )
        if self.dt is not None and not (math.isfinite(self.dt) and self.dt > 0.0):
            raise ConfigError(f"model key 'dt': must be a positive number or null, got {self.dt!r}")

    def step(self, s: np.ndarray, nu: np.ndarray) -> np.ndarray:
        """One prediction ``A s + B nu``."""
        return self.A @ s + self.B @ nu

    def simulate(self, s0: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Free run over any horizon: states ``(n + 1, 4)`` for inputs ``(n, 6)``, starting at ``s0``."""
        u = np.asarray(inputs, dtype=np.float64).reshape(-1, 6)
        out = np.empty((u.shape[0] + 1, 4))
        out[0] = s0
        for k in range(u.shape[0]):
            out[k + 1] = self.A @ out[k] + self.B @ u[k]
        return out

    def to_dict(self) -> dict[str, Any]:
        """The ``model.json`` content (plain JSON types); ``Q_interaction`` only when there is one."""
        out: dict[str, Any] = {
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "input_frame": self.input_frame,
            "dt": self.dt,
            "Q": None if self.Q is None else self.Q.tolist(),
            "R": None if self.R is None else self.R.tolist(),
            "rank": self.rank,
            "dynamics": self.dynamics,
            "provenance": self.provenance,
        }
        if self.Q_interaction is not None:
            out["Q_interaction"] = self.Q_interaction.tolist()
        return out


def model_from_dict(data: Any, path: str | Path | None = None) -> LinearModel:
    """Validate a parsed ``model.json``; every problem is a one-line ``ConfigError`` naming the key."""
    where = None if path is None else str(path)
    if not isinstance(data, dict):
        raise ConfigError("model: the top level must be a JSON object", path=where)
    unknown = sorted(set(data) - MODEL_KEYS)
    if unknown:
        raise ConfigError(
            f"model key {unknown[0]!r}: unknown", path=where, hint=f"allowed: {', '.join(sorted(MODEL_KEYS))}"
        )
    for key in ("A", "B", "input_frame"):
        if key not in data:
            raise ConfigError(f"model key {key!r}: missing", path=where)
    A = _matrix("A", data["A"], (4, 4), where)
    B = _matrix("B", data["B"], (4, 6), where)
    Q = None if data.get("Q") is None else _matrix("Q", data["Q"], (4, 4), where, diag_ok=True)
    R = None if data.get("R") is None else _matrix("R", data["R"], (4, 4), where, diag_ok=True)
    qi = data.get("Q_interaction")
    Q_int = None if qi is None else _matrix("Q_interaction", qi, (4, 4), where, diag_ok=True)
    frame = data["input_frame"]
    if frame not in INPUT_FRAMES:
        raise ConfigError(f"model key 'input_frame': must be 'camera' or 'body', got {frame!r}", path=where)
    dt = data.get("dt")
    if dt is not None and (
        isinstance(dt, bool) or not isinstance(dt, int | float) or not math.isfinite(dt) or dt <= 0
    ):
        raise ConfigError(f"model key 'dt': must be a positive number or null, got {dt!r}", path=where)
    rank = data.get("rank")
    if rank is not None and (isinstance(rank, bool) or not isinstance(rank, int) or rank < 1):
        raise ConfigError(f"model key 'rank': must be a positive integer or null, got {rank!r}", path=where)
    dynamics = data.get("dynamics")
    if dynamics is not None and not isinstance(dynamics, dict):
        raise ConfigError("model key 'dynamics': must be an object or null", path=where)
    provenance = data.get("provenance", {})
    if provenance is None:
        provenance = {}
    if not isinstance(provenance, dict):
        raise ConfigError("model key 'provenance': must be an object", path=where)
    return LinearModel(
        A=A,
        B=B,
        input_frame=frame,
        dt=None if dt is None else float(dt),
        Q=Q,
        R=R,
        provenance=provenance,
        rank=rank,
        dynamics=dynamics,
        Q_interaction=Q_int,
    )


def load_model(path: str | Path) -> LinearModel:
    """Read and validate a ``model.json`` (as written by ``pvreplay identify`` or :func:`save_model`)."""
    p = Path(path)
    if is_special_file(p):
        raise ConfigError("model: not a regular file (a FIFO, socket or device)", path=p)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read model file: {exc.strerror or exc}", path=p) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"model: not valid JSON ({exc.msg} at line {exc.lineno})", path=p) from None
    except RecursionError:
        raise ConfigError("model: not a model (JSON nested too deeply)", path=p) from None
    return model_from_dict(data, p)


def save_model(model: LinearModel, path: str | Path) -> Path:
    """Write ``model`` as ``model.json`` (indented, stable key order) and return the path."""
    p = Path(path)
    p.write_text(json.dumps(model.to_dict(), indent=2) + "\n", encoding="utf-8")
    return p


def _load_authors_model() -> LinearModel:
    text = (resources.files("pvreplay") / "data" / "authors_model.json").read_text(encoding="utf-8")
    return model_from_dict(json.loads(text), "pvreplay/data/authors_model.json")


#: The authors' identified A, B (body-frame twist, their camera, DESIGN step 2).
AUTHORS_MODEL: LinearModel = _load_authors_model()


#: ``kalman.twist_rotation`` choices (settings/pipeline.py; docs/authors-code.md).
TWIST_ROTATIONS: tuple[str, ...] = ("body", "authors", "world")


def rotated_twist(nu_body: np.ndarray, yaw: float, twist_frame_in: str, rotation: str) -> np.ndarray:
    """The 6-D twist the Kalman model gets under ``kalman.twist_rotation`` (body frame for ``body``).

    ``authors`` and ``world`` start from the odometry message's own twist (undoing the reader's
    world-to-body yaw rotation of the linear part when the topic is world-frame) and rotate all
    six components: the authors' ``vel_body = Rt.transpose() * vel_world``
    (kalman_filter_panelLines.cpp:199-223) fills ``Rt`` from ``R_odom(0..8)``, single-index reads
    of a column-major Eigen matrix, so ``Rt``'s blocks hold ``R^T`` and the product is
    ``blockdiag(R, R) v`` (``authors``); ``world`` is ``blockdiag(R^T, R^T) v``, the line's stated
    intent. ``R`` is the yaw rotation: the odometry record keeps no roll or pitch (pvreplay's own
    world-to-body rotation makes the same level-flight assumption).
    """
    nu = np.asarray(nu_body, dtype=np.float64)
    if rotation == "body":
        return nu
    if rotation not in TWIST_ROTATIONS:
        raise ValueError(f"twist_rotation must be one of {TWIST_ROTATIONS}, got {rotation!r}")
    c, s = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    raw = nu.copy()
    if twist_frame_in == "world":  # the message's linear twist, as published
        raw[:3] = Rz @ nu[:3]
    R = Rz if rotation == "authors" else Rz.T
    return np.concatenate((R @ raw[:3], R @ raw[3:]))


def twist_in_model_frame(
    nu_body: np.ndarray, model: LinearModel, ext: Extrinsics = DEFAULT_EXTRINSICS
) -> np.ndarray:
    """Express a body twist in the frame the model's ``B`` expects (``T^-1 nu`` for ``camera``)."""
    nu = np.asarray(nu_body, dtype=np.float64)
    return body_twist_to_camera(nu, ext) if model.input_frame == "camera" else nu


class _Matrices:
    """The attributes of filterpy's ``KalmanFilter`` the fast step uses, without importing filterpy.

    ``filterpy.kalman.kalman_filter`` imports ``filterpy.stats`` and the package imports all
    of filterpy, scipy.stats included (~1 s of every ``pvreplay run``), for a path that only
    reads and writes these seven arrays.
    """

    __slots__ = ("B", "F", "H", "P", "Q", "R", "x")

    def __init__(self) -> None:
        self.F = self.Q = self.R = self.P = self.H = np.eye(4)
        self.B = np.zeros((4, 6))
        self.x = np.zeros((4, 1))


def _filterpy_filter() -> Any:
    """filterpy's filter (the reference path ``filterpy_step=True``), imported only then."""
    from filterpy.kalman import KalmanFilter

    return KalmanFilter(dim_x=4, dim_z=4, dim_u=6)


def filter_noise(
    model: LinearModel, noise: str = "model", Q: np.ndarray | None = None, R: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, str]:
    """The filter's ``(Q, R)`` and where they come from (``kalman.noise``, DESIGN step 2).

    ``model`` takes the model's identified noise when it carries both, else the authors';
    ``authors`` always the authors'. An explicit ``Q`` or ``R`` (``kalman.Q``/``kalman.R``)
    replaces the chosen one.
    """
    if noise not in NOISE_CHOICES:
        raise ConfigError(f"kalman.noise: must be one of {', '.join(NOISE_CHOICES)}, got {noise!r}")
    use_model = noise == "model" and model.Q is not None and model.R is not None
    q = model.Q if use_model else DEFAULT_Q
    r = model.R if use_model else DEFAULT_R
    source = "model" if use_model else "authors"
    if Q is not None or R is not None:
        source += " with kalman." + "/".join(k for k, v in (("Q", Q), ("R", R)) if v is not None)
    q = _matrix("Q", q if Q is None else Q, (4, 4), None, diag_ok=True)
    r = _matrix("R", r if R is None else R, (4, 4), None, diag_ok=True)
    return q, r, source


def convert_dt(model: LinearModel, dt: float) -> LinearModel:
    """The same model sampled every ``dt`` seconds with the twist held (module docstring).

    ``Q`` scales with the interval (a random walk's variance grows linearly), ``R`` does not
    (it is per measurement).

    Raises:
        ConfigError: the model has no ``dt``, or its augmented transition has no real matrix
            logarithm (an eigenvalue of ``A`` at zero or on the negative real axis).
    """
    if model.dt is None:
        raise ConfigError("model key 'dt': unknown, so the model cannot be converted to another interval")
    if not (math.isfinite(dt) and dt > 0.0):
        raise ConfigError(f"frame interval must be a positive number of seconds, got {dt!r}")
    ratio = dt / model.dt
    eig = np.linalg.eigvals(model.A)
    bad = [e for e in eig if abs(e) < 1e-9 or (abs(e.imag) < 1e-12 and e.real < 0.0)]
    if bad:
        raise ConfigError(
            f"model dt {model.dt:.6g} s cannot be converted to the log's frame interval {dt:.6g} s: "
            f"A has the eigenvalue {complex(bad[0]):.4g}, which no continuous system sampled with a "
            "hold produces",
            hint=f"identify a model at this rate (pvreplay identify --dt {dt:.6g})",
        )
    from pvreplay.pipeline.model_cache import converted

    A, B = converted(model.A, model.B, model.dt, dt, _converted)  # stored: no scipy import
    return LinearModel(
        A=A,
        B=B,
        input_frame=model.input_frame,
        dt=float(dt),
        Q=None if model.Q is None else model.Q * ratio,
        R=model.R,
        provenance={**model.provenance, "converted_from_dt": model.dt},
        rank=model.rank,
        dynamics=model.dynamics,
        Q_interaction=None if model.Q_interaction is None else model.Q_interaction * ratio,
    )


def _converted(A: np.ndarray, B: np.ndarray, dt_from: float, dt_to: float) -> tuple[np.ndarray, np.ndarray]:
    """``A``, ``B`` resampled from ``dt_from`` to ``dt_to`` through the augmented matrix logarithm."""
    from scipy.linalg import expm, logm

    m = np.eye(10)
    m[:4, :4], m[:4, 4:] = A, B
    with np.errstate(all="ignore"):
        log_m = logm(m)
    if not np.isfinite(log_m).all() or np.abs(np.imag(log_m)).max() > 1e-8 * max(1.0, np.abs(log_m).max()):
        raise ConfigError(
            f"model dt {dt_from:.6g} s cannot be converted to the log's frame interval {dt_to:.6g} s: "
            "the model's transition has no real matrix logarithm",
            hint=f"identify a model at this rate (pvreplay identify --dt {dt_to:.6g})",
        )
    out = expm(np.real(log_m) * (dt_to / dt_from))
    return out[:4, :4], out[:4, 4:]


def model_for_interval(model: LinearModel, frame_dt: float | None) -> tuple[LinearModel, str | None]:
    """``model`` checked against the log's frame interval: converted when more than 10 % apart.

    Returns the model to filter with and the warning to print (None when none is due).
    A model or a log without a known interval is used as it is.
    """
    if frame_dt is None or model.dt is None or not math.isfinite(frame_dt) or frame_dt <= 0.0:
        return model, None
    if abs(frame_dt - model.dt) <= DT_TOLERANCE * model.dt:
        return model, None
    converted = convert_dt(model, frame_dt)
    return converted, (
        f"the Kalman model's dt {model.dt * 1e3:.2f} ms differs from the log's frame interval "
        f"{frame_dt * 1e3:.2f} ms by more than {DT_TOLERANCE:.0%}: A and B were converted to the "
        "log's interval (matrix logarithm, zero-order hold)"
    )


class LineKalmanFilter:
    """Kalman filter of one edge line around filterpy's ``KalmanFilter`` (dim_x 4, dim_z 4, dim_u 6).

    ``Q``/``R`` default to the model's when it carries them, else to the authors' values.
    ``step(z_k, nu_k)`` predicts frame k from k-1 with ``nu_k-1``, the twist DMDc paired with
    that transition, and keeps ``nu_k`` for the next frame.

    The filter's matrices and state live in a ``_Matrices`` holder (filterpy's object only
    with ``filterpy_step=True``); the per-frame step applies filterpy's own predict and
    update equations to them (the same products in the same order,
    ``H = I`` being exact) without its per-call bookkeeping (input reshaping and checks, deep
    copies of ``z``, prior/posterior copies). The covariance and the gain do not depend on
    the data, only on the previous covariance and on whether the frame had a measurement,
    and with ``F``, ``Q``, ``R`` fixed for the filter's life the Riccati recursion settles on a
    few bitwise-repeating covariances within tens of frames; so the covariance step is
    memoised on the exact bytes of ``P`` (a hit returns what the products would give), and a
    settled frame costs the two state products only. Those are 4x4 and 4x6 matrix-vector
    products, for which a numpy call's fixed cost is several times the arithmetic: the fast
    path keeps the state as four floats and writes the products out in plain float
    arithmetic (the same sums, in an order that differs from BLAS's only by rounding).
    ``filterpy_step=True`` calls ``KalmanFilter.predict``/``update`` instead: the reference the
    fast path is tested against.
    """

    def __init__(
        self,
        model: LinearModel,
        Q: np.ndarray | None = None,
        R: np.ndarray | None = None,
        P0: np.ndarray | None = None,
        *,
        max_coast: int = 5,
        filterpy_step: bool = False,
    ) -> None:
        if max_coast < 0:
            raise ConfigError(f"kalman.max_coast: must be >= 0, got {max_coast}")
        self.model = model
        self.max_coast = int(max_coast)
        kf: Any = _filterpy_filter() if filterpy_step else _Matrices()
        kf.F = np.array(model.A)
        kf.B = np.array(model.B)
        kf.H = np.eye(4)
        q = Q if Q is not None else (model.Q if model.Q is not None else DEFAULT_Q)
        r = R if R is not None else (model.R if model.R is not None else DEFAULT_R)
        kf.Q = _matrix("Q", q, (4, 4), None, diag_ok=True).copy()
        kf.R = _matrix("R", r, (4, 4), None, diag_ok=True).copy()
        self.P0 = _matrix("P0", DEFAULT_P0 if P0 is None else P0, (4, 4), None, diag_ok=True)
        self._kf = kf
        self._I = np.eye(4)
        self.filterpy_step = filterpy_step
        self._steps: dict[tuple[bytes, bool], _CovStep] = {}
        self._F_rows: _Rows = tuple(tuple(row) for row in kf.F.tolist())
        self._B_rows: _Rows = tuple(tuple(row) for row in kf.B.tolist())
        self._x: _State = (0.0, 0.0, 0.0, 0.0)  # the fast path's state (filterpy's lives in kf.x)
        self._initialised = False
        self._coasted = 0
        self._nu_prev: tuple[float, ...] | None = None

    @property
    def initialised(self) -> bool:
        return self._initialised

    @property
    def coasted(self) -> int:
        """Frames predicted without a measurement since the last one."""
        return self._coasted

    @property
    def state(self) -> np.ndarray | None:
        """The state estimate ``(4,)`` (a copy); None before the first measurement and after a loss."""
        if not self._initialised:
            return None
        return self._kf.x[:, 0].copy() if self.filterpy_step else np.array(self._x)

    @property
    def covariance(self) -> np.ndarray | None:
        return self._kf.P.copy() if self._initialised else None

    def reset(self) -> None:
        """Forget the state: the next measurement re-initialises it."""
        self._initialised = False
        self._coasted = 0
        self._nu_prev = None

    def _initialise(self, z: _State) -> None:
        self._kf.x = np.array(z).reshape(4, 1)
        self._x = z
        self._kf.P = np.array(self.P0)
        self._initialised = True
        self._coasted = 0

    def step(self, measurement: Line | None, nu: np.ndarray | None) -> Line | None:
        """Predict with the previous frame's ``B nu`` then update with ``measurement``.

        ``nu`` is this frame's twist in the model's input frame (None, e.g. without odometry:
        the next prediction has no input term); it drives the prediction of the next frame.
        Without a measurement the filter predicts for at most ``max_coast`` frames, then
        reports None; the next measurement re-initialises the state from it with ``P0``.
        Returns the filtered line or None.
        """
        return self._step(measurement, twist_values(nu))

    def _step(self, measurement: Line | None, u_now: tuple[float, ...] | None) -> Line | None:
        """``step`` with the twist already as six finite floats (or None)."""
        z: _State = (0.0, 0.0, 0.0, 0.0)
        if measurement is not None:
            z = (measurement.vx, measurement.vy, measurement.x0, measurement.y0)
            if not math.isfinite(z[0] + z[1] + z[2] + z[3]):
                measurement = None
        u, self._nu_prev = self._nu_prev, u_now
        if not self._initialised:
            if measurement is None:
                self._nu_prev = None
                return None
            self._initialise(z)
            return measurement
        if measurement is None and self._coasted >= self.max_coast:
            self.reset()
            return None
        if self.filterpy_step:
            kf = self._kf
            kf.predict(u=None if u is None else np.array(u).reshape(6, 1))
            if measurement is not None:
                kf.update(np.array(z).reshape(4, 1))
            vx, vy, x0, y0 = kf.x[:, 0].tolist()
        else:
            step = self._covariance_step(measurement is not None)
            self._kf.P = step.P
            vx, vy, x0, y0 = self._x = _state_step(self._x, self._F_rows, self._B_rows, u, step.gain, z)
        self._coasted = self._coasted + 1 if measurement is None else 0
        if not math.isfinite(vx + vy + x0 + y0):
            self.reset()
            return None
        norm = math.hypot(vx, vy)  # Line.from_state on floats
        if norm > 0.0:
            vx, vy = vx / norm, vy / norm
        return Line(-vx, -vy, x0, y0) if vy < 0.0 else Line(vx, vy, x0, y0)

    def _covariance_step(self, measured: bool) -> _CovStep:
        """Gain (None without a measurement) and the new ``P``: filterpy's equations, memoised."""
        kf = self._kf
        key = (kf.P.tobytes(), measured)
        hit = self._steps.get(key)
        if hit is not None:
            return hit
        P = kf.F @ kf.P @ kf.F.T + kf.Q  # predict (fading memory 1)
        K = None
        if measured:  # update with H = I: S = P + R, K = P S^-1, Joseph form
            K = P @ np.linalg.inv(P + kf.R)
            I_KH = self._I - K
            P = I_KH @ P @ I_KH.T + K @ kf.R @ K.T
            K.setflags(write=False)
        P.setflags(write=False)
        if len(self._steps) >= _MEMO_SIZE:  # a covariance that never settles: start over
            self._steps.clear()
        step = _CovStep(K, P, None if K is None else tuple(tuple(row) for row in K.tolist()))
        self._steps[key] = step
        return step


_State = tuple[float, float, float, float]
_Rows = tuple[tuple[float, ...], ...]


@dataclass(frozen=True, slots=True)
class _CovStep:
    """One memoised covariance step: the gain (None: no measurement), the new ``P``, the gain's rows."""

    K: np.ndarray | None
    P: np.ndarray
    gain: _Rows | None


def twist_values(nu: np.ndarray | None) -> tuple[float, ...] | None:
    """The twist as six floats for the filter's input, None when absent or not finite."""
    if nu is None:
        return None
    u = tuple(np.asarray(nu, dtype=np.float64).reshape(6).tolist())
    return u if math.isfinite(sum(u)) else None


def _state_step(
    x: _State, F: _Rows, B: _Rows, u: tuple[float, ...] | None, K: _Rows | None, z: _State
) -> _State:
    """filterpy's state equations on floats: ``x = F x + B u``, then ``x = x + K (z - x)`` when ``K``."""
    x0, x1, x2, x3 = x
    if u is None:
        p = [a * x0 + b * x1 + c * x2 + d * x3 for a, b, c, d in F]
    else:
        u0, u1, u2, u3, u4, u5 = u
        p = [
            (a * x0 + b * x1 + c * x2 + d * x3) + (e * u0 + f * u1 + g * u2 + h * u3 + i * u4 + j * u5)
            for (a, b, c, d), (e, f, g, h, i, j) in zip(F, B, strict=True)
        ]
    p0, p1, p2, p3 = p
    if K is None:
        return p0, p1, p2, p3
    r0, r1, r2, r3 = z[0] - p0, z[1] - p1, z[2] - p2, z[3] - p3
    (a0, b0, c0, d0), (a1, b1, c1, d1), (a2, b2, c2, d2), (a3, b3, c3, d3) = K
    return (
        p0 + (a0 * r0 + b0 * r1 + c0 * r2 + d0 * r3),
        p1 + (a1 * r0 + b1 * r1 + c1 * r2 + d1 * r3),
        p2 + (a2 * r0 + b2 * r1 + c2 * r2 + d2 * r3),
        p3 + (a3 * r0 + b3 * r1 + c3 * r2 + d3 * r3),
    )


class TwinLineFilter:
    """The left and right edge filters, stepped together with the same twist."""

    def __init__(
        self,
        model: LinearModel,
        Q: np.ndarray | None = None,
        R: np.ndarray | None = None,
        P0: np.ndarray | None = None,
        *,
        max_coast: int = 5,
    ) -> None:
        self.left = LineKalmanFilter(model, Q, R, P0, max_coast=max_coast)
        self.right = LineKalmanFilter(model, Q, R, P0, max_coast=max_coast)

    def step(
        self, left: Line | None, right: Line | None, nu: np.ndarray | None
    ) -> tuple[Line | None, Line | None]:
        """Filter both lines; each side coasts and re-initialises on its own."""
        u = twist_values(nu)
        return self.left._step(left, u), self.right._step(right, u)

    def reset(self) -> None:
        self.left.reset()
        self.right.reset()
