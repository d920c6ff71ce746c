"""The authors' published controller beside the paper's (docs/authors-code.md).

Each reference below is written out again from the cited lines of their sources, as the C++ and
Python there compute it (Eigen's matrices, their variable names), not from pvreplay's modules:
``EPVelasco/vision_matrice100`` src/visual_servo_space_null.cpp (commit 1c86bfe) and
src/kalman_filter_panelLines.cpp, ``lfrecalde1/NMPC_Matrice_100`` S_UAV_simple_acados.py (789899a).
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from pvreplay.pipeline.kalman import rotated_twist
from pvreplay.pipeline.nmpc_authors import authors_cost, authors_reference
from pvreplay.pipeline.rate import ServoHold, Ticker
from pvreplay.pipeline.replay import ReplayPipeline
from pvreplay.pipeline.servo import ServoParams
from pvreplay.pipeline.servo_authors import authors_error, authors_jacobian, authors_servo_law
from pvreplay.records import ColorImage, DepthImage, Frame
from pvreplay.settings.pipeline import from_mapping, load_config
from tests.test_replay import INTR, T0, draw_scene, odom

# --- their servo node, l.297-619 of visual_servo_space_null.cpp ------------------------------------


def their_q_vel(
    pv1: tuple[float, float],
    pv2: tuple[float, float],
    Mc: np.ndarray,
    rc: np.ndarray,
    tc: np.ndarray,
    lam: np.ndarray,
    vx_lineal: float,
    d_panel_r: float,
    d_panel_d: float,
    image_width: int,
    zr: float,
    angle_desired: float = 1.5708,
) -> np.ndarray:
    """``q_vel`` (6,) from the two feature points in absolute pixels, line by line."""
    lx, ly = Mc[0, 0], Mc[1, 1]  # l.407-408
    cx, cy = Mc[0, 2], Mc[1, 2]  # l.413-414
    Hc = np.array([[1, 0, 0, cx], [0, 1, 0, cy], [0, 0, 1, 0], [0, 0, 0, 1.0]])  # l.416-419
    x_hough = np.array([[pv1[0], pv2[0]], [pv1[1], pv2[1]], [0, 0], [1, 1.0]])  # l.426-429
    x_chough = np.linalg.inv(Hc) @ x_hough  # l.421, 430
    Spx = [x_chough[0, 0], x_chough[1, 0], x_chough[0, 1], x_chough[1, 1]]  # l.442-445
    J_img = np.array(  # l.448-452
        [
            [
                -(lx / zr),
                0.0,
                Spx[0] / zr,
                (Spx[0] * Spx[1]) / lx,
                -((lx * lx + Spx[0] * Spx[0]) / lx),
                Spx[1],
            ],
            [
                0.0,
                (-ly / zr),
                Spx[1] / zr,
                (ly * ly + (Spx[1] * Spx[1])) / ly,
                -(Spx[0] * Spx[1]) / ly,
                -Spx[0],
            ],
            [
                -(lx / zr),
                0.0,
                Spx[2] / zr,
                (Spx[2] * Spx[3]) / lx,
                -((lx * lx + Spx[2] * Spx[2]) / lx),
                Spx[3],
            ],
            [
                0.0,
                (-ly / zr),
                Spx[3] / zr,
                (ly * ly + (Spx[3] * Spx[3])) / ly,
                -(Spx[2] * Spx[3]) / ly,
                -Spx[2],
            ],
        ]
    )
    Tdc, Rdc = tc, rc  # l.467-470
    ntc = np.array(  # l.474-476
        [[0, -Tdc[2], Tdc[1]], [Tdc[2], 0, -Tdc[0]], [-Tdc[1], Tdc[0], 0]], dtype=np.float64
    )
    nR_Tc = Rdc * ntc  # l.479: cwiseProduct
    T_n = np.block([[Rdc, nR_Tc], [np.zeros((3, 3)), Rdc]])  # l.482-487
    Jcam_robot = J_img @ T_n  # l.490
    v1, v2, u1, u2 = x_chough[1, 0], x_chough[1, 1], x_chough[0, 0], x_chough[0, 1]  # l.501-504
    m = (u2 - u1) / (v2 - v1)  # l.505
    ang_theta = math.atan2((v2 - v1), -(u2 - u1))  # l.511
    r = math.sin(ang_theta) * (u1 - (m) * v1)  # l.512
    J_raux = np.array(  # l.517-521
        [
            -math.sin(ang_theta) * (v1 / (v1 - v2) - 1),
            -math.sin(ang_theta) * ((u1 - u2) / (v1 - v2) - (v1 * (u1 - u2)) / (v1 - v2) ** 2),
            (v1 * math.sin(ang_theta)) / (v1 - v2),
            -(v1 * math.sin(ang_theta) * (u1 - u2)) / (v1 - v2) ** 2,
            math.cos(ang_theta) * (u1 - (v1 * (u1 - u2)) / (v1 - v2)),
        ]
    )
    J_r = np.vstack([J_raux, [0, 0, 0, 0, 1.0]])  # l.524-525
    J_theta_aux = np.array([(v1 - v2), -(u1 - u2), -(v1 - v2), (u1 - u2)])  # l.530
    J_theta_aux = 1 / ((v2 - v1) ** 2 + (u2 - u1) ** 2) * J_theta_aux  # l.531
    J_theta = np.vstack([np.eye(4), J_theta_aux])  # l.533-537
    J_sal = J_r @ J_theta @ Jcam_robot  # l.559
    err_r = 0.0 - r  # l.563
    err_theta = angle_desired - ang_theta  # l.564
    r_aux = (err_r) / (image_width / 2)  # l.569 (an int width halved: even widths only)
    r_th_norm = np.array([lam[0] * r_aux, lam[1] * (err_theta)])  # l.573-574
    r_th_wo_gain = np.array([r_aux, err_theta])  # l.577-578
    gain_null = np.diag([1, 1, 1, lam[3], lam[4], 1.0])  # l.587-592
    gain_null = lam[2] * gain_null  # l.594
    v_null = np.array(  # l.597-602
        [vx_lineal / (1 + np.linalg.norm(r_th_wo_gain)), 0, lam[6] * (d_panel_r - d_panel_d), 0, 0, 0]
    )
    Iden = np.eye(6)  # l.605-610
    J_sal_trans = J_sal.T  # l.612
    in_J_aux = J_sal @ np.linalg.inv(gain_null) @ J_sal_trans  # l.614
    in_J_sal = np.linalg.inv(in_J_aux)  # l.615
    in_J_sal = np.linalg.inv(gain_null) @ J_sal_trans @ in_J_sal  # l.616
    return in_J_sal @ r_th_norm + (Iden - in_J_sal @ J_sal) @ v_null  # l.619


RC = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # cfg/cfg_params_real.yaml
LAMBDA_REAL = np.array([150.0, 0.5, 1.0, 50.0, 50.0, 12.0, 0.0025, 1.0])  # cfg/cfg_params_real.yaml


def _params(lam: np.ndarray, vx: float) -> ServoParams:
    W = lam[2] * np.array([1.0, 1.0, 1.0, lam[3], lam[4], 1.0])
    return ServoParams(K=np.diag(lam[:2]), W=W, vx_max=vx, lambda7=lam[6], law="authors")


def test_authors_servo_matches_their_lines_on_random_states() -> None:
    rng = np.random.default_rng(20)
    for _ in range(300):
        fx, fy = rng.uniform(200.0, 900.0, 2)
        cx, cy = rng.uniform(280.0, 360.0), rng.uniform(200.0, 280.0)
        Mc = np.array([[fx, 0.0, cx, 0.0], [0.0, fy, cy, 0.0], [0.0, 0.0, 1.0, 0.0]])
        tc = rng.uniform(-0.2, 0.2, 3)
        lam = LAMBDA_REAL * rng.uniform(0.5, 2.0, 8)
        vx, zr = rng.uniform(0.1, 1.5), rng.uniform(0.5, 6.0)
        d_r, d_d = rng.uniform(50.0, 500.0, 2)
        centre = rng.uniform([150.0, 150.0], [490.0, 330.0])
        ang, pf = rng.uniform(-0.6, 0.6), rng.uniform(30.0, 200.0)
        up = np.array([math.sin(ang), -math.cos(ang)])
        pv1, pv2 = tuple(centre + pf * up), tuple(centre - pf * up)
        want = their_q_vel(pv1, pv2, Mc, RC, tc, lam, vx, d_r, d_d, 640, zr)
        z1, z2 = (pv1[0] - cx, pv1[1] - cy), (pv2[0] - cx, pv2[1] - cy)
        J = authors_jacobian(z1, z2, zr, fx, fy, RC, tc)
        xi = authors_error(z1, z2, 640)
        got = authors_servo_law(J, xi, d_r, d_d, _params(lam, vx))
        assert not got.singular
        np.testing.assert_allclose(got.nu_c, want, rtol=0.0, atol=1e-9 * max(1.0, float(np.abs(want).max())))


def test_authors_vertical_term_climbs_when_the_array_looks_too_wide() -> None:
    """l.599: ``lambda7 (d_panel_r - d_panel_d)``: wider than desired = too low = climb (body z up)."""
    z1, z2 = (10.0, -100.0), (12.0, 100.0)
    J = authors_jacobian(z1, z2, 1.0, 605.0, 605.0, RC, np.array([0.11, 0.0325, -0.03]))
    xi = authors_error(z1, z2, 640)
    low = authors_servo_law(J, xi, 400.0, 300.0, _params(LAMBDA_REAL, 0.5))
    high = authors_servo_law(J, xi, 200.0, 300.0, _params(LAMBDA_REAL, 0.5))
    assert low.nu_d[2] == pytest.approx(0.25) and high.nu_d[2] == pytest.approx(-0.25)
    assert low.nu_c[2] > 0.0 > high.nu_c[2]


# --- the servo in the pipeline ------------------------------------------------------------------------


def _frame(i: int, t_ns: int, offset: float = 20.0, angle: float = 0.05, odometry=None) -> Frame:  # type: ignore[no-untyped-def]
    bgr, depth = draw_scene(offset, angle, seed=i)
    return Frame(
        t_ns=t_ns,
        index=i,
        color=ColorImage(t_ns, t_ns, "cam", bgr, "bgr8"),
        depth=DepthImage(t_ns, t_ns, "cam", depth, "16UC1"),
        odom=odometry if odometry is not None else odom(t_ns),
        cmd=None,
        camera=INTR,
        issues=(),
    )


def _nu_c(row: object) -> np.ndarray:
    return np.array([getattr(row, f"nu_c_{k}") for k in ("vx", "vy", "vz", "wx", "wy", "wz")])


class Recorder:
    """An NMPC stand-in that keeps what the pipeline hands it and returns a fixed solution."""

    def __init__(self, params: object) -> None:
        from pvreplay.pipeline.nmpc import NmpcResult

        self.params = params
        self.calls: list[tuple[np.ndarray, np.ndarray]] = []
        self._result = NmpcResult(np.zeros(4), "ok", 1, np.zeros((12, 8)), np.zeros((11, 4)), 0.0, 0.0)

    def solve(self, x0, nu_c, **kw):
        self.calls.append((np.array(x0), np.array(nu_c)))
        return self._result

    def forget_input(self) -> None:
        pass

    def reset(self) -> None:
        pass


def _authors_cfg(**overrides: object):  # type: ignore[no-untyped-def]
    return load_config(preset="authors", overrides={"servo.rate_hz": 0.0, "nmpc.rate_hz": 0.0, **overrides})


def test_preset_authors_replays_their_servo_and_nmpc_reference() -> None:
    """Each frame's command is their l.597-619 on the frame's features; the NMPC gets 1.575 times
    ``(vx, vy, vz, wz)`` (S_UAV_simple_acados.py:586-590) and the odometry's z (l.395)."""
    cfg = _authors_cfg()
    rec = Recorder(cfg.nmpc.params())
    p = ReplayPipeline(cfg, INTR, solver=rec)
    frames = [_frame(i, T0 + i * 66_666_667, 30.0 - 5 * i, 0.08 - 0.02 * i) for i in range(6)]
    rows = [p.step(f) for f in frames]
    assert [r.status for r in rows] == ["ok"] * 6
    Mc = np.array([[INTR.fx, 0, INTR.cx, 0], [0, INTR.fy, INTR.cy, 0], [0, 0, 1, 0]], dtype=np.float64)
    for row, (x0, ref) in zip(rows, rec.calls, strict=True):
        pv1 = (row.u1 + INTR.cx, row.v1 + INTR.cy)
        pv2 = (row.u2 + INTR.cx, row.v2 + INTR.cy)
        # the edge lines' distance along the principal point's row, from the filtered lines
        d_r = abs(
            (row.rf_x0 + (INTR.cy - row.rf_y0) * row.rf_vx / row.rf_vy)
            - (row.lf_x0 + (INTR.cy - row.lf_y0) * row.lf_vx / row.lf_vy)
        )
        want = their_q_vel(
            pv1, pv2, Mc, RC, np.array(cfg.camera.t_bc), LAMBDA_REAL, 0.5, d_r, 300.0, 640, 1.0
        )
        np.testing.assert_allclose(_nu_c(row), want, rtol=0.0, atol=1e-9)
        xref = np.zeros(4)  # l.587-590
        xref[0], xref[1], xref[2], xref[3] = (
            1.575 * want[0],
            1.575 * want[1],
            1.575 * want[2],
            1.575 * want[5],
        )
        np.testing.assert_allclose(ref, xref, rtol=0.0, atol=1e-9)
        assert x0[2] == 4.3  # the odometry's z, not the height over the array (3.03 m)
        np.testing.assert_array_equal(authors_reference(want, 1.575), 1.575 * want[[0, 1, 2, 5]])


