"""The camera-motion line filter (``kalman.prediction = interaction``), against independent truth.

- the motion: the flow of static points (its closed form and its small-angle series) against
  the matrix exponential of the twist's generator (scipy);
- the prediction: against the simulator's own projection of the array's edges
  (``sim.truth.project_line``), the camera moved by the twist (finite differences of the
  projection for the rate, an exact constant-twist arc for a whole frame interval);
- the Jacobian against central finite differences of the prediction, the float EKF step
  against the textbook equations in numpy;
- a simulated 12 s flight with field noise (glare, brightness changes, 3x the D435i depth noise,
  colour noise sigma 6; its own seed): jitter ratio <= 0.6 and RMS ratio <= 1 against truth,
  no worse than ``dmd``, and a one-step prediction error at most half of persistence's.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from pvreplay.errors import ConfigError
from pvreplay.pipeline.camera import body_twist_to_camera, intrinsics_preset
from pvreplay.pipeline.kalman import AUTHORS_MODEL, LinearModel
from pvreplay.pipeline.kalman_interaction import (
    InteractionLineFilter,
    InteractionTwinFilter,
    camera_motion,
    ekf_step,
    interaction_noise,
    predict_line,
    sym3,
)
from pvreplay.pipeline.lines import Line
from tests.conftest import run_cli

INTR = intrinsics_preset("d435i")
ANCHOR = (INTR.height - 1) / 2.0
STATES = (
    np.array([3.0, 0.3, 4.3, 0.2, 0.6, -0.3, 0.2, 0.3]),  # x y z psi u v w r
    np.array([1.0, -0.4, 3.6, -0.35, 0.2, 0.35, -0.25, -0.25]),
    np.array([6.0, 0.1, 4.0, 0.05, 0.5, 0.0, 0.0, 0.0]),  # straight along the array
)


def _strip():
    from pvreplay.settings.simulate import SceneConfig
    from pvreplay.sim.scene import build_scene

    return build_scene(SceneConfig(), 0).primary()[0]


def _edges(strip, state: np.ndarray) -> list[tuple[float, float, float, float]]:
    """The simulator's exact image of both long edges at ``state``, anchored at the extractor's row."""
    from pvreplay.sim.truth import project_line

    half = strip.width / 2
    lines = [
        project_line(strip.point(0, c), strip.point(strip.length, c), state, INTR) for c in (-half, half)
    ]
    return [ln.fitline(ANCHOR) for ln in lines]


def _depth(strip, state: np.ndarray) -> float:
    from pvreplay.sim.camera import camera_pose

    return float(camera_pose(state)[1][2] - strip.height)  # a level array under a level camera


def _moved(state: np.ndarray, dt: float) -> np.ndarray:
    """The UAV after ``dt`` s of its body twist held constant (an exact arc in the world)."""
    x, y, z, psi, u, v, w, r = state
    if abs(r) < 1e-12:
        ic, is_ = math.cos(psi) * dt, math.sin(psi) * dt
    else:
        ic = (math.sin(psi + r * dt) - math.sin(psi)) / r
        is_ = (math.cos(psi) - math.cos(psi + r * dt)) / r
    return np.array([x + u * ic - v * is_, y + u * is_ + v * ic, z + w * dt, psi + r * dt, u, v, w, r])


def _camera_twist(state: np.ndarray) -> tuple[float, ...]:
    nu_b = np.array([state[4], state[5], state[6], 0.0, 0.0, state[7]])
    return tuple(body_twist_to_camera(nu_b).tolist())


# -- the motion ------------------------------------------------------------------------------


@pytest.mark.parametrize("scale", [1.0, 1e-4])  # the closed form and the small-angle series
def test_the_motion_is_the_exponential_of_the_twist(scale: float) -> None:
    from scipy.linalg import expm

    from pvreplay.pipeline.camera import skew

    rng = np.random.default_rng(3)
    for _ in range(5):
        nu0, nu1 = rng.normal(0, 0.5, 6) * scale, rng.normal(0, 0.5, 6) * scale
        dt = 1 / 15
        mean = (nu0 + nu1) / 2
        gen = np.zeros((4, 4))  # P' = -[w]x P - v, as a 4x4 linear system on (P, 1)
        gen[:3, :3], gen[:3, 3] = -skew(mean[3:]), -mean[:3]
        flow = expm(gen * dt)
        m = camera_motion(tuple(nu0), tuple(nu1), dt)
        np.testing.assert_allclose(np.array(m.M), flow[:3, :3], rtol=0, atol=1e-14)
        np.testing.assert_allclose(np.array(m.c), flow[:3, 3], rtol=0, atol=1e-14)


def test_a_held_twist_is_the_twist_at_both_ends() -> None:
    nu = (0.1, -0.2, 0.05, 0.01, -0.02, 0.3)
    assert camera_motion(nu, None, 0.05) == camera_motion(nu, nu, 0.05)


# -- the prediction against the simulator's projection ----------------------------------------


@pytest.mark.parametrize("state", STATES)
def test_the_prediction_is_the_simulators_projection_after_a_frame(state: np.ndarray) -> None:
    """A constant body twist over 1/15 s: the predicted edges are the projected edges, to rounding."""
    strip = _strip()
    dt = 1 / 15
    motion = camera_motion(_camera_twist(state), None, dt)
    for before, after in zip(_edges(strip, state), _edges(strip, _moved(state, dt)), strict=True):
        pred = predict_line(before, motion, _depth(strip, state), INTR)
        assert pred is not None
        np.testing.assert_allclose(pred[0][:2], after[:2], rtol=0, atol=1e-12)
        assert pred[0][2] == pytest.approx(after[2], abs=1e-9)
        assert pred[0][3] == ANCHOR
        assert abs(after[2] - before[2]) > 0.05 or state is STATES[2]  # the edges did move


@pytest.mark.parametrize("state", STATES[:2])
def test_the_prediction_rate_matches_finite_differences_of_the_projection(state: np.ndarray) -> None:
    """The camera moved by +-twist*h (first order, as the interaction matrix is): the same rate."""
    strip = _strip()
    h = 1e-5
    psi = state[3]
    eta_dot = np.zeros(8)  # DESIGN step 8: eta_dot = J_b(psi) nu (roll = pitch = 0, a = b = 0)
    eta_dot[:4] = (
        state[4] * math.cos(psi) - state[5] * math.sin(psi),
        state[4] * math.sin(psi) + state[5] * math.cos(psi),
        state[6],
        state[7],
    )
    nu_c = _camera_twist(state)
    depth = _depth(strip, state)
    plus, minus = _edges(strip, state + h * eta_dot), _edges(strip, state - h * eta_dot)
    for line, p, m in zip(_edges(strip, state), plus, minus, strict=True):
        rate_sim = (np.array(p[:3]) - np.array(m[:3])) / (2 * h)
        fwd = predict_line(line, camera_motion(nu_c, None, h), depth, INTR)
        bwd = predict_line(line, camera_motion(nu_c, None, -h), depth, INTR)
        assert fwd is not None and bwd is not None
        rate = (np.array(fwd[0][:3]) - np.array(bwd[0][:3])) / (2 * h)
        np.testing.assert_allclose(rate, rate_sim, rtol=1e-5, atol=1e-7)
        assert abs(rate_sim[2]) > 1.0  # px/s: a rate worth comparing


def test_the_jacobian_matches_central_differences() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        nu0, nu1 = tuple(rng.normal(0, 0.4, 6)), tuple(rng.normal(0, 0.4, 6))
        motion = camera_motion(nu0, nu1, 1 / 15)
        ang = rng.uniform(-0.5, 0.5)
        s = (math.sin(ang), math.cos(ang), rng.uniform(100, 540), ANCHOR)
        depth = rng.uniform(1.5, 5.0)
        out = predict_line(s, motion, depth, INTR)
        assert out is not None
        J = np.array(out[1]).reshape(3, 3)
        num = np.zeros((3, 3))
        for j, h in enumerate((1e-7, 1e-7, 1e-5)):
            sp, sm = list(s), list(s)
            sp[j] += h
            sm[j] -= h
            hi, lo = (
                predict_line(tuple(sp), motion, depth, INTR),
                predict_line(tuple(sm), motion, depth, INTR),
            )
            assert hi is not None and lo is not None
            num[:, j] = (np.array(hi[0][:3]) - np.array(lo[0][:3])) / (2 * h)
        np.testing.assert_allclose(J, num, rtol=1e-5, atol=1e-6)


def test_a_point_behind_the_camera_or_no_depth_gives_no_prediction() -> None:
    s = (0.0, 1.0, 320.0, ANCHOR)
    assert predict_line(s, camera_motion((0, 0, 5.0, 0, 0, 0), None, 1.0), 3.0, INTR) is None
    assert predict_line(s, camera_motion((0,) * 6, None, 0.1), 0.0, INTR) is None


# -- the filter ---------------------------------------------------------------------------------


def _spd(rng: np.random.Generator, scale: np.ndarray) -> np.ndarray:
    a = rng.normal(size=(3, 3)) * scale
    return a @ a.T + np.diag(scale**2) * 0.1


def test_the_float_step_is_the_textbook_ekf() -> None:
    rng = np.random.default_rng(7)
    scale = np.array([1e-3, 1e-4, 0.5])
    for _ in range(20):
        P, Q, R = (_spd(rng, scale) for _ in range(3))
        F = np.eye(3) + rng.normal(0, 0.05, (3, 3))
        x, z = rng.normal(size=3), rng.normal(size=3)
        Pp = F @ P @ F.T + Q
        K = Pp @ np.linalg.inv(Pp + R)
        x_ref, P_ref = x + K @ (z - x), (np.eye(3) - K) @ Pp @ (np.eye(3) - K).T + K @ R @ K.T
        up = lambda m: np.array(sym3(np.pad(m, ((0, 1), (0, 1)))))  # noqa: E731
        xs, Ps = ekf_step(
            tuple(x), sym3(np.pad(P, ((0, 1), (0, 1)))), tuple(F.ravel()), up(Q), up(R), tuple(z)
        )
        np.testing.assert_allclose(xs, x_ref, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(Ps, up(P_ref), rtol=1e-7, atol=1e-15)
        xc, Pc = ekf_step(tuple(x), sym3(np.pad(P, ((0, 1), (0, 1)))), tuple(F.ravel()), up(Q), up(R), None)
        assert xc == tuple(x)
        np.testing.assert_allclose(Pc, up(Pp), rtol=1e-12)


def _filter() -> InteractionLineFilter:
    return InteractionLineFilter(
        np.diag([1e-8, 1e-10, 1e-3, 1e-14]), np.diag([1e-6, 1e-8, 0.05, 1e-14]), np.eye(4)
    )


def test_a_measurement_anchored_elsewhere_is_the_same_line() -> None:
    a, b = _filter(), _filter()
    first = Line(0.1, math.sqrt(0.99), 300.0, ANCHOR)
    a.step(first, None, None, INTR)
    b.step(first, None, None, INTR)
    motion = camera_motion((0.2, 0.1, 0.05, 0.0, 0.0, 0.1), None, 1 / 15)
    z = Line(0.11, math.sqrt(1 - 0.0121), 303.0, ANCHOR)
    out_a = a.step(z, motion, 3.0, INTR)
    out_b = b.step(z.anchored(100.0), motion, 3.0, INTR)
    assert out_a is not None and out_b is not None
    assert out_b.y0 == ANCHOR
    np.testing.assert_allclose(out_b.state(), out_a.state(), rtol=0, atol=1e-9)


def test_coasting_persistence_and_reset() -> None:
    f = _filter()
    assert f.step(None, None, None, INTR) is None and not f.initialised
    z = Line(0.0, 1.0, 320.0, ANCHOR)
    assert f.step(z, None, None, INTR) is z
    held = f.step(z, None, None, INTR)  # no motion: the prediction is the state
    assert held is not None and held.x0 == pytest.approx(320.0)
    for _ in range(f.max_coast):
        assert f.step(None, camera_motion((0.3, 0, 0, 0, 0, 0), None, 0.1), 3.0, INTR) is not None
    assert f.step(None, None, None, INTR) is None and not f.initialised


def test_the_twin_filter_moves_the_lines_by_the_motion_between_stamps() -> None:
    """Measurements that stop: the coasted line follows the camera's motion, not the last fit."""
    strip = _strip()
    state = STATES[1]
    f = InteractionTwinFilter(
        np.diag([1e-8, 1e-10, 1e-3, 1e-14]), np.diag([1e-6, 1e-8, 0.05, 1e-14]), np.eye(4)
    )
    nu = np.array(_camera_twist(state))
    left, right = _edges(strip, state)
    f.step(Line(*left), Line(*right), nu, 0, None, INTR)
    dt_ns = 66_666_667
    coast = f.step(None, None, nu, dt_ns, _depth(strip, state), INTR)
    after = _edges(strip, _moved(state, dt_ns / 1e9))
    for line, true in zip(coast, after, strict=True):
        assert line is not None
        assert line.x0 == pytest.approx(true[2], abs=1e-6)


