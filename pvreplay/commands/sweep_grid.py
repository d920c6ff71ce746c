"""The sweep's grid file: configuration keys with value lists, or explicit combinations -> configurations.

A grid file names any key of ``pvreplay run --print-config`` with the list of values to try::

    servo.K = [[150, 0.5], [300, 0.8]]
    extract.line_fit = ["huber", "l1"]

    [[combination]]            # optional: explicit combinations, crossed with the keys above
    nmpc.solver = "ipopt"
    nmpc.N = 20

Every combination's ``Config`` is built (and so checked) before any log is opened, so an
unknown key or a bad value is one ``ConfigError`` naming the key and the grid file.

``stage_keys`` says which part of a configuration each stage reads, so the sweep can share a
stage's work among combinations that agree on everything it depends on: the reader
(``sync.*`` and the intrinsics preset ``camera.preset``) and the extractor (``extract.*``).
"""

from __future__ import annotations

import hashlib
import itertools
import logging
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pvreplay import config as mechanism
from pvreplay.errors import ConfigError
from pvreplay.settings.pipeline import Config, from_mapping

#: The table of explicit combinations in a grid file.
COMBINATION_TABLE = "combination"
#: The grid file's own key for the most combinations it may make (each one replays every log).
LIMIT_KEY = "max_combinations"
#: Its default: a grid over this is refused before any work (a typo can make a million).
MAX_COMBINATIONS = 10_000
#: From this many combinations on, checking them says so (and how far it got) on stderr.
ANNOUNCE_FROM = 500

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class Combination:
    """One point of the sweep: its name, the swept values (dotted key -> value) and the full config."""

    index: int
    values: dict[str, Any]
    config: Config

    @property
    def name(self) -> str:
        return f"c{self.index:03d}"