# --- rates: a 20 Hz servo in a 15 or 30 fps log -----------------------------------------------------


def _expected_hold(stamps: list[int], computed: list[np.ndarray], rate_hz: float) -> list[np.ndarray]:
    """Independent model of their loop: a tick at t0 + k/rate publishes the newest command of a
    frame stamped strictly before it; a frame carries the last publication at or before it."""
    period = round(1e9 / rate_hz)
    out = []
    for t in stamps:
        k = (t - stamps[0]) // period
        tau = stamps[0] + k * period  # the last tick at or before t
        before = [i for i, s in enumerate(stamps) if s < tau]
        out.append(computed[before[-1]] if before else np.zeros(6))
    return out


@pytest.mark.parametrize("fps", [15, 30])
def test_servo_rate_holds_its_command_between_ticks(fps: int) -> None:
    dt = round(1e9 / fps)
    rng = np.random.default_rng(fps)
    stamps = [T0 + i * dt + int(rng.integers(-2_000_000, 2_000_000)) for i in range(24)]
    frames = [_frame(i, t, 30.0 - 2.0 * i, 0.1 - 0.008 * i) for i, t in enumerate(stamps)]
    every = ReplayPipeline(_authors_cfg(), INTR, solver=Recorder(None))
    computed = [_nu_c(every.step(f)) for f in frames]
    held = ReplayPipeline(_authors_cfg(**{"servo.rate_hz": 20.0}), INTR, solver=Recorder(None))
    got = [_nu_c(held.step(f)) for f in frames]
    want = _expected_hold(stamps, computed, 20.0)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
    changes = sum(not np.array_equal(a, b) for a, b in itertools.pairwise(got))
    if fps == 15:  # a tick in every interval: each frame carries the previous frame's command
        assert changes == len(frames) - 1
        for g, c in zip(got[1:], computed, strict=False):
            np.testing.assert_array_equal(g, c)
    else:  # 23 intervals of 1/30 s hold about 20 * 23 / 30 = 15 publications; the rest hold
        assert abs(changes - 15) <= 1


