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
`replace_tol` of t (its time becomes t), else it is appended (the reference stays sorted by time).
A via-point with Σ → 0 is passed exactly, and the predicted covariance there tends to N·Σ_via.

`derivatives=True` is the full formulation of Huang et al. §3: the state is ξ = [x, ẋ] (D even:
first half positions, second half velocities) and the kernel is the block

    [[k(t, t'),      ∂k/∂t'(t, t')   ],
     [∂k/∂t(t, t'),  ∂²k/∂t∂t'(t, t')]]  ⊗ I_{D/2}.

Huang et al. build these blocks by finite differences with a step δ; ksyn uses the analytic
derivatives of the RBF (with r = t − t'):  ∂k/∂t' = k r/ℓ²,  ∂k/∂t = −k r/ℓ²,
∂²k/∂t∂t' = k (1/ℓ² − r²/ℓ⁴). The prior k(t, t) is then blockdiag(I, I/ℓ²).

Speed: the Cholesky factor of K + λΣ and the weights W = (K + λΣ)⁻¹μ are computed once per change
of the reference (lazily, at the next query), so a mean query is k*·W: an exp of N values and an
(N,)·(N, D) product. `KMP.predict_mean` with a scalar time reuses a preallocated buffer.
The covariance uses the explicit inverse of K + λcΣ (from its Cholesky factor, also cached) and
the Kronecker structure of k* (cost Q·N²·D² for Q queries rather than Q·N²·D³). Via-points reuse
the factor of the reference they were added to (a Schur-complement update, see `_refresh`).

A KMP is not thread-safe (the scalar path writes a shared buffer): give each thread its own
`KMP.copy`, which is cheap because the cached factors are shared read-only.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla

from ksyn_runtime.blas import blas_threads
from ksyn_runtime.synergy._validate import (
    as_array,
    check_increasing,
    check_positive,
    check_shape,
    check_spd,
)

#: Queries for the covariance are processed in chunks of this many times (bounds the memory use).
_COV_CHUNK = 256
#: Mean queries are evaluated in chunks of this many times (keeps the kernel block in cache).
_MEAN_CHUNK = 256


def _cholesky(A: np.ndarray, name: str, value: float):
    """cho_factor of K + λΣ, with a ValueError saying what to change when it is singular."""
    try:
        return sla.cho_factor(A, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        raise ValueError(f"KMP: K + {name}*Sigma is numerically singular ({name}={value:g}): the "
                         f"reference covariances are too small for points this close; increase {name}, "
                         f"the covariances or the spacing of the reference") from None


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
        # Base reference (sorted) with its cached factor, plus the via-points added since.
        self._bt: np.ndarray | None = None
        self._bmu: np.ndarray | None = None
        self._bsig: np.ndarray | None = None
        self._keep: np.ndarray | None = None          # base points not replaced by a via-point
        self._vias: list[tuple[float, np.ndarray, np.ndarray]] = []
        self._bfactor = None                          # Cholesky of the base K + λΣ
        self._bW: np.ndarray | None = None            # base weights (N·D,)
        self._sorted = None                           # cached (t, mu, sigma) of the current set
        self._dirty = True
        self._cov_inv: np.ndarray | None = None

    # ---- shape helpers --------------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        """N, the number of reference points (via-points included)."""
        return 0 if self._bt is None else int(self._keep.sum()) + len(self._vias)

    @property
    def dim(self) -> int:
        """D, the state dimension (positions and velocities when `derivatives`)."""
        if self._bmu is None:
            raise RuntimeError("KMP is not fitted: call fit(t, mean, cov) first")
        return self._bmu.shape[1]

    @property
    def _orders(self) -> int:
        return 2 if self.derivatives else 1

    @property
    def t(self) -> np.ndarray | None:
        """Times (N,) of the current reference points, via-points included, sorted."""
        return None if self._bt is None else self._current()[0]

    @property
    def mu(self) -> np.ndarray | None:
        """Means (N, D) of the current reference points, in the order of `t`."""
        return None if self._bt is None else self._current()[1]

    @property
    def sigma(self) -> np.ndarray | None:
        """Covariances (N, D, D) of the current reference points, in the order of `t`."""
        return None if self._bt is None else self._current()[2]

    def _working(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The current points in working order: kept base points, then via-points (as added)."""
        k = self._keep
        if not self._vias:
            return self._bt[k], self._bmu[k], self._bsig[k]
        vt = np.array([v[0] for v in self._vias])
        vmu = np.array([v[1] for v in self._vias])
        vsig = np.array([v[2] for v in self._vias])
        return (np.concatenate([self._bt[k], vt]), np.concatenate([self._bmu[k], vmu]),
                np.concatenate([self._bsig[k], vsig]))

    def _current(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._sorted is None:
            t, mu, sig = self._working()
            order = np.argsort(t, kind="stable")
            self._sorted = (t[order], mu[order], sig[order])
        return self._sorted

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
        self._set_base(t.copy(), mean.copy(), cov.copy())
        return self

    def _set_base(self, t: np.ndarray, mu: np.ndarray, sig: np.ndarray) -> None:
        self._bt, self._bmu, self._bsig = t, mu, sig
        self._keep = np.ones(t.shape[0], dtype=bool)
        self._vias = []
        self._bfactor = None
        self._bW = None
        self._invalidate()

    def add_via_point(self, t: float, mean, cov) -> KMP:
        """Insert a via-point (replaces the reference point within `replace_tol` of t).

        Args:
            t: time, seconds.
            mean: shape (D,).
            cov: shape (D, D) symmetric positive definite, or a positive scalar s for s·I.

        Returns:
            self (the weights are updated lazily, at the next query).
        """
        if self._bt is None:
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
        # The nearest current point: a kept base point or an earlier via-point.
        base_idx = np.flatnonzero(self._keep)
        db = np.abs(self._bt[base_idx] - t) if base_idx.size else np.array([np.inf])
        dv = np.array([abs(v[0] - t) for v in self._vias]) if self._vias else np.array([np.inf])
        ib, iv = int(np.argmin(db)), int(np.argmin(dv))
        if min(db[ib], dv[iv]) <= self.replace_tol:
            if db[ib] <= dv[iv]:
                self._keep = self._keep.copy()
                self._keep[base_idx[ib]] = False
            else:
                del self._vias[iv]
        self._vias.append((t, mean.copy(), cov.copy()))
        self._invalidate()
        return self

    def add_via_points(self, points) -> KMP:
        """Insert several via-points, each `(t, mean, cov)`; one update at the next query."""
        for p in points:
            self.add_via_point(*p)
        return self

    def copy(self) -> KMP:
        """An independent copy; cached factors (never modified in place) are shared."""
        other = KMP(self.length_scale, self.lam, self.lam_cov, self.derivatives, self.replace_tol)
        if self._bt is None:
            return other
        other._bt, other._bmu, other._bsig = self._bt, self._bmu, self._bsig     # read-only
        other._keep = self._keep.copy()
        other._vias = list(self._vias)
        other._bfactor, other._bW = self._bfactor, self._bW
        other._sorted = self._sorted
        if not self._dirty:
            other._pt, other._W, other._W_flat = self._pt, self._W, self._W_flat
            other._kbuf = np.empty_like(self._kbuf)
            other._cov_inv = self._cov_inv
            other._dirty = False
        return other

    # ---- kernel ---------------------------------------------------------------------------------
    def kernel_blocks(self, t, tref) -> np.ndarray:
        """Φ, shape (Q, R, N, R): the scalar kernel blocks between times `t` (Q,) and `tref` (N,).

        R = 1 (k only) or 2 with `derivatives` (index 0 = position, 1 = velocity; the first R index
        belongs to `t`, the second to `tref`).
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

    def _kernel(self, ta: np.ndarray, tb: np.ndarray) -> np.ndarray:
        """The kernel matrix (|a|·D × |b|·D), state index (n·R + order)·d + component."""
        r = self._orders
        d = self.dim // r
        phi = self.kernel_blocks(ta, tb).reshape(ta.shape[0] * r, tb.shape[0] * r)
        out = np.zeros((phi.shape[0], d, phi.shape[1], d))
        for a in range(d):              # phi ⊗ I_d, filled slice by slice (np.kron is 4x slower)
            out[:, a, :, a] = phi
        return out.reshape(phi.shape[0] * d, phi.shape[1] * d)

    def _system(self, t: np.ndarray, sigma: np.ndarray, lam: float) -> np.ndarray:
        """K + lam·Σ for the points (t, sigma)."""
        A = self._kernel(t, t)
        n, dd = t.shape[0], self.dim
        idx = np.arange(n)[:, None] * dd + np.arange(dd)[None, :]
        A[idx[:, :, None], idx[:, None, :]] += lam * sigma
        return A

    def _apply_system(self, t: np.ndarray, sigma: np.ndarray, lam: float, w: np.ndarray) -> np.ndarray:
        """(K + lam·Σ) w without forming the (N·D)² matrix: Φ (N·R)² times w as (N·R, d), plus the
        block-diagonal Σ part."""
        n, r = t.shape[0], self._orders
        phi = self.kernel_blocks(t, t).reshape(n * r, n * r)
        kw = (phi @ w.reshape(n * r, -1)).reshape(-1)
        sw = np.einsum("nij,nj->ni", sigma, w.reshape(n, -1)).reshape(-1)
        return kw + lam * sw

    def _invalidate(self) -> None:
        self._dirty = True
        self._cov_inv = None
        self._sorted = None

    def _refresh(self) -> None:
        with blas_threads():
            self._refresh_weights()

    def _refresh_weights(self) -> None:
        """Weights W = (K + λΣ)⁻¹μ for the current points, in working order.

        Without via-points this is one Cholesky solve with the cached base factor. With via-points it
        is a block (Schur-complement) solve that reuses the base factor: replaced base points R are
        eliminated exactly, (A_SS)⁻¹b = A⁻¹b − Z (Z_R)⁻¹ (A⁻¹b)_R with Z = A⁻¹E_R, and the appended
        via-points V are bordered on, S_c = C − Bᵀ A_SS⁻¹ B. Cost O(N²D²·(|R| + |V|)D) instead of a
        new O(N³D³) factorisation. Once the via-points outnumber `max(8, N/8)`, the current set
        becomes the new base and is factorised afresh.
        """
        if self._bt is None:
            raise RuntimeError("KMP is not fitted: call fit(t, mean, cov) first")
        n_base = self._bt.shape[0]
        if len(self._vias) > max(8, n_base // 8):
            self._set_base(*self._current())
        if self._bfactor is None:
            A = self._system(self._bt, self._bsig, self.lam)
            self._bfactor = _cholesky(A, "lam", self.lam)
            self._bW = sla.cho_solve(self._bfactor, self._bmu.reshape(-1), check_finite=False)
        dd = self.dim
        removed = np.flatnonzero(~self._keep)
        if not self._vias and not removed.size:
            w = self._bW
        else:
            w = self._schur_solve(removed, dd)
        pt = self._working()[0]
        r = self._orders
        self._pt = pt
        self._W = w.reshape(pt.shape[0], r, dd // r)                 # (N, R, d)
        self._W_flat = self._W.reshape(pt.shape[0] * r, dd // r)     # (N·R, d)
        self._kbuf = np.empty(pt.shape[0])
        self._cov_inv = None
        self._dirty = False

    def _schur_solve(self, removed: np.ndarray, dd: int) -> np.ndarray:
        """Solve the current system with the base factor (see `_refresh`), plus one step of
        iterative refinement against the explicit current matrix: eliminating a replaced point
        amplifies rounding by the conditioning of its neighbourhood (relative residuals of 1e-7 were
        seen with derivative kernels), and one refinement brings it back to a direct solve's ~1e-11."""
        n_base = self._bt.shape[0]
        rows_r = (removed[:, None] * dd + np.arange(dd)[None, :]).reshape(-1)
        keep_rows = np.ones(n_base * dd, dtype=bool)
        keep_rows[rows_r] = False
        nr = rows_r.size
        cols = [np.where(keep_rows, self._bmu.reshape(-1), 0.0)[:, None]]
        if nr:
            er = np.zeros((n_base * dd, nr))
            er[rows_r, np.arange(nr)] = 1.0
            cols.append(er)
        if self._vias:
            vt = np.array([v[0] for v in self._vias])
            B = self._kernel(self._bt, vt)                          # (N·D, V·D)
            B[rows_r] = 0.0
            cols.append(B)
        sol = sla.cho_solve(self._bfactor, np.concatenate(cols, axis=1), check_finite=False)
        if nr:
            Z = sol[:, 1:1 + nr]
            Z_lu = sla.lu_factor(Z[rows_r], check_finite=False)

        def restrict(x: np.ndarray) -> np.ndarray:
            """A_SS⁻¹ b (base-embedded) from x = A⁻¹ b, b supported on S: x − Z (Z_R)⁻¹ x_R."""
            return x - Z @ sla.lu_solve(Z_lu, x[rows_r], check_finite=False) if nr else x

        if self._vias:
            Bs = B[keep_rows]
            X = restrict(sol[:, 1 + nr:])[keep_rows]               # A_SS⁻¹ B
            C = self._kernel(vt, vt) + self.lam * sla.block_diag(*[v[2] for v in self._vias])
            Sc_lu = sla.lu_factor(C - Bs.T @ X, check_finite=False)

        def solve(x_s: np.ndarray, b_v: np.ndarray | None) -> np.ndarray:
            """[w_S, w_V] for the right-hand side [b_S, b_V], given x_s = A⁻¹ [b_S; 0]."""
            y = restrict(x_s)[keep_rows]
            if not self._vias:
                return y
            w_v = sla.lu_solve(Sc_lu, b_v - Bs.T @ y, check_finite=False)
            return np.concatenate([y - X @ w_v, w_v])

        vmu = np.concatenate([v[1] for v in self._vias]) if self._vias else None
        w = solve(sol[:, 0], vmu)
        t, mu, sig = self._working()
        res = mu.reshape(-1) - self._apply_system(t, sig, self.lam, w)
        n_s = int(keep_rows.sum())
        r_s = np.zeros(n_base * dd)
        r_s[keep_rows] = res[:n_s]
        x_s = sla.cho_solve(self._bfactor, r_s, check_finite=False)
        return w + solve(x_s, res[n_s:] if self._vias else None)

    def _covariance_inverse(self) -> np.ndarray:
        if self._dirty:
            self._refresh()
        if self._cov_inv is None:
            with blas_threads():
                self._cov_inv = self._invert_cov_system()
        return self._cov_inv

    def _invert_cov_system(self) -> np.ndarray:
        """(K + λcΣ)⁻¹ for the current points in working order, from its Cholesky factor."""
        t, _, sig = self._working()
        c, lower = _cholesky(self._system(t, sig, self.lam_cov), "lam_cov", self.lam_cov)
        inv, info = sla.lapack.dpotri(c, lower=lower)
        if info != 0:
            raise np.linalg.LinAlgError(f"KMP: inverting K + lam_cov*Sigma failed (info={info})")
        return np.tril(inv) + np.tril(inv, -1).T

    # ---- prediction -----------------------------------------------------------------------------
    def predict_mean(self, t) -> np.ndarray:
        """The predicted mean: shape (D,) for a scalar `t`, (Q, D) for an array of Q times.

        The scalar path allocates only the result; use it in a control loop.
        """
        if self._dirty:
            self._refresh()
        if isinstance(t, float | int) and not isinstance(t, bool):
            if not math.isfinite(t):
                raise ValueError(f"t: non-finite value {t}")
            if not self.derivatives:
                buf = self._kbuf
                np.subtract(self._pt, t, out=buf)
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
        """Vectorised mean, in chunks of `_MEAN_CHUNK` queries so the kernel block stays in cache
        (on a 3000 × 200 query the chunked in-place version is several times faster)."""
        q, n = t.shape[0], self._pt.shape[0]
        out = np.empty((q, self.dim))
        buf = np.empty((min(q, _MEAN_CHUNK), n))
        if self.derivatives:
            kbuf, kr = np.empty_like(buf), np.empty_like(buf)
            wx, wv = self._W[:, 0], self._W[:, 1]
            d = self.dim // 2
            a = self._inv_l2
        for s in range(0, q, _MEAN_CHUNK):
            m = min(_MEAN_CHUNK, q - s)
            r = buf[:m]
            np.subtract.outer(t[s:s + m], self._pt, out=r)
            if not self.derivatives:
                np.multiply(r, r, out=r)
                np.multiply(r, self._neg_half_inv_l2, out=r)
                np.exp(r, out=r)
                np.matmul(r, self._W_flat, out=out[s:s + m])
                continue
            # The four blocks of Φ share k and k·r/ℓ²: two products per output half.
            k, kra = kbuf[:m], kr[:m]
            np.multiply(r, r, out=k)
            np.multiply(k, self._neg_half_inv_l2, out=k)
            np.exp(k, out=k)
            np.multiply(k, r, out=kra)
            kra *= a                                    # ∂k/∂t' = k r/ℓ²  (∂k/∂t = −that)
            np.multiply(r, r, out=r)
            r *= -a * a
            r += a
            r *= k                                      # ∂²k/∂t∂t' = k (1/ℓ² − r²/ℓ⁴)
            out[s:s + m, :d] = k @ wx + kra @ wv
            out[s:s + m, d:] = r @ wv - kra @ wx
        return out

    def prior_cov(self) -> np.ndarray:
        """k(t, t), shape (D, D): I, or blockdiag(I, I/ℓ²) with derivatives."""
        d_full = self.dim
        if not self.derivatives:
            return np.eye(d_full)
        d = d_full // 2
        return np.diag(np.r_[np.ones(d), np.full(d, self._inv_l2)])

    def predict(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Mean (Q, D) and covariance (Q, D, D) at the times `t` (Q,) (a scalar counts as Q = 1)."""
        t = as_array(t, "t", ndim=(0, 1)).reshape(-1)
        mean = self.predict_mean(t)
        inv = self._covariance_inverse()              # in working order, like self._pt
        n, d_full = self._pt.shape[0], self.dim
        m = inv.reshape(n * self._orders, -1)
        cov = np.empty((t.shape[0], d_full, d_full))
        with blas_threads():
            self._quadratic_forms(t, m, cov, n / self.lam_cov * self.prior_cov())
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
        return mean, cov

    def _quadratic_forms(self, t: np.ndarray, m: np.ndarray, cov: np.ndarray, prior: np.ndarray) -> None:
        """cov[q] = prior − (N/λc)·k*(t_q) (K + λcΣ)⁻¹ k*(t_q)ᵀ, chunked, using k*'s Kronecker structure."""
        n, d_full = self._pt.shape[0], self.dim
        r = self._orders
        d = d_full // r
        scale = n / self.lam_cov
        for s in range(0, t.shape[0], _COV_CHUNK):
            tc = t[s:s + _COV_CHUNK]
            q = tc.shape[0]
            phi = self.kernel_blocks(tc, self._pt).reshape(q, r, n * r)
            tmp = (phi.reshape(q * r, n * r) @ m).reshape(q, r, d, n * r, d)
            quad = np.einsum("qraxb,qsx->qrasb", tmp, phi).reshape(q, d_full, d_full)
            cov[s:s + q] = prior - scale * quad
