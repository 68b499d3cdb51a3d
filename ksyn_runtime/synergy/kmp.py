"""Kernelized movement primitives (KMP): adapt a reference trajectory to via- and end-points.

KMP (Huang, Rozo, Silvério, Caldwell, "Kernelized movement primitives", IJRR 2019) takes a
probabilistic reference {t_n, μ_n, Σ_n}, n = 1..N (typically sampled from GMR), and predicts at a new
time t* the mean and covariance

    E[ξ(t*)] = k* (K + λ Σ)⁻¹ μ
    D[ξ(t*)] = (N / λc) (k(t*, t*) − k* (K + λc Σ)⁻¹ k*ᵀ)

with K the (N·D × N·D) kernel matrix, Σ = blockdiag(Σ_1 … Σ_N), μ the stacked means and k* the
(D × N·D) kernel row of t*. The kernel is the RBF k(t, t') = exp(−(t − t')² / (2 ℓ²)), times the
identity on the D outputs.

Note on the seed paper: its Eq. 2 writes the mean as k*(K + λI)⁻¹μ. The KMP paper has λΣ, which
makes a point with a small covariance (a via-point) pull the mean through it; ksyn implements the
KMP form, (K + λΣ)⁻¹μ, for the mean and (K + λc Σ)⁻¹ for the covariance.

Adaptation: a via-point (t, μ, Σ) replaces the reference point whose time is within
``replace_tol`` of t (its time becomes t), else it is appended (the reference stays sorted by time).
A via-point with Σ → 0 is passed exactly, and the predicted covariance there tends to N·Σ_via.

``derivatives=True`` is the full formulation of Huang et al. §3: the state is ξ = [x, ẋ] (D even:
first half positions, second half velocities) and the kernel is the block

    [[k(t, t'),      ∂k/∂t'(t, t')   ],
     [∂k/∂t(t, t'),  ∂²k/∂t∂t'(t, t')]]  ⊗ I_{D/2}.

Huang et al. build these blocks by finite differences with a step δ; ksyn uses the analytic
derivatives of the RBF (with r = t − t'):  ∂k/∂t' = k r/ℓ²,  ∂k/∂t = −k r/ℓ²,
∂²k/∂t∂t' = k (1/ℓ² − r²/ℓ⁴). The prior k(t, t) is then blockdiag(I, I/ℓ²).

Speed: the Cholesky factor of K + λΣ and the weights W = (K + λΣ)⁻¹μ are computed once per change
of the reference (lazily, at the next query), so a mean query is k*·W: an exp of N values and an
(N,)·(N, D) product. :meth:`KMP.predict_mean` with a scalar time reuses a preallocated buffer.
The covariance uses the explicit inverse of K + λcΣ (from its Cholesky factor, also cached) and
the Kronecker structure of k* (cost Q·N²·D² for Q queries rather than Q·N²·D³).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla

from ksyn_runtime.synergy._validate import (
    as_array,
    check_increasing,
    check_positive,
    check_shape,
    check_spd,
)

#: Queries for the covariance are processed in chunks of this many times (bounds the memory use).
_COV_CHUNK = 256


class KMP:
    """A kernelized movement primitive with an RBF kernel.

    Args:
        length_scale: ℓ of the RBF kernel, seconds.
        lam: λ, the regulariser of the mean, (K + λΣ)⁻¹μ.
        lam_cov: λc, the regulariser of the covariance.
        derivatives: state [x, ẋ] with the derivative kernel blocks (see the module docstring).
        replace_tol: a via-point within this many seconds of a reference point replaces it.
    """

    def __init__(self, length_scale: float, lam: float, lam_cov: float, derivatives: bool = False,
                 replace_tol: float = 5e-4) -> None:
        self.length_scale = check_positive(length_scale, "length_scale")
        self.lam = check_positive(lam, "lam")
        self.lam_cov = check_positive(lam_cov, "lam_cov")
        self.derivatives = bool(derivatives)
        replace_tol = float(replace_tol)
        if not math.isfinite(replace_tol) or replace_tol < 0:
            raise ValueError(f"replace_tol: must be a finite number >= 0, got {replace_tol!r}")
        self.replace_tol = replace_tol
        self._inv_l2 = 1.0 / self.length_scale ** 2
        self._neg_half_inv_l2 = -0.5 * self._inv_l2
        self.t: np.ndarray | None = None
        self.mu: np.ndarray | None = None
        self.sigma: np.ndarray | None = None
        self._dirty = True
        self._cov_inv: np.ndarray | None = None

    # ---- shape helpers --------------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        """N, the number of reference points (via-points included)."""
        return 0 if self.t is None else self.t.shape[0]

    @property
    def dim(self) -> int:
        """D, the state dimension (positions and velocities when ``derivatives``)."""
        if self.mu is None:
            raise RuntimeError("KMP is not fitted: call fit(t, mean, cov) first")
        return self.mu.shape[1]

    @property
    def _orders(self) -> int:
        return 2 if self.derivatives else 1

    # ---- reference ------------------------------------------------------------------------------
    def fit(self, t, mean, cov) -> KMP:
        """Set the reference trajectory.

        Args:
            t: array-like, shape (N,), seconds, strictly increasing.
            mean: array-like, shape (N, D).
            cov: array-like, shape (N, D, D), symmetric positive definite.

        Returns:
            self.
        """
        t = as_array(t, "t", ndim=1)
        check_increasing(t, "t")
        mean = as_array(mean, "mean", ndim=2)
        n = t.shape[0]
        if n < 1:
            raise ValueError("t: need at least one reference point")
        if mean.shape[0] != n:
            raise ValueError(f"mean: expected {n} rows (one per entry of t), got shape {mean.shape}")
        d = mean.shape[1]
        if self.derivatives and d % 2:
            raise ValueError(f"mean: derivatives=True needs an even D (positions then velocities), got D={d}")
        cov = as_array(cov, "cov", ndim=3)
        check_shape(cov, "cov", (n, d, d))
        check_spd(cov, "cov")
        self.t, self.mu, self.sigma = t.copy(), mean.copy(), cov.copy()
        self._invalidate()
        return self

    def add_via_point(self, t: float, mean, cov) -> KMP:
        """Insert a via-point (replaces the reference point within ``replace_tol`` of t).

        Args:
            t: time, seconds.
            mean: shape (D,).
            cov: shape (D, D) symmetric positive definite, or a positive scalar s for s·I.

        Returns:
            self (the factorisation is redone lazily, at the next query).
        """
        if self.t is None:
            raise RuntimeError("KMP is not fitted: call fit(t, mean, cov) before add_via_point")
        t = float(as_array(t, "t", ndim=0))
        d = self.dim
        mean = as_array(mean, "mean", ndim=1)
        check_shape(mean, "mean", (d,))
        cov = as_array(cov, "cov", ndim=(0, 2))
        if cov.ndim == 0:
            cov = check_positive(float(cov), "cov") * np.eye(d)
        check_shape(cov, "cov", (d, d))
        check_spd(cov, "cov")
        i = int(np.argmin(np.abs(self.t - t)))
        if abs(self.t[i] - t) <= self.replace_tol:
            self.t[i], self.mu[i], self.sigma[i] = t, mean, cov
            check_increasing(self.t, "t (after replacing a reference point by the via-point)")
        else:
            j = int(np.searchsorted(self.t, t))
            self.t = np.insert(self.t, j, t)
            self.mu = np.insert(self.mu, j, mean, axis=0)
            self.sigma = np.insert(self.sigma, j, cov, axis=0)
        self._invalidate()
        return self

    def add_via_points(self, points) -> KMP:
        """Insert several via-points, each ``(t, mean, cov)``; one refactorisation at the next query."""
        for p in points:
            self.add_via_point(*p)
        return self

    def copy(self) -> KMP:
        """An independent copy (reference and cached factors)."""
        other = KMP(self.length_scale, self.lam, self.lam_cov, self.derivatives, self.replace_tol)
        if self.t is not None:
            other.t, other.mu, other.sigma = self.t.copy(), self.mu.copy(), self.sigma.copy()
        if not self._dirty:
            other._W = self._W.copy()
            other._W_flat = other._W.reshape(self._W_flat.shape)
            other._kbuf = np.empty_like(self._kbuf)
            other._cov_inv = self._cov_inv        # never modified in place: safe to share
            other._dirty = False
        return other

    # ---- kernel ---------------------------------------------------------------------------------
    def kernel_blocks(self, t, tref) -> np.ndarray:
        """Φ, shape (Q, R, N, R): the scalar kernel blocks between times ``t`` (Q,) and ``tref`` (N,).

        R = 1 (k only) or 2 with ``derivatives`` (index 0 = position, 1 = velocity; the first R index
        belongs to ``t``, the second to ``tref``).
        """
        r = t[:, None] - tref[None, :]
        k = np.exp(self._neg_half_inv_l2 * r * r)
        if not self.derivatives:
            return k[:, None, :, None]
        a = self._inv_l2
        kr = k * r * a
        out = np.empty((t.shape[0], 2, tref.shape[0], 2))
        out[:, 0, :, 0] = k
        out[:, 0, :, 1] = kr                          # ∂k/∂t'
        out[:, 1, :, 0] = -kr                         # ∂k/∂t
        out[:, 1, :, 1] = k * (a - r * r * a * a)     # ∂²k/∂t∂t'
        return out

    def _system(self, lam: float) -> np.ndarray:
        """K + lam·Σ, shape (N·D, N·D), state index (n·R + order)·d + component."""
        n, d_full = self.mu.shape
        r = self._orders
        d = d_full // r
        phi = self.kernel_blocks(self.t, self.t).reshape(n * r, n * r)
        A4 = np.zeros((n * r, d, n * r, d))
        for a in range(d):              # phi ⊗ I_d, filled slice by slice (np.kron is 4x slower)
            A4[:, a, :, a] = phi
        A = A4.reshape(n * d_full, n * d_full)
        idx = np.arange(n)[:, None] * d_full + np.arange(d_full)[None, :]
        A[idx[:, :, None], idx[:, None, :]] += lam * self.sigma
        return A

    def _invalidate(self) -> None:
        self._dirty = True
        self._cov_inv = None

    def _refresh(self) -> None:
        if self.t is None:
            raise RuntimeError("KMP is not fitted: call fit(t, mean, cov) first")
        n, d_full = self.mu.shape
        factor = sla.cho_factor(self._system(self.lam), lower=True, check_finite=False)
        w = sla.cho_solve(factor, self.mu.reshape(-1), check_finite=False)
        d = d_full // self._orders
        self._W = w.reshape(n, self._orders, d)              # (N, R, d)
        self._W_flat = self._W.reshape(n * self._orders, d)    # (N·R, d)
        self._kbuf = np.empty(n)
        self._cov_inv = None
        self._dirty = False

    def _covariance_inverse(self) -> np.ndarray:
        if self._dirty:
            self._refresh()
        if self._cov_inv is None:
            c, lower = sla.cho_factor(self._system(self.lam_cov), lower=True, check_finite=False)
            inv, info = sla.lapack.dpotri(c, lower=lower)
            if info != 0:
                raise np.linalg.LinAlgError(f"KMP: inverting K + lam_cov*Sigma failed (info={info})")
            inv = np.tril(inv) + np.tril(inv, -1).T
            self._cov_inv = inv
        return self._cov_inv

    # ---- prediction -----------------------------------------------------------------------------
    def predict_mean(self, t) -> np.ndarray:
        """The predicted mean: shape (D,) for a scalar ``t``, (Q, D) for an array of Q times.

        The scalar path allocates only the result; use it in a control loop.
        """
        if self._dirty:
            self._refresh()
        if isinstance(t, float | int) and not isinstance(t, bool):
            if not math.isfinite(t):
                raise ValueError(f"t: non-finite value {t}")
            if not self.derivatives:
                buf = self._kbuf
                np.subtract(self.t, t, out=buf)
                np.multiply(buf, buf, out=buf)
                np.multiply(buf, self._neg_half_inv_l2, out=buf)
                np.exp(buf, out=buf)
                return buf @ self._W_flat
            t = np.array([t])
            return self._mean(t)[0]
        t = as_array(t, "t", ndim=(0, 1))
        if t.ndim == 0:
            return self._mean(t.reshape(1))[0]
        return self._mean(t)

    def _mean(self, t: np.ndarray) -> np.ndarray:
        r = t[:, None] - self.t[None, :]
        k = np.exp(self._neg_half_inv_l2 * r * r)
        if not self.derivatives:
            return k @ self._W_flat
        # The four blocks of Φ share k and k·r/ℓ²: two products per output half, no (Q,2,N,2) array.
        a = self._inv_l2
        kr = k * r
        kr *= a
        wx, wv = self._W[:, 0], self._W[:, 1]
        pos = k @ wx + kr @ wv
        r *= r
        r *= -a * a
        r += a
        r *= k                          # ∂²k/∂t∂t'
        vel = r @ wv - kr @ wx
        return np.concatenate([pos, vel], axis=1)

    def prior_cov(self) -> np.ndarray:
        """k(t, t), shape (D, D): I, or blockdiag(I, I/ℓ²) with derivatives."""
        d_full = self.dim
        if not self.derivatives:
            return np.eye(d_full)
        d = d_full // 2
        return np.diag(np.r_[np.ones(d), np.full(d, self._inv_l2)])

    def predict(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Mean (Q, D) and covariance (Q, D, D) at the times ``t`` (Q,) (a scalar counts as Q = 1)."""
        t = as_array(t, "t", ndim=(0, 1)).reshape(-1)
        mean = self.predict_mean(t)
        inv = self._covariance_inverse()
        n, d_full = self.mu.shape
        r = self._orders
        d = d_full // r
        m = inv.reshape(n * r, d * n * r * d)
        prior = self.prior_cov()
        scale = n / self.lam_cov
        cov = np.empty((t.shape[0], d_full, d_full))
        for s in range(0, t.shape[0], _COV_CHUNK):
            tc = t[s:s + _COV_CHUNK]
            q = tc.shape[0]
            phi = self.kernel_blocks(tc, self.t).reshape(q, r, n * r)
            tmp = (phi.reshape(q * r, n * r) @ m).reshape(q, r, d, n * r, d)
            quad = np.einsum("qraxb,qsx->qrasb", tmp, phi).reshape(q, d_full, d_full)
            cov[s:s + q] = scale * (prior - quad)
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
        return mean, cov
