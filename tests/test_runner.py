"""``pvreplay run`` end to end on small MCAP logs written into tmp_path with pvreplay's own writer.

The logs carry broken content on purpose (color data shorter than height*step, a header
stamp that goes backwards, NaN odometry) so that the per-frame statuses, the one-row-per-frame
rule and the summary are checked through the real reader, synchroniser and CLI.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from pvreplay.settings.pipeline import load_config
from tests.conftest import run_cli
from tests.test_replay import INTR, draw_scene, truth_nu_c

T0 = 1_700_000_000_000_000_000
FRAME_NS = 66_666_667  # 15 fps
ODOM_NS = 20_000_000  # 50 Hz

DESIGN_COLUMNS = [
    *["t_ns", "frame", "status", "l_vx", "l_vy", "l_x0", "l_y0", "r_vx", "r_vy", "r_x0", "r_y0"],
    *[
        "lf_vx",
        "lf_vy",
        "lf_x0",
        "lf_y0",
        "rf_vx",
        "rf_vy",
        "rf_x0",
        "rf_y0",
        "u1",
        "v1",
        "u2",
        "v2",
        "r_px",
        "theta_rad",
        "err_r",
        "err_theta",
    ],
    *[
        "depth_m",
        "eta_z",
        "x",
        "y",
        "z",
        "psi",
        "u",
        "v",
        "w",
        "wz",
        "tw_vx",
        "tw_vy",
        "tw_vz",
        "tw_wx",
        "tw_wy",
        "tw_wz",
    ],
    *["nu_c_vx", "nu_c_vy", "nu_c_vz", "nu_c_wx", "nu_c_wy", "nu_c_wz", "nu_d_vx", "nu_d_vz"],
    *["nu_ref_u", "nu_ref_v", "nu_ref_w", "nu_ref_r", "nmpc_status", "nmpc_iters"],
    *["t_decode_ms", "t_extract_ms", "t_kalman_ms", "t_servo_ms", "t_nmpc_ms", "t_total_ms"],
]
CMD = ["cmd_vx", "cmd_vy", "cmd_vz", "cmd_wx", "cmd_wy", "cmd_wz"]

BROKEN_DATA, BACKWARDS, NAN_ODOM = 3, 6, 9


def write_log(
    path: Path,
    n: int = 12,
    *,
    broken: bool = True,
    depth: bool = True,
    odom: bool = True,
    all_broken: bool = False,
) -> Path:
    """An inspection-like log: color, aligned depth, CameraInfo at 15 fps; odometry, commands at 50 Hz."""
    from pvreplay.io.write.logs import open_writer

    with open_writer(path, "mcap", chunk_size=256 * 1024) as w:
        end = T0 + n * FRAME_NS
        if odom:
            for k, t in enumerate(range(T0, end, ODOM_NS)):
                bad = broken and abs(t - (T0 + NAN_ODOM * FRAME_NS)) < 30_000_000
                pos = (math.nan, 0.0, 4.3) if bad else (0.02 * k, 0.0, 4.3)
                w.add_odometry(
                    "/dji_sdk/odometry",
                    t,
                    position=pos,
                    yaw=0.0,
                    linear=(0.3, 0.0, 0.0),
                    angular=(0, 0, 0.01),
                )
                w.add_twist("/m100/velocityControl", t, (0.25, 0.01, 0.0), (0.0, 0.0, 0.02))
        for i in range(n):
            t = T0 + i * FRAME_NS
            bgr, dep = draw_scene(25.0 - 3 * i, 0.06 - 0.01 * i, seed=i)
            w.add_camera_info(
                "/camera/color/camera_info",
                t,
                width=640,
                height=480,
                fx=INTR.fx,
                fy=INTR.fy,
                cx=INTR.cx,
                cy=INTR.cy,
            )
            if all_broken or (broken and i == BROKEN_DATA):
                w.add_message(
                    "/camera/color/image_raw", "sensor_msgs/msg/Image", t, _image_msg(t, b"\0" * 10)
                )
            elif broken and i == BACKWARDS:  # recorded in order, stamped 200 ms in the past
                msg = _image_msg(t - 200_000_000, bgr.tobytes())
                w.add_message("/camera/color/image_raw", "sensor_msgs/msg/Image", t, msg)
            else:
                w.add_color("/camera/color/image_raw", t, bgr)
            if depth:
                w.add_depth("/camera/aligned_depth_to_color/image_raw", t, dep)
    return path


def _image_msg(stamp: int, data: bytes) -> dict:
    return {
        "header": {"stamp": stamp, "frame_id": "camera_color_optical_frame"},
        "height": 480,
        "width": 640,
        "encoding": "bgr8",
        "is_bigendian": 0,
        "step": 1920,
        "data": np.frombuffer(data, np.uint8),
    }


def read_rows(csv_path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with csv_path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        return list(reader.fieldnames or []), list(reader)


def num(row: dict[str, str], key: str) -> float:
    return float(row[key]) if row[key] != "" else math.nan


@pytest.fixture(scope="module")
def replayed(tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    root = tmp_path_factory.mktemp("run")
    log = write_log(root / "flight.mcap")
    out = root / "out"
    r = run_cli("run", str(log), "--out", str(out), "--mcap-out", str(root / "annotated.mcap"))
    return SimpleNamespace(log=log, out=out, root=root, result=r, run_dir=out / "flight")


def test_run_writes_one_row_per_color_frame(replayed: SimpleNamespace) -> None:
    r = replayed.result
    assert r.code == 0, r.err
    assert str(replayed.run_dir) in r.out and "mean |error|" in r.out and "nmpc" in r.out
    columns, rows = read_rows(replayed.run_dir / "frames.csv")
    assert columns[: len(DESIGN_COLUMNS)] == DESIGN_COLUMNS
    assert set(CMD) <= set(columns)
    assert len(rows) == 12
    assert [int(x["frame"]) for x in rows] == list(range(12))
    status = [x["status"] for x in rows]
    assert status[BROKEN_DATA] == "decode_error"
    assert status[BACKWARDS] == "time_backwards"
    assert status[NAN_ODOM] == "nan_odom"
    others = [s for i, s in enumerate(status) if i not in (BROKEN_DATA, BACKWARDS, NAN_ODOM)]
    assert others == ["ok"] * 9
    assert "image data" in rows[BROKEN_DATA]["flags"]
    assert num(rows[0], "cmd_vx") == pytest.approx(0.25)


def test_rows_recompute_independently(replayed: SimpleNamespace) -> None:
    cfg = load_config()
    _, rows = read_rows(replayed.run_dir / "frames.csv")
    checked = 0
    for row in rows:
        if row["status"] not in ("ok", "time_backwards"):
            continue
        ns = SimpleNamespace(**{k: num(row, k) for k in ("u1", "v1", "u2", "v2", "depth_m", "eta_z", "w")})
        nu_c = np.array([num(row, f"nu_c_{k}") for k in ("vx", "vy", "vz", "wx", "wy", "wz")])
        np.testing.assert_allclose(nu_c, truth_nu_c(ns, cfg), rtol=1e-6, atol=1e-7)
        nu_ref = np.array([num(row, k) for k in ("nu_ref_u", "nu_ref_v", "nu_ref_w", "nu_ref_r")])
        assert np.all(np.abs(nu_ref) <= np.array(cfg.nmpc.u_max) + 1e-9)
        assert num(row, "nmpc_z_max") <= 4.5 + 1e-6
        assert row["nmpc_status"] == "ok" and int(row["nmpc_iters"]) >= 1
        checked += 1
    assert checked == 10


def test_summary_fields(replayed: SimpleNamespace) -> None:
    s = json.loads((replayed.run_dir / "summary.json").read_text())
    data = replayed.log.read_bytes()
    assert s["input"]["size_bytes"] == len(data)
    assert s["input"]["sha256"] == hashlib.sha256(data).hexdigest()
    assert s["input"]["format"] == "mcap" and s["input"]["truncated"] is False
    assert s["topics"]["color"]["topic"] == "/camera/color/image_raw" and s["topics"]["color"]["reason"]
    assert s["topics"]["cmd"]["topic"] == "/m100/velocityControl"
    assert s["camera"]["source"] == "camera_info"
    assert s["config"]["servo"]["K"] == [150.0, 0.5] and s["config"]["nmpc"]["solver"] == "rti"
    assert s["frames"] == 12 and sum(s["counts"].values()) == 12
    assert s["counts"]["ok"] == 9 and s["counts"]["decode_error"] == 1
    _, rows = read_rows(replayed.run_dir / "frames.csv")
    for key in ("err_r", "err_theta", "err_vx"):
        a = np.abs([num(x, key) for x in rows if x[key] != ""])
        mean = a.sum() / a.size
        std = math.sqrt(((a - mean) ** 2).sum() / (a.size - 1))
        assert s["statistics"][key]["mean"] == pytest.approx(mean, rel=1e-12)
        assert s["statistics"][key]["std"] == pytest.approx(std, rel=1e-9)
        assert s["statistics"][key]["n"] == a.size
    for stage in ("extract", "kalman", "servo", "nmpc", "total"):
        t = s["runtime_ms"][stage]
        assert 0 < t["median"] <= t["p95"] and t["mean"] > 0
    assert s["runtime_ms"]["extract"]["n"] == 11  # all but the undecodable frame
    for name in ("errors", "commands", "trajectory", "runtime"):
        png = replayed.run_dir / "plots" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_annotated_mcap_has_standard_types(replayed: SimpleNamespace) -> None:
    from pvreplay.io.formats.open import open_log

    with open_log(replayed.root / "annotated.mcap") as reader:
        topics = {t.name: t for t in reader.topics()}
    assert topics["/pvreplay/annotations"].msgtype == "foxglove_msgs/msg/ImageAnnotations"
    assert topics["/pvreplay/annotations"].count == 11
    assert topics["/pvreplay/color"].msgtype == "sensor_msgs/msg/Image"  # the input, passed through
    assert topics["/pvreplay/mask/rgb"].count == 11
    # the frame stamped 200 ms in the past has no depth partner within the 20 ms slop
    assert topics["/pvreplay/mask/depth"].count == 10
    assert topics["/pvreplay/nu_c"].msgtype == "geometry_msgs/msg/TwistStamped"
    assert topics["/pvreplay/nu_c"].count == 10  # no command on the decode_error and nan_odom frames
    assert topics["/pvreplay/state"].count == 12
    assert all(t.encoding == "cdr" for t in topics.values())
    import cv2
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    seen = {}
    with (replayed.root / "annotated.mcap").open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages():
            seen.setdefault(channel.topic, msg)
    mask = seen["/pvreplay/mask/rgb"]
    assert mask.format == "png"
    assert cv2.imdecode(np.frombuffer(bytes(mask.data), np.uint8), cv2.IMREAD_UNCHANGED).shape == (480, 640)
    nu_c = seen["/pvreplay/nu_c"].twist
    assert math.isfinite(nu_c.linear.x) and seen["/pvreplay/state"].status == "ok"


def test_existing_output_needs_force(replayed: SimpleNamespace) -> None:
    r = run_cli("run", str(replayed.log), "--out", str(replayed.out))
    assert r.code == 2 and "output folder exists" in r.err and "--force" in r.err
    r = run_cli("run", str(replayed.log), "--out", str(replayed.out), "--force", "--nmpc", "ipopt")
    assert r.code == 0, r.err
    s = json.loads((replayed.run_dir / "summary.json").read_text())
    assert s["config"]["nmpc"]["solver"] == "ipopt"
    assert not [p for p in replayed.out.iterdir() if p.name.startswith(".")]  # no temporary folder left


def test_log_without_depth_and_odometry(tmp_path: Path) -> None:
    log = write_log(tmp_path / "rgb_only.mcap", n=4, broken=False, depth=False, odom=False)
    r = run_cli("run", str(log), "--out", str(tmp_path / "o"))
    assert r.code == 0, r.err
    columns, rows = read_rows(tmp_path / "o" / "rgb_only" / "frames.csv")
    assert "cmd_vx" not in columns  # no command topic, no logged-command columns
    assert [x["status"] for x in rows] == ["no_odom"] * 4
    assert all("no_depth" in x["flags"] for x in rows)
    assert all(x["r_px"] != "" and x["nu_c_vx"] == "" for x in rows)


def test_no_frame_processed_is_exit_1(tmp_path: Path) -> None:
    log = write_log(tmp_path / "dead.mcap", n=3, all_broken=True)
    r = run_cli("run", str(log), "--out", str(tmp_path / "o"))
    assert r.code == 1
    # The decode problems are warned first (once per kind), then the one error line.
    *warnings, error = r.err.strip().splitlines()
    assert "no frame could be processed" in error and error.startswith("error:")
    assert all(w.startswith("warning:") for w in warnings)
    _, rows = read_rows(tmp_path / "o" / "dead" / "frames.csv")
    assert [x["status"] for x in rows] == ["decode_error"] * 3


def test_bad_input_is_exit_2(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a log at all")
    r = run_cli("run", str(junk), "--out", str(tmp_path / "o"))
    assert r.code == 2 and r.err.startswith("error:") and "junk.mcap" in r.err
    assert not (tmp_path / "o" / "junk").exists()


def test_several_logs_with_workers(tmp_path: Path) -> None:
    a = write_log(tmp_path / "a.mcap", n=3, broken=False)
    b = tmp_path / "b.mcap"
    shutil.copy(a, b)
    r = run_cli("run", str(a), str(b), "--out", str(tmp_path / "o"), "--workers", "2")
    assert r.code == 0, r.err
    for stem in ("a", "b"):
        _, rows = read_rows(tmp_path / "o" / stem / "frames.csv")
        assert [x["status"] for x in rows] == ["ok"] * 3
    assert "2 logs replayed" in r.out


def test_no_log_runs_the_bundled_sample(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from pvreplay.commands import run as runner

    log = write_log(tmp_path / "inspection.mcap", n=2, broken=False)
    monkeypatch.setattr(runner, "default_sample", lambda: log)
    r = run_cli("run", "--out", str(tmp_path / "o"))
    assert r.code == 0, r.err
    assert "bundled inspection sample" in r.out
    summary = json.loads((tmp_path / "o" / "inspection" / "summary.json").read_text())
    # the sample is a simulated flight: replayed with the simulator's preset unless told otherwise
    assert summary["config"]["preset"] == "sim"
    r = run_cli("run", "--out", str(tmp_path / "o2"), "--preset", "real")
    assert r.code == 0, r.err
    summary = json.loads((tmp_path / "o2" / "inspection" / "summary.json").read_text())
    assert summary["config"]["preset"] == "real"


def test_several_logs_on_a_dask_cluster(tmp_path: Path) -> None:
    distributed = pytest.importorskip("dask.distributed")
    a = write_log(tmp_path / "a.mcap", n=3, broken=False)
    b = tmp_path / "b.mcap"
    shutil.copy(a, b)
    with (
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None
        ) as cluster,
    ):
        r = run_cli(
            "run", str(a), str(b), "--out", str(tmp_path / "o"), "--scheduler", cluster.scheduler_address
        )
    assert r.code == 0, r.err
    for stem in ("a", "b"):
        _, rows = read_rows(tmp_path / "o" / stem / "frames.csv")
        assert [x["status"] for x in rows] == ["ok"] * 3


def test_unreachable_dask_scheduler_is_one_error_line(tmp_path: Path) -> None:
    pytest.importorskip("dask.distributed")
    a = write_log(tmp_path / "a.mcap", n=1, broken=False)
    r = run_cli("run", str(a), "--out", str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:9")
    assert r.code == 2
    assert r.err.startswith("error: cannot reach the Dask scheduler")


def test_depth_on_another_clock_is_explained(tmp_path: Path) -> None:
    import numpy as np

    from pvreplay.io.write.logs import open_writer

    log = tmp_path / "offset.mcap"
    rng = np.random.default_rng(0)
    with open_writer(log, "mcap") as w:
        for i in range(5):
            t = 1_000_000_000 + i * 66_000_000
            w.add_color("/camera/color/image_raw", t, rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
            depth = np.full((48, 64), 3000, np.uint16)
            w.add_depth("/camera/aligned_depth_to_color/image_raw", t + 12_300_000_000, depth)
    r = run_cli("run", str(log), "--out", str(tmp_path / "o"))
    assert r.code == 0, r.err
    assert "no color frame got a depth image" in r.err and "after color stamps" in r.err
    _, rows = read_rows(tmp_path / "o" / "offset" / "frames.csv")
    assert len(rows) == 5