def test_nmpc_rate_iterates_per_tick_and_holds_between() -> None:
    from pvreplay.pipeline.nmpc import RtiNmpc

    cfg = _authors_cfg(**{"nmpc.rate_hz": 30.0})
    for fps, want in ((15, 2), (30, 1), (60, None)):
        dt = round(1e9 / fps)
        p = ReplayPipeline(cfg, INTR, solver=RtiNmpc(cfg.nmpc.params(), compiled=False))
        rows = [p.step(_frame(i, T0 + i * dt)) for i in range(7)]
        iters = [r.nmpc_iters for r in rows[1:]]
        if want is not None:
            assert iters == [want] * 6
        else:  # 60 fps: a tick every other frame, the frames between hold the last solution
            assert sorted(set(iters)) == [0, 1]
            for a, b in itertools.pairwise(rows[1:]):
                if b.nmpc_iters == 0:
                    assert (b.nu_ref_u, b.nu_ref_w) == (a.nu_ref_u, a.nu_ref_w)


def test_ticker_counts_ticks_between_stamps() -> None:
    t = Ticker(20.0)
    assert t.ticks(1000) == 1
    assert t.ticks(1000 + 49_999_999) == 0
    assert t.ticks(1000 + 50_000_000) == 1
    assert t.ticks(1000 + 160_000_000) == 2
    assert t.ticks(1000 + 100_000_000) == 0  # backwards: nothing, the clock stays
    assert t.ticks(1000 + 200_000_000) == 1
    h: ServoHold[int] = ServoHold(20.0, 0)
    assert [h.step(s, v) for s, v in ((0, 1), (30_000_000, 2), (60_000_000, 3), (70_000_000, None))] == [
        0,
        0,
        2,
        2,
    ]