def _dotted(table: Mapping[str, Any], where: str) -> dict[str, Any]:
    """``{"servo": {"K": ...}}`` -> ``{"servo.K": ...}``; a key may be written quoted or bare."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        if isinstance(value, Mapping):
            for sub, v in _dotted(value, where).items():
                out[f"{key}.{sub}"] = v
        else:
            out[key] = value
    for key in out:
        if key.count(".") > 1:
            raise ConfigError(f"{key}: unknown configuration key (expected 'section.key')", path=where)
    return out


def read_grid(path: str | Path) -> tuple[dict[str, list[Any]], list[dict[str, Any]]]:
    """The swept keys with their value lists, and the explicit combinations, of a grid file.

    Raises:
        ConfigError: unreadable file, a key without a non-empty list, an empty grid, more
            combinations than ``max_combinations`` (default ``MAX_COMBINATIONS``).
    """
    where = str(Path(path))
    data = mechanism.read_toml(path)
    limit = data.pop(LIMIT_KEY, MAX_COMBINATIONS)
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
        raise ConfigError(f"{LIMIT_KEY}: expected a whole number >= 1, got {limit!r}", path=where)
    explicit = data.pop(COMBINATION_TABLE, [])
    if not isinstance(explicit, list) or not all(isinstance(c, Mapping) for c in explicit):
        raise ConfigError(f"{COMBINATION_TABLE}: expected tables ([[{COMBINATION_TABLE}]])", path=where)
    keys = _dotted(data, where)
    grid: dict[str, list[Any]] = {}
    for key, values in keys.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(
                f"{key}: expected a non-empty list of values to sweep, got {values!r}",
                path=where,
                hint=f"e.g. {key} = [a, b] (a list of lists for a vector key)",
            )
        grid[key] = values
    combos = [_dotted(c, where) for c in explicit]
    if not grid and not combos:
        raise ConfigError("the grid names no key and no combination", path=where)
    count = max(1, len(combos)) * math.prod(len(v) for v in grid.values())
    if count > limit:
        raise ConfigError(
            f"the grid makes {count:,} combinations, more than {LIMIT_KEY} = {limit:,}",
            path=where,
            hint=f"sweep fewer values, or raise the bound with a top-level {LIMIT_KEY} = N in the grid",
        )
    return grid, combos


def combinations(
    grid_path: str | Path,
    base: Mapping[str, Any] | None = None,
    *,
    preset: str | None = None,
    base_where: str | None = None,
) -> list[Combination]:
    """Every combination of the grid file, each as a checked ``Config`` on top of ``base``.

    ``base`` is the parsed ``--config`` file (``base_where`` its path) and ``preset`` the
    ``--preset``; a grid key ``preset`` sweeps the preset itself.

    Raises:
        ConfigError: naming the key and the grid file, before any work starts.
    """
    where = str(Path(grid_path))
    grid, explicit = read_grid(grid_path)
    base_data = dict(base or {})
    from_mapping(base_data, preset=preset, where=base_where)  # the base on its own, errors naming it
    keys = list(grid)
    product = [dict(zip(keys, values, strict=True)) for values in itertools.product(*grid.values())]
    points = [{**e, **p} for e in (explicit or [{}]) for p in product]
    out: list[Combination] = []
    seen: dict[str, int] = {}
    loud = len(points) >= ANNOUNCE_FROM
    step = max(1, len(points) // 10)
    t0 = time.perf_counter()
    for i, values in enumerate(points):
        if loud and i % step == 0:
            log.info("checking the grid's configurations: %d of %d", i, len(points), extra={"notice": True})
        cfg = _config(base_data, values, preset, where)
        text = hashlib.sha256(cfg.to_toml().encode()).hexdigest()  # a digest: 10,000 texts add up
        if text in seen:
            raise ConfigError(
                f"combinations {seen[text]} and {i} are the same configuration ({_describe(values)})",
                path=where,
            )
        seen[text] = i
        out.append(Combination(index=i, values=values, config=cfg))
    log.info("%d combinations checked in %.1f s", len(out), time.perf_counter() - t0)
    return out


def _config(base: Mapping[str, Any], values: Mapping[str, Any], preset: str | None, where: str) -> Config:
    chosen = values.get("preset", preset)
    data = {k: dict(v) if isinstance(v, Mapping) else v for k, v in base.items()}
    tables = mechanism.sections(Config)
    for key, value in values.items():
        if key == "preset":
            continue
        name, _, sub = key.partition(".")
        if name not in tables or not sub:
            raise ConfigError(
                f"{key}: unknown configuration key", path=where, hint=f"sections: {', '.join(tables)}"
            )
        mechanism.set_dotted(data, key, value)
    try:
        return from_mapping(data, preset=chosen, where=where)
    except ConfigError as exc:
        raise ConfigError(exc.message, path=where, hint=exc.hint) from None


def _describe(values: Mapping[str, Any]) -> str:
    return ", ".join(f"{k} = {mechanism.toml_value(v)}" for k, v in values.items()) or "the base"


def swept_keys(combos: list[Combination]) -> list[str]:
    """The dotted keys that are set in some combination, in first-seen order."""
    return list(dict.fromkeys(k for c in combos for k in c.values))


def value_text(value: Any) -> str:
    """A swept value as one cell (TOML syntax: ``[150, 0.5]``, ``"huber"`` without quotes)."""
    return value if isinstance(value, str) else mechanism.toml_value(value)


def stage_keys(cfg: Config) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
    """``(reader key, extractor key)``: configurations equal in a key share that stage's work.

    The reader depends on ``sync.*`` and on the intrinsics preset (a frame without camera
    info gets it); the extractor on ``extract.*`` only. Everything else (``kalman``,
    ``features``, ``servo``, ``nmpc``, ``camera`` extrinsics, ``divergence``) is downstream
    and runs per combination.
    """
    values = mechanism.to_dict(cfg)
    reader = (tuple(mechanism.flatten(values["sync"])), cfg.camera.preset)
    return reader, tuple(mechanism.flatten(values["extract"]))
