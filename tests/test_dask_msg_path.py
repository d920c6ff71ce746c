"""``--msg-path`` reaches Dask workers: each task carries the client's definition folders.

Local pool workers inherit ``PVREPLAY_MSG_PATH`` from the CLI's environment; a Dask worker
does not (it was started elsewhere, before the command). The log here is a Humble-style
rosbag2 bag (no definitions stored) whose odometry is a robot's own message type, defined
only in a ``--msg-path`` folder and read through ``[topics.odom]``; the cluster's worker
process is started before the command sets the variable, as a remote worker would be.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from pvreplay.io.messages import msgpath
from tests.conftest import run_cli
from tests.test_replay import INTR, draw_scene

T0 = 1_700_000_000_000_000_000
FRAME_NS = 66_666_667
STATE = "acme_msgs/msg/State"
DEFINITION = "float64[3] position\nfloat64 yaw\nfloat64[3] velocity\nfloat64[3] rates\n"
MAPPING = """
[topics.odom]
position = "/acme/state.position"
orientation = "/acme/state.yaw"
linear = "/acme/state.velocity"
angular = "/acme/state.rates"
"""


def _bag_without_definitions(path: Path, frames: int = 3) -> Path:
    """Colour, depth, camera info at 15 fps and ``/acme/state`` at 50 Hz, in a bag with no definition."""
    from pvreplay.io.write.logs import open_writer

    with open_writer(path, "ros2") as w:
        w.register_msg(STATE, DEFINITION)
        for k, t in enumerate(range(T0 - 100_000_000, T0 + frames * FRAME_NS + 100_000_000, 20_000_000)):
            state = {
                "position": np.array([0.01 * k, 0.0, 4.3]),
                "yaw": 0.0,
                "velocity": np.array([0.3, 0.0, 0.0]),
                "rates": np.array([0.0, 0.0, 0.01]),
            }
            w.add_message("/acme/state", STATE, t, state)
        for i in range(frames):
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
            w.add_color("/camera/color/image_raw", t, bgr)
            w.add_depth("/camera/aligned_depth_to_color/image_raw", t, dep)
    for db in path.glob("*.db3"):  # as Humble records it: no definitions in the storage
        con = sqlite3.connect(db)
        with con:
            con.execute("DROP TABLE IF EXISTS message_definitions")
        con.close()
    return path


@pytest.fixture
def flight(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[Path, Path, Path]:
    monkeypatch.delenv(msgpath.MSG_PATH_ENV, raising=False)
    log = _bag_without_definitions(tmp_path / "acme")
    defs = tmp_path / "defs"
    (defs / "acme_msgs" / "msg").mkdir(parents=True)
    (defs / "acme_msgs" / "msg" / "State.msg").write_text(DEFINITION, encoding="utf-8")
    config = tmp_path / "acme.toml"
    config.write_text(MAPPING, encoding="utf-8")
    return log, defs, config


def test_the_type_is_only_in_the_msg_path_folder(flight: tuple[Path, Path, Path], tmp_path: Path) -> None:
    log, defs, config = flight
    without = run_cli("run", str(log), "--config", str(config), "--out", str(tmp_path / "o0"))
    assert without.code == 2 and "acme_msgs/msg/State" in without.err, without.err
    serial = run_cli(
        "run", str(log), "--config", str(config), "--out", str(tmp_path / "o1"), "--msg-path", str(defs)
    )
    assert serial.code == 0, serial.err


def test_dask_workers_resolve_the_msg_path_definitions(
    flight: tuple[Path, Path, Path], tmp_path: Path
) -> None:
    distributed = pytest.importorskip("dask.distributed")
    log, defs, config = flight
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        r = run_cli(
            "run",
            str(log),
            "--config",
            str(config),
            "--out",
            str(tmp_path / "o"),
            "--msg-path",
            str(defs),
            "--scheduler",
            cluster.scheduler_address,
        )
        grid = tmp_path / "grid.toml"
        grid.write_text("servo.vx_max = [0.5, 1.0]\n", encoding="utf-8")
        swept = run_cli(
            "sweep",
            str(log),
            "--grid",
            str(grid),
            "--config",
            str(config),
            "--out",
            str(tmp_path / "sweep"),
            "--msg-path",
            str(defs),
            "--scheduler",
            cluster.scheduler_address,
        )
    assert swept.code == 0, swept.err
    table = json.loads((tmp_path / "sweep" / "sweep.json").read_text())
    assert table["pairs"] == 2 and table["failed"] == 0, table  # none failed for want of the definition
    assert [row["status"] for row in table["rows"]] == ["ok", "ok"]
    assert r.code == 0, r.err
    summary = json.loads((tmp_path / "o" / "acme" / "summary.json").read_text())
    assert summary["topics"]["odom"]["topic"] == "/acme/state"
    assert summary["counts"]["no_odom"] == 0 and summary["frames"] == 3
