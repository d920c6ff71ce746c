"""The visual-servoing law with null-space projection (paper Algorithm 1, eqs. 6-7; DESIGN step 6).

``nu_c = J_dag (xi_d_dot + K xi_tilde) + (I - J_dag J) nu_d`` with the W-weighted
pseudo-inverse ``J_dag = W^-1 J^T (J W^-1 J^T)^-1``. ``J`` is 2x6, so the only inverse is
of a 2x2 matrix; it is written out by hand (and ``W^-1`` is a vector when ``W`` is
diagonal, as in Table 2), and the scalar parts (``nu_d``, the 2x2) stay plain floats, so a
call is a few small numpy products.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pvreplay.errors import ConfigError

_ZERO2 = np.zeros(2)
_ZERO2.setflags(write=False)
#: Relative threshold on ``det(J W^-1 J^T)`` below which the task is treated as singular.
SINGULAR_RCOND = 1e-12


def _as_matrix(name: str, value: object, n: int) -> np.ndarray:
    a = np.array(value, dtype=np.float64)
    if a.ndim == 1:
        a = np.diag(a)
    if a.shape != (n, n) or not np.isfinite(a).all():
        raise ConfigError(
            f"servo.{name}: expected a finite {n}x{n} matrix or {n} diagonal values, got {a.shape}"
        )
    if not np.allclose(a, a.T) or np.linalg.eigvalsh(a).min() <= 0.0:
        raise ConfigError(f"servo.{name}: must be symmetric positive definite")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class ServoParams:
    """Gains of the law; defaults are the paper's Table 2 (simulation: ``vx_max`` 1 m/s)."""

    K: np.ndarray = field(default_factory=lambda: np.diag([150.0, 0.5]))
    W: np.ndarray = field(default_factory=lambda: np.diag([1.0, 1.0, 1.0, 50.0, 50.0, 1.0]))
    k1: float = 10.0
    k2: float = 10.0
    vx_max: float = 1.0
    eta_zd: float = 3.0
    eta_zd_dot: float = 0.0
    #: ``paper`` (eq. 7's ``nu_d``) or ``authors`` (their null-space vector, ``servo_authors``).
    law: str = "paper"
    #: Gain of the authors' vertical term on the width error in pixels (m/s per px).
    lambda7: float = 0.0025
    #: ``diag(W)^-1`` when ``W`` is diagonal (fast path), else None.
    w_inv: np.ndarray | None = field(init=False, repr=False)
    #: ``W^-1`` in full, for the general path.
    W_inv: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        K = _as_matrix("K", self.K, 2)
        W = _as_matrix("W", self.W, 6)
        for name in ("k1", "k2", "vx_max", "eta_zd", "eta_zd_dot"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"servo.{name}: must be finite")
        if self.k1 < 0.0 or self.k2 < 0.0:
            raise ConfigError("servo.k1/k2: must be >= 0")
        if self.law not in ("paper", "authors"):
            raise ConfigError(f"servo.law: expected 'paper' or 'authors', got {self.law!r}")
        if not (math.isfinite(self.lambda7) and self.lambda7 >= 0.0):
            raise ConfigError("servo.lambda7: must be finite and >= 0")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "W", W)
        diagonal = np.count_nonzero(W - np.diag(np.diag(W))) == 0
        w_inv = 1.0 / np.diag(W) if diagonal else None
        W_inv = np.diag(w_inv) if w_inv is not None else np.linalg.inv(W)
        if w_inv is not None:
            w_inv.setflags(write=False)
        W_inv.setflags(write=False)
        object.__setattr__(self, "w_inv", w_inv)
        object.__setattr__(self, "W_inv", W_inv)


SERVO_PRESETS: dict[str, ServoParams] = {"sim": ServoParams(vx_max=1.0), "real": ServoParams(vx_max=0.5)}


def servo_preset(name: str) -> ServoParams:
    """Table 2 gains with the forward speed of the simulated (1 m/s) or real (0.5 m/s) flights."""
    try:
        return SERVO_PRESETS[name]
    except KeyError:
        raise ConfigError(f"servo preset: unknown name {name!r}", hint="choose 'sim' or 'real'") from None


