"""KMP (Eq. 2 in the KMP form): via-points, far-from-data limits, derivatives, cached updates."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ksyn_runtime.synergy import KMP


def _reference(seed: int, n: int = 50, d: int = 2, duration: float = 1.0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, duration, n)
    freq = rng.uniform(0.5, 3.0, d)
    mean = np.sin(np.outer(t, freq) + rng.uniform(0, np.pi, d))
    a = rng.normal(scale=0.05, size=(n, d, d))
    cov = a @ np.swapaxes(a, 1, 2) + 1e-2 * np.eye(d)
    return t, mean, cov


def _naive(kmp: KMP, tq: np.ndarray):
    """Eq. 2 with explicit block matrices and matrix inverses (non-derivative kernel)."""
    t, mu, sig = kmp.t, kmp.mu, kmp.sigma
    n, d = mu.shape
    ell = kmp.length_scale

    def k(a, b):
        return np.exp(-((a - b) ** 2) / (2 * ell**2)) * np.eye(d)

    K = np.block([[k(a, b) for b in t] for a in t])
    S = np.zeros_like(K)
    for i in range(n):
        S[i * d:(i + 1) * d, i * d:(i + 1) * d] = sig[i]
    inv_m, inv_c = np.linalg.inv(K + kmp.lam * S), np.linalg.inv(K + kmp.lam_cov * S)
    means, covs = [], []
    for x in tq:
        ks = np.hstack([k(x, b) for b in t])
        means.append(ks @ inv_m @ mu.reshape(-1))
        covs.append(n / kmp.lam_cov * (k(x, x) - ks @ inv_c @ ks.T))
    return np.array(means), np.array(covs)


def test_matches_explicit_formula():
    """Mean k*(K+λΣ)⁻¹μ and covariance (N/λc)(k − k*(K+λcΣ)⁻¹k*ᵀ), against explicit inverses."""
    t, mean, cov = _reference(0, n=30)
    kmp = KMP(0.1, 0.5, 2.0).fit(t, mean, cov)
    tq = np.linspace(-0.3, 1.3, 23)
    m, c = kmp.predict(tq)
    m2, c2 = _naive(kmp, tq)
    np.testing.assert_allclose(m, m2, atol=1e-10)
    np.testing.assert_allclose(c, c2, atol=1e-10)
    np.testing.assert_allclose(kmp.predict_mean(0.37), _naive(kmp, [0.37])[0][0], atol=1e-10)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), tv=st.floats(0.05, 0.95), lam=st.floats(0.1, 5.0),
       lam_cov=st.floats(0.1, 5.0), target=st.lists(st.floats(-2, 2), min_size=2, max_size=2))
def test_via_point_is_passed_and_its_covariance_is_N_sigma(seed, tv, lam, lam_cov, target):
    """Σ_via = 1e-6·I: the mean passes within 1e-3 and the covariance is N·Σ_via / (1 + λcΣ_via/v),
    v the variance the other points leave there, so (1 − small)·N·Σ_via ≤ D ≤ N·Σ_via."""
    t, mean, cov = _reference(seed)
    kmp = KMP(0.05, lam, lam_cov).fit(t, mean, cov).add_via_point(tv, target, 1e-6 * np.eye(2))
    m, c = kmp.predict([tv])
    assert np.max(np.abs(m[0] - target)) < 1e-3
    eig = np.linalg.eigvalsh(c[0] / (kmp.n_points * 1e-6))
    assert eig.max() <= 1.0 + 1e-3
    assert eig.min() >= 0.99


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), lam_cov=st.floats(0.1, 10.0), derivatives=st.booleans())
def test_far_from_data_prior(seed, lam_cov, derivatives):
    """Far from every reference point the mean → 0 and the covariance → (N/λc)·k(t, t)."""
    t, mean, cov = _reference(seed, d=4 if derivatives else 2)
    kmp = KMP(0.05, 1.0, lam_cov, derivatives=derivatives).fit(t, mean, cov)
    m, c = kmp.predict([t[-1] + 2.0, t[0] - 3.0])
    np.testing.assert_allclose(m, 0.0, atol=1e-12)
    prior = kmp.n_points / lam_cov * kmp.prior_cov()
    np.testing.assert_allclose(c, np.broadcast_to(prior, c.shape), rtol=1e-9)
    if derivatives:
        np.testing.assert_allclose(np.diag(kmp.prior_cov()), [1, 1, 400, 400])


def test_derivative_kmp_reproduces_known_velocity():
    """State [x, ẋ] of x = (sin 2t, t²): the predicted velocity is the true one in the interior."""
    t = np.linspace(0.0, 3.0, 200)
    x = np.c_[np.sin(2 * t), t**2]
    v = np.c_[2 * np.cos(2 * t), 2 * t]
    kmp = KMP(0.1, 0.1, 1.0, derivatives=True).fit(t, np.c_[x, v], np.tile(1e-4 * np.eye(4), (200, 1, 1)))
    tq = np.linspace(0.3, 2.7, 13)
    m = kmp.predict_mean(tq)
    np.testing.assert_allclose(m[:, 2:], np.c_[2 * np.cos(2 * tq), 2 * tq], atol=2e-3)
    np.testing.assert_allclose(m[:, :2], np.c_[np.sin(2 * tq), tq**2], atol=2e-3)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_derivative_output_is_time_derivative_of_position_output(seed):
    """With the analytic kernel blocks, predicted ẋ(t) is exactly d/dt of predicted x(t)."""
    t, mean, cov = _reference(seed, d=4)
    kmp = KMP(0.08, 0.5, 1.0, derivatives=True).fit(t, mean, cov)
    kmp.add_via_point(0.5, [1.0, -1.0, 0.0, 0.0], 1e-6)
    tq, h = np.linspace(0.1, 0.9, 9), 1e-6
    num = (kmp.predict_mean(tq + h)[:, :2] - kmp.predict_mean(tq - h)[:, :2]) / (2 * h)
    np.testing.assert_allclose(kmp.predict_mean(tq)[:, 2:], num, atol=1e-5 * max(1, np.abs(num).max()))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), derivatives=st.booleans(),
       times=st.lists(st.floats(-0.2, 1.2), min_size=1, max_size=6))
def test_cached_update_equals_fresh_factorisation(seed, derivatives, times):
    """Via-points solved with the base factor (Schur update) equal a fresh fit on the same points."""
    d = 4 if derivatives else 2
    t, mean, cov = _reference(seed, d=d)
    kmp = KMP(0.05, 0.7, 1.3, derivatives=derivatives, replace_tol=0.01).fit(t, mean, cov)
    kmp.predict_mean(0.0)
    rng = np.random.default_rng(seed)
    for tv in times:
        kmp.add_via_point(tv, rng.normal(size=d), 1e-4)
    fresh = KMP(0.05, 0.7, 1.3, derivatives=derivatives).fit(kmp.t, kmp.mu, kmp.sigma)
    tq = np.linspace(-0.3, 1.3, 17)
    scale = max(1.0, np.abs(fresh.predict_mean(tq)).max())
    np.testing.assert_allclose(kmp.predict_mean(tq), fresh.predict_mean(tq), atol=1e-7 * scale)
    np.testing.assert_allclose(kmp.predict(tq)[1], fresh.predict(tq)[1], atol=1e-7 * kmp.n_points)


def test_replace_or_append():
    """A via-point within replace_tol replaces the point (its time becomes t), else it is appended."""
    t, mean, cov = _reference(1, n=11)
    kmp = KMP(0.1, 1.0, 1.0, replace_tol=5e-4).fit(t, mean, cov)
    kmp.add_via_point(0.5003, [0.0, 0.0], 1e-6)
    assert kmp.n_points == 11 and 0.5003 in kmp.t and 0.5 not in kmp.t
    kmp.add_via_point(0.5006, [1.0, 1.0], 1e-6)        # replaces the via-point just added
    assert kmp.n_points == 11 and 0.5006 in kmp.t
    kmp.add_via_point(0.55, [0.0, 0.0], 1e-6)
    assert kmp.n_points == 12 and np.all(np.diff(kmp.t) > 0)
    np.testing.assert_allclose(kmp.predict_mean(0.5006), [1.0, 1.0], atol=1e-3)


def test_scalar_path_and_copy_independence():
    """The scalar fast path equals the vectorised one; a copy's via-points leave the original alone."""
    t, mean, cov = _reference(2)
    kmp = KMP(0.05, 1.0, 1.0).fit(t, mean, cov)
    np.testing.assert_allclose(kmp.predict_mean(0.3), kmp.predict_mean(np.array([0.3]))[0], atol=1e-14)
    before = kmp.predict_mean(np.linspace(0, 1, 5))
    other = kmp.copy().add_via_point(0.5, [5.0, 5.0], 1e-6)
    assert np.abs(other.predict_mean(0.5) - 5.0).max() < 1e-3
    np.testing.assert_array_equal(kmp.predict_mean(np.linspace(0, 1, 5)), before)