# --- their NMPC cost, S_UAV_simple_acados.py:317-341 -------------------------------------------------


def their_stage_cost(x: np.ndarray, u: np.ndarray, p: np.ndarray, u_max: float = 5.0) -> float:
    """``error.T @ Q_mat @ error + u.T @ R_mat @ u + 5 * value`` of l.317-341, ``p`` their 9 parameters."""
    n, az, z_max = 2, 0.1, 4.3  # l.498-500
    error = p[0:8] - x  # l.317
    force_external = p[8]  # l.318
    z_system = x[2]  # l.321
    aux_z = ((z_system - z_max) ** n) / az  # l.322
    value = np.exp(-aux_z)  # l.323
    Q_mat = np.zeros((8, 8))  # l.325-329
    Q_mat[4, 4] = 1.1
    Q_mat[5, 5] = 1.1
    Q_mat[6, 6] = 1 * (1 - force_external)
    Q_mat[7, 7] = 1.1
    R_mat = np.diag([1.3 * (1 / u_max)] * 4)  # l.331-335
    return float(error.T @ Q_mat @ error + u.T @ R_mat @ u + (5) * value)  # l.341


def test_authors_cost_matches_their_expression_on_random_predictions() -> None:
    cfg = load_config(preset="authors")
    p = cfg.nmpc.params()
    rng = np.random.default_rng(7)
    for _ in range(200):
        N = p.N
        X = rng.normal(size=(N + 1, 8))
        X[:, 2] = rng.uniform(3.0, 5.5, N + 1)
        U = rng.uniform(-5.0, 5.0, (N, 4))
        hdp = rng.normal(size=6)
        xref = np.zeros(8)
        xref[4:8] = 1.575 * hdp[[0, 1, 2, 5]]  # l.587-590
        campo = math.exp(-(((X[0, 2] - 4.3) ** 2) / 0.1))  # force_field at the measured state, l.472-477, 570
        params = np.concatenate((xref, [campo]))  # l.612
        want = sum(their_stage_cost(X[k], U[k], params) for k in range(N))
        got = authors_cost(X, U, authors_reference(hdp, p_scale(cfg)), p.Q, p.R, p.barrier)
        assert got == pytest.approx(want, rel=1e-12, abs=1e-9)


