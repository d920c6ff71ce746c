"""Closed-loop simulation (``flight.mode = "closed-loop"``), scored against the simulator's own truth.

The truth is what the renderer and the UAV model know (``/pvreplay/truth/features``: the
exact projection of the array's centre line and the true height; ``/pvreplay/truth/pose``),
never the pipeline's estimates. Logs are read back with the ``mcap`` library directly.
The runs reproduce the paper's Sec. III: convergence from an offset under visual servoing +
NMPC, and visual servoing alone vs + NMPC with ``eta_zd`` = 5 m against the 4.5 m ceiling.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pvreplay.commands.simulate import simulate
from pvreplay.errors import ConfigError
from pvreplay.pipeline.replay import STATUSES
from pvreplay.settings.simulate import load_sim_config
from pvreplay.sim.closed_loop import STATE_LABELS, STATE_TOPIC
from pvreplay.sim.truth import LABELS

#: The paper's camera rate (Sec. III: 640x480 at 30 fps). The servo's height loop (k2 = 10)
#: under the NMPC's rate cost is lightly damped at 30 fps and limit-cycles at 15 fps
#: (``test_the_height_loop_cycles_at_15_fps_and_settles_at_30``), so the paper's experiments fly at 30.
FPS = 30
CMD = "/m100/velocityControl"
#: The webots camera (fx 204 px) keeps the whole array and the ground strips of the depth
#: branch in view from 0.5 m beside it at 2.5 m, which the D435i's 605 px would not.
BASE: dict[str, Any] = {
    "flight.mode": "closed-loop",
    "camera.preset": "webots",
    "flight.fps": FPS,
    "flight.start_along_m": 3.0,
    "seed": 4,
}
OFFSET = {"flight.lateral_offset_m": 0.5, "flight.yaw_offset_deg": 10.0, "flight.height_over_array_m": 2.5}


def _read(path: Path) -> dict[str, list[tuple[int, Any]]]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[tuple[int, Any]]] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


class Flight:
    """A closed-loop log as arrays: truth per frame, the applied commands, the loop's state."""

    def __init__(self, path: Path) -> None:
        msgs = _read(path)
        self.truth = np.array([m.data for _, m in msgs["/pvreplay/truth/features"]])
        poses = msgs["/pvreplay/truth/pose"]
        self.pose = np.array([[m.pose.position.x, m.pose.position.y] for _, m in poses])
        self.cmd = np.array(
            [[m.twist.linear.x, m.twist.linear.y, m.twist.linear.z, m.twist.angular.z] for _, m in msgs[CMD]]
        )
        self.cmd_t = np.array([t for t, _ in msgs[CMD]])
        self.frame_t = np.array([t for t, _ in msgs["/pvreplay/truth/features"]])
        self.state = np.array([m.data for _, m in msgs[STATE_TOPIC]])
        self.state_labels = [d.label for d in msgs[STATE_TOPIC][0][1].layout.dim]
        self.t = (self.frame_t - self.frame_t[0]) / 1e9
        self.fps = round(1.0 / float(np.median(np.diff(self.t))))

    def col(self, label: str) -> np.ndarray:
        return self.truth[:, LABELS.index(label)]

    def st(self, label: str) -> np.ndarray:
        return self.state[:, STATE_LABELS.index(label)]

    def settling_time(self) -> float:
        """First time after which the true |r| < 10 px and |theta| < 0.03 rad hold to the end."""
        bad = (np.abs(self.col("r_px")) >= 10.0) | (np.abs(self.col("theta_rad")) >= 0.03)
        idx = np.flatnonzero(bad)
        if idx.size == 0:
            return 0.0
        return float(self.t[idx[-1] + 1]) if idx[-1] + 1 < len(self.t) else math.inf

    def forward_speed(self) -> np.ndarray:
        """True speed along the array (world x), from the truth poses."""
        return np.gradient(self.pose[:, 0]) * self.fps


