"""SynergySubspace: Eq. 1 / Eq. 8, PCA figures (Allegro published numbers), bad input."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ksyn_runtime.synergy import SynergySubspace

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
ALLEGRO = DATA / "hand-postures" / "allegro_joint_positions.csv"


def _configs(seed: int, n_post: int, n_joints: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    latent = rng.normal(size=(n_post, 3)) * [1.0, 0.5, 0.1]
    return latent @ rng.normal(size=(3, n_joints)) + rng.uniform(0, 1, n_joints) + 0.01 * rng.normal(size=(n_post, n_joints))


def test_allegro_published_figures():
    """PC1/PC2 score ranges and 77.9 % + 14.0 % = 91.9 % of grasp-synergy (felixduvallet)."""
    if not ALLEGRO.exists():
        pytest.skip(f"shared data not present: {ALLEGRO}")
    X = np.loadtxt(ALLEGRO, delimiter=",", skiprows=1)
    assert X.shape == (82, 16)
    sub = SynergySubspace.fit(X, 2)
    scores = sub.project(X)
    for k, (lo, hi) in enumerate([(-1.18130, 1.12507), (-0.41371, 0.45478)]):
        got = sorted([scores[:, k].min(), scores[:, k].max()])
        want = sorted([lo, hi]) if np.isclose(got[0], lo, atol=1e-4) else sorted([-hi, -lo])
        np.testing.assert_allclose(got, want, atol=1e-4)
    np.testing.assert_allclose(sub.explained_variance_ratio[:2], [0.779, 0.140], atol=5e-4)
    assert round(sub.explained_variance_ratio_total * 100, 1) == 91.9
    np.testing.assert_allclose(sub.explained_variance_ratio.sum(), 1.0)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n_joints=st.integers(2, 16), n_comp=st.integers(1, 16))
def test_project_reconstruct_identity_on_subspace(seed, n_joints, n_comp):
    """project(reconstruct(e)) == e, and reconstruct(project(θ)) == θ for θ in the subspace."""
    n_comp = min(n_comp, n_joints)
    sub = SynergySubspace.fit(_configs(seed, 30, n_joints), n_comp)
    rng = np.random.default_rng(seed + 1)
    e = rng.normal(size=(5, n_comp))
    theta = sub.reconstruct(e)
    np.testing.assert_allclose(sub.project(theta), e, atol=1e-9)
    np.testing.assert_allclose(sub.reconstruct(sub.project(theta)), theta, atol=1e-9)
    np.testing.assert_allclose(sub.E.T @ sub.E, np.eye(n_comp), atol=1e-9)


def test_given_non_orthonormal_E_uses_pseudo_inverse():
    """A hand-made Ê is inverted with the pseudo-inverse (Eq. 1), not its transpose."""
    E = np.array([[2.0, 0.0], [1.0, 1.0], [0.0, 3.0]])
    sub = SynergySubspace(E, np.zeros(3))
    e = np.array([0.3, -0.7])
    np.testing.assert_allclose(sub.project(sub.reconstruct(e)), e, atol=1e-12)
    np.testing.assert_allclose(sub.reconstruct(e, theta0=np.ones(3)), E @ e + 1.0)


def test_batched_shapes_and_theta0():
    """Eq. 1 / Eq. 8 keep leading axes; θ0 replaces q0 in Eq. 8."""
    sub = SynergySubspace.fit(_configs(0, 40, 6), 2)
    e = np.zeros((4, 3, 2))
    assert sub.reconstruct(e).shape == (4, 3, 6)
    np.testing.assert_allclose(sub.reconstruct(e)[0, 0], sub.q0)
    assert sub.project(np.zeros((7, 6))).shape == (7, 2)
    np.testing.assert_allclose(sub.reconstruct(np.zeros(2), theta0=np.arange(6.0)), np.arange(6.0))


def test_given_q0_decomposes_deviations_from_it():
    """With a nominal posture, the subspace spans the motions away from it (uncentred)."""
    rng = np.random.default_rng(3)
    q0 = np.zeros(4)
    direction = np.array([1.0, 1.0, 0.0, 0.0]) / np.sqrt(2)
    X = rng.uniform(0.2, 1.0, (20, 1)) * direction
    sub = SynergySubspace.fit(X, 1, q0=q0)
    np.testing.assert_allclose(np.abs(sub.E[:, 0]), np.abs(direction), atol=1e-12)
    np.testing.assert_allclose(sub.q0, q0)


def test_bad_input():
    """NaN/inf, shapes and n_components > joints name the problem."""
    X = _configs(1, 10, 6)
    with pytest.raises(ValueError, match=r"n_components: 7 > 6 joints"):
        SynergySubspace.fit(X, 7)
    with pytest.raises(ValueError, match="n_components"):
        SynergySubspace.fit(X, 0)
    bad = X.copy()
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match=r"configs: non-finite value nan at index \(3, 2\)"):
        SynergySubspace.fit(bad, 2)
    with pytest.raises(ValueError, match=r"configs: expected a 2-D array"):
        SynergySubspace.fit(X[0], 2)
    with pytest.raises(ValueError, match=r"q0: expected shape \(6\)"):
        SynergySubspace.fit(X, 2, q0=np.zeros(5))
    sub = SynergySubspace.fit(X, 2, joint_names=list("abcdef"))
    with pytest.raises(ValueError, match=r"theta: expected shape \(\.\.\., 6\)"):
        sub.project(np.zeros(5))
    with pytest.raises(ValueError, match=r"e: non-finite value inf"):
        sub.reconstruct([0.0, np.inf])
    with pytest.raises(ValueError, match=r"unknown joint name 'z'; valid: a, b, c, d, e, f"):
        sub.joint_index(["a", "z"])
    with pytest.raises(ValueError, match="joint_names: expected 6 names"):
        SynergySubspace.fit(X, 2, joint_names=["a"])