def p_scale(cfg: object) -> float:
    return float(cfg.nmpc.ref_scale)  # type: ignore[attr-defined]


def test_authors_preset_has_their_horizon() -> None:
    """l.484-491, 543: ``N_prediction = len(arange(0, 10/30 + 1/30, 1/30))`` intervals over 10/30 s."""
    cfg = load_config(preset="authors")
    frec = 30
    t_s = 1 / frec
    t_prediction = 10 / frec
    N_prediction = np.arange(0, t_prediction + t_s, t_s).shape[0]
    assert N_prediction == cfg.nmpc.N
    assert cfg.nmpc.dt == pytest.approx(t_prediction / N_prediction, rel=1e-15)
    assert cfg.nmpc.u_max == (5.0,) * 4 and cfg.nmpc.R == (1.3 / 5,) * 4
    # the printed configuration loads back to the same one
    import tomllib

    again = from_mapping(tomllib.loads(cfg.to_toml()))
    assert again == cfg


@pytest.mark.parametrize("z0, w_ref", [(3.9, 0.6), (4.5, -0.4), (3.0, 0.3)])
def test_authors_rti_converges_to_the_ipopt_solution(z0: float, w_ref: float) -> None:
    """RTI iterations from one state reach IPOPT's converged solution of their OCP, barrier included."""
    from pvreplay.pipeline.nmpc import IpoptNmpc, RtiNmpc

    p = load_config(preset="authors").nmpc.params()
    x0 = np.array([0.0, 0.0, z0, 0.1, 0.2, 0.0, 0.1, 0.0])
    nu = np.array([0.5, 0.0, w_ref, 0.1])
    rti = RtiNmpc(p, compiled=False)
    for _ in range(40):
        r = rti.solve(x0, nu, dt_since_last=1 / 30)
    ref = IpoptNmpc(p).solve(x0, nu)
    assert r.status == ref.status == "ok"
    np.testing.assert_allclose(r.u_pred, ref.u_pred, atol=1e-6)
    assert r.cost == pytest.approx(ref.cost, rel=1e-9)
    assert r.cost == pytest.approx(authors_cost(ref.x_pred, ref.u_pred, nu, p.Q, p.R, p.barrier), rel=1e-6)
    if z0 != 3.0:  # near z_max the barrier moves the solution (at 3 m it is 5e-7 and does not)
        flat = IpoptNmpc(dataclasses.replace(p, barrier=(0.0, *p.barrier[1:]))).solve(x0, nu)
        assert np.abs(flat.u_pred - ref.u_pred).max() > 1e-2


