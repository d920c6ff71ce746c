"""Line Kalman filter and model.json: synthetic systems, an independent filter, round trips, bad keys."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pvreplay.errors import ConfigError
from pvreplay.pipeline.camera import DEFAULT_EXTRINSICS
from pvreplay.pipeline.kalman import (
    AUTHORS_MODEL,
    DEFAULT_Q,
    DEFAULT_R,
    LinearModel,
    LineKalmanFilter,
    TwinLineFilter,
    convert_dt,
    filter_noise,
    load_model,
    model_for_interval,
    save_model,
    twist_in_model_frame,
)
from pvreplay.pipeline.kalman_noise import filter_segment
from pvreplay.pipeline.lines import Line

DESIGN_A = [
    [1.0009, -0.0000, 0.0006, -0.0008],
    [0.0055, 0.9999, -0.0052, 0.0035],
    [0.0140, 0.0002, 0.9862, 0.0092],
    [-0.0150, 0.0001, 0.0261, 0.9781],
]
DESIGN_B = [
    [-0.9638, 8.9483, 0.0896, -0.1520, 0.0094, 0.0040],
    [0.7797, -6.4889, 0.0767, -0.3674, 0.0065, -0.1636],
    [0.3306, -4.1860, 0.6446, 0.0237, -0.0293, 0.0055],
    [-1.7365, 16.9488, -0.6440, -0.0352, 0.0546, 0.0209],
]


def synthetic_system(seed: int = 0, n: int = 400):
    """A known stable A, B; states driven by inputs plus process noise, and noisy measurements.

    DMDc's pairing: ``inputs[k]`` drives ``states[k] -> states[k+1]``.
    """
    rng = np.random.default_rng(seed)
    A = np.array([[0.98, 0.01, 0, 0], [0.0, 0.97, 0, 0], [0.2, 0.0, 0.95, 0.02], [0.0, 0.3, 0.01, 0.96]])
    B = rng.normal(scale=[[0.01], [0.01], [1.0], [1.0]], size=(4, 6))
    q_sd = np.array([0.002, 0.002, 0.3, 0.3])
    r_sd = np.array([0.03, 0.03, 4.0, 4.0])
    s = np.array([0.1, 0.99, 320.0, 240.0])
    states, meas, inputs = [], [], []
    for _ in range(n):
        nu = rng.normal(scale=0.5, size=6)
        inputs.append(nu)
        states.append(s)
        meas.append(s + rng.normal(scale=r_sd))
        s = A @ s + B @ nu + rng.normal(scale=q_sd)
    model = LinearModel(A, B, "camera", dt=1 / 30)
    return model, np.diag(q_sd**2), np.diag(r_sd**2), np.array(states), np.array(meas), np.array(inputs)


def test_authors_model_is_the_design_preset() -> None:
    np.testing.assert_array_equal(AUTHORS_MODEL.A, DESIGN_A)
    np.testing.assert_array_equal(AUTHORS_MODEL.B, DESIGN_B)
    assert AUTHORS_MODEL.input_frame == "body"
    np.testing.assert_allclose(AUTHORS_MODEL.Q, 100 * np.eye(4))
    np.testing.assert_allclose(AUTHORS_MODEL.R, 0.01 * np.diag([10, 10, 100, 100]))


def test_filter_reduces_the_measurement_error() -> None:
    model, Q, R, states, meas, inputs = synthetic_system()
    kf = LineKalmanFilter(model, Q=Q, R=R, P0=np.diag([0.01, 0.01, 25.0, 25.0]))
    est = []
    for z, nu in zip(meas, inputs, strict=True):
        kf.step(Line(*z), nu)
        est.append(kf.state)
    est = np.array(est)[50:]
    err_f = np.sqrt(((est - states[50:]) ** 2).mean(axis=0))
    err_m = np.sqrt(((meas[50:] - states[50:]) ** 2).mean(axis=0))
    assert (err_f < 0.7 * err_m).all(), (err_f, err_m)


def test_filter_matches_an_independent_kalman_filter() -> None:
    model, Q, R, _, meas, inputs = synthetic_system(seed=1, n=60)
    kf = LineKalmanFilter(model, Q=Q, R=R)
    A, B = model.A, model.B
    x, P = meas[0].copy(), np.eye(4)
    kf.step(Line(*meas[0]), inputs[0])
    for z, nu_prev, nu in zip(meas[1:], inputs[:-1], inputs[1:], strict=True):
        x, P = A @ x + B @ nu_prev, A @ P @ A.T + Q  # the twist DMDc paired with k-1 -> k
        K = np.linalg.solve((P + R).T, P.T).T  # P (P + R)^-1, H = I
        x, P = x + K @ (z - x), (np.eye(4) - K) @ P
        out = kf.step(Line(*z), nu)
        np.testing.assert_allclose(kf.state, x, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(out.state(), Line.from_state(x).state(), atol=1e-9)


def test_fast_step_equals_filterpy_predict_update() -> None:
    """The per-frame path applies filterpy's equations itself: same states and covariances."""
    model, Q, R, _, meas, inputs = synthetic_system(seed=2, n=120)
    rng = np.random.default_rng(3)
    fast = LineKalmanFilter(model, Q=Q, R=R, max_coast=3)
    ref = LineKalmanFilter(model, Q=Q, R=R, max_coast=3, filterpy_step=True)
    for z, nu in zip(meas, inputs, strict=True):
        line = None if rng.random() < 0.2 else Line(*z)  # coasting, losses and re-initialisations
        twist = None if rng.random() < 0.1 else nu
        a, b = fast.step(line, twist), ref.step(line, twist)
        assert (a is None) == (b is None)
        if a is not None and b is not None:
            np.testing.assert_allclose(a.state(), b.state(), rtol=1e-9, atol=0)
            np.testing.assert_allclose(fast.state, ref.state, rtol=1e-9, atol=0)
            np.testing.assert_allclose(fast.covariance, ref.covariance, rtol=1e-9, atol=1e-12)
        assert fast.coasted == ref.coasted
    settled = LineKalmanFilter(model, Q=Q, R=R)
    for z, nu in zip(meas, inputs, strict=True):
        settled.step(Line(*z), nu)
    assert len(settled._steps) < len(meas) // 2  # the covariance steps repeat: the memo is used