def _fly(tmp: Path, name: str, **overrides: Any) -> Flight:
    cfg = load_sim_config(None, {**BASE, **overrides})
    out = tmp / f"{name}.mcap"
    simulate(cfg, out, "mcap")
    return Flight(out)


@pytest.fixture(scope="module")
def converge(tmp_path_factory: pytest.TempPathFactory) -> Flight:
    """Visual servoing + NMPC from 0.5 m beside the array, 10 deg of yaw and 0.5 m too low."""
    return _fly(tmp_path_factory.mktemp("cl"), "converge", **OFFSET, **{"flight.duration_s": 20.0})


@pytest.fixture(scope="module")
def ceiling(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Flight]:
    """The paper's second experiment: eta_zd = 5 m above the NMPC's 4.5 m bound, both controllers."""
    tmp = tmp_path_factory.mktemp("ceiling")
    # the servo realised for the measured vz (servo.vz_feedback = measured): eq. 6 as printed,
    # the default, loses the array at the bound (test_eq_6_as_printed_loses_the_array_...)
    common = {
        "flight.duration_s": 6.0,
        "pipeline.servo.eta_zd": 5.0,
        "pipeline.servo.vz_feedback": "measured",
    }
    return {c: _fly(tmp, c, **common, **{"flight.controller": c}) for c in ("vs-nmpc", "vs")}


def test_vs_nmpc_converges_onto_the_centre_line_from_an_offset(converge: Flight) -> None:
    f = converge
    assert f.col("r_px")[0] > 30 and f.col("theta_rad")[0] == pytest.approx(-math.radians(10), abs=1e-3)
    assert f.col("height_over_array_m")[0] == pytest.approx(2.5, abs=0.01)
    t_settle = f.settling_time()
    assert t_settle < 13.0, t_settle
    late = f.t >= 15.0
    assert np.abs(f.col("r_px")[late]).max() < 5.0
    assert np.abs(f.col("theta_rad")[late]).max() < 0.01
    assert np.abs(f.col("lateral_offset_m")[late]).max() < 0.08
    # height: up towards eta_zd = 3 m at once, never far past it (held: see the next test)
    h = f.col("height_over_array_m")
    assert np.abs(h[f.t >= 1.0] - 3.0).max() < 0.3
    # every frame controlled, and what was applied is the NMPC's first control
    assert set(f.st("status")) == {float(STATUSES.index("ok"))}
    nu_ref = np.stack([f.st(n) for n in ("nu_ref_u", "nu_ref_v", "nu_ref_w", "nu_ref_r")], axis=1)
    np.testing.assert_allclose(f.cmd, nu_ref, atol=1e-12)
    np.testing.assert_array_equal(f.cmd_t, f.frame_t)


def test_vs_nmpc_holds_the_height(converge: Flight) -> None:
    """eta_zd = 3 m reached within a few seconds and held to 5 cm (at the paper's 30 fps; see below)."""
    h = converge.col("height_over_array_m")
    assert np.abs(h[converge.t >= 4.0] - 3.0).max() < 0.05


def test_vs_nmpc_forward_speed_reaches_the_command(converge: Flight) -> None:
    """With the default ``rate`` input cost the NMPC does not bias the speed: it follows the servo's
    ``nu_c``, which rises to ``vx_max`` = 1 m/s as the error vanishes (issue 10: >= 0.95 vx_max
    within 10 s of the standard start)."""
    v = converge.forward_speed()
    t = converge.t
    vx_max = 1.0
    assert v[0] < 0.05  # from hover
    assert v[t >= 10.0].min() >= 0.95 * vx_max
    assert v.max() < vx_max + 0.02  # no overshoot past the command
    # It tracks the command: nu_c jitters frame to frame with the extracted lines (through the
    # null space), which no vehicle follows within one frame, so the speed is held against
    # nu_c averaged over one second (the closed loop's time scale), to the same 0.02 m/s.
    nu_c = converge.st("nu_c_vx")
    fps = round(1.0 / float(np.median(np.diff(t))))
    nu_c_avg = np.convolve(nu_c, np.ones(fps) / fps, mode="same")
    late = (t >= 10.0) & (t <= t[-1] - 1.0)
    assert np.abs(v[late] - nu_c_avg[late]).max() < 0.02
    assert np.abs(np.diff(v[t >= 10.0])).max() < 0.02  # smooth, no oscillation


