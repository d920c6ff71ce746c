"""Every setting of ``pvreplay identify`` and the names of what it fits (states, twist inputs, columns)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from pvreplay.errors import InputError

STATE_NAMES: tuple[str, ...] = ("vx", "vy", "x0", "y0")
TWIST_NAMES: tuple[str, ...] = ("vx", "vy", "vz", "wx", "wy", "wz")
LINE_COLUMNS: dict[str, tuple[str, ...]] = {
    "left": tuple(f"l_{n}" for n in STATE_NAMES),
    "right": tuple(f"r_{n}" for n in STATE_NAMES),
}

TWIST_COLUMNS: tuple[str, ...] = tuple(f"tw_{n}" for n in TWIST_NAMES)
#: Frame statuses whose twist or timing cannot be trusted (the frame splits the data).
BAD_STATUSES: frozenset[str] = frozenset({"decode_error", "time_backwards", "nan_odom", "no_odom"})
#: Frame issue tags (``Frame.issues``) with the same meaning, for logs.
BAD_ISSUES: tuple[str, ...] = ("decode_error", "time_backwards", "nan_odom")


class ColumnsError(InputError):
    """A ``frames.csv`` lacks the columns identification needs."""


@dataclass(frozen=True, slots=True)
class IdentifyOptions:
    """Every setting of ``pvreplay identify`` (the CLI flags), checked in ``__post_init__``.

    Attributes:
        input_frame: frame of the twist inputs of the fitted model (``camera`` or ``body``).
        inputs: twist components to identify B for (None: all six); the others get zero
            columns in B and are reported as not identified.
        per_line: one model per edge line instead of one for both.
        rank, ridge: DMDc truncation rank and Tikhonov regularisation.
        dt: resample each segment to this uniform step (s); None: keep the frames.
        gap_factor: an interval longer than this many median intervals splits the data.
        train_fraction: time-ordered share of each input's pairs used for fitting.
        horizon: steps of the multi-step validation.
        estimate_noise: estimate the Kalman noise Q and R and write them into the model.
        dynamics: also fit X1..X19; dynamics_only: fit only those (no line model).
        cmd_topic, odom_topic, color_topic, depth_topic: topic overrides for logs.
        csv_twist_frame: frame of a CSV's ``tw_*`` (None: from ``summary.json`` beside it, else camera).
        savgol_window, savgol_order: the derivative filter of ``dynamics``.
        offset_a, offset_b: known body-frame offsets from the centre of mass (m).
        cmd_max_age_s: a held command older than this splits the dynamics data.
        plots: write the figures.
        progress: show a progress bar while the extractor runs (the CLI: on a terminal).
    """

    input_frame: str = "camera"
    inputs: tuple[str, ...] | None = None
    per_line: bool = False
    rank: int | None = None
    ridge: float = 0.0
    dt: float | None = None
    gap_factor: float = 1.5
    train_fraction: float = 0.8
    horizon: int = 30
    estimate_noise: bool = True
    dynamics: bool = False
    dynamics_only: bool = False
    cmd_topic: str | None = None
    odom_topic: str | None = None
    color_topic: str | None = None
    depth_topic: str | None = None
    csv_twist_frame: str | None = None
    savgol_window: int = 11
    savgol_order: int = 3
    offset_a: float = 0.0
    offset_b: float = 0.0
    cmd_max_age_s: float = 0.5
    plots: bool = True
    progress: bool = False

    def __post_init__(self) -> None:
        if self.input_frame not in ("camera", "body"):
            raise InputError(f"--input-frame must be camera or body, got {self.input_frame!r}")
        if self.csv_twist_frame not in (None, "camera", "body"):
            raise InputError(f"--csv-twist-frame must be camera or body, got {self.csv_twist_frame!r}")
        if self.inputs is not None:
            bad = [n for n in self.inputs if n not in TWIST_NAMES]
            if bad or not self.inputs or len(set(self.inputs)) != len(self.inputs):
                raise InputError(
                    f"--inputs: expected distinct names among {', '.join(TWIST_NAMES)}, "
                    f"got {','.join(self.inputs)}"
                )
        if not 0.0 < self.train_fraction < 1.0:
            raise InputError(f"--train-fraction must be in (0, 1), got {self.train_fraction}")
        if self.horizon < 1:
            raise InputError(f"--horizon must be >= 1, got {self.horizon}")
        if self.dt is not None and not (math.isfinite(self.dt) and self.dt > 0):
            raise InputError(f"--dt must be a positive number of seconds, got {self.dt}")
        if not self.gap_factor > 1.0:
            raise InputError(f"gap factor must be > 1, got {self.gap_factor}")
        if self.rank is not None and self.rank < 1:
            raise InputError(f"--rank must be >= 1, got {self.rank}")
        if not self.ridge >= 0:
            raise InputError(f"--ridge must be >= 0, got {self.ridge}")

    @property
    def input_indices(self) -> list[int]:
        names = TWIST_NAMES if self.inputs is None else self.inputs
        return sorted(TWIST_NAMES.index(n) for n in names)

    @property
    def fit_lines(self) -> bool:
        return not self.dynamics_only

    @property
    def fit_dynamics(self) -> bool:
        return self.dynamics or self.dynamics_only
