"""The Kalman noise identified from data, and the filter it gives, judged against truth.

Two kinds of flights, neither the one the model was identified on:

- a synthetic line system with known ``R`` and smooth model errors of known size (the
  assumptions of ``pipeline.kalman_noise``): identification must recover the noise, and the
  filter must meet DESIGN's targets (jitter ratio <= 0.5, RMS ratio <= 1);
- a simulated flight (``pvreplay simulate``, its own seed) replayed with the bundled default
  model: ``summary.json`` and ``identify`` report the ratios against the simulator's truth.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pvreplay.commands.identify import identify
from pvreplay.identification.options import LINE_COLUMNS, TWIST_COLUMNS, IdentifyOptions
from pvreplay.pipeline.filter_quality import column_at_row, side_quality
from pvreplay.pipeline.kalman import LineKalmanFilter, load_model
from pvreplay.pipeline.lines import Line
from tests.conftest import run_cli

DT_NS = 66_666_667  # 15 Hz
ANCHOR = 239.5
# A line-like system: (vx, vy, x0, y0), vy and the anchor row y0 constant, x0 driven by vx and the twist.
A = np.array([[0.98, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.5, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
B = np.zeros((4, 6))
B[0, 2], B[0, 5], B[2, 0], B[2, 1], B[2, 5] = 0.005, 0.01, -13.5, 0.2, -0.5
R_SD = np.array([0.002, 1e-4, 0.5, 0.0])  # white measurement noise
W_SD = np.array([0.0005, 0.0, 0.15, 0.0])  # model error: AR(1) with RHO, smooth like a UAV's
RHO = 0.9


def _flight(seed: int, m: int) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Smooth twists (sums of slow sines), true lines and their measurements for both sides."""
    rng = np.random.default_rng(seed)
    k = np.arange(m)
    tw = np.column_stack(
        [
            0.1 * np.sin(2 * np.pi * k / p + rng.uniform(0, 2 * np.pi))
            + 0.05 * np.sin(2 * np.pi * k / (0.37 * p))
            for p in (90, 130, 70, 170, 110, 60)
        ]
    )
    truth, meas = {}, {}
    for side, x0 in (("left", 200.0), ("right", 440.0)):
        s = np.zeros((m, 4))
        s[0] = (0.05, 1.0, x0, ANCHOR)
        g = np.zeros(4)
        for i in range(m - 1):
            g = RHO * g + np.sqrt(1 - RHO**2) * W_SD * rng.standard_normal(4)
            s[i + 1] = A @ s[i] + B @ tw[i] + g
        truth[side] = s
        meas[side] = s + R_SD * rng.standard_normal(s.shape)
    return tw, truth, meas


def _frames_csv(path: Path, tw: np.ndarray, meas: dict[str, np.ndarray]) -> Path:
    m = tw.shape[0]
    cols: dict[str, np.ndarray] = {"t_ns": 10**18 + DT_NS * np.arange(m, dtype=np.int64)}
    for side, names in LINE_COLUMNS.items():
        cols.update({n: meas[side][:, i] for i, n in enumerate(names)})
    cols.update({n: tw[:, i] for i, n in enumerate(TWIST_COLUMNS)})
    df = pd.DataFrame(cols)
    df.insert(1, "frame", np.arange(m))
    df.insert(2, "status", "ok")
    df["flags"] = ""
    df.to_csv(path, index=False)
    return path


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = tmp_path_factory.mktemp("synthetic")
    tw, _, meas = _flight(seed=1, m=4000)
    res = identify([_frames_csv(root / "frames.csv", tw, meas)], root / "id", IdentifyOptions(plots=False))
    return {"model": load_model(root / "id" / "model.json"), "report": res.report}


def test_column_at_row() -> None:
    lines = np.array([[0.6, 0.8, 100.0, 50.0], [0.0, 1.0, 7.0, 0.0], [1.0, 0.0, 3.0, 3.0]])
    got = column_at_row(lines, 250.0)
    np.testing.assert_allclose(got[:2], [100.0 + 0.75 * 200.0, 7.0])
    assert np.isnan(got[2])  # horizontal