@dataclass(frozen=True, slots=True, eq=False)
class ServoOutput:
    """Result of one call; ``singular`` flags a task without a usable Jacobian.

    When ``singular`` is True (``J W^-1 J^T`` not invertible, or non-finite inputs, e.g. no
    features) the law is undefined: ``nu_c`` is zero (the pipeline's command when features
    are lost) and ``J_dag`` is zero; ``nu_d`` is still reported.
    """

    nu_c: np.ndarray
    nu_d: np.ndarray
    J_dag: np.ndarray
    singular: bool = False


def desired_twist(
    xi_tilde: np.ndarray | tuple[float, float], eta_z: float, params: ServoParams
) -> np.ndarray:
    """Eq. 7: ``nu_d = [vx_max / (1 + k1 |xi_tilde|), 0, eta_zd_dot + k2 tanh(eta_zd - eta_z), 0, 0, 0]``."""
    return np.array(_desired(float(xi_tilde[0]), float(xi_tilde[1]), eta_z, params))


def _desired(e0: float, e1: float, eta_z: float, params: ServoParams) -> list[float]:
    vxd = params.vx_max / (1.0 + params.k1 * math.sqrt(e0 * e0 + e1 * e1))
    vzd = params.eta_zd_dot + params.k2 * math.tanh(params.eta_zd - eta_z)
    return [vxd, 0.0, vzd, 0.0, 0.0, 0.0]


def weighted_pseudoinverse(J: np.ndarray, params: ServoParams) -> np.ndarray | None:
    """``W^-1 J^T (J W^-1 J^T)^-1`` (6x2), or None when ``J W^-1 J^T`` is singular.

    The 2x2 ``J W^-1 J^T`` is one product and its inverse is written out, so the call is a
    few numpy operations on 2x6 arrays.
    """
    # np.dot rather than @ throughout: on 2x6 arrays matmul's per-call cost is most of the product
    JWi = J * params.w_inv if params.w_inv is not None else np.dot(J, params.W_inv)
    (a, b), (c, d) = np.dot(JWi, J.T).tolist()
    det = a * d - b * c
    scale = abs(a * d) + abs(b * c)
    if not (math.isfinite(det) and scale > 0.0 and abs(det) > SINGULAR_RCOND * scale):
        return None
    return np.dot(JWi.T, np.array([[d / det, -b / det], [-c / det, a / det]]))


def servo_law(
    J: np.ndarray,
    xi_tilde: np.ndarray | tuple[float, float],
    eta_z: float,
    params: ServoParams,
    xi_d_dot: np.ndarray = _ZERO2,
) -> ServoOutput:
    """Body-frame command ``nu_c`` (6,) of eq. 6 for the task Jacobian ``J`` (2x6) and error ``xi_tilde``.

    ``J`` maps the body twist to the feature rates (``features.task_jacobian``, DESIGN's
    ``J_l J_f T^-1``); the first term imposes ``J nu_c = xi_d_dot + K xi_tilde``, the
    null-space term realises ``nu_d`` (forward speed, height) as far as it does not disturb
    the task. Never raises on singular input: see :class:`ServoOutput`.
    """
    e0, e1 = float(xi_tilde[0]), float(xi_tilde[1])
    desired = _desired(e0, e1, eta_z, params)
    nu_d = np.array(desired)
    if not math.isfinite(desired[0] + desired[2]):
        return ServoOutput(np.zeros(6), nu_d, np.zeros((6, 2)), singular=True)
    J_dag = weighted_pseudoinverse(J, params)
    if J_dag is None:
        return ServoOutput(np.zeros(6), nu_d, np.zeros((6, 2)), singular=True)
    task = xi_d_dot + np.dot(params.K, np.array([e0, e1]))
    nu_c = np.dot(J_dag, task - np.dot(J, nu_d)) + nu_d
    return ServoOutput(nu_c, nu_d, J_dag)