def test_coasting_then_loss_then_reinitialisation() -> None:
    model = AUTHORS_MODEL
    kf = LineKalmanFilter(model, max_coast=5)
    first = Line(0.05, 0.9987, 250.0, 0.0)
    assert kf.step(first, np.zeros(6)) == first  # first measurement initialises
    np.testing.assert_array_equal(kf.covariance, np.eye(4))
    nu = np.array([0.3, 0.05, 0.0, 0.0, 0.0, 0.02])
    kf.step(Line(0.06, 0.998, 252.0, 0.0), nu)
    s = kf.state
    for _ in range(5):
        out = kf.step(None, nu)
        s = model.A @ s + model.B @ nu
        assert out is not None
        np.testing.assert_allclose(kf.state, s, atol=1e-9)
    assert kf.coasted == 5
    assert kf.step(None, nu) is None and kf.state is None
    assert kf.step(None, nu) is None
    again = Line(-0.1, 0.995, 400.0, 10.0)
    assert kf.step(again, nu) == again
    np.testing.assert_array_equal(kf.state, again.state())
    np.testing.assert_array_equal(kf.covariance, np.eye(4))
    # a measurement within the coasting window updates instead of re-initialising
    kf.step(None, nu)
    kf.step(Line(-0.1, 0.995, 401.0, 10.0), nu)
    assert kf.coasted == 0 and not np.array_equal(kf.state, [-0.1, 0.995, 401.0, 10.0])


