"""Issue 19 (items 7-14): hostile inputs that crashed, hung or misled, and a new user's rough edges.

Each test builds its input here (logs from ``tests.test_runner.write_log``, rewritten with
the ``mcap`` peer library where a defect must be planted) and checks the one promise:
one ``error:`` line with exit 2 for unusable input, a status and a warning for a defect
inside a readable log, no hang, no internal error.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import struct
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

import pvreplay
from pvreplay import cli
from pvreplay.commands._warning_lines import show_warning
from pvreplay.errors import ConfigError, DecodeError
from tests.conftest import REPO, run_cli
from tests.test_messages import camera_info_raw, decoder_for
from tests.test_runner import write_log

COLOR = "/camera/color/image_raw"


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_log(tmp_path_factory.mktemp("logs") / "flight.mcap", n=6, broken=False)


def _rewrite(src: Path, dst: Path, edit=None, extra=None) -> Path:
    """Copy an MCAP message by message; ``edit(topic, data) -> data``; ``extra(writer, topic_ids)``."""
    with src.open("rb") as f, dst.open("wb") as g:
        reader = make_reader(f)
        summary = reader.get_summary()
        w = Writer(g)
        w.start("ros2", "test")
        schemas = {i: w.register_schema(s.name, s.encoding, s.data) for i, s in summary.schemas.items()}
        channels = {
            i: w.register_channel(c.topic, c.message_encoding, schemas[c.schema_id], c.metadata)
            for i, c in summary.channels.items()
        }
        n = 0
        for _, ch, m in reader.iter_messages():
            data = m.data if edit is None else edit(ch.topic, m.data)
            w.add_message(channels[ch.id], m.log_time, data, m.publish_time)
            if extra is not None and ch.topic == COLOR:
                n += 1
                extra(w, n, m.log_time)
        w.finish()
    return dst


# -- 9: internal errors become one line ---------------------------------------------------------


def test_a_file_name_that_is_not_utf8_is_one_error_line(log: Path, tmp_path: Path) -> None:
    name = os.fsdecode(b"bad\xff.mcap")
    r = run_cli("run", str(tmp_path / name), "--out", str(tmp_path / "o"))
    assert r.code == 2 and r.err.count("\n") == 1
    assert "not valid UTF-8" in r.err and "bad\\xff.mcap" in r.err and "internal" not in r.err


def test_no_home_directory_falls_back_to_a_private_temporary_cache(monkeypatch: pytest.MonkeyPatch) -> None:
    from pvreplay import private_cache

    def no_home() -> Path:
        raise RuntimeError("Could not determine home directory.")

    for name in ("PVREPLAY_CACHE_DIR", "XDG_CACHE_HOME", "HOME"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(Path, "home", staticmethod(no_home))
    folder = private_cache.cache_dir()
    assert folder.name == f"pvreplay-{os.getuid()}" and folder.parent == Path(
        __import__("tempfile").gettempdir()
    )


@pytest.mark.parametrize(("width", "height"), [(0, 480), (640, 0)])
def test_camera_info_without_an_image_size_is_invalid_camera_info(width: int, height: int) -> None:
    raw = camera_info_raw("cdr", [605.2, 0, 316.9, 0, 604.9, 243.2, 0, 0, 1])
    # width and height are the two uint32 after header + the CDR alignment: rewrite them
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    msg = store.deserialize_cdr(raw.data, "sensor_msgs/msg/CameraInfo")
    msg.width, msg.height = width, height
    data = bytes(store.serialize_cdr(msg, "sensor_msgs/msg/CameraInfo"))
    bad = type(raw)(raw.topic, raw.msgtype, raw.encoding, raw.log_time_ns, data)
    dec = decoder_for("cdr", ("/info", "sensor_msgs/msg/CameraInfo"))
    with pytest.raises(DecodeError, match=rf"no image size \({width}x{height}\)"):
        dec.camera_info(bad)


def test_a_second_message_type_on_the_colour_topic_costs_its_messages_not_the_log(
    log: Path, tmp_path: Path
) -> None:
    def extra(w: Writer, n: int, t: int) -> None:
        if n == 1:
            extra.channel = w.register_channel(
                COLOR, "cdr", w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
            )
        if n == 3:
            w.add_message(extra.channel, t + 1000, b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00", t + 1000)

    mixed = _rewrite(log, tmp_path / "mixed.mcap", extra=extra)
    r = run_cli("run", str(mixed), "--out", str(tmp_path / "o"))
    assert r.code == 0, r.err
    assert "also carries std_msgs/msg/String" in r.err
    rows = (tmp_path / "o" / "mixed" / "frames.csv").read_text().splitlines()[1:]
    statuses = [row.split(",")[2] for row in rows]
    assert len(statuses) == 7 and statuses.count("decode_error") == 1


@pytest.mark.parametrize("what", ["config", "grid", "model"])
def test_inputs_nested_500_deep_are_one_error_line(what: str, log: Path, tmp_path: Path) -> None:
    deep = tmp_path / f"deep.{'json' if what == 'model' else 'toml'}"
    nest = "[" * 500 + "]" * 500  # tomllib recurses per level; json's C parser only far deeper
    deep.write_text(
        "[" * 100_000 + "]" * 100_000
        if what == "model"
        else f'["servo.K"]\nvalues = {nest}\n'
        if what == "grid"
        else f"x = {nest}\n"
    )
    args = {
        "config": ("run", "--config", str(deep), "--print-config"),
        "grid": ("sweep", str(log), "--grid", str(deep), "--out", str(tmp_path / "sw")),
        "model": ("run", str(log), "--model", str(deep), "--out", str(tmp_path / "o")),
    }[what]
    r = run_cli(*args)
    assert r.code == 2 and "nested too deeply" in r.err and "internal" not in r.err, r.err


def test_log_file_that_is_a_folder_is_one_error_line(log: Path, tmp_path: Path) -> None:
    r = run_cli("--log-file", str(tmp_path), "info", str(log))
    assert (
        r.code == 2
        and r.err
        == f"error: {tmp_path}: cannot write the log file: it is a folder (give --log-file a file)\n"
    )


def test_a_full_disk_names_where_it_was_writing(
    log: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from pvreplay.commands import run as runner

    def full(*args: object, **kwargs: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(runner, "run_logs", full)
    r = run_cli("run", str(log), "--out", str(tmp_path / "deep" / "out"))
    assert r.code == 1 and "internal" not in r.err
    assert r.err.startswith(f"error: under {tmp_path / 'deep' / 'out'}: No space left on device")


def test_dynamics_on_odometry_of_1e308_leaves_those_samples_out(caplog: pytest.LogCaptureFixture) -> None:
    from pvreplay.identification.dynamics import dynamics_segments
    from pvreplay.identification.options import IdentifyOptions

    t = np.arange(0, 2_000_000_000, 20_000_000, dtype=np.int64)
    nu = np.full((t.size, 4), 0.3)
    nu[10:20, 0] = 1e308
    data = {
        "odom_t": t,
        "odom": nu,
        "cmd_t": t,
        "cmd": np.full((t.size, 4), 0.25),
        "topics": {"odom": "/o", "cmd": "/c"},
    }
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow on the way
        with caplog.at_level(logging.WARNING):
            segments = dynamics_segments(data, IdentifyOptions())
    assert "10 odometry and 0 command samples exceed" in caplog.text
    assert all(np.abs(seg.nu).max() < 1e3 for _, seg in segments) and segments


def test_a_start_past_the_end_of_an_intact_log_says_so(log: Path, tmp_path: Path) -> None:
    r = run_cli("run", str(log), "--start", "1e30", "--out", str(tmp_path / "o"))
    assert r.code == 2 and "lies outside the log" in r.err and "damag" not in r.err
    with pytest.raises(pvreplay.InputError, match="lies outside the log"):
        pvreplay.replay(log, start=50)


# -- 10: no hang, no unbounded work -------------------------------------------------------------


@pytest.mark.timeout(60)
@pytest.mark.parametrize("command", ["info", "run", "identify", "config", "model", "log-file", "trajectory"])
def test_a_fifo_is_an_error_not_a_hang(command: str, log: Path, tmp_path: Path) -> None:
    fifo = tmp_path / "stream.mcap"
    os.mkfifo(fifo)
    args = {
        "info": ("info", str(fifo)),
        "run": ("run", str(fifo), "--out", str(tmp_path / "o")),
        "identify": ("identify", str(fifo), "--out", str(tmp_path / "i")),
        "config": ("run", "--config", str(fifo), "--print-config"),
        "model": ("run", str(log), "--model", str(fifo), "--out", str(tmp_path / "o")),
        "log-file": ("--log-file", str(fifo), "info", str(log)),
        "trajectory": (
            "simulate",
            "--mode",
            "scripted",
            "--trajectory",
            str(fifo),
            "--out",
            str(tmp_path / "t.mcap"),
        ),
    }[command]
    r = run_cli(*args)
    assert r.code == 2 and ("not a regular file" in r.err or "a FIFO or socket" in r.err), r.err


def test_a_grid_over_the_bound_is_refused_before_any_work(log: Path, tmp_path: Path) -> None:
    from pvreplay.commands.sweep_grid import combinations

    grid = tmp_path / "grid.toml"
    grid.write_text(
        "nmpc.N = [" + ", ".join(map(str, range(1, 101))) + "]\n"
        "extract.v_min = [" + ", ".join(map(str, range(100, 200))) + "]\n"
        "servo.k1 = [1.0, 2.0]\n"
    )
    r = run_cli("sweep", str(log), "--grid", str(grid), "--out", str(tmp_path / "sw"))
    assert r.code == 2 and "makes 20,000 combinations, more than max_combinations = 10,000" in r.err
    assert not (tmp_path / "sw").exists()
    grid.write_text("max_combinations = 4\nnmpc.N = [5, 6]\nservo.k1 = [1.0, 2.0]\n")
    assert len(combinations(grid)) == 4
    grid.write_text("max_combinations = 3\nnmpc.N = [5, 6]\nservo.k1 = [1.0, 2.0]\n")
    with pytest.raises(ConfigError, match="makes 4 combinations"):
        combinations(grid)


# -- 11: time that does not advance, names that leave OUT ------------------------------------------


def test_identical_header_stamps_are_not_matched_silently(log: Path, tmp_path: Path) -> None:
    first: list[bytes] = []

    def same_stamp(topic: str, data: bytes) -> bytes:
        if topic != COLOR:
            return data
        first.append(data[4:12])
        return data[:4] + first[0] + data[12:]

    same = _rewrite(log, tmp_path / "same.mcap", edit=same_stamp)
    r = run_cli("run", str(same), "--out", str(tmp_path / "o"))
    assert r.code == 0, r.err
    assert "5 color frames repeat the previous frame's header stamp" in r.err
    rows = (tmp_path / "o" / "same" / "frames.csv").read_text().splitlines()[1:]
    assert [row.split(",")[2] for row in rows][1:] == ["time_backwards"] * 5


@pytest.mark.parametrize("name", ["..mcap", "...mcap"])
def test_a_log_named_dots_writes_a_run_folder_inside_out(name: str, log: Path, tmp_path: Path) -> None:
    dotted = tmp_path / "in" / name
    dotted.parent.mkdir()
    dotted.write_bytes(log.read_bytes())
    out = tmp_path / "out"
    r = run_cli("run", str(dotted), "--out", str(out))
    assert r.code == 0, r.err
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["log"]
    assert (out / "log" / "frames.csv").is_file() and not (out / "frames.csv").exists()


# -- 12: a new user's first steps ---------------------------------------------------------------


def test_short_help_and_version_options() -> None:
    assert run_cli("-V").out.strip() == f"pvreplay {pvreplay.__version__}"
    for args in (("-h",), ("run", "-h")):
        r = run_cli(*args)
        assert r.code == 0 and "Usage:" in r.out


def test_a_closed_stdout_pipe_ends_quietly_with_exit_0(log: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "pvreplay", "info", str(log)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()
    assert proc.wait(timeout=60) == 0
    assert proc.stderr.read() == b""


def test_a_failed_run_leaves_its_error_in_the_log_file(tmp_path: Path) -> None:
    log_file = tmp_path / "pvreplay.log"
    r = run_cli(
        "--log-file", str(log_file), "run", str(tmp_path / "missing.mcap"), "--out", str(tmp_path / "o")
    )
    assert r.code == 2
    assert "ERROR pvreplay: no such file or directory" in log_file.read_text()


def test_notices_show_without_v_and_library_warnings_become_warning_lines(
    capsys: pytest.CaptureFixture[str],
) -> None:
    import warnings as w

    saved = w.showwarning
    try:
        cli._setup_logging(False)
        logging.getLogger("pvreplay.pipeline.nmpc_native").info(
            "compiling the NMPC ...", extra={"notice": True}
        )
        logging.getLogger("pvreplay.x").info("not shown without -v")
        with w.catch_warnings():
            w.simplefilter("always")
            w.showwarning = show_warning
            np.float64(1e308) * np.float64(10)
        logging.getLogger("matplotlib").warning("\x1b[31mred\x1b[0m")
        err = capsys.readouterr().err
    finally:
        w.showwarning = saved
    assert "info: compiling the NMPC ..." in err and "not shown" not in err
    assert "warning: overflow encountered in scalar multiply (RuntimeWarning)" in err
    assert "warning: matplotlib: \\x1b[31mred\\x1b[0m" in err and "\x1b" not in err
    cli._setup_logging(False, quiet=True)
    logging.getLogger("pvreplay.pipeline.nmpc_native").info("compiling", extra={"notice": True})
    assert capsys.readouterr().err == ""


def test_info_into_a_pipe_has_no_escape_bytes(log: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO), "FORCE_COLOR": "", "TERM": "xterm-256color"}
    out = subprocess.run(
        [sys.executable, "-m", "pvreplay", "info", str(log)], capture_output=True, env=env, check=True
    )
    assert b"\x1b" not in out.stdout and b"\x1b" not in out.stderr


# -- 13: the Python API -------------------------------------------------------------------------


def test_public_errors_are_exported_and_report_is_the_function() -> None:
    import importlib

    for name in (
        "InputError",
        "ConfigError",
        "LogFormatError",
        "TopicError",
        "DecodeError",
        "WorkFailedError",
    ):
        assert issubclass(getattr(pvreplay, name), pvreplay.PvreplayError)
    importlib.import_module("pvreplay.report.batch")  # the subpackage loads...
    from pvreplay.report import stats  # noqa: F401

    assert callable(pvreplay.report) and not isinstance(
        pvreplay.report, type(sys)
    )  # ...the name stays the function
    assert (
        pvreplay.report.__name__ == "report" and sys.modules["pvreplay.report"].__name__ == "pvreplay.report"
    )


def test_api_errors_name_keyword_arguments_not_flags(log: Path) -> None:
    with pytest.raises(ConfigError) as bad_preset:
        pvreplay.replay(log, preset="nope")
    assert "--" not in str(bad_preset.value) and "preset=" in str(bad_preset.value)
    with pytest.raises(pvreplay.InputError) as bad_inputs:
        pvreplay.identify(log, inputs=("vx", "vx"))
    assert "--inputs" not in str(bad_inputs.value) and "inputs=" in str(bad_inputs.value)


def test_a_frame_repr_is_short(log: Path) -> None:
    frame = next(iter(pvreplay.read_frames(log)))
    text = repr(frame)
    assert len(text) < 2000 and "image=<480x640x3 uint8>" in text and "depth_mm=<480x640 uint16>" in text


# -- 14: names, help, the full annotated MCAP ---------------------------------------------------------


def test_help_shows_plain_metavars_and_errors_in_plain_words() -> None:
    for command, metavar in (
        ("info", "LOG"),
        ("run", "[LOG]..."),
        ("identify", "INPUT..."),
        ("report", "RUN_DIR..."),
    ):
        r = run_cli(command, "--help")
        assert f"{command} [OPTIONS] {metavar}" in r.out
        assert "{" not in r.out and "list[" not in r.out
    r = run_cli("run", "--workers", "0")
    assert r.code == 2 and "expected a number >= 1" in r.err and "Input should" not in r.err


def test_mcap_out_full_writes_every_logged_command_once(log: Path, tmp_path: Path) -> None:
    annotated = tmp_path / "a.mcap"
    r = run_cli(
        "run", str(log), "--out", str(tmp_path / "o"), "--mcap-out", str(annotated), "--mcap-out-full"
    )
    assert r.code == 0, r.err
    with log.open("rb") as f:
        logged = sorted(
            m.log_time for _, c, m in make_reader(f).iter_messages() if c.topic == "/m100/velocityControl"
        )
    with annotated.open("rb") as f:
        written = sorted(
            struct.unpack_from("<iI", m.data, 4)[0] * 10**9 + struct.unpack_from("<iI", m.data, 4)[1]
            for _, c, m in make_reader(f).iter_messages()
            if c.topic == "/pvreplay/input/cmd"
        )
    assert written == logged and len(written) == len(set(written)) > 6
    assert json.loads((tmp_path / "o" / "flight" / "summary.json").read_text())["frames"] == 6


def test_an_output_path_that_cannot_be_made_is_one_line_naming_it(log: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "file.txt"
    blocker.write_text("a file, not a folder")
    from tests.test_reporting import write_run

    run = write_run(tmp_path / "run", [0, 1, 2], ["ok", "ok", "ok"], err_r=[0.0, 1.0, 2.0])
    r = run_cli("report", str(run), "--signals", "err_r", "--out", str(blocker / "sub"))
    assert r.code == 2 and "internal" not in r.err and str(blocker) in r.err, r.err
    assert r.err.count("\n") == 1


def test_identify_on_the_bundled_sample_says_which_inputs_to_pass() -> None:
    with pytest.raises(pvreplay.InputError, match=r"inputs=\('vx', 'vy', 'vz', 'wz'\)") as info:
        pvreplay.identify(pvreplay.sample(), preset="sim")
    assert "--" not in str(info.value)
    model = pvreplay.identify(pvreplay.sample(), preset="sim", inputs=("vx", "vy", "vz", "wz"), horizon=10)
    assert model.A.shape == (4, 4)
