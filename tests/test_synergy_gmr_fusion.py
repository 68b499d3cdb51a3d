"""GMR conditionals (law of total covariance) and Eq. 3 fusion of Gaussians with priorities."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ksyn_runtime.synergy import GMR, fuse


def _spd(rng: np.random.Generator, d: int, floor: float = 0.1) -> np.ndarray:
    a = rng.normal(size=(d, d))
    return a @ a.T + floor * np.eye(d)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), d=st.integers(1, 4))
def test_single_gaussian_gmr_is_its_conditional(seed, d):
    """One component: mean μx + Σxt σtt⁻¹ (t − μt), covariance Σxx − Σxt Σtx / σtt, at every t."""
    rng = np.random.default_rng(seed)
    mu = rng.normal(size=d + 1)
    S = _spd(rng, d + 1)
    g = GMR.from_gmm([1.0], [mu], [S])
    t = rng.normal(size=7) * 3
    mean, cov = g.predict(t)
    want_mean = mu[1:] + np.outer(t - mu[0], S[1:, 0] / S[0, 0])
    want_cov = S[1:, 1:] - np.outer(S[1:, 0], S[0, 1:]) / S[0, 0]
    np.testing.assert_allclose(mean, want_mean, atol=1e-10)
    np.testing.assert_allclose(cov, np.broadcast_to(want_cov, cov.shape), atol=1e-10)


def test_mixture_uses_law_of_total_covariance():
    """Two components: Σ h_k (Σ_k|t + μ_k μ_kᵀ) − μμᵀ, with h_k ∝ π_k 𝒩(t; μ_t,k, σ_tt,k)."""
    rng = np.random.default_rng(5)
    means = np.array([[0.0, 1.0, -1.0], [1.0, -2.0, 0.5]])
    covs = np.stack([_spd(rng, 3), _spd(rng, 3)])
    priors = np.array([0.3, 0.7])
    g = GMR.from_gmm(priors, means, covs)
    for t in (-0.5, 0.4, 1.7):
        lik = priors * np.exp(-0.5 * (t - means[:, 0]) ** 2 / covs[:, 0, 0]) / np.sqrt(covs[:, 0, 0])
        h = lik / lik.sum()
        mus = [m[1:] + c[1:, 0] / c[0, 0] * (t - m[0]) for m, c in zip(means, covs, strict=True)]
        cks = [c[1:, 1:] - np.outer(c[1:, 0], c[0, 1:]) / c[0, 0] for c in covs]
        mean = sum(hk * m for hk, m in zip(h, mus, strict=True))
        cov = sum(hk * (c + np.outer(m, m)) for hk, c, m in zip(h, cks, mus, strict=True)) - np.outer(mean, mean)
        got_m, got_c = g.predict([t])
        np.testing.assert_allclose(got_m[0], mean, atol=1e-12)
        np.testing.assert_allclose(got_c[0], cov, atol=1e-12)


def test_far_query_takes_nearest_component():
    """Responsibilities are computed in the log domain: a far query gets finite weights."""
    g = GMR.from_gmm([0.5, 0.5], [[0.0, 1.0], [1.0, 2.0]], [np.eye(2) * 1e-3] * 2)
    mean, cov = g.predict([50.0, -50.0])
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))
    np.testing.assert_allclose(mean[:, 0], [2.0, 1.0])


def test_fit_recovers_a_trend():
    """GMR.fit on three noisy demos of x = (sin 3t, 2t) reproduces the curve."""
    rng = np.random.default_rng(0)
    t = np.tile(np.linspace(0, 1, 100), 3)
    X = np.c_[np.sin(3 * t), 2 * t] + 0.01 * rng.normal(size=(300, 2))
    g = GMR.fit(t, X, 6, seed=0)
    tq = np.linspace(0.05, 0.95, 10)
    mean, cov = g.predict(tq)
    np.testing.assert_allclose(mean, np.c_[np.sin(3 * tq), 2 * tq], atol=0.03)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    g2 = GMR.fit(t, X, 6, seed=0)
    np.testing.assert_array_equal(g2.means, g.means)


def test_gmr_bad_input():
    with pytest.raises(ValueError, match=r"covariances: covariance at index 1 is not positive definite"):
        GMR.from_gmm([0.5, 0.5], [[0, 0], [1, 1]], [np.eye(2), -np.eye(2)])
    with pytest.raises(ValueError, match=r"X: expected 3 rows"):
        GMR.fit([0, 1, 2], np.zeros((4, 2)), 1)
    with pytest.raises(ValueError, match=r"n_components: must be in 1\.\.3"):
        GMR.fit([0, 1, 2], np.zeros((3, 2)), 5)
    with pytest.raises(ValueError, match=r"t: non-finite value nan at index 1"):
        GMR.fit([0, np.nan, 2], np.zeros((3, 2)), 1)
    with pytest.raises(ValueError, match=r"priors: must be >= 0"):
        GMR.from_gmm([-1.0], [[0, 0]], [np.eye(2)])


# ---- fusion (Eq. 3) ----------------------------------------------------------------------------

@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), d=st.integers(1, 5))
def test_fuse_one_gaussian_priority_one_is_itself(seed, d):
    rng = np.random.default_rng(seed)
    mu, S = rng.normal(size=d), _spd(rng, d)
    mean, cov = fuse([mu], [S], [1.0])
    np.testing.assert_allclose(mean, mu, atol=1e-10)
    np.testing.assert_allclose(cov, S, rtol=1e-9, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), m=st.integers(1, 4), c=st.floats(0.1, 10.0))
def test_fuse_is_a_precision_weighted_product(seed, m, c):
    """Σ⁻¹ = Σ Υ_m Σ_m⁻¹, μ = Σ Σ Υ_m Σ_m⁻¹ μ_m; scaling every Υ by c divides Σ by c, keeps μ."""
    rng = np.random.default_rng(seed)
    d = 3
    mus = rng.normal(size=(m, d))
    Ss = np.stack([_spd(rng, d) for _ in range(m)])
    ups = rng.uniform(0.1, 2.0, m)
    mean, cov = fuse(mus, Ss, ups)
    P = sum(u * np.linalg.inv(S) for u, S in zip(ups, Ss, strict=True))
    np.testing.assert_allclose(cov, np.linalg.inv(P), rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(mean, np.linalg.solve(P, sum(u * np.linalg.solve(S, x) for u, S, x in zip(ups, Ss, mus, strict=True))), atol=1e-9)
    mean_c, cov_c = fuse(mus, Ss, c * ups)
    np.testing.assert_allclose(mean_c, mean, atol=1e-9)
    np.testing.assert_allclose(cov_c, cov / c, rtol=1e-8, atol=1e-12)


def test_fuse_per_time_step_and_zero_priority():
    """(M, Q, D) inputs fuse step by step; a priority of 0 removes that Gaussian at that step."""
    rng = np.random.default_rng(2)
    mus = rng.normal(size=(2, 5, 2))
    Ss = np.stack([[_spd(rng, 2) for _ in range(5)] for _ in range(2)])
    ups = np.array([[1.0, 0.0, 0.5, 1.0, 2.0], [0.0, 1.0, 0.5, 1.0, 1.0]])
    mean, cov = fuse(mus, Ss, ups)
    assert mean.shape == (5, 2) and cov.shape == (5, 2, 2)
    np.testing.assert_allclose(mean[0], mus[0, 0], atol=1e-12)
    np.testing.assert_allclose(mean[1], mus[1, 1], atol=1e-12)
    for q in range(5):
        mq, cq = fuse(mus[:, q], Ss[:, q], ups[:, q])
        np.testing.assert_allclose(mean[q], mq, atol=1e-12)
        np.testing.assert_allclose(cov[q], cq, atol=1e-12)
    m1, _ = fuse(mus, Ss, [0.5, 0.5])
    np.testing.assert_allclose(m1, fuse(mus, Ss, np.full((2, 5), 0.5))[0])


def test_fuse_bad_input():
    S = np.eye(2)
    with pytest.raises(ValueError, match=r"priorities: must be >= 0, got -1.0 at index 1"):
        fuse([[0, 0], [1, 1]], [S, S], [1.0, -1.0])
    with pytest.raises(ValueError, match=r"priorities: at least one must be > 0"):
        fuse([[0, 0], [1, 1]], [S, S], [0.0, 0.0])
    with pytest.raises(ValueError, match=r"covs: covariance at index 0 is not positive definite"):
        fuse([[0, 0]], [np.diag([1.0, -1.0])], [1.0])
    with pytest.raises(ValueError, match=r"covs: expected shape \(2, 2, 2\)"):
        fuse([[0, 0], [1, 1]], [S], [1.0, 1.0])
    with pytest.raises(ValueError, match=r"priorities: expected 2 entries"):
        fuse([[0, 0], [1, 1]], [S, S], [1.0])
    with pytest.raises(ValueError, match=r"means: non-finite value nan"):
        fuse([[0, np.nan]], [S], [1.0])
