"""Postural synergies: the PCA subspace of hand configurations (the paper's Eq. 1 and Eq. 8).

Demonstrated hand configurations θ_k (radians, one row per posture) are centred on a nominal
posture q0, stacked into the configuration matrix C = [θ̂_1 … θ̂_K]ᵀ with θ̂_k = θ_k − q0, and
decomposed by a singular value decomposition. The first `n_components` right singular vectors are
the columns of the synergy matrix Ê (joints × components). Then

* Eq. 1 — synergy coefficients of a configuration: e = Ê⁺ (θ − q0),
* Eq. 8 — a configuration from synergy coefficients: θ = Ê e + θ0 (θ0 defaults to q0).

Ê⁺ is the Moore–Penrose pseudo-inverse; for a fitted subspace the columns are orthonormal so
Ê⁺ = Êᵀ, but a subspace built from a given Ê (`SynergySubspace(E=..., q0=...)`) may not be.

With the default `q0=None` the nominal posture is the mean configuration (ordinary PCA). When a
nominal posture is given (e.g. the open hand), the decomposition is of the deviations from it,
uncentred, so that the subspace spans the motions away from q0 — what Eq. 8 needs when θ0 = q0.

The sign of each component is made deterministic: its largest-magnitude entry is positive.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ksyn_runtime.synergy._validate import as_array, check_shape


class SynergySubspace:
    """A synergy matrix Ê (n_joints × n_components) and nominal posture q0 (radians).

    Build it with `fit` from demonstrated configurations, or directly from a known `E` and
    `q0`. `explained_variance_ratio` holds the share of variance of *every* component of the
    fit (length min(n_postures, n_joints)), `explained_variance_ratio_total` the share of the
    `n_components` kept.
    """

    def __init__(self, E, q0, explained_variance_ratio=None,
                 joint_names: Sequence[str] | None = None) -> None:
        E = as_array(E, "E", ndim=2)
        q0 = as_array(q0, "q0", ndim=1)
        n_joints, n_comp = E.shape
        if n_comp < 1 or n_comp > n_joints:
            raise ValueError(f"E: expected shape (n_joints, n_components) with 1 <= n_components <= "
                             f"n_joints, got {E.shape}")
        check_shape(q0, "q0", (n_joints,))
        if joint_names is not None:
            joint_names = tuple(str(j) for j in joint_names)
            if len(joint_names) != n_joints:
                raise ValueError(f"joint_names: expected {n_joints} names (one per row of E), "
                                 f"got {len(joint_names)}")
            if len(set(joint_names)) != n_joints:
                raise ValueError(f"joint_names: names must be unique, got {joint_names}")
        self.E = E
        self.q0 = q0
        self.joint_names: tuple[str, ...] | None = joint_names
        self.E_pinv = np.linalg.pinv(E)
        if explained_variance_ratio is None:
            self.explained_variance_ratio = np.full(n_comp, np.nan)
        else:
            self.explained_variance_ratio = as_array(explained_variance_ratio,
                                                     "explained_variance_ratio", ndim=1)

    # ---- construction ---------------------------------------------------------------------------
    @classmethod
    def fit(cls, configs, n_components: int, q0=None,
            joint_names: Sequence[str] | None = None) -> SynergySubspace:
        """PCA of `configs` (array-like, shape (n_postures, n_joints), radians).

        Args:
            configs: one hand configuration per row.
            n_components: number of synergies kept, 1 <= n_components <= min(n_postures, n_joints).
            q0: nominal posture, shape (n_joints,); None = the mean configuration (ordinary PCA).
            joint_names: optional names of the joints, in column order.

        Returns:
            The fitted subspace.
        """
        C = as_array(configs, "configs", ndim=2)
        n_post, n_joints = C.shape
        if n_post < 2:
            raise ValueError(f"configs: need at least 2 postures, got {n_post}")
        if isinstance(n_components, bool) or int(n_components) != n_components:
            raise ValueError(f"n_components: expected an integer, got {n_components!r}")
        n_components = int(n_components)
        if n_components > n_joints:
            raise ValueError(f"n_components: {n_components} > {n_joints} joints")
        if n_components < 1 or n_components > n_post:
            raise ValueError(f"n_components: must be in 1..{min(n_post, n_joints)}, got {n_components}")
        if q0 is None:
            q0 = C.mean(axis=0)
        else:
            q0 = as_array(q0, "q0", ndim=1)
            check_shape(q0, "q0", (n_joints,))
        _, s, vt = np.linalg.svd(C - q0, full_matrices=False)
        # Deterministic signs: the largest-magnitude entry of each component is positive.
        flip = np.sign(vt[np.arange(vt.shape[0]), np.argmax(np.abs(vt), axis=1)])
        vt *= np.where(flip == 0, 1.0, flip)[:, None]
        var = s ** 2
        total = var.sum()
        ratio = var / total if total > 0 else np.zeros_like(var)
        return cls(vt[:n_components].T.copy(), q0, ratio, joint_names=joint_names)

    # ---- properties -----------------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return self.E.shape[0]

    @property
    def n_components(self) -> int:
        return self.E.shape[1]

    @property
    def explained_variance_ratio_total(self) -> float:
        """Share of the variance explained by the `n_components` kept synergies (0..1)."""
        return float(np.sum(self.explained_variance_ratio[: self.n_components]))

    # ---- Eq. 1 and Eq. 8 ------------------------------------------------------------------------
    def project(self, theta) -> np.ndarray:
        """Eq. 1: e = Ê⁺ (θ − q0).

        Args:
            theta: array-like, shape (..., n_joints), radians.

        Returns:
            Synergy coefficients, shape (..., n_components).
        """
        theta = as_array(theta, "theta")
        if theta.ndim == 0 or theta.shape[-1] != self.n_joints:
            raise ValueError(f"theta: expected shape (..., {self.n_joints}), got {theta.shape}")
        return (theta - self.q0) @ self.E_pinv.T

    def reconstruct(self, e, theta0=None) -> np.ndarray:
        """Eq. 8: θ = Ê e + θ0.

        Args:
            e: array-like, shape (..., n_components), synergy coefficients.
            theta0: shape (n_joints,) radians; None = q0.

        Returns:
            Configurations, shape (..., n_joints), radians.
        """
        e = as_array(e, "e")
        if e.ndim == 0 or e.shape[-1] != self.n_components:
            raise ValueError(f"e: expected shape (..., {self.n_components}), got {e.shape}")
        if theta0 is None:
            theta0 = self.q0
        else:
            theta0 = as_array(theta0, "theta0", ndim=1)
            check_shape(theta0, "theta0", (self.n_joints,))
        return e @ self.E.T + theta0

    def joint_index(self, names: Sequence[str]) -> np.ndarray:
        """Row indices of the joints called `names`; a ValueError lists the valid names."""
        if self.joint_names is None:
            raise ValueError("joint names requested but this subspace has no joint_names")
        index = {n: i for i, n in enumerate(self.joint_names)}
        out = []
        for n in names:
            if n not in index:
                raise ValueError(f"unknown joint name {n!r}; valid: {', '.join(self.joint_names)}")
            out.append(index[n])
        return np.asarray(out, dtype=int)

    def __repr__(self) -> str:
        return (f"SynergySubspace(n_joints={self.n_joints}, n_components={self.n_components}, "
                f"explained={self.explained_variance_ratio_total:.3f})")
