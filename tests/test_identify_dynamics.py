"""Identification of X1..X19: exact hold integrals, known parameters recovered, honest fixing."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pvreplay.commands.identify import IdentifyOptions, identify
from pvreplay.errors import TopicError
from pvreplay.io.write.logs import open_writer
from pvreplay.pipeline.dynamics import AUTHORS_X, DynamicsParams, kinematic_matrix, rk4_step
from pvreplay.pipeline.identify import IllPosedError
from pvreplay.pipeline.identify_dynamics import (
    PARAM_NAMES,
    DynamicsLSQ,
    DynamicsSegment,
    free_run_nrmse,
    structural_fixes,
    zoh_interval_means,
)

STRUCTURAL_AB0 = {"X2", "X4", "X6", "X7", "X8", "X12", "X15", "X17", "X18"}
DT = 0.02  # DJI odometry and command rate, 50 Hz


def _true_params(seed: int, a: float = 0.0, b: float = 0.0) -> DynamicsParams:
    rng = np.random.default_rng(seed)
    return DynamicsParams(tuple(np.array(AUTHORS_X) * rng.uniform(0.75, 1.25, 19)), a, b)


def _references(n: int, seed: int) -> np.ndarray:
    """Rich references: random steps every 0.6 s plus slow sines (like a pilot's sticks)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    steps = np.repeat(rng.uniform(-1, 1, (n // 30 + 1, 4)), 30, axis=0)[:n] * [1.0, 1.0, 0.5, 0.8]
    sines = np.stack([0.4 * np.sin(2 * np.pi * f * t + k) for k, f in enumerate((0.13, 0.21, 0.17, 0.29))], 1)
    return steps + sines


def _simulate(p: DynamicsParams, n: int, seed: int, noise: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """States x_k at the odometry times (measured, with velocity noise) and the held references."""
    refs = _references(n, seed)
    x = np.array([0.0, 0.0, 3.0, 0.3, 0, 0, 0, 0])
    xs = np.empty((n, 8))
    for k in range(n):
        xs[k] = x
        x = rk4_step(x, refs[k], DT, p, substeps=4)
    rng = np.random.default_rng(seed + 1)
    xs[:, 4:] += noise * rng.standard_normal((n, 4))
    return xs, refs


def _write_dynamics_log(path: Path, p: DynamicsParams, n: int = 2500, seed: int = 3) -> Path:
    """Odometry in the DJI convention (world-frame linear twist) and TwistStamped references."""
    xs, refs = _simulate(p, n, seed)
    t0 = 1_700_000_000_000_000_000
    with open_writer(path, "mcap") as w:
        for k in range(n):
            t_ns = t0 + k * 20_000_000
            w.add_twist("/m100/velocityControl", t_ns, refs[k, :3], (0.0, 0.0, refs[k, 3]))
            eta_dot = kinematic_matrix(xs[k, 3], p) @ xs[k, 4:]
            w.add_odometry(
                "/dji_sdk/odometry",
                t_ns,
                position=xs[k, :3],
                yaw=xs[k, 3],
                linear=eta_dot[:3],
                angular=(0.0, 0.0, xs[k, 7]),
            )
    return path


def test_zoh_interval_means_are_exact_for_any_command_rate() -> None:
    rng = np.random.default_rng(0)
    cmd_t = np.cumsum(rng.integers(5_000_000, 40_000_000, 80)).astype(np.int64)
    cmd = rng.standard_normal((80, 2))
    edges = np.arange(cmd_t[3], cmd_t[-1], 20_000_000, dtype=np.int64)
    got = zoh_interval_means(cmd_t, cmd, edges)
    fine = np.arange(edges[0], edges[-1], 1_000)  # brute force: average of the hold on a 1 us grid
    held = cmd[np.searchsorted(cmd_t, fine, side="right") - 1]
    idx = np.searchsorted(edges, fine, side="right") - 1
    want = np.array([held[idx == k].mean(axis=0) for k in range(edges.size - 1)])
    assert np.allclose(got, want, atol=5e-4)
    before = zoh_interval_means(cmd_t, cmd, np.array([cmd_t[0] - 10, cmd_t[0] + 10]))
    assert np.isnan(before).all()


def test_structural_fixes_follow_the_offsets() -> None:
    assert {PARAM_NAMES[j] for j in structural_fixes(0.0, 0.0)} == STRUCTURAL_AB0
    with_offsets = structural_fixes(0.05, -0.03)
    assert {PARAM_NAMES[j] for j in with_offsets} == {"X8"}
    assert "X9" in with_offsets[7]


def _segments(xs: np.ndarray, refs: np.ndarray) -> DynamicsSegment:
    t = np.arange(xs.shape[0]) * DT
    t_ns = np.round(t * 1e9).astype(np.int64)
    return DynamicsSegment(t, xs[:, 4:], zoh_interval_means(t_ns, refs, t_ns))


def test_offsets_identify_everything_but_x8() -> None:
    p = _true_params(7, a=0.08, b=-0.05)
    xs, refs = _simulate(p, 3000, seed=11)
    est = DynamicsLSQ(a=p.a, b=p.b).fit([_segments(xs, refs)])
    assert set(est.fixed_) == {"X8"}
    X, truth = est.X_, np.array(p.X)
    assert X[7] == AUTHORS_X[7]  # fixed at the prior, not invented
    # X9 absorbs X8's share of the same column: X9 + (a^2 + b^2) X8 is what the data determine.
    r2 = p.a**2 + p.b**2
    assert X[8] + r2 * X[7] == pytest.approx(truth[8] + r2 * truth[7], rel=0.02)
    others = [j for j in range(19) if j not in (7, 8)]
    assert np.max(np.abs(X[others] - truth[others]) / np.abs(truth[others])) < 0.02


def test_too_few_samples_and_bad_filter_settings_are_refused() -> None:
    xs, refs = _simulate(_true_params(1), 40, seed=2)
    with pytest.raises(IllPosedError, match="too few odometry samples"):
        DynamicsLSQ().fit([_segments(xs, refs)])
    with pytest.raises(IllPosedError, match="odd"):
        DynamicsLSQ(window=10)


def test_recovers_known_parameters_from_a_simulated_log(tmp_path: Path) -> None:
    p = _true_params(5)
    log = _write_dynamics_log(tmp_path / "dyn.mcap", p)
    res = identify([log], tmp_path / "out", IdentifyOptions(dynamics_only=True, plots=False))
    block = json.loads((tmp_path / "out" / "dynamics.json").read_text())
    X, truth = np.array(block["X"]), np.array(p.X)
    assert set(block["fixed"]) == STRUCTURAL_AB0
    ident = [PARAM_NAMES.index(n) for n in block["identified"]]
    assert len(ident) == 10
    rel = np.abs(X[ident] - truth[ident]) / np.abs(truth[ident])
    assert rel.max() < 0.02, dict(zip(block["identified"], rel.round(4), strict=True))
    for name, entry in block["fixed"].items():
        assert entry["value"] == AUTHORS_X[PARAM_NAMES.index(name)]
        assert "a = 0, b = 0" in entry["why"]
    # The simulator reads the file back (same keys as model.json's dynamics block).
    from pvreplay.sim.uav import load_dynamics

    assert np.allclose(load_dynamics(tmp_path / "out" / "dynamics.json").X, X)
    v = res.report["dynamics"]["validation"]
    assert v["beats_authors"]
    for name in ("u", "v", "w", "r"):
        assert v["models"]["fitted"]["nrmse"][name] < 0.05
        assert v["models"]["fitted"]["nrmse"][name] < v["models"]["authors"]["nrmse"][name]


def test_free_run_of_the_true_model_tracks_noise_free_data() -> None:
    p = _true_params(2)
    xs, refs = _simulate(p, 600, seed=4, noise=0.0)
    out = free_run_nrmse([_segments(xs, refs)], {"truth": p, "authors": DynamicsParams()}, substeps=4)
    assert max(out["models"]["truth"]["nrmse"].values()) < 1e-4
    assert min(out["models"]["authors"]["nrmse"].values()) > 1e-3


def test_dynamics_without_a_command_topic_names_the_fix(tmp_path: Path) -> None:
    log = tmp_path / "odom_only.mcap"
    with open_writer(log, "mcap") as w:
        for k in range(50):
            w.add_odometry(
                "/dji_sdk/odometry", 10**9 + k * 20_000_000, position=(0, 0, 1), yaw=0.0, linear=(0, 0, 0),
                angular=(0, 0, 0),
            )  # fmt: skip
    with pytest.raises(TopicError, match="--cmd-topic"):
        identify([log], tmp_path / "out", IdentifyOptions(dynamics_only=True, plots=False))
