"""Velocity references for the two open-loop flight modes: a manual pilot and a CSV script.

The manual pilot reproduces the paper's identification flight: a person flying over the
array, varying forward, lateral and vertical speed, altitude and yaw, while keeping the
array in view. It is a feedback policy on the true pose (the pilot sees the drone) plus
seeded excitation (a multisine for broad spectrum and held "stick" steps, like a
pilot's inputs), so every input of the dynamics and every image feature is excited.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Protocol

import numpy as np

from pvreplay.errors import ConfigError
from pvreplay.settings.simulate import FlightConfig
from pvreplay.sim.scene import Scene
from pvreplay.special_files import is_special_file

COLUMNS = ("t_s", "u", "v", "w", "r")
"""Columns of a scripted trajectory CSV: time (s) and the references u, v, w (m/s), r (rad/s)."""


class Pilot(Protocol):
    """Anything that gives the velocity reference ``[u, v, w, r]`` at time ``t_s`` for a state."""

    def reference(self, t_s: float, state: np.ndarray) -> np.ndarray: ...


def _excitation(rng: np.random.Generator, duration_s: float, hz: float) -> np.ndarray:
    """One excitation signal in about [-1, 1] sampled at ``hz``: multisine plus smoothed steps."""
    n = math.ceil(duration_s * hz) + 2
    t = np.arange(n) / hz
    freqs = rng.uniform(0.03, 0.6, size=6)
    phases = rng.uniform(0, 2 * math.pi, size=6)
    multi = np.sin(2 * math.pi * freqs[:, None] * t[None, :] + phases[:, None]).sum(axis=0) / math.sqrt(3.0)
    steps = np.empty(n)
    i = 0
    while i < n:
        hold = int(rng.uniform(1.0, 4.0) * hz)
        steps[i : i + hold] = rng.uniform(-1.0, 1.0) if rng.random() > 0.25 else 0.0
        i += hold
    alpha = 1.0 - math.exp(-1.0 / (0.4 * hz))  # stick moved over ~0.4 s, not instantly
    smooth = np.empty(n)
    acc = 0.0
    for k in range(n):
        acc += alpha * (steps[k] - acc)
        smooth[k] = acc
    return np.clip(0.45 * multi + 0.6 * smooth, -1.0, 1.0)


class ManualPilot:
    """Pilot-like excitation flight over the primary array, back and forth along it."""

    def __init__(self, cfg: FlightConfig, scene: Scene, seed: int, hz: float = 50.0) -> None:
        self.cfg = cfg
        self.scene = scene
        self.hz = hz
        rng = np.random.default_rng([seed, 0x91107])
        self._sig = np.stack([_excitation(rng, cfg.duration_s, hz) for _ in range(7)])
        self._direction = 1.0

    def _e(self, i: int, t_s: float) -> float:
        k = min(int(t_s * self.hz), self._sig.shape[1] - 1)
        return float(self._sig[i, k])

    def reference(self, t_s: float, state: np.ndarray) -> np.ndarray:
        c = self.cfg
        strip, s_along, l_across = self.scene.nearest_primary(state[:2])
        total = sum(st.length for st in self.scene.primary())
        start = sum(st.length for st in self.scene.primary()[: self.scene.primary().index(strip)])
        pos = start + s_along
        margin = min(6.0, 0.25 * total)
        if pos > total - margin:
            self._direction = -1.0
        elif pos < margin:
            self._direction = 1.0
        # along/across the array, then rotated into the body frame by the yaw error
        v_along = self._direction * c.manual_forward_mps * (1.0 + 0.6 * self._e(0, t_s))
        lat_target = 0.35 * self._e(1, t_s)
        v_across = 0.8 * (lat_target - l_across) + 0.5 * c.manual_lateral_mps * self._e(2, t_s)
        yaw_err = math.remainder(float(state[3]) - strip.heading, 2 * math.pi)
        cy, sy = math.cos(yaw_err), math.sin(yaw_err)
        u = cy * v_along + sy * v_across
        v = -sy * v_along + cy * v_across
        h_target = np.clip(c.height_over_array_m + 0.7 * self._e(3, t_s), 2.0, 4.2)
        h = float(state[2]) - strip.height
        w = 0.8 * (h_target - h) + 0.5 * c.manual_vertical_mps * self._e(4, t_s)
        yaw_target = 0.3 * self._e(5, t_s)
        r = 1.0 * (yaw_target - yaw_err) + 0.5 * c.manual_yaw_rate_rps * self._e(6, t_s)
        lim = (
            2.0 * c.manual_forward_mps + 0.2,
            2.0 * c.manual_lateral_mps,
            2.0 * c.manual_vertical_mps,
            2.0 * c.manual_yaw_rate_rps,
        )
        return np.clip([u, v, w, r], [-x for x in lim], lim)


class ScriptedPilot:
    """Velocity references from a CSV (``t_s,u,v,w,r``), each row held until the next one."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.t, self.refs = read_trajectory(self.path)

    def reference(self, t_s: float, state: np.ndarray) -> np.ndarray:
        del state
        i = int(np.searchsorted(self.t, t_s + 1e-9, side="right")) - 1
        return self.refs[i] if i >= 0 else np.zeros(4)


