"""DMDc against known systems and against PyDMD's independent implementation."""

from __future__ import annotations

import numpy as np
import pytest

from pvreplay.pipeline.identify import DMDc, IllPosedError


def _system(seed: int = 0, n: int = 4, q: int = 6, m: int = 3000, noise: float = 1e-4):
    rng = np.random.default_rng(seed)
    a = np.eye(n) + 0.02 * rng.standard_normal((n, n))
    a /= max(1.0, np.abs(np.linalg.eigvals(a)).max() / 0.99)  # stable, like the line dynamics
    b = 0.1 * rng.standard_normal((n, q))
    u = rng.standard_normal((m, q))
    s = np.zeros((m, n))
    s[0] = rng.standard_normal(n)
    for k in range(m - 1):
        s[k + 1] = a @ s[k] + b @ u[k]
    return a, b, s + noise * rng.standard_normal(s.shape), u


def test_recovers_known_a_b_at_small_noise() -> None:
    a, b, s, u = _system()
    model = DMDc().fit(s, u)
    assert np.linalg.norm(model.A - a) / np.linalg.norm(a) < 1e-3
    assert np.linalg.norm(model.B - b) / np.linalg.norm(b) < 1e-3


def test_identical_to_pydmd_without_truncation() -> None:
    pydmd = pytest.importorskip("pydmd")
    _, _, s, u = _system(seed=3, m=800)
    ours = DMDc().fit(s, u)
    peer = pydmd.DMDc(svd_rank=-1, svd_rank_omega=-1).fit(s.T, u[:-1].T)
    a_peer = peer.basis @ peer.operator.as_numpy_array @ peer.basis.conj().T
    assert np.allclose(ours.A, a_peer.real, rtol=0, atol=1e-8)
    assert np.allclose(ours.B, np.asarray(peer.B).real, rtol=0, atol=1e-8)


def test_svd_route_equals_gram_route_on_well_posed_data() -> None:
    _, _, s, u = _system(seed=5, m=500)
    full = DMDc().fit(s, u)
    truncated_full_rank = DMDc(rank=10).fit(s, u)
    assert np.allclose(full.A, truncated_full_rank.A, atol=1e-9)
    assert np.allclose(full.B, truncated_full_rank.B, atol=1e-9)


def test_segments_do_not_pair_across_gaps() -> None:
    a, _, s, u = _system(seed=1, m=2000, noise=0.0)
    junk = np.full_like(s[:50], 1e3)  # a jump between segments would wreck a fit that crossed it
    model = DMDc().fit([s[:1000], s[1000:]], [u[:1000], u[1000:]])
    assert np.allclose(model.A, a, atol=1e-8)
    spoiled = DMDc().fit(np.vstack([s[:1000], junk, s[1000:]]), np.vstack([u[:1000], u[:50], u[1000:]]))
    assert not np.allclose(spoiled.A, a, atol=1e-3)


def test_simulate_any_horizon_matches_the_truth_without_noise() -> None:
    _, _, s, u = _system(seed=2, noise=0.0)
    model = DMDc().fit(s, u)
    sim = model.simulate(s[100], u[100:130])
    assert sim.shape == (31, 4)
    assert np.allclose(sim, s[100:131], atol=1e-8)
    assert np.allclose(model.predict(s[:10], u[:10]), s[1:11], atol=1e-9)


def test_ridge_shrinks_the_operator() -> None:
    _, _, s, u = _system(seed=4, m=400)
    plain = DMDc().fit(s, u)
    ridged = DMDc(ridge=1e4).fit(s, u)
    assert np.linalg.norm(ridged.B) < np.linalg.norm(plain.B)


def test_unexcited_input_is_named() -> None:
    _, _, s, u = _system(seed=6, m=300)
    u[:, 4] = 0.3
    with pytest.raises(IllPosedError, match="wy never change"):
        DMDc().fit(s, u, input_names=["vx", "vy", "vz", "wx", "wy", "wz"])


def test_collinear_inputs_are_refused_not_fitted() -> None:
    _, _, s, u = _system(seed=7, m=300)
    u[:, 1] = 2.0 * u[:, 0]
    with pytest.raises(IllPosedError, match="ill-conditioned"):
        DMDc().fit(s, u)
    assert DMDc(rank=9).fit(s, u).A.shape == (4, 4)


def test_too_few_samples() -> None:
    with pytest.raises(IllPosedError, match="too few samples"):
        DMDc().fit(np.zeros((5, 4)), np.ones((5, 6)))
    with pytest.raises(IllPosedError, match="at least two"):
        DMDc().fit([np.zeros((1, 4))], [np.zeros((1, 6))])


def test_eigenvalues_of_a_stable_fit_are_inside_the_unit_circle() -> None:
    _, _, s, u = _system(seed=8)
    assert np.abs(DMDc().fit(s, u).eigenvalues).max() < 1.0