def test_twin_filter_sides_are_independent() -> None:
    twin = TwinLineFilter(AUTHORS_MODEL, max_coast=0)
    left, right = Line(0.0, 1.0, 200.0, 0.0), Line(0.0, 1.0, 440.0, 0.0)
    assert twin.step(left, right, np.zeros(6)) == (left, right)
    out_l, out_r = twin.step(left, None, np.zeros(6))
    assert out_l is not None and out_r is None


def test_twist_in_model_frame() -> None:
    nu = np.array([0.5, 0.1, -0.2, 0.01, 0.02, 0.3])
    np.testing.assert_array_equal(twist_in_model_frame(nu, AUTHORS_MODEL), nu)
    cam = LinearModel(AUTHORS_MODEL.A, AUTHORS_MODEL.B, "camera")
    np.testing.assert_allclose(twist_in_model_frame(nu, cam), DEFAULT_EXTRINSICS.T_inv @ nu)


def test_model_json_round_trip(tmp_path: Path) -> None:
    model, Q, R, *_ = synthetic_system(n=1)
    full = LinearModel(
        model.A,
        model.B,
        "body",
        dt=0.05,
        Q=Q,
        R=R,
        provenance={"inputs": ["a.bag"]},
        rank=5,
        dynamics={"X": [1.0]},
    )
    back = load_model(save_model(full, tmp_path / "model.json"))
    for key in ("A", "B", "Q", "R"):
        np.testing.assert_array_equal(getattr(back, key), getattr(full, key))
    assert (back.input_frame, back.dt, back.rank, back.provenance, back.dynamics) == (
        "body",
        0.05,
        5,
        {"inputs": ["a.bag"]},
        {"X": [1.0]},
    )
    minimal = tmp_path / "minimal.json"
    minimal.write_text(json.dumps({"A": DESIGN_A, "B": DESIGN_B, "input_frame": "camera"}))
    m = load_model(minimal)
    assert m.Q is None and m.dt is None and m.provenance == {}


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"gain": 1}, "'gain'"),
        ({"A": [[1, 0], [0, 1]]}, "'A'"),
        ({"B": "x"}, "'B'"),
        ({"input_frame": "world"}, "'input_frame'"),
        ({"dt": -0.1}, "'dt'"),
        ({"Q": [[float("nan")] * 4] * 4}, "'Q'"),
        ({"rank": 2.5}, "'rank'"),
        ({"provenance": [1]}, "'provenance'"),
    ],
)
def test_model_json_bad_keys(tmp_path: Path, change: dict, named: str) -> None:
    data = {"A": DESIGN_A, "B": DESIGN_B, "input_frame": "camera"} | change
    path = tmp_path / "model.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match=named) as info:
        load_model(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_model_json_missing_key_and_broken_files(tmp_path: Path) -> None:
    path = tmp_path / "model.json"
    path.write_text(json.dumps({"A": DESIGN_A, "input_frame": "camera"}))
    with pytest.raises(ConfigError, match="'B': missing"):
        load_model(path)
    path.write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        load_model(path)
    with pytest.raises(ConfigError, match="cannot read"):
        load_model(tmp_path / "absent.json")


def test_fast_filter_does_not_import_filterpy() -> None:
    """The run path's filters step without filterpy (its package import costs ~1 s, scipy.stats)."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from pvreplay.pipeline.kalman import AUTHORS_MODEL, TwinLineFilter\n"
        "from pvreplay.pipeline.lines import Line\n"
        "f = TwinLineFilter(AUTHORS_MODEL)\n"
        "line = Line(0.1, 1.0, 300.0, 240.0)\n"
        "for _ in range(3):\n"
        "    f.step(line, line, [0.5, 0, 0, 0, 0, 0])\n"
        "assert f.left.state is not None\n"
        "print(sorted(m for m in sys.modules if m.startswith(('filterpy', 'scipy.stats'))))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_prediction_uses_the_twist_dmdc_paired_with_the_transition() -> None:
    """Noise-free ``s_k+1 = A s_k + B nu_k``: coasting from ``s_0`` reproduces the states exactly.

    With the twist of the frame being predicted (the old pairing, one frame late) the same
    coasting drifts by ``B (nu_k - nu_k-1)`` per frame.
    """
    model, _, _, states, _, inputs = synthetic_system(seed=4, n=6)
    clean = np.array(states[:1])
    for nu in inputs[:5]:
        clean = np.vstack([clean, model.A @ clean[-1] + model.B @ nu])
    kf = LineKalmanFilter(model, max_coast=10)
    kf.step(Line(*clean[0]), inputs[0])
    for k in range(1, 6):
        kf.step(None, inputs[k])
        np.testing.assert_allclose(kf.state, clean[k], rtol=1e-12, atol=1e-9)
    late = LineKalmanFilter(model, max_coast=10)
    late.step(Line(*clean[0]), None)
    late.step(None, inputs[0])  # the previous code's pairing: nu_0 arrives one frame late
    assert np.abs(late.state - clean[1]).max() > 1e-3


def test_numpy_validation_filter_equals_the_line_filter() -> None:
    """``kalman_noise.filter_segment`` (identify's validation) is the run's filter, equation for equation."""
    model, Q, R, _, meas, inputs = synthetic_system(seed=5, n=80)
    kf = LineKalmanFilter(model, Q=Q, R=R)
    ref = []
    for z, nu in zip(meas, inputs, strict=True):
        kf.step(Line(*z), nu)
        ref.append(kf.state)
    out, innov = filter_segment(model.A, model.B, Q, R, meas, inputs)
    np.testing.assert_allclose(out, np.array(ref), rtol=1e-9, atol=1e-9)
    assert np.isnan(innov[0]).all() and np.isfinite(innov[1:]).all()


def test_noise_choice_model_or_authors() -> None:
    model, Q, R, *_ = synthetic_system(n=1)
    with_noise = LinearModel(model.A, model.B, "camera", dt=1 / 15, Q=Q, R=R)
    q, r, src = filter_noise(with_noise, "model")
    np.testing.assert_array_equal(q, Q)
    np.testing.assert_array_equal(r, R)
    assert src == "model"
    q, r, src = filter_noise(with_noise, "authors")
    np.testing.assert_array_equal(q, 100.0 * np.eye(4))  # DESIGN step 2, the authors' values
    np.testing.assert_array_equal(r, 0.01 * np.diag([10.0, 10.0, 100.0, 100.0]))
    assert src == "authors"
    q, r, src = filter_noise(model, "model")  # no identified noise in the model: the authors'
    np.testing.assert_array_equal(q, DEFAULT_Q)
    np.testing.assert_array_equal(r, DEFAULT_R)
    q, _, src = filter_noise(with_noise, "model", Q=np.diag([1.0, 2.0, 3.0, 4.0]))
    np.testing.assert_array_equal(q, np.diag([1.0, 2.0, 3.0, 4.0]))
    assert src == "model with kalman.Q"
    with pytest.raises(ConfigError, match=r"kalman\.noise"):
        filter_noise(model, "tuned")


def test_pipeline_applies_kalman_noise_authors() -> None:
    from pvreplay.pipeline.replay import ReplayPipeline
    from pvreplay.settings.pipeline import load_config

    model, Q, R, *_ = synthetic_system(n=1)
    with_noise = LinearModel(model.A, model.B, "camera", dt=1 / 15, Q=Q, R=R)
    for noise, q, r in (("model", Q, R), ("authors", DEFAULT_Q, DEFAULT_R)):
        cfg = load_config(preset="sim", overrides={"kalman.noise": noise, "kalman.prediction": "dmd"})
        pipe = ReplayPipeline(cfg, model=with_noise, solver=object())
        for f in (pipe.filters.left, pipe.filters.right):
            np.testing.assert_array_equal(f._kf.Q, q)
            np.testing.assert_array_equal(f._kf.R, r)
        assert pipe.noise_source == noise


def _stable_model(dt: float = 1 / 15) -> LinearModel:
    """A model whose A is the exponential of a known continuous system (so it has a real logarithm)."""
    from scipy.linalg import expm

    rng = np.random.default_rng(6)
    Ac = -0.5 * np.eye(4) + 0.2 * rng.standard_normal((4, 4))
    Bc = rng.standard_normal((4, 6))
    M = np.zeros((10, 10))
    M[:4, :4], M[:4, 4:] = Ac, Bc
    E = expm(M * dt)
    return LinearModel(E[:4, :4], E[:4, 4:], "camera", dt=dt, Q=np.eye(4), R=2 * np.eye(4))


def test_dt_conversion_same_interval_is_identity_and_double_is_two_held_steps() -> None:
    m = _stable_model()
    same = convert_dt(m, m.dt)
    np.testing.assert_allclose(same.A, m.A, atol=1e-10)
    np.testing.assert_allclose(same.B, m.B, atol=1e-10)
    double = convert_dt(m, 2 * m.dt)
    # two steps with nu held: s2 = A (A s0 + B nu) + B nu
    np.testing.assert_allclose(double.A, m.A @ m.A, atol=1e-10)
    np.testing.assert_allclose(double.B, m.A @ m.B + m.B, atol=1e-10)
    np.testing.assert_allclose(double.Q, 2 * m.Q)
    np.testing.assert_array_equal(double.R, m.R)
    back = convert_dt(convert_dt(m, m.dt / 3), m.dt)
    np.testing.assert_allclose(back.A, m.A, atol=1e-9)
    np.testing.assert_allclose(back.B, m.B, atol=1e-9)
    assert double.dt == 2 * m.dt and double.provenance["converted_from_dt"] == m.dt


def test_dt_check_warns_converts_or_refuses() -> None:
    m = _stable_model(dt=0.05)
    same, warning = model_for_interval(m, 0.054)  # 8 % apart: used as identified
    assert same is m and warning is None
    assert model_for_interval(m, None) == (m, None)
    conv, warning = model_for_interval(m, 1 / 15)
    assert warning is not None and "50.00 ms" in warning and "66.67 ms" in warning
    np.testing.assert_allclose(conv.A, convert_dt(m, 1 / 15).A)
    flip = LinearModel(np.diag([1.0, -0.5, 0.9, 1.0]), m.B, "camera", dt=0.05)
    with pytest.raises(ConfigError, match="cannot be converted") as info:
        model_for_interval(flip, 0.1)
    assert "0.05 s" in str(info.value) and "0.1 s" in str(info.value)
    with pytest.raises(ConfigError, match="'dt': unknown"):
        convert_dt(LinearModel(m.A, m.B, "camera"), 0.1)


def test_pipeline_converts_a_model_of_another_interval_with_a_warning(
    caplog: pytest.LogCaptureFixture,
) -> None:
    from pvreplay.pipeline.replay import ReplayPipeline
    from pvreplay.settings.pipeline import load_config

    cfg = load_config(preset="sim")
    m = _stable_model(dt=0.05)
    with caplog.at_level("WARNING", logger="pvreplay"):
        pipe = ReplayPipeline(cfg, model=m, solver=object(), frame_dt=0.1)
    assert pipe.model.dt == 0.1
    np.testing.assert_allclose(pipe.filters.left._kf.F, m.A @ m.A, atol=1e-10)
    assert any("50.00 ms" in r.getMessage() and "100.00 ms" in r.getMessage() for r in caplog.records)
    assert ReplayPipeline(cfg, model=m, solver=object(), frame_dt=0.052).model is m
    flip = LinearModel(np.diag([1.0, -0.5, 0.9, 1.0]), m.B, "camera", dt=0.05)
    with pytest.raises(ConfigError, match="cannot be converted"):
        ReplayPipeline(cfg, model=flip, solver=object(), frame_dt=0.1)