def read_trajectory(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Parse and check a trajectory CSV; errors name the file and the line."""
    if is_special_file(path):
        raise ConfigError("trajectory CSV: not a regular file (a FIFO, socket or device)", path=path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise ConfigError("trajectory CSV not found", path=path) from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read the trajectory CSV: {exc}", path=path) from exc
    lines = (line for line in text.splitlines() if not line.lstrip().startswith("#"))
    rows = [r for r in csv.reader(lines) if r]
    if not rows:
        raise ConfigError("trajectory CSV is empty", path=path, hint=f"header {','.join(COLUMNS)}")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise ConfigError(
            f"trajectory CSV lacks column(s) {', '.join(missing)}",
            path=path,
            hint=f"header must name {','.join(COLUMNS)}",
        )
    cols = [header.index(c) for c in COLUMNS]
    values = []
    for n, row in enumerate(rows[1:], start=2):
        try:
            vals = [float(row[i]) for i in cols]
        except (IndexError, ValueError):
            raise ConfigError(
                f"line {n}: expected numbers in {','.join(COLUMNS)}, got {','.join(row)}", path=path
            ) from None
        if not all(math.isfinite(v) for v in vals):
            raise ConfigError(f"line {n}: values must be finite", path=path)
        values.append(vals)
    if not values:
        raise ConfigError("trajectory CSV has a header but no rows", path=path)
    arr = np.array(values)
    if np.any(np.diff(arr[:, 0]) <= 0):
        raise ConfigError("trajectory CSV: t_s must be strictly increasing", path=path)
    return arr[:, 0], arr[:, 1:]


def make_pilot(cfg: FlightConfig, scene: Scene, seed: int) -> Pilot:
    """The pilot of ``cfg.mode`` (open-loop modes only: in a closed loop the pipeline flies)."""
    if cfg.mode == "closed-loop":
        raise ConfigError("flight.mode = closed-loop has no pilot: the pipeline flies (see sim.closed_loop)")
    if cfg.mode == "manual":
        return ManualPilot(cfg, scene, seed)
    if cfg.trajectory is None:
        raise ConfigError("flight.mode = scripted needs flight.trajectory")
    return ScriptedPilot(cfg.trajectory)


def initial_state(cfg: FlightConfig, scene: Scene) -> np.ndarray:
    """Start over the primary array: ``start_along_m`` from its start, offset and turned as configured."""
    strip = scene.primary()[0]
    across = np.array([-math.sin(strip.heading), math.cos(strip.heading)])
    xy = np.asarray(strip.origin) + cfg.start_along_m * strip.e_s[:2] + cfg.lateral_offset_m * across
    z = strip.height + cfg.height_over_array_m
    psi = math.remainder(strip.heading + math.radians(cfg.yaw_offset_deg), 2 * math.pi)
    return np.array([xy[0], xy[1], z, psi, 0.0, 0.0, 0.0, 0.0])