def test_ratios_of_known_errors_and_only_measured_frames_count() -> None:
    rng = np.random.default_rng(0)
    n = 20_000
    truth = np.column_stack(
        [np.zeros(n), np.ones(n), 300.0 + np.cumsum(rng.normal(size=n)), np.full(n, 240.0)]
    )
    raw, filt = truth.copy(), truth.copy()
    raw[:, 2] += 2.0 + rng.normal(scale=1.0, size=n)  # bias + white
    filt[:, 2] += 2.0 + rng.normal(scale=0.5, size=n)
    q = side_quality(raw, filt, truth, 240.0)
    # white errors: jitter = sqrt(2) sigma, so the ratio is 0.5; 20k frames put it within 3 %
    assert q["jitter_ratio"] == pytest.approx(0.5, rel=0.03)
    assert q["rms_ratio"] == pytest.approx(np.sqrt((4 + 0.25) / (4 + 1)), rel=0.03)
    assert q["raw_mean_px"] == pytest.approx(2.0, abs=0.05)
    spiked = filt.copy()
    spiked[100, 2] += 1e6
    measured = np.ones(n, dtype=bool)
    measured[100] = False
    assert side_quality(raw, spiked, truth, 240.0, measured)["jitter_ratio"] == pytest.approx(
        q["jitter_ratio"], rel=0.01
    )


def test_identified_noise_matches_the_known_system(synthetic: dict) -> None:
    model = synthetic["model"]
    assert model.R is not None and model.Q is not None
    r_sd, q_sd = np.sqrt(np.diag(model.R)), np.sqrt(np.diag(model.Q))
    # R: ~7600 smoother residuals give each variance to ~2 % (sd 1 %); 5 % is 5 standard errors
    np.testing.assert_allclose(r_sd[[0, 2]], R_SD[[0, 2]], rtol=0.05)
    # Q is a difference of variances (one-step residual minus 2 R): ~2 standard errors is 40 % in sd
    np.testing.assert_allclose(q_sd[[0, 2]], W_SD[[0, 2]], rtol=0.4)
    noise = synthetic["report"]["lines"]["pooled"]["noise"]
    assert 0.0 < noise["steady_gain_diag"]["x0"] < 0.6  # Q << R: a filter that smooths


def test_filter_with_identified_noise_meets_the_targets_on_another_flight(synthetic: dict) -> None:
    """DESIGN step 2 targets on a flight the model was not identified on: jitter <= 0.5, rms <= 1."""
    tw, truth, meas = _flight(seed=2, m=600)
    for side in ("left", "right"):
        kf = LineKalmanFilter(synthetic["model"])
        filtered = []
        for z, nu in zip(meas[side], tw, strict=True):
            out = kf.step(Line(*z), nu)
            assert out is not None
            filtered.append(kf.state)
        q = side_quality(meas[side], np.array(filtered), truth[side], 243.0)
        assert q["jitter_ratio"] <= 0.5, (side, q)
        assert q["rms_ratio"] <= 1.0, (side, q)


# -- a simulated flight with truth topics -------------------------------------------------------

TRAJECTORY = """t_s,u,v,w,r
0.0,0.5,0.0,0.0,0.0
1.0,0.5,-0.25,0.0,-0.10
2.0,0.5,0.2,0.1,0.12
3.5,0.5,-0.3,-0.1,0.0
4.5,0.5,0.0,0.0,-0.15
"""


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """A 6 s scripted flight with its own seed (the bundled samples use 1 and 2), replayed and identified."""
    from pvreplay.commands.simulate import simulate
    from pvreplay.settings.simulate import load_sim_config

    root = tmp_path_factory.mktemp("sim")
    traj = root / "trajectory.csv"
    traj.write_text(TRAJECTORY, encoding="utf-8")
    cfg = load_sim_config(
        None,
        {
            "seed": 11,
            "flight.mode": "scripted",
            "flight.trajectory": str(traj),
            "flight.duration_s": 6.0,
            "flight.start_along_m": 3.0,
            "flight.lateral_offset_m": 0.2,
        },
    )
    log = root / "flight.mcap"
    simulate(cfg, log, "mcap")
    bag = root / "flight.bag"  # ROS 1: the truth topic interleaved with raw images in lz4 chunks
    simulate(cfg, bag, "ros1")
    result = run_cli("run", str(log), "--out", str(root / "run"), "--preset", "sim")
    assert result.code == 0, result.err
    summary = json.loads((root / "run" / "flight" / "summary.json").read_text())
    ident = identify(
        [log],
        root / "id",
        IdentifyOptions(inputs=("vx", "vy", "vz", "wz"), horizon=5, plots=False),
        _sim_config(),
    )
    return {"summary": summary, "identify": ident.report, "log": log, "bag": bag, "root": root}


