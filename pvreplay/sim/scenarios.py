"""Scenarios of a closed-loop sweep: a TOML of ``[[scenario]]`` tables -> one ``SimConfig`` per flight.

A scenario is the situation a tuning must cope with, not the tuning itself::

    [[scenario]]
    name = "gusty-offset"          # optional; s0, s1, ... by default
    lateral_offset_m = 0.5         # where the closed loop starts (flight.*)
    yaw_offset_deg = 10.0
    height_over_array_m = 2.6
    start_along_m = 3.0
    eta_zd = 3.0                   # the task: pipeline servo.eta_zd, servo.vx_max
    vx_max = 1.0
    duration_s = 10.0
    fps = 30
    seeds = [1, 2, 3]              # one flight per seed (scene, noise, gusts, drops)
    [scenario.scene]               # any [scene] key of simulate
    tilt_deg = 5.0
    [scenario.disturbance]         # any [disturbance] key of simulate
    wind_mps = [2.0, 1.0, 0.0]
    turbulence = "light"

Keys left out keep the base simulation's value (``--sim-config``, else simulate's defaults with
``flight.mode = "closed-loop"``). Every key goes through ``pvreplay.config``: named, typed and
bounded, an error naming ``scenario[i].key`` and the file.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pvreplay import config as mechanism
from pvreplay.config import build_section, check, choice, num, text
from pvreplay.errors import ConfigError
from pvreplay.settings.simulate import FPS_CHOICES, DisturbanceConfig, SceneConfig, SimConfig, from_dict

TABLE = "scenario"
#: Most seeds a scenario may list (each is a flight per combination).
MAX_SEEDS = 1000
_SEED = num(0, 2**63 - 1, integer=True)
#: Scenario key -> the simulate key it sets (``pipeline.*`` ones are the pipeline's task).
FLIGHT_KEYS: dict[str, str] = {
    "lateral_offset_m": "flight.lateral_offset_m",
    "yaw_offset_deg": "flight.yaw_offset_deg",
    "height_over_array_m": "flight.height_over_array_m",
    "start_along_m": "flight.start_along_m",
    "duration_s": "flight.duration_s",
    "fps": "flight.fps",
    "controller": "flight.controller",
    "eta_zd": "pipeline.servo.eta_zd",
    "vx_max": "pipeline.servo.vx_max",
}


@dataclass(frozen=True, slots=True)
class ScenarioSpec:
    """The keys of one ``[[scenario]]`` table (None: the base simulation's value)."""

    name: str | None = field(default=None, metadata=text(optional=True))
    lateral_offset_m: float | None = field(default=None, metadata=num(-100, 100, optional=True))
    yaw_offset_deg: float | None = field(default=None, metadata=num(-180, 180, optional=True))
    height_over_array_m: float | None = field(default=None, metadata=num(0, 100, lo_open=True, optional=True))
    start_along_m: float | None = field(default=None, metadata=num(-10_000, 10_000, optional=True))
    duration_s: float | None = field(default=None, metadata=num(0, 3600, lo_open=True, optional=True))
    fps: int | None = field(default=None, metadata={**choice(*FPS_CHOICES), "optional": True})
    controller: str | None = field(default=None, metadata={**choice("vs-nmpc", "vs"), "optional": True})
    eta_zd: float | None = field(default=None, metadata=num(0, 65.535, lo_open=True, optional=True))
    vx_max: float | None = field(default=None, metadata=num(0, 20, optional=True))


@dataclass(frozen=True, slots=True)
class Scenario:
    """One checked scenario: its name, the simulate keys it sets, its seeds and its tables."""

    index: int
    name: str
    settings: tuple[tuple[str, Any], ...]
    seeds: tuple[int, ...]
    scene: tuple[tuple[str, Any], ...] = ()
    disturbance: tuple[tuple[str, Any], ...] = ()

    def sim_config(self, base: Mapping[str, Any], seed: int, pipeline: Mapping[str, Any]) -> SimConfig:
        """The flight of this scenario for ``seed`` with the combination's ``pipeline`` keys on top.

        ``base`` is a parsed simulate TOML (or ``{}``); ``pipeline`` dotted ``pvreplay run``
        keys (``servo.K``): the grid's, which beat the scenario's ``eta_zd`` and ``vx_max``.
        """
        data = copy.deepcopy(dict(base))
        data.setdefault("flight", {})["mode"] = "closed-loop"
        data["seed"] = seed
        for key, value in self.settings:
            mechanism.set_dotted(data, key, value, depth=3)
        for table, values in (("scene", self.scene), ("disturbance", self.disturbance)):
            for key, value in values:
                data.setdefault(table, {})[key] = value
        for key, value in pipeline.items():
            mechanism.set_dotted(data, f"pipeline.{key}", value, depth=3)
        return from_dict(data)


def _seeds(value: Any, key: str, where: str) -> tuple[int, ...]:
    if not isinstance(value, list) or not value or len(value) > MAX_SEEDS:
        raise ConfigError(f"{key}: expected a list of 1 to {MAX_SEEDS} seeds, got {value!r}", path=where)
    seeds = tuple(check(f"{key}[{i}]", v, _SEED, where) for i, v in enumerate(value))
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"{key}: a seed is listed twice: {list(seeds)}", path=where)
    return seeds


