"""Replay-level tests of ``pipeline/replay.py`` on Frame objects built here.

The frames are drawn synthetic RGB-D images of one array (white edges, blue panel, closer
depth), so every branch (ok, no_depth, no_odom, nan_odom, decode_error, time_backwards,
no_lines) can be produced exactly. ``nu_c`` of every row is recomputed from the row's own
``zeta``, ``depth_m`` and ``eta_z`` with an independent implementation of ``J_f``, ``J_l``,
``T^-1`` and the servo law written below (not the package's functions).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from pvreplay.pipeline.replay import COLUMNS, STATUSES, ReplayPipeline
from pvreplay.records import CameraIntrinsics, ColorImage, DepthImage, Frame, Odometry
from pvreplay.settings.pipeline import load_config

INTR = CameraIntrinsics(640, 480, 605.1937, 604.9555, 316.9394, 243.1880, source="test")
T0 = 1_700_000_000_000_000_000
DT = 33_333_333


def draw_scene(
    offset_px: float = 0.0, angle_rad: float = 0.0, width_px: float = 300.0, *, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """A 640x480 BGR image and uint16 depth (mm) of one straight array seen from ~3 m.

    The array's centre line passes through ``(cx + offset_px, cy)`` at ``angle_rad`` from
    the image v axis; its edges are white bands, the panel dark blue, the ground brown.
    """
    rng = np.random.default_rng(seed)
    h, w = 480, 640
    bgr = np.empty((h, w, 3), np.uint8)
    bgr[:] = (60, 95, 130)
    bgr = np.clip(bgr.astype(np.int16) + rng.integers(-6, 7, size=(h, w, 1)), 0, 255).astype(np.uint8)
    depth = np.full((h, w), 4300, np.uint16)
    s, c = math.sin(angle_rad), math.cos(angle_rad)
    uo = INTR.cx + offset_px
    half = width_px / 2.0

    def edge(sign: float) -> list[tuple[int, int]]:
        # points of the edge line at rows -50 and h+50: u = uo + sign*half/cos + (v - cy) * tan
        return [(round(uo + sign * half / c + (v - INTR.cy) * s / c), v) for v in (-50, h + 50)]

    (l0, l1), (r0, r1) = edge(-1.0), edge(1.0)
    poly = np.array([l0, r0, r1, l1], np.int32)
    cv2.fillPoly(bgr, [poly], (110, 50, 20))
    cv2.fillPoly(depth, [poly], 3000)
    cv2.line(bgr, l0, l1, (255, 255, 255), 8)
    cv2.line(bgr, r0, r1, (255, 255, 255), 8)
    return bgr, depth


def odom(
    t_ns: int, *, z: float = 4.3, u: float = 0.3, v: float = -0.05, w: float = 0.02, **kw: float
) -> Odometry:
    values = {"x": 1.0, "y": -0.5, "yaw": 0.1, "p": 0.01, "q": -0.02, "r": 0.03}
    values.update(kw)
    return Odometry(t_ns=t_ns, record_ns=t_ns, z=z, u=u, v=v, w=w, **values)


def make_frame(
    i: int,
    *,
    offset_px: float = 20.0,
    angle_rad: float = 0.05,
    with_depth: bool = True,
    with_odom: bool = True,
    issues: tuple[str, ...] = (),
    color: bool = True,
    image: np.ndarray | None = None,
    depth_mm: np.ndarray | None = None,
    odometry: Odometry | None = None,
) -> Frame:
    t = T0 + i * DT
    bgr, depth = draw_scene(offset_px, angle_rad, seed=i)
    bgr = bgr if image is None else image
    depth = depth if depth_mm is None else depth_mm
    return Frame(
        t_ns=t,
        index=i,
        color=ColorImage(t, t, "cam", bgr, "bgr8") if color else None,
        depth=DepthImage(t, t, "cam", depth, "16UC1") if with_depth else None,
        odom=(odometry or odom(t)) if with_odom else None,
        cmd=None,
        camera=INTR,
        issues=issues,
    )


# --- independent truth -------------------------------------------------------------------------


def truth_T_inv(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Body twist -> camera twist for a camera at (R, t) in the body: inverse of [[R, [t]x R], [0, R]]."""
    tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    T = np.block([[R, tx @ R], [np.zeros((3, 3)), R]])
    return np.linalg.inv(T)


def truth_features(u1: float, v1: float, u2: float, v2: float) -> tuple[float, float]:
    theta = math.atan2(u2 - u1, v2 - v1)
    return u1 * math.cos(theta) - v1 * math.sin(theta), theta