@pytest.fixture(scope="module")
def converge_absolute(tmp_path_factory: pytest.TempPathFactory) -> Flight:
    """The same flight under the paper's printed input cost ``||u||_R``."""
    tmp = tmp_path_factory.mktemp("cl_abs")
    return _fly(
        tmp, "absolute", **OFFSET, **{"flight.duration_s": 20.0, "pipeline.nmpc.input_cost": "absolute"}
    )


def test_absolute_input_cost_settles_the_speed_where_it_puts_it(converge_absolute: Flight) -> None:
    """``nmpc.input_cost = absolute`` penalises the input that holds the speed (``X10 v``), not its change.

    The forward channel is linear at r = 0, so the speed settles at a fixed fraction of
    ``nu_c``, derived in ``tests.test_nmpc.absolute_settled_gain`` from the model and the
    OCP alone (about 0.43; the infinite-horizon value ``1 / (1 + R X10^2)`` bounds it).
    The servo's ``nu_c`` still rises (about 0.01 m/s per s at the end) and the speed lags it
    by a closed-loop time constant of a few seconds, i.e. by about 0.01 m/s: the margin is twice that.
    """
    from pvreplay.pipeline.nmpc import NmpcParams
    from tests.test_nmpc import absolute_settled_gain

    f = converge_absolute
    v = f.forward_speed()
    late = f.t >= 18.0
    gain = absolute_settled_gain(NmpcParams())
    x10, r_weight = 0.5941, 1.4
    assert gain < 1.0 / (1.0 + r_weight * x10**2)
    expected = gain * f.st("nu_c_vx")[late]
    assert np.abs(v[late] - expected).max() < 0.02
    assert v.max() < 0.5  # the bias: half the 1 m/s command is never reached
    assert np.abs(np.diff(v[late])).max() < 0.02


def test_nmpc_keeps_the_height_under_the_bound_where_servoing_alone_climbs_past_it(
    ceiling: dict[str, Flight],
) -> None:
    nmpc, vs = ceiling["vs-nmpc"], ceiling["vs"]
    h_nmpc, h_vs = nmpc.col("height_over_array_m"), vs.col("height_over_array_m")
    assert h_nmpc.max() <= 4.5 + 0.05  # measured 4.39 m
    # It does go up to the bound: within 0.2 m (the horizon's last predicted height touches
    # 4.5 m; the step applied stops short, by about 0.1 m under the rate input cost).
    assert h_nmpc[nmpc.t >= 3.0].min() > 4.5 - 0.2
    assert h_vs.max() > 4.5 + 0.5  # measured about 5.3 m: eta_zd = 5 m, overshoot included
    assert np.abs(h_vs[vs.t >= 5.0] - 5.0).max() < 0.2
    # servoing alone keeps the array centred and in view through the climb (vs-nmpc: below)
    assert np.abs(vs.col("r_px")).max() < 15.0
    assert vs.st("valid").all()
    assert nmpc.st("valid")[nmpc.t < 5.0].all()


def test_nmpc_keeps_the_array_centred_against_the_ceiling(ceiling: dict[str, Flight]) -> None:
    """At the bound the NMPC does not fly the servo's climb; the servo's task is realised for the
    vertical speed the UAV has (``servo.vz_feedback = measured``), so the array stays centred.
    The bound is the one servoing alone meets through its climb (15 px)."""
    f = ceiling["vs-nmpc"]
    assert np.abs(f.col("r_px")).max() < 15.0
    assert f.st("valid").all()
    at_bound = f.t >= 3.0
    assert f.st("nu_c_vz")[at_bound].min() > 1.0  # still asking to climb: the NMPC holds the height