def test_many_via_points_rebase():
    """Past max(8, N/8) via-points the current set becomes the base; results stay exact."""
    t, mean, cov = _reference(4, n=40)
    kmp = KMP(0.05, 1.0, 1.0).fit(t, mean, cov)
    vias = np.linspace(0.013, 0.987, 12)
    for tv in vias:
        kmp.add_via_point(tv, [0.5, -0.5], 1e-6)
    np.testing.assert_allclose(kmp.predict_mean(vias), np.tile([0.5, -0.5], (12, 1)), atol=1e-3)
    assert kmp.n_points == 52


def test_bad_input():
    """Each bad argument raises ValueError naming it."""
    t, mean, cov = _reference(0, n=10)
    with pytest.raises(ValueError, match=r"t: time must be strictly increasing, but t\[3\]"):
        KMP(0.1, 1, 1).fit(t[[0, 1, 2, 2, 4, 5, 6, 7, 8, 9]], mean, cov)
    bad = mean.copy()
    bad[4, 1] = np.inf
    with pytest.raises(ValueError, match=r"mean: non-finite value inf at index \(4, 1\)"):
        KMP(0.1, 1, 1).fit(t, bad, cov)
    with pytest.raises(ValueError, match=r"cov: expected shape \(10, 2, 2\)"):
        KMP(0.1, 1, 1).fit(t, mean, cov[:, :1, :1])
    npd = cov.copy()
    npd[6] = np.diag([1.0, -1.0])
    with pytest.raises(ValueError, match=r"cov: covariance at index 6 is not positive definite"):
        KMP(0.1, 1, 1).fit(t, mean, npd)
    asym = cov.copy()
    asym[2, 0, 1] += 0.5
    with pytest.raises(ValueError, match=r"cov: covariance at index 2 is not symmetric"):
        KMP(0.1, 1, 1).fit(t, mean, asym)
    with pytest.raises(ValueError, match="derivatives=True needs an even D"):
        KMP(0.1, 1, 1, derivatives=True).fit(t, np.zeros((10, 3)), np.tile(np.eye(3), (10, 1, 1)))
    with pytest.raises(ValueError, match="length_scale: must be a finite number > 0"):
        KMP(0.0, 1, 1)
    with pytest.raises(ValueError, match="lam_cov: must be a finite number > 0"):
        KMP(0.1, 1, float("nan"))
    kmp = KMP(0.1, 1, 1).fit(t, mean, cov)
    with pytest.raises(ValueError, match=r"mean: expected shape \(2\)"):
        kmp.add_via_point(0.5, [1.0, 2.0, 3.0], 1e-6)
    with pytest.raises(ValueError, match=r"cov: covariance is not positive definite"):
        kmp.add_via_point(0.5, [1.0, 2.0], np.diag([1.0, 0.0]))
    with pytest.raises(ValueError, match=r"t: non-finite value nan"):
        kmp.predict([0.1, np.nan])
    with pytest.raises(RuntimeError, match="not fitted"):
        KMP(0.1, 1, 1).add_via_point(0.0, [0, 0], 1)


def test_singular_system_is_reported_with_a_fix():
    """Dense points with vanishing covariances: a ValueError that names λ and what to change."""
    t = np.linspace(0, 1, 400)
    kmp = KMP(0.3, 1e-6, 1e-6).fit(t, np.zeros((400, 2)), np.tile(np.eye(2) * 1e-12, (400, 1, 1)))
    with pytest.raises(ValueError, match=r"K \+ lam\*Sigma is numerically singular \(lam=1e-06\).*increase lam"):
        kmp.predict_mean(0.5)
