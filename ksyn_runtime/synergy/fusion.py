"""Priorities: the product of M Gaussians with precisions scaled by Υ (the paper's Eq. 3).

Each of M sub-plans (e.g. one per finger group) proposes a Gaussian 𝒩(μ̂_m, Σ̂_m) in synergy space.
With priorities Υ_m >= 0 the fused Gaussian is the normalised product

    𝒩(μ, Σ) ∝ Π_m 𝒩(μ̂_m, Σ̂_m / Υ_m),   i.e.   Σ⁻¹ = Σ_m Υ_m Σ̂_m⁻¹,   μ = Σ Σ_m Υ_m Σ̂_m⁻¹ μ̂_m.

A priority of 0 removes a sub-plan; doubling every priority halves the fused covariance and leaves
the mean unchanged. The product is taken per time step when the inputs carry a time axis.
"""

from __future__ import annotations

import numpy as np

from ksyn_runtime.synergy._validate import as_array, check_spd


def fuse(means, covs, priorities) -> tuple[np.ndarray, np.ndarray]:
    """Fuse M Gaussians with priorities (Eq. 3).

    Args:
        means: array-like, shape (M, D) or per time step (M, Q, D).
        covs: array-like, shape (M, D, D) or (M, Q, D, D), symmetric positive definite.
        priorities: array-like, shape (M,) or (M, Q), >= 0, with at least one positive per step.

    Returns:
        `(mean, cov)` of shapes (D,), (D, D) or (Q, D), (Q, D, D).
    """
    means = as_array(means, "means", ndim=(2, 3))
    covs = as_array(covs, "covs", ndim=(3, 4))
    prio = as_array(priorities, "priorities", ndim=(1, 2))
    m = means.shape[0]
    if m < 1:
        raise ValueError("means: need at least one Gaussian (M >= 1)")
    if covs.shape != means.shape + means.shape[-1:]:
        raise ValueError(f"covs: expected shape {means.shape + means.shape[-1:]} to match means "
                         f"{means.shape}, got {covs.shape}")
    check_spd(covs, "covs")
    timed = means.ndim == 3
    if prio.shape[0] != m:
        raise ValueError(f"priorities: expected {m} entries (one per Gaussian), got shape {prio.shape}")
    if prio.ndim == 2:
        if not timed or prio.shape[1] != means.shape[1]:
            want = f"({m}, {means.shape[1]})" if timed else f"({m},)"
            raise ValueError(f"priorities: expected shape {want}, got {prio.shape}")
    if np.any(prio < 0):
        i = tuple(int(x) for x in np.argwhere(prio < 0)[0])
        raise ValueError(f"priorities: must be >= 0, got {prio[i]} at index {i[0] if len(i) == 1 else i}")
    total = prio.sum(axis=0)
    if np.any(total <= 0):
        where = "" if total.ndim == 0 else f" at time step {int(np.argmax(total <= 0))}"
        raise ValueError(f"priorities: at least one must be > 0{where}")
    if timed and prio.ndim == 1:
        prio = np.broadcast_to(prio[:, None], means.shape[:2])
    prec = np.linalg.inv(covs)                                         # (M, [Q,] D, D)
    w_prec = prec * prio[..., None, None]
    info = np.einsum("...ij,...j->...i", w_prec, means)                # (M, [Q,] D)
    fused_prec = w_prec.sum(axis=0)
    cov = np.linalg.inv(fused_prec)
    mean = np.einsum("...ij,...j->...i", cov, info.sum(axis=0))
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    return mean, cov
