"""``Config.to_mapping`` is the mapping its TOML text parses to: the API needs no TOML round trip."""

from __future__ import annotations

import math
import tomllib

import pytest

from pvreplay.settings.pipeline import from_mapping, load_config


@pytest.mark.parametrize("preset", ["real", "sim"])
def test_the_mapping_builds_the_configuration_its_toml_builds(preset: str) -> None:
    cfg = load_config(
        preset=preset,
        overrides={"kalman.Q": (1.0, 2.0, 3.0, 4.0), "nmpc.solver": "ipopt", "servo.eta_zd": 3},
    )
    data = cfg.to_mapping()
    assert "Q" in data["kalman"] and "R" not in data["kalman"]  # unset keys left out, as in the TOML
    again = from_mapping(data, where=cfg.source)
    assert again == from_mapping(tomllib.loads(cfg.to_toml()), where=cfg.source) == cfg
    assert again.to_toml() == cfg.to_toml()


def test_infinite_bounds_stay_infinite() -> None:
    """The NMPC's state bounds hold -inf/inf: the mapping keeps them as floats, not strings."""
    cfg = load_config(preset="real")
    infinite = [
        (name, key)
        for name, table in cfg.to_mapping().items()
        if isinstance(table, dict)
        for key, value in table.items()
        if isinstance(value, tuple) and any(isinstance(v, float) and math.isinf(v) for v in value)
    ]
    assert infinite
    assert from_mapping(cfg.to_mapping()) == cfg
