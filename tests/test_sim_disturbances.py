"""Field disturbances of ``simulate`` (``[disturbance]``): drops, wind on the UAV, timing, motion blur.

Every check is against an independent expectation: the drop chain's long-run share and burst
length against Gilbert's formulas, the UAV's drift in a steady wind against the model's steady
state (``C (nu - nu_w) = 0``), the log's stamps against the configured latency and clock offset,
and the blurred image against renders at the displaced poses.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pvreplay.errors import ConfigError
from pvreplay.pipeline.dynamics import DynamicsParams
from pvreplay.settings.simulate import DisturbanceConfig, load_sim_config
from pvreplay.sim.dropouts import Dropouts
from pvreplay.sim.uav import GRID_HZ, Uav
from pvreplay.sim.wind import AirMass


def _runs(lost: list[bool]) -> list[int]:
    runs, n = [], 0
    for x in lost:
        if x:
            n += 1
        elif n:
            runs.append(n)
            n = 0
    return runs


@pytest.mark.parametrize(("rate", "burst"), [(0.1, 1.0), (0.2, 4.0)])
def test_drop_share_and_burst_length(rate: float, burst: float) -> None:
    d = Dropouts(rate, burst, np.random.default_rng(5))
    lost = [d.lost() for _ in range(200_000)]
    share = float(np.mean(lost))
    assert share == pytest.approx(rate, abs=4 * np.sqrt(rate * (1 - rate) * burst * 2 / len(lost)))
    runs = _runs(lost)
    # independent drops: runs are geometric with mean 1 / (1 - rate); bursts: mean ``burst``
    expected = 1.0 / (1.0 - rate) if burst == 1.0 else burst
    assert float(np.mean(runs)) == pytest.approx(expected, rel=0.05)


def test_no_drops_draws_nothing() -> None:
    rng = np.random.default_rng(1)
    d = Dropouts(0.0, 1.0, rng)
    assert not any(d.lost() for _ in range(100))
    assert rng.random() == np.random.default_rng(1).random()


def test_steady_wind_moves_the_uav_with_the_air_unless_the_autopilot_cancels_it() -> None:
    p = DynamicsParams()
    wind = (1.0, -0.5, 0.0)
    x0 = np.array([0, 0, 3, 0.7, 0, 0, 0, 0], dtype=float)
    drift = Uav(x0, p, AirMass(wind, None, 1 / GRID_HZ, np.random.default_rng(0)), wind_tau_s=0.0)
    drift.advance(np.zeros(4), 40 * GRID_HZ)
    # steady state of nu_dot = M^-1 (0 - C (nu - nu_w)): nu = nu_w, i.e. the wind over ground
    c, s = np.cos(drift.x[3]), np.sin(drift.x[3])
    ground = np.array([c * drift.x[4] - s * drift.x[5], s * drift.x[4] + c * drift.x[5]])
    assert ground == pytest.approx(wind[:2], abs=1e-3)
    held = Uav(x0, p, AirMass(wind, None, 1 / GRID_HZ, np.random.default_rng(0)), wind_tau_s=2.0)
    held.advance(np.zeros(4), 60 * GRID_HZ)
    assert np.abs(held.x[4:8]).max() < 1e-3  # the estimate caught up: no drift left
    assert np.hypot(*held.x[:2]) < 1.2 * 2.0 * np.hypot(*wind[:2])  # moved about wind * tau, then held


def test_no_wind_flies_the_old_model_exactly() -> None:
    from pvreplay.pipeline.dynamics import rk4_step

    x0 = np.array([1, 2, 3, 0.3, 0.2, 0.1, 0, 0.05])
    ref = np.array([0.5, -0.2, 0.1, 0.1])
    a = Uav(x0, DynamicsParams(), AirMass((0, 0, 0), None, 1 / GRID_HZ, np.random.default_rng(0)))
    a.advance(ref, 30)
    b = rk4_step(x0, ref, 30 / GRID_HZ, DynamicsParams(), substeps=30)
    assert a.x[:3] == pytest.approx(b[:3], abs=1e-12)


def test_disturbance_keys_are_checked() -> None:
    assert not DisturbanceConfig().wind_on
    with pytest.raises(ConfigError, match="turbulence_sigmas_mps"):
        load_sim_config(overrides={"disturbance.turbulence": "sigmas"})
    with pytest.raises(ConfigError, match="camera_drop_rate"):
        load_sim_config(overrides={"disturbance.camera_drop_rate": 0.7, "disturbance.camera_drop_burst": 2.0})
    with pytest.raises(ConfigError, match=r"disturbance\.exposure_s"):
        load_sim_config(overrides={"disturbance.exposure_s": 1.0})


def _read(path: Path) -> dict[str, list[tuple[int, int]]]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[tuple[int, int]]] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages():
            header = getattr(decoded, "header", None)
            stamp = -1 if header is None else header.stamp.sec * 10**9 + header.stamp.nanosec
            out.setdefault(channel.topic, []).append((message.log_time, stamp))
    return out


def test_log_shows_the_clock_offset_and_the_drops(tmp_path: Path) -> None:
    from pvreplay.commands.simulate import simulate

    base = {"flight.duration_s": 4.0, "camera.width": 160, "camera.height": 120, "seed": 2}
    field = {
        "disturbance.camera_clock_offset_s": 0.25,
        "disturbance.camera_latency_s": 0.05,
        "disturbance.camera_drop_rate": 0.2,
        "disturbance.odom_drop_rate": 0.1,
        "disturbance.odom_drop_burst": 3.0,
    }
    simulate(load_sim_config(overrides=base), tmp_path / "a.mcap", "mcap")
    simulate(load_sim_config(overrides={**base, **field}), tmp_path / "b.mcap", "mcap")
    a, b = _read(tmp_path / "a.mcap"), _read(tmp_path / "b.mcap")
    color = "/camera/color/image_raw"
    odom = "/dji_sdk/odometry"
    assert len(a[color]) == 60 and len(a[odom]) == 200
    assert 0 < len(b[color]) < 60 and 0 < len(b[odom]) < 200
    t_a = {s for _, s in a[color]}
    # every frame that arrived is stamped 0.25 s after its capture tick on the odometry clock
    assert {s - 250_000_000 for _, s in b[color]} <= t_a
    # the odometry keeps its own clock
    assert {s for _, s in b[odom]} <= {s for _, s in a[odom]}


def test_motion_blur_is_the_mean_over_the_exposure() -> None:
    from pvreplay.sim.camera import intrinsics
    from pvreplay.sim.engine import Simulation
    from pvreplay.sim.render import Renderer

    over = {
        "camera.width": 160,
        "camera.height": 120,
        "disturbance.exposure_s": 0.02,
        "disturbance.blur_samples": 3,
    }
    sim = Simulation(load_sim_config(overrides=over))
    renderer = Renderer(sim.scene, intrinsics(sim.config.camera))
    state = np.array([3.0, 0.1, 4.3, 0.2, 2.0, 0.5, 0.0, 0.3])
    blurred, depth = sim.field.render(renderer, state, 1.0)
    c, s = np.cos(0.2), np.sin(0.2)
    rate = np.array([c * 2.0 - s * 0.5, s * 2.0 + c * 0.5, 0.0, 0.3])
    views = []
    for tau in (-0.01, 0.0, 0.01):
        moved = state.copy()
        moved[:4] += rate * tau
        views.append(renderer.render(moved)[0].astype(np.float64))
    expected = np.clip(np.rint(np.mean(views, axis=0)), 0, 255)
    assert np.array_equal(blurred, expected.astype(np.uint8))
    assert np.array_equal(depth, renderer.render(state)[1])
    assert not np.array_equal(blurred, renderer.render(state)[0])
    still = state.copy()
    still[4:] = 0.0
    assert np.array_equal(sim.field.render(renderer, still, 1.0)[0], renderer.render(still)[0])