def truth_J(zeta: np.ndarray, Z: float, fx: float, fy: float, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    rows = []
    for ub, vb in (zeta[:2], zeta[2:]):
        x, y = ub / fx, vb / fy
        L = np.array([[-1 / Z, 0, x / Z, x * y, -(1 + x * x), y], [0, -1 / Z, y / Z, 1 + y * y, -x * y, -x]])
        rows += [fx * L[0], fy * L[1]]
    Jf = np.array(rows)
    # J_l by central differences of (r, theta) over (u1, v1, u2, v2): independent of the analytic form
    Jl = np.zeros((2, 4))
    h = 1e-4
    for k in range(4):
        e = np.zeros(4)
        e[k] = h
        Jl[:, k] = (np.array(truth_features(*(zeta + e))) - np.array(truth_features(*(zeta - e)))) / (2 * h)
    return Jl @ Jf @ truth_T_inv(R, t)


def truth_nu_c(row: object, cfg: object) -> np.ndarray:
    s, f = cfg.servo, cfg.features  # type: ignore[attr-defined]
    R = np.array(cfg.camera.R_bc).reshape(3, 3)  # type: ignore[attr-defined]
    t = np.array(cfg.camera.t_bc)  # type: ignore[attr-defined]
    zeta = np.array([row.u1, row.v1, row.u2, row.v2])  # type: ignore[attr-defined]
    r, theta = truth_features(*zeta)
    xi = np.array([(f.r_d - r) / (INTR.width / 2), f.theta_d - theta])
    J = truth_J(zeta, row.depth_m, INTR.fx, INTR.fy, R, t)  # type: ignore[attr-defined]
    Winv = np.diag(1.0 / np.array(s.W))
    Jdag = Winv @ J.T @ np.linalg.inv(J @ Winv @ J.T)
    nu_d = np.array(
        [
            s.vx_max / (1 + s.k1 * np.linalg.norm(xi)),
            0,
            s.eta_zd_dot + s.k2 * math.tanh(s.eta_zd - row.eta_z),
            0,
            0,
            0,
        ]  # type: ignore[attr-defined]
    )
    nu_c = Jdag @ (np.diag(s.K) @ xi) + (np.eye(6) - Jdag @ J) @ nu_d
    if s.vz_feedback == "none":
        return nu_c
    # servo.vz_feedback = measured: min ||nu - nu_d||_W s.t. J nu = K xi and nu_z = the measured w,
    # solved through its KKT system; the vertical request stays eq. 6's
    A = np.vstack((J, np.eye(6)[2]))
    b = np.append(np.diag(s.K) @ xi, row.w)  # type: ignore[attr-defined]
    W = np.diag(s.W)
    kkt = np.block([[2 * W, A.T], [A, np.zeros((3, 3))]])
    nu = np.linalg.solve(kkt, np.concatenate((2 * W @ nu_d, b)))[:6]
    nu[2] = nu_c[2]
    return nu


def nu_c_of(row: object) -> np.ndarray:
    return np.array([getattr(row, f"nu_c_{k}") for k in ("vx", "vy", "vz", "wx", "wy", "wz")])


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def run_frames(cfg, frames):  # type: ignore[no-untyped-def]
    p = ReplayPipeline(cfg, INTR)
    return [p.step(f, decode_ns=1000) for f in frames]


# --- tests --------------------------------------------------------------------------------------------


def test_ok_frames_match_independent_servo_law(cfg) -> None:  # type: ignore[no-untyped-def]
    frames = [make_frame(i, offset_px=30.0 - 4 * i, angle_rad=0.08 - 0.01 * i) for i in range(8)]
    rows = run_frames(cfg, frames)
    assert [r.status for r in rows] == ["ok"] * 8
    for row in rows:
        r, theta = truth_features(row.u1, row.v1, row.u2, row.v2)
        assert row.r_px == pytest.approx(r, abs=1e-9)
        assert row.theta_rad == pytest.approx(theta, abs=1e-12)
        assert row.err_r == pytest.approx(-r / 320.0, abs=1e-12)
        assert row.depth_src == "measured" and row.height_src == "depth"
        # the depth along the centre line is the panel's 3 m; the height adds the camera's 3 cm
        assert row.depth_m == pytest.approx(3.0, abs=1e-9)
        assert row.eta_z == pytest.approx(3.03, abs=1e-9)
        np.testing.assert_allclose(nu_c_of(row), truth_nu_c(row, cfg), rtol=1e-6, atol=1e-7)
        assert row.nu_d_vz == pytest.approx(10 * math.tanh(3.0 - 3.03), rel=1e-12)
        assert row.err_vx == pytest.approx(row.nu_c_vx - 0.3)
        assert row.nmpc_status == "ok"
    # the array right of centre (offset > 0, r > 0) gives a negative r error
    assert rows[0].r_px > 0 and rows[0].err_r < 0


def test_constant_depth_mode_uses_the_constant(cfg) -> None:  # type: ignore[no-untyped-def]
    c = load_config(overrides={"features.depth_mode": "constant", "features.depth_constant_m": 1.0})
    rows = run_frames(c, [make_frame(i) for i in range(3)])
    for row in rows:
        assert row.depth_m == 1.0 and row.depth_src == "constant"
        assert row.eta_z == pytest.approx(3.03)  # the height still comes from the measured depth
        np.testing.assert_allclose(nu_c_of(row), truth_nu_c(row, c), rtol=1e-6, atol=1e-7)


def test_kalman_twist_in_model_frame(cfg) -> None:  # type: ignore[no-untyped-def]
    frames = [make_frame(i) for i in range(2)]
    body = np.array([0.3, -0.05, 0.02, 0.01, -0.02, 0.03])
    R = np.array(cfg.camera.R_bc).reshape(3, 3)
    t = np.array(cfg.camera.t_bc)
    p = ReplayPipeline(cfg, INTR)  # default model: authors' (body frame) unless one is bundled
    row = p.step(frames[0])
    tw = np.array([getattr(row, f"tw_{k}") for k in ("vx", "vy", "vz", "wx", "wy", "wz")])
    expected = truth_T_inv(R, t) @ body if p.model.input_frame == "camera" else body
    np.testing.assert_allclose(tw, expected, atol=1e-12)
    from pvreplay.pipeline.kalman import AUTHORS_MODEL, LinearModel

    cam_model = LinearModel(A=AUTHORS_MODEL.A, B=AUTHORS_MODEL.B, input_frame="camera")
    row = ReplayPipeline(cfg, INTR, model=cam_model).step(frames[1])
    tw = np.array([getattr(row, f"tw_{k}") for k in ("vx", "vy", "vz", "wx", "wy", "wz")])
    np.testing.assert_allclose(tw, truth_T_inv(R, t) @ body, atol=1e-12)


def test_every_bad_frame_gets_its_status(cfg) -> None:  # type: ignore[no-untyped-def]
    blank = np.full((480, 640, 3), (60, 95, 130), np.uint8)
    t5 = T0 + 5 * DT
    nan_od = Odometry(t5, t5, 1.0, 0.0, math.nan, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0)
    frames = [
        make_frame(0),
        make_frame(1, with_depth=False),
        make_frame(2, with_odom=False),
        make_frame(3, color=False, issues=("decode_error:image data is 10 bytes, shorter than ...",)),
        make_frame(4, issues=("time_backwards",)),
        make_frame(5, odometry=nan_od, issues=("nan_odom",)),
        make_frame(6, image=blank, depth_mm=np.full((480, 640), 4300, np.uint16)),
        make_frame(7, image=np.zeros((480, 640), np.uint8)),  # not a BGR image: undecodable for us
        make_frame(8),
    ]
    rows = run_frames(cfg, frames)
    expected = ["ok", "no_depth", "no_odom", "decode_error", "time_backwards", "nan_odom", "no_lines"]
    assert [r.status for r in rows] == [*expected, "decode_error", "ok"]
    assert all(r.status in STATUSES for r in rows)
    assert [r.frame for r in rows] == list(range(9))
    ok, nodepth, noodom, dec, back, nanod, nolines, dec2, _ = rows
    # no depth: RGB branch only, height and J depth from the last frame, still controls
    assert nodepth.eta_z == ok.eta_z and nodepth.height_src == "last" and nodepth.depth_src == "last"
    assert math.isfinite(nodepth.nu_c_vx) and nodepth.nmpc_status == "ok"
    np.testing.assert_allclose(nu_c_of(nodepth), truth_nu_c(nodepth, cfg), rtol=1e-6, atol=1e-7)
    # no odometry / NaN odometry: features, no controller
    for r in (noodom, nanod):
        assert math.isfinite(r.r_px) and math.isfinite(r.u1)
        assert math.isnan(r.nu_c_vx) and math.isnan(r.nu_ref_u) and r.nmpc_status == ""
        assert math.isnan(r.tw_vx)
    # undecodable color: nothing from the image
    for r in (dec, dec2):
        assert math.isnan(r.l_vx) and math.isnan(r.r_px) and math.isnan(r.nu_c_vx)
    assert "decode_error:image data" in dec.flags
    # time going backwards is flagged but the frame is still processed
    assert math.isfinite(back.nu_c_vx)
    np.testing.assert_allclose(nu_c_of(back), truth_nu_c(back, cfg), rtol=1e-6, atol=1e-7)
    # no lines: the reference commands zero and the NMPC tracks it
    assert math.isnan(nolines.r_px)
    np.testing.assert_array_equal(nu_c_of(nolines), np.zeros(6))
    assert nolines.nmpc_status == "ok" and math.isfinite(nolines.nu_ref_u)
    for r in rows:
        assert len(r.values()) == len(COLUMNS)
        assert r.t_total_ms >= 0 and r.t_decode_ms == pytest.approx(0.001)


def test_height_before_any_depth_falls_back(cfg) -> None:  # type: ignore[no-untyped-def]
    rows = run_frames(
        cfg, [make_frame(0, with_depth=False, with_odom=False), make_frame(1, with_depth=False)]
    )
    assert rows[0].height_src == "desired" and rows[0].eta_z == cfg.servo.eta_zd
    # a fallback is never kept as "the last value": once odometry exists, z - array_z_m is used
    assert rows[1].height_src == "odometry" and rows[1].eta_z == pytest.approx(4.3)
    c = load_config(overrides={"features.height_source": "odometry", "features.array_z_m": 1.3})
    row = run_frames(c, [make_frame(0)])[0]
    assert row.eta_z == pytest.approx(4.3 - 1.3) and row.height_src == "odometry"
    np.testing.assert_allclose(nu_c_of(row), truth_nu_c(row, c), rtol=1e-6, atol=1e-7)


def test_nmpc_constraints_hold_when_the_servo_asks_to_climb() -> None:
    # the paper's second experiment: eta_zd = 5 m above a 4.5 m ceiling
    c = load_config(overrides={"servo.eta_zd": 5.0, "features.height_source": "odometry"})
    p = ReplayPipeline(c, INTR)
    u_max = np.array(c.nmpc.u_max)
    for i in range(12):
        t = T0 + i * DT
        row = p.step(make_frame(i, odometry=odom(t, z=4.2 + 0.02 * i, w=0.3)))
        assert row.status == "ok", row.flags
        assert row.nu_c_vz > 1.0  # the servo law wants to climb
        nu_ref = np.array([row.nu_ref_u, row.nu_ref_v, row.nu_ref_w, row.nu_ref_r])
        assert np.all(np.abs(nu_ref) <= u_max + 1e-9)
        assert row.nmpc_z_max <= 4.5 + 1e-6
        assert row.nu_ref_w < row.nu_c_vz  # the ceiling, not the servo, decides the climb


def test_recorded_state_above_the_ceiling_is_steered_back_not_failed() -> None:
    # a pilot flying 6 m over the array: soft state bounds keep the NMPC solvable
    c = load_config(overrides={"features.height_source": "odometry"})
    p = ReplayPipeline(c, INTR)
    row = p.step(make_frame(0, odometry=odom(T0, z=6.0, w=0.0)))
    assert row.status == "ok", row.flags
    assert row.nmpc_status == "ok"
    assert row.nmpc_max_violation > 0.5  # reported, not hidden
    assert row.nu_ref_w < 0.0  # descend towards the 4.5 m ceiling
    hard = ReplayPipeline(
        load_config(overrides={"features.height_source": "odometry", "nmpc.soft_state_bounds": False}), INTR
    )
    assert hard.step(make_frame(0, odometry=odom(T0, z=6.0, w=0.0))).status == "solver_fail"


def test_weighting_matrix_keeps_roll_pitch_rates_small() -> None:
    frames = [make_frame(i, offset_px=60.0, angle_rad=0.15) for i in range(4)]
    table2 = run_frames(load_config(), frames)
    identity = run_frames(load_config(overrides={"servo.W": [1.0] * 6}), frames)
    wxy_t2 = np.mean([abs(r.nu_c_wx) + abs(r.nu_c_wy) for r in table2])
    wxy_id = np.mean([abs(r.nu_c_wx) + abs(r.nu_c_wy) for r in identity])
    assert wxy_t2 < 0.25 * wxy_id
    assert wxy_t2 < 1e-2  # rad/s


def test_step_never_raises_on_odd_frames(cfg) -> None:  # type: ignore[no-untyped-def]
    p = ReplayPipeline(cfg, INTR)
    small_depth = DepthImage(T0, T0, "cam", np.full((240, 320), 3000, np.uint16), "16UC1")
    f = make_frame(0)
    odd = Frame(f.t_ns, 0, f.color, small_depth, f.odom, None, None)  # no camera: the preset is used
    row = p.step(odd)
    assert row.status == "no_depth" and "depth_unusable" in row.flags
    assert math.isfinite(row.nu_c_vx)


def test_nmpc_gets_the_frame_interval_and_the_previous_control(cfg) -> None:  # type: ignore[no-untyped-def]
    """u_{-1} of the rate cost is the NMPC's previous output only after a frame it controlled;
    the warm start is shifted by the time since the NMPC last ran (frames without it included)."""
    from pvreplay.pipeline.nmpc import RtiNmpc

    class Recorder:
        def __init__(self) -> None:
            self.inner = RtiNmpc(cfg.nmpc.params())
            self.params = self.inner.params
            self.calls: list[tuple[float | None, np.ndarray | None]] = []

        def solve(self, x0, nu_c, **kw):  # type: ignore[no-untyped-def]
            last = self.inner._ws.u_last  # what the rate cost will take as u_{-1} (None: steady state)
            self.calls.append((kw.get("dt_since_last"), None if last is None else last.copy()))
            return self.inner.solve(x0, nu_c, **kw)

        def forget_input(self) -> None:
            self.inner.forget_input()

        def reset(self) -> None:
            self.inner.reset()

    blank = np.full((480, 640, 3), (60, 95, 130), np.uint8)
    frames = [
        make_frame(0),
        make_frame(1),
        make_frame(2, with_odom=False),  # no NMPC
        make_frame(3),
        make_frame(4, image=blank, depth_mm=np.full((480, 640), 4300, np.uint16)),  # no_lines
        make_frame(5),
        make_frame(7),  # frame 6 missing from the log
    ]
    rec = Recorder()
    p = ReplayPipeline(cfg, INTR, solver=rec)
    rows = [p.step(f) for f in frames]
    assert [r.status for r in rows] == ["ok", "ok", "no_odom", "ok", "no_lines", "ok", "ok"]
    dt = DT / 1e9
    since = [c[0] for c in rec.calls]
    assert since[0] is None
    np.testing.assert_allclose(since[1:], [dt, 2 * dt, dt, dt, 2 * dt], rtol=1e-12)
    prev = [c[1] for c in rec.calls]

    def nu_ref(r: object) -> np.ndarray:
        return np.array([getattr(r, f"nu_ref_{k}") for k in "uvwr"])

    assert prev[0] is None  # first frame: the steady-state input of the measured velocity
    np.testing.assert_array_equal(prev[1], nu_ref(rows[0]))
    assert prev[2] is None  # after the frame without odometry
    np.testing.assert_array_equal(prev[3], nu_ref(rows[3]))
    assert prev[4] is None  # after no_lines: the NMPC's output was not the control
    np.testing.assert_array_equal(prev[5], nu_ref(rows[5]))


def test_vz_feedback_none_is_eq_6_as_printed(cfg) -> None:  # type: ignore[no-untyped-def]
    """``servo.vz_feedback = none`` (the default) is the paper's law; ``measured`` corrects it for w."""
    c = load_config(overrides={"servo.vz_feedback": "none"})
    assert load_config().servo.vz_feedback == "none"  # DESIGN step 6: eq. 6 as printed
    measured = load_config(overrides={"servo.vz_feedback": "measured"})
    frames = [make_frame(i) for i in range(3)]
    plain, fed = run_frames(c, frames), run_frames(measured, frames)
    for a, b in zip(plain, fed, strict=True):
        np.testing.assert_allclose(nu_c_of(a), truth_nu_c(a, c), rtol=1e-6, atol=1e-7)
        assert a.nu_c_vz == b.nu_c_vz  # the vertical request is eq. 6's either way
        # the frames ask for -0.3 m/s while the odometry measures +0.02 m/s: the lateral command differs
        assert abs(a.nu_c_vy - b.nu_c_vy) > 1e-4


def test_the_model_interval_warning_names_the_log(cfg, caplog) -> None:  # type: ignore[no-untyped-def]
    """With ``--workers`` every log warns on its own: the warning says which log it is about."""
    dt = ReplayPipeline(cfg).model.dt
    with caplog.at_level("WARNING", logger="pvreplay"):
        ReplayPipeline(cfg, frame_dt=dt / 2, log_name="/logs/flight 7.mcap")
    [message] = [r.getMessage() for r in caplog.records if "frame interval" in r.getMessage()]
    assert message.startswith("/logs/flight 7.mcap: the Kalman model's dt")