def scenario_from_table(index: int, table: Any, where: str) -> Scenario:
    """One checked ``[[scenario]]`` table: its ``ScenarioSpec`` keys, seeds, scene and disturbance."""
    prefix = f"{TABLE}[{index}]"
    if not isinstance(table, Mapping):
        raise ConfigError(f"{prefix}: expected a table ([[{TABLE}]]), got {table!r}", path=where)
    rest = dict(table)
    seeds = _seeds(rest.pop("seeds", [0]), f"{prefix}.seeds", where)
    scene = build_section(SceneConfig, f"{prefix}.scene", rest.pop("scene", {}), where)
    dist = build_section(DisturbanceConfig, f"{prefix}.disturbance", rest.pop("disturbance", {}), where)
    spec = build_section(ScenarioSpec, prefix, rest, where)
    raw_scene, raw_dist = dict(table.get("scene", {})), dict(table.get("disturbance", {}))
    settings = tuple((FLIGHT_KEYS[k], getattr(spec, k)) for k in FLIGHT_KEYS if getattr(spec, k) is not None)
    return Scenario(
        index=index,
        name=spec.name or f"s{index}",
        settings=settings,
        seeds=seeds,
        scene=tuple((k, getattr(scene, k)) for k in raw_scene),
        disturbance=tuple((k, getattr(dist, k)) for k in raw_dist),
    )


def load_scenarios(path: str | Path, base: Mapping[str, Any] | None = None) -> list[Scenario]:
    """Every scenario of a TOML file, each flight's ``SimConfig`` built once (so checked) before any flies.

    Raises:
        ConfigError: an unreadable file, no ``[[scenario]]``, an unknown or bad key (naming
            ``scenario[i].key`` and the file), two scenarios with one name.
    """
    where = str(Path(path))
    data = mechanism.read_toml(path)
    extra = [k for k in data if k != TABLE]
    if extra:
        raise ConfigError(f"{extra[0]}: unknown key (a scenario file holds [[{TABLE}]] tables)", path=where)
    tables = data.get(TABLE)
    if not isinstance(tables, list) or not tables:
        raise ConfigError(f"no [[{TABLE}]] table", path=where, hint=f"see {__name__}")
    out = [scenario_from_table(i, t, where) for i, t in enumerate(tables)]
    names = [s.name for s in out]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise ConfigError(f"two scenarios are named {dup!r}", path=where)
    for s in out:
        try:
            s.sim_config(base or {}, s.seeds[0], {})
        except ConfigError as exc:
            raise ConfigError(
                f"{TABLE}[{s.index}] ({s.name}): {exc.message}", path=where, hint=exc.hint
            ) from None
    return out
