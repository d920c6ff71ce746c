"""UAV dynamics against independent truth: hand-written equations, scipy's integrator, CasADi."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pvreplay.pipeline.dynamics import (
    AUTHORS_X,
    DynamicsParams,
    casadi_dynamics,
    casadi_rk4,
    continuous,
    coriolis_matrix,
    kinematic_matrix,
    mass_matrix,
    regressor,
    rk4_step,
)

ZERO_COLUMNS_WITHOUT_OFFSETS = {1, 3, 5, 6, 7, 11, 14, 16, 17}  # X2 X4 X6 X7 X8 X12 X15 X17 X18


def _random_params(rng: np.random.Generator, offsets: bool = True) -> DynamicsParams:
    X = tuple(rng.uniform(0.3, 1.5, 19))
    if not offsets:
        return DynamicsParams(X=X)
    return DynamicsParams(X=X, a=float(rng.uniform(-0.2, 0.2)), b=float(rng.uniform(-0.2, 0.2)))


def _xdot_by_hand(x: np.ndarray, u_ref: np.ndarray, p: DynamicsParams) -> np.ndarray:
    """DESIGN step 8 written out scalar by scalar, without the module's matrices."""
    X1, X2, X3, X4, X5, X6, X7, X8, X9, X10, X11, X12, X13, X14, X15, X16, X17, X18, X19 = p.X
    a, b = p.a, p.b
    _, _, _, psi, u, v, w, r = x
    c, s = math.cos(psi), math.sin(psi)
    eta_dot = [
        c * u - s * v - (a * s + b * c) * r,
        s * u + c * v + (a * c - b * s) * r,
        w,
        r,
    ]
    M = np.array(
        [
            [X1, 0, 0, b * X2],
            [0, X3, 0, a * X4],
            [0, 0, X5, 0],
            [b * X6, a * X7, 0, X8 * (a**2 + b**2) + X9],
        ]
    )
    Cnu = np.array(
        [
            X10 * u + r * X11 * v + a * r * X12 * r,
            r * X13 * u + X14 * v + b * r * X15 * r,
            X16 * w,
            a * r * X17 * u + b * r * X18 * v + X19 * r,
        ]
    )
    nu_dot = np.linalg.solve(M, u_ref - Cnu)
    return np.concatenate((eta_dot, nu_dot))


def test_authors_parameters_are_the_design_values() -> None:
    assert len(AUTHORS_X) == 19
    assert AUTHORS_X[0] == 0.6756 and AUTHORS_X[10] == -0.8109 and AUTHORS_X[18] == 0.9752
    assert DynamicsParams().X == AUTHORS_X


def test_params_are_validated() -> None:
    with pytest.raises(ValueError, match="19"):
        DynamicsParams(X=(1.0,) * 18)
    with pytest.raises(ValueError, match="finite"):
        DynamicsParams(a=math.nan)


@pytest.mark.parametrize("offsets", [False, True])
def test_continuous_matches_hand_written_equations(offsets: bool) -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        p = _random_params(rng, offsets)
        x = rng.normal(size=8) * np.array([5, 5, 2, 3, 1, 1, 1, 1])
        u = rng.normal(size=4)
        np.testing.assert_allclose(continuous(x, u, p), _xdot_by_hand(x, u, p), rtol=1e-12, atol=1e-12)


def test_matrices_match_design() -> None:
    p = DynamicsParams(a=0.1, b=-0.07)
    nu = np.array([0.3, -0.2, 0.1, 0.7])
    M = mass_matrix(nu, p)
    C = coriolis_matrix(nu, p)
    X = p.X
    assert M[3, 3] == pytest.approx(X[7] * (0.1**2 + 0.07**2) + X[8])
    assert M[0, 3] == pytest.approx(-0.07 * X[1]) and M[3, 1] == pytest.approx(0.1 * X[6])
    assert C[0, 1] == pytest.approx(0.7 * X[10]) and C[3, 0] == pytest.approx(0.1 * 0.7 * X[16])
    assert C[2, 2] == X[15] and C[2, :2].tolist() == [0.0, 0.0]
    J = kinematic_matrix(0.4, p)
    assert J[0, 3] == pytest.approx(-(0.1 * math.sin(0.4) - 0.07 * math.cos(0.4)))
    # The mass matrix of the authors' model with a = b = 0 is diagonal.
    assert (
        np.count_nonzero(
            mass_matrix(nu, DynamicsParams()) - np.diag(np.diag(mass_matrix(nu, DynamicsParams())))
        )
        == 0
    )


@pytest.mark.parametrize("offsets", [False, True])
def test_rk4_matches_scipy_solve_ivp(offsets: bool) -> None:
    rng = np.random.default_rng(2)
    p = _random_params(rng, offsets) if offsets else DynamicsParams()
    for _ in range(5):
        x0 = rng.normal(size=8)
        u = rng.uniform(-2, 2, size=4)
        dt = 0.05
        ref = solve_ivp(
            lambda _t, x, u=u: _xdot_by_hand(x, u, p), (0.0, dt), x0, method="DOP853", rtol=1e-12, atol=1e-13
        )
        exact = ref.y[:, -1]
        # One RK4 step has a local error O(dt^5); 20 substeps make it negligible.
        np.testing.assert_allclose(rk4_step(x0, u, dt, p), exact, atol=2e-5)
        np.testing.assert_allclose(rk4_step(x0, u, dt, p, substeps=20), exact, atol=1e-11)


