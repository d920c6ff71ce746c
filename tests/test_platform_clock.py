"""The PX4 clock's offset: the minimum of (log time - PX4 time) over the first second, not the first's.

A PX4 log whose first odometry message was logged 40 ms late (a DDS burst at start-up, the
next ones draining it), the others 0.5-3 ms late: the offset measured on that first message
alone would shift every odometry sample by 40 ms (2 cm at the flight's 0.55 m/s). The least
delayed message of the first second gives the offset within its own 0.5 ms, and ``info``,
the frames and ``summary.json`` show that same offset.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pvreplay.commands.info import inspect_log
from pvreplay.io.stream.frames import FrameSource
from tests.conftest import run_cli
from tests.platform_logs import BOOT_NS, Flight, _px4
from tests.test_platforms import RATES, _known_flight, _truth

ODOM = "/fmu/out/vehicle_odometry"
FIRST_DELAY_NS = 40_000_000
LEAST_DELAY_NS = 500_000  # the least delayed message of the first second (the 8th)


def _delay(k: int) -> int:
    """The transport delay of the k-th odometry message: a start-up burst (40, 31, 22, 13, 4 ms, still
    logged in order), one of 0.5 ms, the rest 1-3 ms."""
    if k < 5:
        return FIRST_DELAY_NS - 9_000_000 * k
    if k == 7:
        return LEAST_DELAY_NS
    if k == 150:  # after the first second: not part of the measurement
        return 0
    return 1_000_000 + (k * 379_000) % 2_000_000


class _Delayed:
    """A log writer whose odometry messages are logged ``_delay(k)`` after PX4 stamped them."""

    def __init__(self, writer: Any) -> None:
        self.writer = writer
        self.k = 0

    def register_msg(self, *args: Any, **kwargs: Any) -> None:
        self.writer.register_msg(*args, **kwargs)

    def add_message(self, topic: str, msgtype: str, t_ns: int, msg: Any) -> None:
        if topic == ODOM:
            t_ns += _delay(self.k)
            self.k += 1
        self.writer.add_message(topic, msgtype, t_ns, msg)


def _px4_delayed(flight: Flight, path: Path) -> Path:
    from pvreplay.io.write.logs import open_writer

    with open_writer(path, "mcap") as w:
        for topic, t, form, payload in flight.images:
            w.add_compressed_bytes(topic, t, form, payload)
        _px4(flight, _Delayed(w))
    return path


@pytest.fixture(scope="module")
def delayed_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _px4_delayed(_known_flight(), tmp_path_factory.mktemp("clock") / "px4.mcap")


def test_the_offset_is_the_least_delayed_message_of_the_first_second(delayed_log: Path) -> None:
    expected = BOOT_NS + LEAST_DELAY_NS
    assert inspect_log(delayed_log).as_json()["profile"]["clock_offset_ns"] == expected
    with FrameSource(delayed_log) as source:
        frames = list(source)
        stats = source.stats
    assert stats is not None and stats.platform_clock_offset_ns == expected
    assert len(frames) > 20
    for f in frames:
        assert f.odom is not None, (f.index, f.issues)
        # each sample is stamped its PX4 time + the offset: late by the least delay only
        pos, yaw = _truth(f.t_ns - LEAST_DELAY_NS)
        assert np.allclose((f.odom.x, f.odom.y, f.odom.z), pos, atol=1e-6, rtol=0)
        assert abs(math.remainder(f.odom.yaw - yaw, 2 * math.pi)) < 1e-6
        assert np.allclose((f.odom.p, f.odom.q, f.odom.r), RATES, atol=1e-6, rtol=0)


def test_info_and_summary_show_the_same_offset(delayed_log: Path, tmp_path: Path) -> None:
    info = run_cli("info", "--json", str(delayed_log))
    assert info.code == 0, info.err
    offset = info.json()["profile"]["clock_offset_ns"]
    r = run_cli("run", str(delayed_log), "--out", str(tmp_path / "o"), "--preset", "sim")
    assert r.code == 0, r.err
    summary = json.loads((tmp_path / "o" / "px4" / "summary.json").read_text())
    assert summary["sync"]["platform_clock_offset_ns"] == offset == BOOT_NS + LEAST_DELAY_NS