def test_authors_formulation_compiles_its_own_step() -> None:
    from pvreplay.pipeline.nmpc import step_description

    paper = load_config().nmpc.params()
    authors = dataclasses.replace(paper, formulation="authors")
    assert step_description(paper, False) != step_description(authors, False)


# --- their Kalman node's twist, kalman_filter_panelLines.cpp:188-223 --------------------------------


def their_vel_body(quat_xyzw: tuple[float, float, float, float], twist: np.ndarray) -> np.ndarray:
    """l.192-223 with Eigen's semantics: ``R_odom(i)`` is the i-th coefficient in column-major order."""
    x, y, z, w = quat_xyzw
    m = np.array(  # tf::Matrix3x3(q), rows m[i]
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    R_odom = np.empty((3, 3))
    for i in range(3):  # l.206-210
        for j in range(3):
            R_odom[i, j] = m[i][j]
    flat = R_odom.flatten(order="F")  # Eigen::Matrix3f stores (and single-indexes) column-major
    Rt = np.zeros((6, 6))  # l.216-221, filled row by row by the comma initialiser
    Rt[0, :3], Rt[1, :3], Rt[2, :3] = flat[0:3], flat[3:6], flat[6:9]
    Rt[3, 3:], Rt[4, 3:], Rt[5, 3:] = flat[0:3], flat[3:6], flat[6:9]
    return Rt.T @ twist  # l.223


def test_twist_rotation_authors_is_their_line_223() -> None:
    rng = np.random.default_rng(223)
    for frame in ("world", "body"):
        for _ in range(50):
            yaw = rng.uniform(-math.pi, math.pi)
            u, v, w, p, q, r = rng.normal(size=6)
            c, s = math.cos(yaw), math.sin(yaw)
            # the message's twist: what the reader had before its world-to-body rotation
            raw = (
                np.array([c * u - s * v, s * u + c * v, w, p, q, r])
                if frame == "world"
                else np.array([u, v, w, p, q, r])
            )
            quat = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
            got = rotated_twist(np.array([u, v, w, p, q, r]), yaw, frame, "authors")
            np.testing.assert_allclose(got, their_vel_body(quat, raw), atol=1e-12)
            Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
            intent = np.concatenate((Rz.T @ raw[:3], Rz.T @ raw[3:]))  # R^T: world to body, as commented
            np.testing.assert_allclose(
                rotated_twist(np.array([u, v, w, p, q, r]), yaw, frame, "world"), intent
            )
    body = np.arange(6.0)
    np.testing.assert_array_equal(rotated_twist(body, 0.7, "world", "body"), body)


def test_pipeline_feeds_the_rotated_twist_to_the_model() -> None:
    cfg = _authors_cfg()
    rec = Recorder(cfg.nmpc.params())
    row = ReplayPipeline(cfg, INTR, solver=rec).step(_frame(0, T0, odometry=odom(T0, yaw=0.4)))
    o = odom(T0, yaw=0.4)
    want = rotated_twist(np.array([o.u, o.v, o.w, o.p, o.q, o.r]), 0.4, o.twist_frame_in, "authors")
    got = np.array([row.tw_vx, row.tw_vy, row.tw_vz, row.tw_wx, row.tw_wy, row.tw_wz])
    np.testing.assert_allclose(got, want, atol=1e-15)  # their model takes the body twist as is
    assert not np.allclose(got, [o.u, o.v, o.w, o.p, o.q, o.r])


def test_run_preset_authors_on_the_bundled_sample(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """``pvreplay run --preset authors`` replays the sample with their code and reports the divergence
    of its commands from the flown ones, which differs from ``--preset real``'s."""
    import json

    from tests.conftest import run_cli

    divergence = {}
    for preset in ("real", "authors"):
        result = run_cli("run", "--out", str(tmp_path / preset), "--preset", preset)
        assert result.code == 0, result.err
        summary = json.loads((tmp_path / preset / "inspection" / "summary.json").read_text())
        assert summary["config"]["servo"]["law"] == ("authors" if preset == "authors" else "paper")
        divergence[preset] = summary["divergence"]["nu_c"]["w"]["rms"]
    # the sample flies at ~3 m, where the array is ~400 px wide: their width term climbs
    assert divergence["authors"] > 2 * divergence["real"]