@pytest.mark.parametrize("which", ["log", "bag"])
def test_truth_from_the_replay_pass_equals_a_read_of_its_own(simulated: dict, which: str) -> None:
    from pvreplay.io.stream.frames import FrameSource
    from pvreplay.io.stream.truth import read_truth_lines

    path = simulated[which]
    cfg = _sim_config()
    with FrameSource(path, cfg.read_options(), cfg.camera.intrinsics()) as src:
        assert src.truth is not None
        stamps = [f.color.t_ns for f in src]
        collected = src.truth.result()
    alone = read_truth_lines(path)
    assert collected is not None and alone is not None and collected.t_ns.size >= len(stamps) > 0
    for name in ("t_ns", "left", "right"):
        np.testing.assert_array_equal(getattr(collected, name), getattr(alone, name))
    np.testing.assert_array_equal(collected.aligned(stamps)["left"], alone.aligned(stamps)["left"])


def test_the_runs_filter_block_is_the_one_a_separate_read_gives(simulated: dict) -> None:
    from pvreplay.commands._filter import filter_summary

    frames = pd.read_csv(simulated["root"] / "run" / "flight" / "frames.csv", keep_default_na=False)
    frames = frames.replace("", np.nan)
    again = filter_summary(simulated["log"], frames, simulated["summary"]["camera"]["cy"])
    assert again is not None
    for side in ("left", "right"):
        for key, value in simulated["summary"]["filter"][side].items():
            assert again[side][key] == pytest.approx(value, rel=1e-12, nan_ok=True), (side, key)


def test_a_log_without_truth_has_no_collector_and_no_filter_block(tmp_path: Path) -> None:
    from pvreplay.commands.simulate import simulate
    from pvreplay.io.stream.frames import FrameSource
    from pvreplay.settings.simulate import load_sim_config

    log = tmp_path / "other.mcap"  # truth under another topic name: not the simulator's truth
    cfg = load_sim_config(None, {"flight.duration_s": 1.0, "output.truth_features_topic": "/x/features"})
    simulate(cfg, log, "mcap")
    run_cfg = _sim_config()
    with FrameSource(log, run_cfg.read_options(), run_cfg.camera.intrinsics()) as src:
        assert src.truth is None
        assert sum(1 for _ in src) > 0
    result = run_cli("run", str(log), "--out", str(tmp_path / "run"), "--preset", "sim")
    assert result.code == 0, result.err
    assert json.loads((tmp_path / "run" / "other" / "summary.json").read_text())["filter"] is None


def _sim_config():
    from pvreplay.settings.pipeline import load_config

    return load_config(preset="sim")


def test_run_reports_the_filter_against_truth(simulated: dict) -> None:
    s = simulated["summary"]
    # the default model carries identified Q and R, and Q_interaction for the default prediction
    assert s["model"]["noise"] == "model (Q_interaction)"
    assert s["model"]["prediction"] == s["filter"]["prediction"] == "interaction"
    block = s["filter"]
    for side in ("left", "right"):
        q = block[side]
        assert q["frames"] >= 0.9 * s["frames"]
        # the target "no larger RMS error than the raw fits", with 1 % for the sampling
        # spread of a ratio of two RMS over ~90 frames of nearly identical errors
        assert q["rms_ratio"] <= 1.01, q
        assert 0.0 < q["jitter_ratio"] <= 1.05, q


def test_filter_halves_the_jitter_on_a_simulated_flight(simulated: dict) -> None:
    """DESIGN's target, met by the default camera-motion prediction (``dmd`` does not: see
    docs/kalman-interaction.md; its one-step error of the true edges, 0.4-1 px, dwarfs the
    extractor's white noise, so its gain stays ~1)."""
    for side in ("left", "right"):
        assert simulated["summary"]["filter"][side]["jitter_ratio"] <= 0.5


def test_identify_reports_the_filter_on_its_validation_split(simulated: dict) -> None:
    noise = simulated["identify"]["lines"]["pooled"]["noise"]
    assert noise["R_std"]["x0"] > 0 and noise["Q_std"]["x0"] > 0
    quality = noise["filter_quality"]
    assert set(quality) == {"left", "right"}
    for q in quality.values():
        assert q["frames"] > 0 and np.isfinite(q["jitter_ratio"]) and np.isfinite(q["rms_ratio"])
    assert simulated["identify"]["inputs"][0]["truth"] is True
