"""``servo.vz_feedback``: the task realised for the measured vertical speed (``pipeline.servo_realised``).

Checked against the constrained least-squares problem it solves, written out as its KKT
system (``min ||nu - nu_d||_W`` s.t. ``J nu = task``, ``nu_z = w``), and against the feature
rates ``J nu`` the UAV would see flying the command with the measured vertical speed.
"""

from __future__ import annotations

import numpy as np
import pytest

from pvreplay.pipeline.servo import ServoParams, servo_law
from pvreplay.pipeline.servo_realised import VZ, task_for_realised_vz

RNG = np.random.default_rng(11)


def _kkt(J: np.ndarray, task: np.ndarray, nu_d: np.ndarray, W: np.ndarray, w: float) -> np.ndarray:
    A = np.vstack((J, np.eye(6)[VZ]))
    b = np.append(task, w)
    kkt = np.block([[2 * W, A.T], [A, np.zeros((3, 3))]])
    return np.linalg.solve(kkt, np.concatenate((2 * W @ nu_d, b)))[:6]


def _spd(n: int) -> np.ndarray:
    a = RNG.normal(size=(n, n))
    return a @ a.T + n * np.eye(n)


@pytest.mark.parametrize("W", [np.diag([1.0, 1.0, 1.0, 50.0, 50.0, 1.0]), np.eye(6), _spd(6)])
def test_solves_the_constrained_least_squares_problem(W: np.ndarray) -> None:
    params = ServoParams(W=W)
    for _ in range(50):
        J = RNG.normal(size=(2, 6)) * np.array([300.0, 300.0, 30.0, 300.0, 300.0, 1.0])
        xi = RNG.uniform(-0.2, 0.2, size=2)
        eta_z, w = RNG.uniform(1.0, 5.0), RNG.uniform(-2.0, 2.0)
        so = servo_law(J, xi, eta_z, params)
        task = params.K @ xi
        got = task_for_realised_vz(so.nu_c, J, so.J_dag, w, params)
        expected = _kkt(J, task, so.nu_d, params.W, w)
        assert got[VZ] == so.nu_c[VZ]  # the height loop's request to the NMPC is eq. 6's
        others = np.arange(6) != VZ
        np.testing.assert_allclose(got[others], expected[others], rtol=1e-8, atol=1e-9)
        # flown with the measured vertical speed, the command realises the task exactly
        flown = got.copy()
        flown[VZ] = w
        np.testing.assert_allclose(J @ flown, task, rtol=1e-9, atol=1e-7)


def test_is_eq_6_when_the_vertical_speed_is_flown() -> None:
    params = ServoParams()
    J = RNG.normal(size=(2, 6)) * 100.0
    so = servo_law(J, np.array([0.05, -0.02]), 3.4, params)
    got = task_for_realised_vz(so.nu_c, J, so.J_dag, float(so.nu_c[VZ]), params)
    np.testing.assert_allclose(got, so.nu_c, rtol=0.0, atol=1e-12)


def test_eq_6_misses_the_task_when_the_climb_is_not_flown() -> None:
    """Eq. 6's lateral command counts on the climb it asks for; at a ceiling (w = 0) it drives r away."""
    params = ServoParams()
    J = RNG.normal(size=(2, 6)) * 100.0
    so = servo_law(J, np.array([-0.05, 0.0]), 4.4, params)  # eta_zd 3 m: asks to descend
    assert abs(so.nu_c[VZ]) > 1.0
    eq6_flown = so.nu_c.copy()
    eq6_flown[VZ] = 0.0
    task = params.K @ np.array([-0.05, 0.0])
    assert np.abs(J @ eq6_flown - task).max() > 1.0
    fixed = task_for_realised_vz(so.nu_c, J, so.J_dag, 0.0, params)
    fixed[VZ] = 0.0
    np.testing.assert_allclose(J @ fixed, task, atol=1e-7)


def test_leaves_the_command_alone_when_the_task_fixes_vz() -> None:
    """A task whose rows determine vz leaves no freedom to re-solve (g_z = 0): eq. 6 is returned."""
    params = ServoParams(W=np.eye(6))
    J = np.zeros((2, 6))
    J[0, VZ] = 1.0
    J[1, 0] = 1.0
    so = servo_law(J, np.array([0.1, 0.1]), 3.0, params)
    got = task_for_realised_vz(so.nu_c, J, so.J_dag, 0.0, params)
    np.testing.assert_array_equal(got, so.nu_c)
