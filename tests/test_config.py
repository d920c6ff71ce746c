"""The run schema (``settings/pipeline.py``) on ``config.py``: Table 2, presets, TOML, precedence, errors."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import pytest

from pvreplay.errors import ConfigError
from pvreplay.settings.pipeline import Config, from_mapping, load_config
from pvreplay.settings.simulate import SimConfig
from tests.conftest import run_cli


def test_defaults_are_table_2_and_design() -> None:
    c = load_config()
    assert c.preset == "real"
    assert c.servo.K == (150.0, 0.5)
    assert c.servo.W == (1.0, 1.0, 1.0, 50.0, 50.0, 1.0)
    assert (c.servo.k1, c.servo.k2, c.servo.eta_zd, c.servo.vx_max) == (10.0, 10.0, 3.0, 0.5)
    assert (c.features.r_d, c.features.theta_d) == (0.0, 0.0)
    assert (c.nmpc.N, c.nmpc.dt, c.nmpc.solver) == (10, 0.05, "rti")
    assert c.nmpc.Q == (1.0,) * 4 and c.nmpc.R == (1.4,) * 4
    assert c.nmpc.u_max == (2.0, 2.0, 2.0, 1.5)
    assert c.nmpc.x_min == (-math.inf, -math.inf, 0.0, -math.pi, -2.0, -2.0, -2.0, -1.5)
    assert c.nmpc.x_max == (math.inf, math.inf, 4.5, math.pi, 2.0, 2.0, 2.0, 1.5)
    assert (c.extract.v_min, c.extract.s_max, c.extract.area_min) == (250, 100, 800.0)
    assert (c.features.depth_mode, c.features.height_source, c.features.array_width_m) == (
        "measured",
        "depth",
        2.0,
    )
    assert c.camera.t_bc == (0.11, 0.0325, -0.03)
    assert c.sync.depth_slop_ms == 20.0
    # the pipeline objects build from it
    assert c.nmpc.params().x_max[2] == 4.5
    assert c.servo.params().W[3, 3] == 50.0
    assert c.extract.params().v_min == 250


def test_sim_preset_changes_thresholds_and_speed() -> None:
    c = load_config(preset="sim")
    assert (c.extract.v_min, c.extract.s_max, c.extract.area_min, c.servo.vx_max) == (200, 30, 40.0, 1.0)
    assert c.servo.K == (150.0, 0.5)


def test_toml_file_cli_precedence(tmp_path: Path) -> None:
    p = tmp_path / "c.toml"
    p.write_text(
        'preset = "sim"\n[servo]\nK = [300, 0.8]\nvx_max = 0.7\n[nmpc]\nsolver = "ipopt"\n'
        "[camera]\nR_bc = [[0, -1, 0], [-1, 0, 0], [0, 0, -1]]\n"
    )
    c = load_config(p)
    assert c.preset == "sim" and c.extract.v_min == 200
    assert c.servo.K == (300.0, 0.8) and c.servo.vx_max == 0.7  # the file beats the preset
    assert c.nmpc.solver == "ipopt" and c.source == str(p)
    c2 = load_config(p, preset="real", overrides={"nmpc.solver": "rti", "extract.impl": None})
    assert c2.preset == "real" and c2.extract.v_min == 250  # --preset beats the file's preset
    assert c2.servo.vx_max == 0.7  # ... but not the file's explicit values
    assert c2.nmpc.solver == "rti"  # flags beat the file; None means "not given"


def test_to_toml_round_trips() -> None:
    c = load_config(preset="sim", overrides={"features.d_desired_px": 130.0, "kalman.Q": [1, 2, 3, 4]})
    back = from_mapping(tomllib.loads(c.to_toml()))
    assert back == c
    d = c.to_dict()
    assert d["nmpc"]["x_max"][0] == "inf" and d["servo"]["K"] == [150.0, 0.5]
    assert Config() == load_config()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[servo]\nK = [150, -1]\n", "servo.K: expected 2 positive numbers"),
        ("[servo]\nK = [150]\n", "servo.K: expected 2 positive numbers"),
        ("[servo]\nKp = 1\n", "servo.Kp: unknown key"),
        ("[servoo]\nK = [1, 2]\n", "servoo: unknown section"),
        ('[nmpc]\nsolver = "acados"\n', "nmpc.solver: expected one of rti, ipopt"),
        ("[nmpc]\nN = 0\n", "nmpc.N: expected an integer >= 1"),
        ("[nmpc]\nN = 2.5\n", "nmpc.N: expected an integer"),
        ("[nmpc]\nR = [1.4, 1.4, 0, 1.4]\n", "nmpc.R: expected 4 positive numbers"),
        (
            "[nmpc]\nx_min = [0, 0, 5, 0, 0, 0, 0, 0]\n",
            "nmpc.x_min: element 2 (5.0) exceeds nmpc.x_max (4.5)",
        ),
        ("[extract]\nv_min = 300\n", "extract.v_min: expected an integer >= 0 and <= 255"),
        ("[extract]\nrobust_ground = 1\n", "extract.robust_ground: expected true or false"),
        ('[features]\ndepth_mode = "guess"\n', "features.depth_mode: expected one of measured, constant"),
        ("[features]\narray_width_m = 0\n", "features.array_width_m: expected a number > 0"),
        ("[servo]\neta_zd = -3\n", "servo.eta_zd: expected a number > 0"),
        ('[sync]\nodom_mode = "linear"\n', "sync.odom_mode: expected one of interpolate, nearest"),
        (
            "[camera]\nR_bc = [1, 0, 0, 0, 1, 0, 0, 0, 2]\n",
            "camera.R_bc/t_bc: extrinsics: R_bc is not a rotation",
        ),
        ("servo = 3\n", "servo: expected a table"),
        ('preset = "field"\n', "preset: expected one of real, sim"),
        ("[servo\n", "not valid TOML"),
    ],
)
def test_bad_values_name_the_key(tmp_path: Path, text: str, message: str) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(p)
    assert message in str(info.value)
    assert str(p) in str(info.value)  # the file is named too
    assert info.value.exit_code == 2


@pytest.mark.parametrize("key", ["dilate_height", "dilate_width"])
def test_huge_kernels_are_refused_naming_the_key(tmp_path: Path, key: str) -> None:
    """Issue 8: a kernel of 1e8 px ran out of memory (height) or never finished (width)."""
    p = tmp_path / "huge.toml"
    p.write_text(f"[extract]\n{key} = 100000000\n")
    with pytest.raises(ConfigError, match=rf"extract\.{key}: expected an integer >= 1 and <= \d+"):
        load_config(p)
    r = run_cli("run", "--config", str(p), "--print-config")
    assert r.code == 2 and f"extract.{key}" in r.err and str(p) in r.err


def _rules(schema: type, prefix: str = "") -> list[tuple[str, dict]]:
    """Every (dotted key, rule) of a schema, sections included."""
    out: list[tuple[str, dict]] = []
    for f in dataclasses.fields(schema):
        if dataclasses.is_dataclass(f.default_factory):
            out += _rules(f.default_factory, f"{f.name}.")  # type: ignore[arg-type]
        else:
            out.append((prefix + f.name, dict(f.metadata)))
    return out


@pytest.mark.parametrize("schema", [Config, SimConfig])
def test_every_numeric_key_has_an_upper_bound(schema: type) -> None:
    """Issue 8: no number without a range that makes sense for a 640x480 to 4K image."""
    rules = _rules(schema)
    assert all("kind" in rule for _, rule in rules), [k for k, r in rules if "kind" not in r]
    unbounded = [k for k, r in rules if r["kind"] == "num" and r["hi"] is None]
    unbounded += [
        k for k, r in rules if r["kind"] == "vec" and r["bound"] is None and k != "camera.R_bc"
    ]  # R_bc is bounded by being a rotation (cross_check)
    assert unbounded == []


def test_bad_override_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nmpc\.solver: expected one of rti, ipopt, got 'osqp'"):
        load_config(overrides={"nmpc.solver": "osqp"})
    with pytest.raises(ConfigError, match="--preset: expected one of real, sim"):
        load_config(preset="lab")
    with pytest.raises(ConfigError, match="cannot read the configuration"):
        load_config(tmp_path / "absent.toml")


def test_cli_print_config_and_bad_config(tmp_path: Path) -> None:
    r = run_cli("run", "--print-config", "--preset", "sim", "--nmpc", "ipopt", "--extractor", "reference")
    assert r.code == 0, r.err
    c = from_mapping(tomllib.loads(r.out))
    assert c == load_config(preset="sim", overrides={"nmpc.solver": "ipopt", "extract.impl": "reference"})
    bad = tmp_path / "bad.toml"
    bad.write_text("[servo]\nK = [1, 2, 3]\n")
    r = run_cli("run", "--config", str(bad), "--print-config")
    assert r.code == 2
    assert r.err.strip() == f"error: {bad}: servo.K: expected 2 positive numbers <= 10000.0, got [1, 2, 3]"
    r = run_cli("run", "--nmpc", "acados", "--print-config")
    assert r.code == 2 and r.err.startswith("error: invalid value for '--nmpc': 'acados'")


def test_integer_bounds_are_compared_exactly() -> None:
    """Issue 8: ``float(value)`` rounded 2**63 - 1 up to 2**63, so the seed's own bound refused it."""
    from pvreplay.config import check, num
    from pvreplay.settings.simulate import load_sim_config

    top = 2**63 - 1
    assert load_sim_config(overrides={"seed": top}).seed == top
    with pytest.raises(ConfigError, match=rf"seed: expected an integer >= 0 and <= {top}, got {top + 1}"):
        load_sim_config(overrides={"seed": top + 1})
    r = run_cli("simulate", "--seed", str(top), "--print-config")
    assert r.code == 0, r.err
    assert f"seed = {top}" in r.out
    # an open integer end just past 2**53, where neighbouring ints share a float
    rule = num(0, 2**53 + 1, hi_open=True, integer=True)
    assert check("k", 2**53, rule) == 2**53
    with pytest.raises(ConfigError):
        check("k", 2**53 + 1, rule)
    with pytest.raises(ConfigError, match="k: expected an integer"):  # the rule for 3.0 is unchanged
        check("k", 3.0, rule)
    # the same rule for integer choices: 15.0 == 15, but a camera rate of 15.0 went on as a float
    with pytest.raises(ConfigError, match=r"flight\.fps: expected one of 15, 30, got 15\.0"):
        load_sim_config(overrides={"flight.fps": 15.0})
    assert load_sim_config(overrides={"flight.fps": 15}).flight.fps == 15


@pytest.mark.parametrize(
    "text", ["[servo]\neta_zd = 1" + "0" * 400 + "\n", "[servo]\nK = [1" + "0" * 400 + ", 1]\n"]
)
def test_integers_too_large_for_a_float_are_refused(tmp_path: Path, text: str) -> None:
    """An integer of 400 digits for a number key was an internal OverflowError, not a ConfigError."""
    p = tmp_path / "big.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=r"servo\.(eta_zd|K): expected"):
        load_config(p)
