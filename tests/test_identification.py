"""The whole ``identify`` path: frames.csv / logs in, model.json + report + plots out, CLI errors."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pvreplay.cli import main
from pvreplay.commands.identify import identify
from pvreplay.identification.options import LINE_COLUMNS, TWIST_COLUMNS, ColumnsError, IdentifyOptions
from pvreplay.pipeline.camera import DEFAULT_EXTRINSICS
from pvreplay.pipeline.identify import IllPosedError
from pvreplay.pipeline.kalman import load_model

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "samples" / "manual.mcap"
DT_NS = 66_666_667  # 15 Hz camera


def _truth(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    a = np.eye(4) + 0.02 * rng.standard_normal((4, 4))
    a /= max(1.0, np.abs(np.linalg.eigvals(a)).max() / 0.98)
    return a, 0.1 * rng.standard_normal((4, 6))


def _frames_csv(
    path: Path, a: np.ndarray, b: np.ndarray, *, m: int = 3000, noise: float = 1e-4, seed: int = 1
) -> Path:
    """A frames.csv as ``pvreplay run`` writes it, from a known line model, with a few bad frames."""
    rng = np.random.default_rng(seed)
    tw = rng.standard_normal((m, 6))
    cols: dict[str, np.ndarray] = {"t_ns": 10**18 + DT_NS * np.arange(m, dtype=np.int64)}
    for side, names in LINE_COLUMNS.items():
        s = np.zeros((m, 4))
        s[0] = rng.standard_normal(4)
        for k in range(m - 1):
            s[k + 1] = a @ s[k] + b @ tw[k]
        s += noise * rng.standard_normal(s.shape)
        if side == "right":
            s[m // 2 : m // 2 + 10] = np.nan  # the right line is lost for a while: a gap in that stream only
        cols.update({n: s[:, i] for i, n in enumerate(names)})
    cols.update({n: tw[:, i] for i, n in enumerate(TWIST_COLUMNS)})
    df = pd.DataFrame(cols)
    df.insert(1, "frame", np.arange(m))
    df.insert(2, "status", "ok")
    # Frames whose timing cannot be trusted carry junk; they must split the data, not enter it.
    junk = [m // 4, m // 4 + 1, 3 * m // 4]
    df.loc[junk, "status"] = "time_backwards"
    df.loc[junk, list(LINE_COLUMNS["left"])] = 1e3
    lost = slice(m // 2 - 20, m // 2 - 18)
    df.loc[lost, "status"] = "no_odom"
    df.loc[lost, list(TWIST_COLUMNS)] = np.nan
    df.to_csv(path, index=False)
    return path


def _rel(x: np.ndarray, y: np.ndarray) -> float:
    return float(np.linalg.norm(x - y) / np.linalg.norm(y))


def test_recovers_a_known_model_from_a_frames_csv(tmp_path: Path) -> None:
    a, b = _truth()
    csv = _frames_csv(tmp_path / "frames.csv", a, b)
    res = identify([csv], tmp_path / "out", IdentifyOptions(estimate_noise=True))
    model = load_model(tmp_path / "out" / "model.json")
    assert _rel(model.A, a) < 1e-3
    assert _rel(model.B, b) < 1e-3
    assert model.input_frame == "camera"
    assert model.dt == pytest.approx(DT_NS / 1e9)
    # the noise is written (its accuracy needs a smooth truth: tests/test_filter_quality.py)
    for m in (model.Q, model.R):
        assert m is not None and np.allclose(m, m.T) and np.linalg.eigvalsh(m).min() > 0
    prov = model.provenance
    assert prov["inputs"][0]["sha256"] == hashlib.sha256(csv.read_bytes()).hexdigest()
    assert prov["pvreplay_version"] and prov["created"]
    sec = res.report["lines"]["pooled"]
    assert sec["stable"] and max(sec["eigenvalue_abs"]) < 1.0
    assert sec["train"]["segments"] >= 5  # left split by the junk and the no_odom frames, right by its gap
    for key in ("one_step", "h30"):
        v = sec["validation"][key]
        assert v["beats_persistence"] and v["nrmse_total"] < v["persistence_nrmse_total"]
    report = json.loads((tmp_path / "out" / "identify_report.json").read_text())
    assert np.allclose(report["lines"]["pooled"]["A"], model.A)
    names = {Path(p).name for p in report["plots"]}
    assert names == {"pooled_prediction.png", "pooled_residuals.png", "pooled_eigenvalues.png"}
    for p in report["plots"]:
        assert (tmp_path / "out" / p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_body_frame_model_and_per_line_models(tmp_path: Path) -> None:
    a, b_cam = _truth(seed=4)
    csv = _frames_csv(tmp_path / "frames.csv", a, b_cam, m=1500)
    opts = IdentifyOptions(input_frame="body", per_line=True, plots=False, csv_twist_frame="camera")
    res = identify([csv], tmp_path / "out", opts)
    assert set(res.models) == {"left", "right"}
    b_body = b_cam @ DEFAULT_EXTRINSICS.T_inv  # B_cam nu_cam = B_cam T^-1 nu_body
    for side in ("left", "right"):
        model = load_model(tmp_path / "out" / f"model_{side}.json")
        assert model.input_frame == "body"
        assert _rel(model.B, b_body) < 2e-3
        assert _rel(model.A, a) < 2e-3


def test_csv_route_trains_only_on_frames_with_two_valid_lines(tmp_path: Path) -> None:
    """A one-sided fit, or two fits one of which is outside 45-135 degrees (``no_lines``), never enters.

    Their line columns hold junk here: had they entered, A and B would be far off.
    """
    a, b = _truth(seed=5)
    csv = _frames_csv(tmp_path / "frames.csv", a, b, m=2000)
    df = pd.read_csv(csv)
    df["flags"] = ""
    out_of_range = np.arange(100, 2000, 97)  # both fitted, one outside the angle range: flagged
    df.loc[out_of_range, list(LINE_COLUMNS["left"])] = 50.0
    df.loc[out_of_range, "flags"] = "no_lines"
    one_sided = np.arange(150, 2000, 89)  # only the left line fitted (a CSV without flags says no more)
    df.loc[one_sided, list(LINE_COLUMNS["left"])] = -50.0
    df.loc[one_sided, list(LINE_COLUMNS["right"])] = np.nan
    df.to_csv(csv, index=False)
    res = identify([csv], tmp_path / "out", IdentifyOptions(plots=False))
    model = load_model(tmp_path / "out" / "model.json")
    assert _rel(model.A, a) < 1e-3
    assert _rel(model.B, b) < 1e-3
    lost = set(out_of_range) | set(one_sided) | set(range(1000, 1010))  # and the fixture's right-line gap
    assert res.report["inputs"][0]["frames_with_both_lines"] == 2000 - len(lost)


def test_resampling_to_an_explicit_dt_is_reported(tmp_path: Path) -> None:
    a, b = _truth(seed=2)
    csv = _frames_csv(tmp_path / "frames.csv", a, b, m=800)
    res = identify([csv], tmp_path / "out", IdentifyOptions(dt=0.1, plots=False))
    sec = res.report["lines"]["pooled"]
    assert sec["resampled"] and sec["dt"] == 0.1
    assert load_model(tmp_path / "out" / "model.json").dt == 0.1
    assert "0.1 s grid" in res.report["notes"]["resampling"]


def test_csv_without_the_needed_columns_is_refused(tmp_path: Path) -> None:
    csv = tmp_path / "frames.csv"
    pd.DataFrame({"t_ns": [1, 2], "l_vx": [0.0, 0.1]}).to_csv(csv, index=False)
    with pytest.raises(ColumnsError, match=r"l_vy.*tw_wz"):
        identify([csv], tmp_path / "out", IdentifyOptions(plots=False))


def test_too_few_valid_samples_is_refused(tmp_path: Path) -> None:
    a, b = _truth()
    csv = _frames_csv(tmp_path / "frames.csv", a, b, m=3000)
    df = pd.read_csv(csv).iloc[:12]
    df.to_csv(csv, index=False)
    with pytest.raises(IllPosedError, match="too few"):
        identify([csv], tmp_path / "out", IdentifyOptions(plots=False))


def test_unexcited_twist_components_are_named(tmp_path: Path) -> None:
    a, b = _truth()
    csv = _frames_csv(tmp_path / "frames.csv", a, b, m=600)
    df = pd.read_csv(csv)
    df[["tw_wx", "tw_wy"]] = 0.0  # roll and pitch held by the autopilot
    df.to_csv(csv, index=False)
    with pytest.raises(IllPosedError, match=r"wx \(camera frame\), wy \(camera frame\).*--inputs"):
        identify([csv], tmp_path / "out", IdentifyOptions(plots=False))
    res = identify(
        [csv], tmp_path / "out", IdentifyOptions(inputs=("vx", "vy", "vz", "wz"), plots=False), force=True
    )
    model = load_model(res.models["pooled"])
    assert np.all(model.B[:, 3:5] == 0.0)
    assert res.report["lines"]["pooled"]["inputs_fixed_zero"] == ["wx", "wy"]


def test_existing_outputs_need_force(tmp_path: Path) -> None:
    a, b = _truth()
    csv = _frames_csv(tmp_path / "frames.csv", a, b, m=400)
    identify([csv], tmp_path / "out", IdentifyOptions(plots=False))
    with pytest.raises(Exception, match="--force"):
        identify([csv], tmp_path / "out", IdentifyOptions(plots=False))


def test_cli_end_to_end_and_error_lines(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b = _truth()
    csv = _frames_csv(tmp_path / "frames.csv", a, b, m=600)
    model_out = tmp_path / "default_model.json"
    main(["identify", str(csv), "--out", str(tmp_path / "o"), "--model-out", str(model_out)])
    out = capsys.readouterr().out
    assert "beats persistence" in out and "model.json" in out
    assert _rel(load_model(model_out).A, a) < 5e-3
    bad = tmp_path / "bad.csv"
    bad.write_text("t_ns,status\n1,ok\n")
    with pytest.raises(SystemExit) as exc:
        main(["identify", str(bad), "--out", str(tmp_path / "o2")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "lacks the columns" in err[0]
    # The installed entry point, as a user runs it: bad usage exits 2 with one line.
    proc = subprocess.run(
        [sys.executable, "-m", "pvreplay.cli", "identify", str(csv), "--input-frame", "world"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        check=False,
    )
    assert proc.returncode == 2
    err = proc.stderr.strip()
    assert (
        err.startswith("error: ")
        and "--input-frame" in err
        and "'world'" in err
        and len(err.splitlines()) == 1
    )


@pytest.mark.skipif(not SAMPLE.exists(), reason="bundled manual-flight sample not generated")
def test_manual_sample_model_beats_persistence(tmp_path: Path) -> None:
    from pvreplay.settings.pipeline import load_config

    opts = IdentifyOptions(inputs=("vx", "vy", "vz", "wz"), dynamics=True)
    res = identify([SAMPLE], tmp_path / "out", opts, load_config(preset="sim"))
    model = load_model(res.models["pooled"])
    sec = res.report["lines"]["pooled"]
    assert sec["validation"]["one_step"]["beats_persistence"]
    assert model.dynamics is not None and set(model.dynamics["fixed"]) >= {"X2", "X8"}
    # The simulator flies the authors' parameters: they come back from its odometry.
    from pvreplay.pipeline.dynamics import AUTHORS_X
    from pvreplay.pipeline.identify_dynamics import PARAM_NAMES

    for name in model.dynamics["identified"]:
        j = PARAM_NAMES.index(name)
        assert model.dynamics["X"][j] == pytest.approx(AUTHORS_X[j], rel=0.02)
