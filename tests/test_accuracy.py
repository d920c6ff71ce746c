"""The whole replay on the bundled simulated inspection flight, scored against its truth topic.

Independent truth: the simulator's exact projection of the array centre line
(``/pvreplay/truth/features``), not anything the pipeline computed. Three replays: ``fast``
with its default ``huber`` line fit, ``fast`` with ``extract.line_fit = "l1"`` (the authors'
fit, which must reproduce ``reference`` row for row) and ``reference``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pvreplay.io.formats.open import open_log
from pvreplay.io.messages.decoder import MessageDecoder
from tests.conftest import REPO, run_cli

SAMPLE = REPO / "data" / "samples" / "inspection.mcap"
TRUTH = "/pvreplay/truth/features"


def _truth(path: Path) -> pd.DataFrame:
    rows = {}
    with open_log(path) as reader:
        decoder = MessageDecoder(reader.topics(), path=path)
        for raw in reader.messages([TRUTH]):
            msg = decoder.deserialize(raw)
            labels = [d.label for d in msg.layout.dim]
            rows[decoder.stamp_ns(raw)] = dict(zip(labels, np.asarray(msg.data, dtype=float), strict=True))
    return pd.DataFrame.from_dict(rows, orient="index")


@pytest.fixture(scope="module")
def replays(tmp_path_factory: pytest.TempPathFactory) -> dict[str, pd.DataFrame]:
    if not SAMPLE.is_file():
        pytest.fail(f"bundled sample missing: {SAMPLE} (regenerate with make samples)")
    out = {}
    for name, impl, line_fit in (
        ("fast", "fast", None),
        ("fast_l1", "fast", "l1"),
        ("reference", "reference", None),
    ):
        root = tmp_path_factory.mktemp(name)
        # the fits themselves: the Kalman prediction that passes them through (dmd, gain ~1;
        # the default camera-motion filter smooths them over frames, see test_kalman_interaction)
        config = root / "config.toml"
        fit = "" if line_fit is None else f'[extract]\nline_fit = "{line_fit}"\n'
        config.write_text(f'{fit}[kalman]\nprediction = "dmd"\n', encoding="utf-8")
        args = ["run", str(SAMPLE), "--out", str(root), "--preset", "sim", "--extractor", impl]
        args += ["--config", str(config)]
        result = run_cli(*args)
        assert result.code == 0, result.err
        out[name] = pd.read_csv(root / "inspection" / "frames.csv")
    return out


def test_every_frame_has_a_row_and_is_ok(replays: dict[str, pd.DataFrame]) -> None:
    frames = replays["fast"]
    with open_log(SAMPLE) as reader:
        colors = [t.count for t in reader.topics() if t.name.startswith("/camera/color/image_raw")]
    assert len(frames) == colors[0]
    assert (frames["status"] == "ok").mean() > 0.95


def test_extractor_accuracy_against_truth(replays: dict[str, pd.DataFrame]) -> None:
    truth = _truth(SAMPLE).add_prefix("true_")
    joined = replays["fast"].set_index("t_ns").join(truth, how="inner")
    assert len(joined) == len(replays["fast"])
    ok = joined[joined["status"] == "ok"]
    assert np.median(np.abs(ok["r_px"] - ok["true_r_px"])) <= 3.0
    assert np.median(np.abs(ok["theta_rad"] - ok["true_theta_rad"])) <= 0.01


def test_fast_with_l1_and_reference_extractors_give_identical_rows(replays: dict[str, pd.DataFrame]) -> None:
    cols = ["l_vx", "l_vy", "l_x0", "l_y0", "r_vx", "r_vy", "r_x0", "r_y0", "status"]
    pd.testing.assert_frame_equal(replays["fast_l1"][cols], replays["reference"][cols])


def test_huber_line_fit_is_no_less_accurate_than_l1(replays: dict[str, pd.DataFrame]) -> None:
    """DESIGN step 1 "Line fit": median and p95 of both errors within 5 % of the authors' fit."""
    truth = _truth(SAMPLE).add_prefix("true_")
    errors = {}
    for name in ("fast", "fast_l1"):
        joined = replays[name].set_index("t_ns").join(truth, how="inner")
        ok = joined[joined["status"] == "ok"]
        errors[name] = {
            "r": np.abs(ok["r_px"] - ok["true_r_px"]),
            "theta": np.abs(ok["theta_rad"] - ok["true_theta_rad"]),
        }
    for feature in ("r", "theta"):
        for q in (50, 95):
            huber = float(np.percentile(errors["fast"][feature], q))
            l1 = float(np.percentile(errors["fast_l1"][feature], q))
            assert huber <= 1.05 * l1, f"{feature} p{q}: huber {huber:.4g} > 1.05 x l1 {l1:.4g}"