def test_the_noise_the_filter_takes() -> None:
    q_int = np.diag([1e-9, 1e-11, 1e-4, 1e-14])
    model = LinearModel(A=np.eye(4), B=np.zeros((4, 6)), Q=np.eye(4), R=0.01 * np.eye(4), Q_interaction=q_int)
    Q, R, source = interaction_noise(model, "model")
    np.testing.assert_array_equal(Q, q_int)
    np.testing.assert_array_equal(R, 0.01 * np.eye(4))
    assert source == "model (Q_interaction)"
    Q, _, source = interaction_noise(LinearModel(A=np.eye(4), B=np.zeros((4, 6)), Q=np.eye(4), R=np.eye(4)))
    assert source.startswith("model (no Q_interaction")
    np.testing.assert_array_equal(Q, np.eye(4))
    bare = LinearModel(A=np.eye(4), B=np.zeros((4, 6)))
    Q, _, source = interaction_noise(bare, "model", Q=np.diag([1.0, 2.0, 3.0, 4.0]))
    assert source == "authors with kalman.Q" and Q[3, 3] == 4.0
    assert model.to_dict()["Q_interaction"] == q_int.tolist()
    assert "Q_interaction" not in AUTHORS_MODEL.to_dict()
    _, _, source = interaction_noise(model, "authors")
    assert source == "authors"