def test_eq_6_as_printed_loses_the_array_against_the_ceiling(tmp_path: Path) -> None:
    """``servo.vz_feedback = none`` (perfect tracking assumed): the lateral command meant to hold r
    against a climb that is not flown drives the array out of the image (it grows from 2 px past 30 px
    within 6 s; the issue-10 report measured 54 px and lost lines)."""
    overrides = {"flight.duration_s": 6.0, "pipeline.servo.eta_zd": 5.0, "pipeline.servo.vz_feedback": "none"}
    f = _fly(tmp_path, "eq6", **overrides)
    r = np.abs(f.col("r_px"))
    assert r[0] < 5.0 and np.nanmax(r) > 30.0


def _height_loop_band(fps: int, window: tuple[float, float]) -> float:
    """max |z - eta_zd| in ``window`` (s) of the servo's height loop alone on the NMPC's own model.

    No renderer, no sensor noise: ``vz = k2 tanh(eta_zd - z)`` (Table 2, k2 = 10) from the exact
    height, through the default NMPC (``rate`` cost), flying the model it predicts with, from
    0.5 m below ``eta_zd`` = 3 m; the command is held for one frame.
    """
    from pvreplay.pipeline.nmpc import NmpcParams, RtiNmpc
    from pvreplay.pipeline.servo import ServoParams
    from pvreplay.sim.uav import GRID_HZ, Uav

    params, servo = NmpcParams(), ServoParams()
    nmpc = RtiNmpc(params)
    uav = Uav(np.array([0.0, 0.0, servo.eta_zd - 0.5, 0.0, 0.0, 0.0, 0.0, 0.0]), params.dynamics)
    heights = []
    for k in range(round(window[1] * fps)):
        vz = servo.k2 * math.tanh(servo.eta_zd - uav.x[2])
        res = nmpc.solve(uav.x, np.array([0.0, 0.0, vz, 0.0]), dt_since_last=None if k == 0 else 1.0 / fps)
        uav.advance(res.u0, GRID_HZ // fps)
        heights.append(uav.x[2])
    t = (np.arange(len(heights)) + 1) / fps
    return float(np.abs(np.array(heights)[t >= window[0]] - servo.eta_zd).max())


def test_the_height_loop_cycles_at_15_fps_and_settles_at_30() -> None:
    """Why the closed-loop flights run at the paper's 30 fps: the cycle is the gains' and the rate's.

    With the Table 2 gain k2 = 10 the height loop needs a velocity loop much faster than 0.1 s;
    the ``rate`` cost's NMPC tracks fast but with little damping, and a frame's hold (67 ms at
    15 fps) costs the loop its margin: at 15 fps it settles into a limit cycle with w_ref
    switching between its +-2 m/s bounds (about +-0.17 m; still that between 8 and 12 s),
    while at 30 fps it decays (under 5 cm after 6 s). No renderer or sensor takes part.
    """
    # 0.1 m: half the 0.2 m error at which k2 tanh(.) asks for the 2 m/s input bound
    assert _height_loop_band(15, (8.0, 12.0)) > 0.1
    assert _height_loop_band(30, (6.0, 12.0)) < 0.05


def test_vs_applies_the_servo_command_clipped_to_the_input_bounds(ceiling: dict[str, Flight]) -> None:
    f = ceiling["vs"]
    nu_c = np.stack([f.st(n) for n in ("nu_c_vx", "nu_c_vy", "nu_c_vz", "nu_c_wz")], axis=1)
    u_max = np.array([2.0, 2.0, 2.0, 1.5])  # pvreplay.config NmpcConfig.u_max defaults
    np.testing.assert_allclose(f.cmd, np.clip(nu_c, -u_max, u_max), atol=1e-12)
    assert nu_c[0, 2] > 2.0 and f.cmd[0, 2] == 2.0  # the climb command did saturate


def test_hovers_when_the_array_is_out_of_view(tmp_path: Path) -> None:
    f = _fly(tmp_path, "away", **{"flight.lateral_offset_m": 10.0, "flight.duration_s": 1.0})
    assert (f.col("in_view") == 0.0).all()
    assert set(f.st("status")) == {float(STATUSES.index("no_lines"))}
    assert not f.st("valid").any()
    assert (f.cmd == 0.0).all()
    assert np.abs(f.pose - f.pose[0]).max() < 1e-9  # zero command from rest: the UAV stays put


def test_same_seed_same_bytes(tmp_path: Path) -> None:
    def digest(name: str, seed: int) -> str:
        cfg = load_sim_config(None, {**BASE, **OFFSET, "flight.duration_s": 1.0, "seed": seed})
        out = tmp_path / name
        simulate(cfg, out, "mcap")
        return hashlib.sha256(out.read_bytes()).hexdigest()

    assert digest("a.mcap", 3) == digest("b.mcap", 3)
    assert digest("c.mcap", 3) != digest("d.mcap", 5)


def test_pipeline_table_is_validated_and_applied(tmp_path: Path) -> None:
    toml = tmp_path / "sim.toml"
    run_cfg = tmp_path / "run.toml"
    run_cfg.write_text("[nmpc]\nN = 12\n")
    toml.write_text(
        '[flight]\nmode = "closed-loop"\ncontroller = "vs"\n\n'
        '[pipeline]\npreset = "real"\nconfig = "run.toml"\nservo.eta_zd = 5\nservo.K = [100, 0.4]\n'
    )
    cfg = load_sim_config(toml)
    pipe = cfg.pipeline.load()
    assert cfg.flight.controller == "vs" and pipe.preset == "real"
    assert pipe.servo.eta_zd == 5.0 and pipe.servo.K == (100.0, 0.4) and pipe.nmpc.N == 12
    assert pipe.servo.vx_max == 0.5  # the real preset's
    assert load_sim_config(None).pipeline.load().servo.vx_max == 1.0  # default preset: sim
    over = load_sim_config(toml, {"pipeline.servo.eta_zd": 4.0, "pipeline.preset": "sim"})
    assert over.pipeline.load().servo.eta_zd == 4.0 and over.pipeline.load().servo.vx_max == 1.0
    toml.write_text("[pipeline]\nservo.bogus = 1\n")
    with pytest.raises(ConfigError, match=r"pipeline\.servo\.bogus"):
        load_sim_config(toml)
    toml.write_text("[pipeline]\nservos.eta_zd = 1\n")
    with pytest.raises(ConfigError, match=r"pipeline\.servos\.eta_zd"):
        load_sim_config(toml)
    with pytest.raises(ConfigError, match=r"pipeline\.servo\.eta_zd"):
        load_sim_config(None, {"pipeline.servo.eta_zd": -1.0})
    with pytest.raises(ConfigError, match=r"pipeline\.preset"):
        load_sim_config(None, {"pipeline.preset": "webots"})
    with pytest.raises(ConfigError, match=r"flight\.controller"):
        load_sim_config(None, {"flight.controller": "pid"})
    with pytest.raises(ConfigError, match=r"section\.key"):
        load_sim_config(None, {"flight.a.b": 1})


def test_cli_flies_a_closed_loop(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from pvreplay.cli import app

    out = tmp_path / "cl.mcap"
    args = ["simulate", "-o", str(out), "--mode", "closed-loop", "--controller", "vs", "--camera", "webots"]
    args += ["--duration", "1", "--lateral-offset", "0.4", "--yaw-offset", "-5", "--height", "3.5"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "closed loop under vs" in result.output
    f = Flight(out)
    assert len(f.cmd) == len(f.truth) == 15  # the simulator's default rate, 15 fps, for one second
    assert f.col("height_over_array_m")[0] == pytest.approx(3.5, abs=0.01)
    assert f.col("yaw_error_rad")[0] == pytest.approx(math.radians(-5), abs=1e-9)
    psi = math.radians(-5)  # the truth is the camera's offset: B_t_C = (0.11, 0.0325) m from the body
    assert f.col("lateral_offset_m")[0] == pytest.approx(0.4 + 0.11 * math.sin(psi) + 0.0325 * math.cos(psi))
    assert f.st("valid").all()


def test_pvreplay_run_on_the_log_reproduces_the_loop(tmp_path: Path) -> None:
    """The log is self-consistent: an open-loop replay sees the frames and commands the loop had."""
    import pandas as pd
    from typer.testing import CliRunner

    from pvreplay.cli import app

    # kalman.prediction = dmd in the loop and the replay: its gain ~1 passes the fits through,
    # where the camera-motion prediction would carry the odometry difference below (the
    # replay's interpolated twist against the loop's latest sample) into the lines as well
    flags = {"flight.duration_s": 2.0, "output.compress": False, "pipeline.kalman.prediction": "dmd"}
    cfg = load_sim_config(None, {**BASE, **OFFSET, **flags})
    log = tmp_path / "cl.mcap"
    simulate(cfg, log, "mcap")
    (tmp_path / "dmd.toml").write_text('[kalman]\nprediction = "dmd"\n', encoding="utf-8")
    args = ["run", str(log), "--preset", "sim", "--config", str(tmp_path / "dmd.toml")]
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    rows = pd.read_csv(tmp_path / "out" / "cl" / "frames.csv")
    f = Flight(log)
    assert len(rows) == len(f.cmd) and (rows["status"] == "ok").all()
    # the command matched to each frame is the one the loop applied at that frame
    np.testing.assert_array_equal(rows[["cmd_vx", "cmd_vy", "cmd_vz", "cmd_wz"]].to_numpy(), f.cmd)
    # same images, same features; the replay interpolates odometry to the frame stamp where
    # the loop used the latest sample (<= 20 ms old), so the NMPC's x0 differs slightly, and so
    # do the servo's components that realise the task for the measured w (servo.vz_feedback)
    for name in ("err_r", "err_theta", "eta_z", "nu_c_vz"):
        np.testing.assert_allclose(rows[name].to_numpy(), f.st(name), atol=1e-4, err_msg=name)
    for name in ("nu_c_vx", "nu_c_vy", "nu_c_wz"):
        np.testing.assert_allclose(rows[name].to_numpy(), f.st(name), atol=0.05, err_msg=name)
    nu_ref = rows[["nu_ref_u", "nu_ref_v", "nu_ref_w", "nu_ref_r"]].to_numpy()
    assert np.abs(nu_ref - f.cmd).max() < 0.05


def test_a_throttled_recording_keeps_every_nth_frame_of_the_same_flight(tmp_path: Path) -> None:
    """``output.frame_every = 2``: the loop flies at 30 fps, the log holds 15 fps of its frames."""
    full = _fly(tmp_path, "full", **OFFSET, **{"flight.duration_s": 1.0})
    half = _fly(tmp_path, "half", **OFFSET, **{"flight.duration_s": 1.0, "output.frame_every": 2})
    assert len(full.truth) == 30 and len(half.truth) == 15 and half.fps == 15
    np.testing.assert_array_equal(half.frame_t, full.frame_t[::2])
    np.testing.assert_array_equal(half.truth, full.truth[::2])  # the same flight, every other frame
    # what the loop did at every frame it flew is logged, recorded frame or not
    np.testing.assert_array_equal(half.cmd, full.cmd)
    np.testing.assert_array_equal(half.cmd_t, full.cmd_t)
    np.testing.assert_array_equal(half.state, full.state)
    with pytest.raises(ConfigError, match=r"output\.frame_every"):
        load_sim_config(None, {"output.frame_every": 0})


def test_cli_writes_a_throttled_recording(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from pvreplay.cli import app

    out = tmp_path / "cl.mcap"
    args = ["simulate", "-o", str(out), "--mode", "closed-loop", "--camera", "webots", "--duration", "1"]
    result = CliRunner().invoke(app, [*args, "--fps", "30", "--frame-every", "3"])
    assert result.exit_code == 0, result.output
    assert "10 frames" in result.output
    f = Flight(out)
    assert len(f.truth) == 10 and len(f.cmd) == 30 and f.fps == 10
    assert CliRunner().invoke(app, [*args, "--frame-every", "0"]).exit_code == 2
