"""Gaussian mixture regression (GMR): a reference trajectory e(t) from demonstrations.

A Gaussian mixture Σ_k π_k 𝒩([t, x]; μ_k, Σ_k) is fitted on the joint samples [t, x] of the
demonstrated synergy trajectories (time first). Conditioning every component on time gives

    h_k(t)  ∝ π_k 𝒩(t; μ_t,k, σ_tt,k)                       (responsibilities, Σ_k h_k = 1)
    μ_k(t)  = μ_x,k + Σ_xt,k σ_tt,k⁻¹ (t − μ_t,k)            (component conditional mean)
    Σ_k|t   = Σ_xx,k − Σ_xt,k σ_tt,k⁻¹ Σ_tx,k                (component conditional covariance)

and the mixture's conditional mean and covariance (law of total covariance):

    E[x|t]   = Σ_k h_k μ_k(t)
    Cov[x|t] = Σ_k h_k (Σ_k|t + μ_k(t) μ_k(t)ᵀ) − E[x|t] E[x|t]ᵀ.

Everything is vectorised over the query times. The responsibilities are computed in the log domain
so that a query far from every component still gets finite weights (the nearest component wins).
scikit-learn is imported only inside `GMR.fit`.
"""

from __future__ import annotations

import numpy as np

from ksyn_runtime.synergy._validate import as_array, check_shape, check_spd


class GMR:
    """A Gaussian mixture over [t, x] (time first) used as a regressor x | t.

    `priors` (K,), `means` (K, 1 + D), `covariances` (K, 1 + D, 1 + D).
    """

    def __init__(self, priors, means, covariances) -> None:
        priors = as_array(priors, "priors", ndim=1)
        means = as_array(means, "means", ndim=2)
        covs = as_array(covariances, "covariances", ndim=3)
        k = priors.shape[0]
        if k < 1:
            raise ValueError("priors: need at least one component")
        if means.shape[0] != k or means.shape[1] < 2:
            raise ValueError(f"means: expected shape ({k}, 1 + D) with D >= 1, got {means.shape}")
        check_shape(covs, "covariances", (k, means.shape[1], means.shape[1]))
        if np.any(priors < 0) or priors.sum() <= 0:
            raise ValueError(f"priors: must be >= 0 with a positive sum, got {priors}")
        check_spd(covs, "covariances")
        self.priors = priors / priors.sum()
        self.means = means
        self.covariances = covs
        # Per-component pieces of the conditional, computed once.
        self._mu_t = means[:, 0]
        self._var_t = covs[:, 0, 0]
        self._mu_x = means[:, 1:]
        self._gain = covs[:, 1:, 0] / self._var_t[:, None]                       # (K, D)
        self._cond_cov = covs[:, 1:, 1:] - np.einsum("ki,kj->kij", self._gain, covs[:, 0, 1:])
        self._log_norm = np.log(self.priors) - 0.5 * np.log(2 * np.pi * self._var_t)

    @property
    def n_components(self) -> int:
        return self.priors.shape[0]

    @property
    def n_dims(self) -> int:
        """D, the dimension of x (the output)."""
        return self.means.shape[1] - 1

    @classmethod
    def from_gmm(cls, priors, means, covariances) -> GMR:
        """A GMR from a mixture's parameters (time is the first dimension)."""
        return cls(priors, means, covariances)

    @classmethod
    def fit(cls, t, X, n_components: int, seed: int = 0, reg_covar: float = 1e-6,
            n_init: int = 1) -> GMR:
        """Fit a full-covariance Gaussian mixture on [t, X] with scikit-learn.

        Args:
            t: array-like, shape (n_samples,), seconds. Several demonstrations may be stacked, so
                `t` need not be monotonic.
            X: array-like, shape (n_samples, D), e.g. synergy coefficients.
            n_components: number of Gaussians, 1 <= n_components <= n_samples.
            seed: random state of the EM initialisation (the fit is deterministic given it).
            reg_covar: added to the covariance diagonals (scikit-learn's regulariser).
            n_init: EM restarts; the best likelihood is kept.
        """
        t = as_array(t, "t", ndim=1)
        X = as_array(X, "X", ndim=(1, 2))
        if X.ndim == 1:
            X = X[:, None]
        if X.shape[0] != t.shape[0]:
            raise ValueError(f"X: expected {t.shape[0]} rows (one per entry of t), got {X.shape[0]}")
        if isinstance(n_components, bool) or int(n_components) != n_components:
            raise ValueError(f"n_components: expected an integer, got {n_components!r}")
        n_components = int(n_components)
        if not 1 <= n_components <= t.shape[0]:
            raise ValueError(f"n_components: must be in 1..{t.shape[0]} (the number of samples), "
                             f"got {n_components}")
        from sklearn.mixture import GaussianMixture

        gmm = GaussianMixture(n_components=n_components, covariance_type="full",
                              random_state=seed, reg_covar=reg_covar, n_init=n_init)
        gmm.fit(np.column_stack([t, X]))
        return cls(gmm.weights_, gmm.means_, gmm.covariances_)

    def responsibilities(self, t) -> np.ndarray:
        """h_k(t), shape (Q, K): the weight of each component at each query time."""
        t = as_array(t, "t", ndim=(0, 1)).reshape(-1)
        d = t[:, None] - self._mu_t[None, :]
        logp = self._log_norm[None, :] - 0.5 * d * d / self._var_t[None, :]
        logp -= logp.max(axis=1, keepdims=True)
        h = np.exp(logp)
        h /= h.sum(axis=1, keepdims=True)
        return h

    def predict(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Conditional mean (Q, D) and covariance (Q, D, D) of x given each time in `t` (Q,)."""
        t = as_array(t, "t", ndim=(0, 1)).reshape(-1)
        h = self.responsibilities(t)                                              # (Q, K)
        mu = self._mu_x[None] + (t[:, None] - self._mu_t[None])[..., None] * self._gain[None]  # (Q,K,D)
        mean = np.einsum("qk,qkd->qd", h, mu)
        second = np.einsum("qk,kij->qij", h, self._cond_cov) + np.einsum("qk,qki,qkj->qij", h, mu, mu)
        cov = second - mean[:, :, None] * mean[:, None, :]
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
        return mean, cov