def test_the_prediction_is_a_checked_choice() -> None:
    from pvreplay.settings.pipeline import load_config

    assert load_config(overrides={"kalman.prediction": "dmd"}).kalman.prediction == "dmd"
    with pytest.raises(ConfigError, match=r"kalman\.prediction"):
        load_config(overrides={"kalman.prediction": "ukf"})


# -- a flight with field noise -------------------------------------------------------------------


@pytest.fixture(scope="module")
def field_flight(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """A 12 s manual flight with field noise and its own seed, replayed with each prediction."""
    from pvreplay.commands.simulate import simulate
    from pvreplay.settings.simulate import load_sim_config

    root = tmp_path_factory.mktemp("field")
    cfg = load_sim_config(
        None,
        {
            "seed": 41,
            "scene.glare": True,
            "scene.brightness_changes": True,
            "noise.depth_sigma_at_3m_m": 0.03,
            "noise.color_sigma": 6.0,
            "flight.duration_s": 12.0,
            "flight.start_along_m": 4.0,
        },
    )
    log = root / "field.mcap"
    simulate(cfg, log, "mcap")
    out: dict = {"log": log}
    for prediction in ("dmd", "interaction"):
        toml = root / f"{prediction}.toml"
        toml.write_text(f'[kalman]\nprediction = "{prediction}"\n', encoding="utf-8")
        res = run_cli(
            "run", str(log), "--out", str(root / prediction), "--preset", "sim", "--config", str(toml)
        )
        assert res.code == 0, res.err
        folder = root / prediction / "field"
        out[prediction] = json.loads((folder / "summary.json").read_text())
        out[f"{prediction}_frames"] = pd.read_csv(folder / "frames.csv")
    return out


def test_the_interaction_filter_filters_a_field_flight(field_flight: dict) -> None:
    s = field_flight["interaction"]
    assert s["filter"]["prediction"] == "interaction" and s["model"]["prediction"] == "interaction"
    assert s["model"]["noise"] == "model (Q_interaction)"
    assert field_flight["dmd"]["filter"]["prediction"] == "dmd"
    for side in ("left", "right"):
        q, d = s["filter"][side], field_flight["dmd"]["filter"][side]
        assert q["frames"] >= 0.9 * s["frames"]
        assert q["jitter_ratio"] <= 0.6, q
        assert q["rms_ratio"] <= 1.0, q
        assert q["jitter_ratio"] <= d["jitter_ratio"] and q["rms_ratio"] <= d["rms_ratio"] + 1e-3, (q, d)


def test_the_interaction_prediction_halves_persistences_one_step_error(field_flight: dict) -> None:
    """On the raw fits, with the replay's own depth: one step of the prediction against holding the line."""
    from pvreplay.pipeline.kalman_interaction_identify import identify_interaction, one_step

    df = field_flight["interaction_frames"]
    t = df["t_ns"].to_numpy(dtype=np.int64)
    tw = df[[f"tw_{k}" for k in ("vx", "vy", "vz", "wx", "wy", "wz")]].to_numpy()  # camera frame
    depths = {(0, int(ti)): float(d) for ti, d in zip(t, df["depth_m"], strict=True) if np.isfinite(d)}
    from pvreplay.pipeline.filter_quality import measured_frames

    both = measured_frames(df["flags"].tolist(), df["l_x0"], df["r_x0"])  # what the filter was given
    assert both.mean() > 0.9
    segs = []
    for side, p in (("left", "l"), ("right", "r")):
        states = df[[f"{p}_{k}" for k in ("vx", "vy", "x0", "y0")]].to_numpy()
        states[~both] = np.nan
        segs.append(SimpleNamespace(source=0, line=side, t_ns=t, states=states, inputs=tw, truth=None))
    pred, meas, start, _, _ = one_step(segs, depths, INTR, np.eye(6))
    assert pred.shape[0] >= 0.8 * 2 * (len(t) - 1)
    rms_pred = float(np.sqrt(np.mean((meas[:, 2] - pred[:, 2]) ** 2)))
    rms_hold = float(np.sqrt(np.mean((meas[:, 2] - start[:, 2]) ** 2)))
    assert rms_pred <= 0.5 * rms_hold, (rms_pred, rms_hold)
    # identify's report of the same: its own depth (the array's width), train / validation split
    half = len(t) * 3 // 4
    train = [
        SimpleNamespace(**{**vars(s), "t_ns": s.t_ns[:half], "states": s.states[:half], "inputs": tw[:half]})
        for s in segs
    ]
    val = [
        SimpleNamespace(**{**vars(s), "t_ns": s.t_ns[half:], "states": s.states[half:], "inputs": tw[half:]})
        for s in segs
    ]
    R = np.diag([1e-6, 1e-8, 0.04, 1e-14])
    Q, section = identify_interaction(
        train, val, R, np.eye(4), np.zeros((4, 6)), intr=INTR, to_camera=np.eye(6), array_width_m=2.0
    )
    v = section["validation_one_step"]
    assert section["Q_from"] == "smoother" and Q.shape == (4, 4)
    assert v["interaction_nrmse_total"] <= 0.5 * v["persistence_nrmse_total"], v
    assert v["dmd_nrmse_total"] == pytest.approx(v["persistence_nrmse_total"])  # A = I, B = 0 holds


def test_identify_writes_q_interaction_from_the_truth(field_flight: dict, tmp_path: Path) -> None:
    from pvreplay.commands.identify import IdentifyOptions, identify
    from pvreplay.pipeline.kalman import load_model
    from pvreplay.settings.pipeline import load_config

    res = identify(
        [field_flight["log"]],
        tmp_path / "id",
        IdentifyOptions(inputs=("vx", "vy", "vz", "wz"), horizon=5, plots=False),
        load_config(preset="sim"),
    )
    section = res.report["lines"]["pooled"]["interaction"]
    assert section["Q_from"] == "truth"
    # the prediction's own error is a small part of the measured lines' one-step residual
    assert section["Q_std"]["x0"] < 0.3 * section["one_step_residual_std"]["x0"]
    assert section["Q_std"]["x0"] < section["Q_smoother_std"]["x0"]
    v = section["validation_one_step"]
    assert v["interaction_nrmse_total"] <= 0.5 * v["persistence_nrmse_total"], v
    model = load_model(res.models["pooled"])
    assert model.Q_interaction is not None
    np.testing.assert_allclose(model.Q_interaction, np.array(section["Q"]), rtol=1e-12)