def test_rk4_is_fourth_order() -> None:
    p = DynamicsParams(a=0.05, b=0.02)
    x0 = np.array([0.0, 0.0, 2.0, 0.5, 1.0, -0.5, 0.3, 1.2])
    u = np.array([1.5, -1.0, 0.5, -1.5])
    T = 0.4
    exact = solve_ivp(
        lambda _t, x: _xdot_by_hand(x, u, p), (0, T), x0, method="DOP853", rtol=1e-13, atol=1e-14
    ).y[:, -1]
    errs = [np.linalg.norm(rk4_step(x0, u, T, p, substeps=n) - exact) for n in (4, 8, 16)]
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert all(3.7 < o < 4.3 for o in orders), orders


def test_substeps_must_be_positive() -> None:
    with pytest.raises(ValueError):
        rk4_step(np.zeros(8), np.zeros(4), 0.05, DynamicsParams(), substeps=0)


@pytest.mark.parametrize("offsets", [False, True])
def test_casadi_model_equals_numpy_model(offsets: bool) -> None:
    rng = np.random.default_rng(3)
    p = _random_params(rng, offsets)
    f = casadi_dynamics(p)
    F = casadi_rk4(p, 0.05)
    F3 = casadi_rk4(p, 0.05, substeps=3)
    for _ in range(30):
        x = rng.normal(size=8) * 2
        u = rng.uniform(-2, 2, size=4)
        np.testing.assert_allclose(np.array(f(x, u)).ravel(), continuous(x, u, p), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.array(F(x, u)).ravel(), rk4_step(x, u, 0.05, p), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            np.array(F3(x, u)).ravel(), rk4_step(x, u, 0.05, p, substeps=3), rtol=1e-12, atol=1e-12
        )


@pytest.mark.parametrize("offsets", [False, True])
def test_regressor_reproduces_the_model(offsets: bool) -> None:
    rng = np.random.default_rng(4)
    p = _random_params(rng, offsets)
    nu = rng.normal(size=(40, 4))
    nu_dot = rng.normal(size=(40, 4))
    Y = regressor(nu, nu_dot, p.a, p.b)
    assert Y.shape == (40, 4, 19)
    X = np.array(p.X)
    for k in range(40):
        expected = mass_matrix(nu[k], p) @ nu_dot[k] + coriolis_matrix(nu[k], p) @ nu[k]
        np.testing.assert_allclose(Y[k] @ X, expected, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(regressor(nu[k], nu_dot[k], p.a, p.b), Y[k])
    # And nu_ref = Y X inverts the forward model: nu_dot from continuous() gives back u_ref.
    x = np.concatenate((rng.normal(size=4), nu[0]))
    u_ref = rng.normal(size=4)
    nd = continuous(x, u_ref, p)[4:]
    np.testing.assert_allclose(regressor(nu[0], nd, p.a, p.b) @ X, u_ref, atol=1e-12)


def test_regressor_shows_unidentifiable_parameters() -> None:
    rng = np.random.default_rng(5)
    nu = rng.normal(size=(200, 4))
    nu_dot = rng.normal(size=(200, 4))
    Y0 = regressor(nu, nu_dot).reshape(-1, 19)
    zero = {j for j in range(19) if not np.any(Y0[:, j])}
    assert zero == ZERO_COLUMNS_WITHOUT_OFFSETS
    assert np.linalg.matrix_rank(Y0) == 19 - len(ZERO_COLUMNS_WITHOUT_OFFSETS)
    # With offsets every column acts, but X8 and X9 only through X8 (a^2+b^2) + X9.
    Y1 = regressor(nu, nu_dot, 0.1, -0.05).reshape(-1, 19)
    assert all(np.any(Y1[:, j]) for j in range(19))
    assert np.linalg.matrix_rank(Y1) == 18


def test_regressor_least_squares_recovers_parameters() -> None:
    rng = np.random.default_rng(6)
    p = _random_params(rng, offsets=False)
    nu = rng.normal(size=(300, 4))
    u_ref = rng.normal(size=(300, 4))
    nu_dot = np.array(
        [continuous(np.concatenate((np.zeros(4), n)), u, p)[4:] for n, u in zip(nu, u_ref, strict=True)]
    )
    Y = regressor(nu, nu_dot).reshape(-1, 19)
    cols = [j for j in range(19) if j not in ZERO_COLUMNS_WITHOUT_OFFSETS]
    est, *_ = np.linalg.lstsq(Y[:, cols], u_ref.reshape(-1), rcond=None)
    np.testing.assert_allclose(est, np.array(p.X)[cols], rtol=1e-9)


def test_regressor_rejects_mismatched_shapes() -> None:
    with pytest.raises(ValueError):
        regressor(np.zeros(4), np.zeros(3))
