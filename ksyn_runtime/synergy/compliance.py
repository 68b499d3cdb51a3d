"""Soft synergies and grasp forces (the paper's Eq. 4).

The soft-synergy model (Bicchi, Gabiccini, Santello 2011; Prattichizzo et al. 2013) lets the hand
deviate from its synergy reference where it touches the object:

    Δq_ref = Ê Δe            the reference joint motion commanded through the synergies (rad)
    Δq     = Δq_ref − C_h Δτ  the actual motion, yielding to the joint torques Δτ (N·m)

so a finger blocked by the object at Δq builds up Δτ = C_h⁻¹ (Δq_ref − Δq). At the contacts the
grasp is balanced by

    f_c = G⁺ ω + ξ Δe

with G the grasp matrix (6 × n_f: contact forces → object wrench), ω the wrench (N, N·m) the
contacts must exert on the object (e.g. minus gravity), G⁺ω the minimal-norm balancing forces and
ξ (n_f × n_e) the internal-force subspace reached by the synergies: forces in the null space of G
that squeeze the object without moving it. `internal_force_map` derives ξ from the hand's
contact Jacobian, compliance and contact stiffness for a blocked object.

Symbols and units: Ê (n_joints × n_e) synergy matrix; C_h hand compliance, rad/(N·m), a
(n_joints × n_joints) matrix or the (n_joints,) diagonal of one; J (n_f × n_joints) contact Jacobian,
m/rad; K_c contact stiffness, N/m, matrix or diagonal. Functions are batched over leading axes where
the docstring says (..., n).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ksyn_runtime.synergy._validate import as_array, check_shape


def _matrix(C, n: int, name: str) -> np.ndarray:
    """`C` as an (n, n) matrix: a (n,) vector is the diagonal, a scalar is c·I."""
    C = as_array(C, name, ndim=(0, 1, 2))
    if C.ndim == 0:
        return float(C) * np.eye(n)
    if C.ndim == 1:
        check_shape(C, name, (n,))
        return np.diag(C)
    check_shape(C, name, (n, n))
    return C


def _vector(x, n: int, name: str) -> np.ndarray:
    x = as_array(x, name)
    if x.ndim == 0 or x.shape[-1] != n:
        raise ValueError(f"{name}: expected shape (..., {n}), got {x.shape}")
    return x


def joint_displacement(E, delta_e) -> np.ndarray:
    """Δq_ref = Ê Δe: the joint motion (rad, shape (..., n_joints)) of a synergy change (..., n_e)."""
    E = as_array(E, "E", ndim=2)
    delta_e = _vector(delta_e, E.shape[1], "delta_e")
    return delta_e @ E.T


def posture_from_torque(delta_q_ref, delta_tau, C_h) -> np.ndarray:
    """Δq = Δq_ref − C_h Δτ: where the compliant hand ends up under joint torques Δτ (N·m).

    Args:
        delta_q_ref: shape (..., n_joints), rad, the synergy reference motion.
        delta_tau: shape (..., n_joints), N·m.
        C_h: compliance, rad/(N·m): scalar, (n_joints,) diagonal or (n_joints, n_joints).
    """
    delta_q_ref = as_array(delta_q_ref, "delta_q_ref")
    n = delta_q_ref.shape[-1] if delta_q_ref.ndim else 0
    delta_q_ref = _vector(delta_q_ref, n, "delta_q_ref")
    delta_tau = _vector(delta_tau, n, "delta_tau")
    return delta_q_ref - delta_tau @ _matrix(C_h, n, "C_h").T


def torque_from_posture(delta_q_ref, delta_q, C_h) -> np.ndarray:
    """Δτ = C_h⁻¹ (Δq_ref − Δq): the joint torques (N·m) of a posture blocked short of its reference.

    Args:
        delta_q_ref: shape (..., n_joints), rad, the synergy reference motion.
        delta_q: shape (..., n_joints), rad, the motion actually made (e.g. stopped by contact).
        C_h: compliance, rad/(N·m): scalar, (n_joints,) diagonal or (n_joints, n_joints), positive
            definite.
    """
    delta_q_ref = as_array(delta_q_ref, "delta_q_ref")
    n = delta_q_ref.shape[-1] if delta_q_ref.ndim else 0
    delta_q_ref = _vector(delta_q_ref, n, "delta_q_ref")
    delta_q = _vector(delta_q, n, "delta_q")
    C = _matrix(C_h, n, "C_h")
    diag = np.diag(C)
    if np.any(diag <= 0):
        raise ValueError(f"C_h: compliance must be > 0 on the diagonal, got {diag}")
    return np.linalg.solve(C, (delta_q_ref - delta_q).reshape(-1, n).T).T.reshape(delta_q.shape)


def contact_forces(G, wrench, xi, delta_e) -> np.ndarray:
    """Eq. 4: f_c = G⁺ ω + ξ Δe, the contact forces (N) balancing `wrench` plus internal forces.

    Args:
        G: grasp matrix, shape (6, n_f) (or (k, n_f)): contact forces → object wrench.
        wrench: ω, shape (6,) [N, N·m], the wrench the contacts must exert on the object.
        xi: ξ, shape (n_f, n_e), internal forces per unit synergy change (N per unit e).
        delta_e: Δe, shape (..., n_e).

    Returns:
        Shape (..., n_f).
    """
    G = as_array(G, "G", ndim=2)
    wrench = as_array(wrench, "wrench", ndim=1)
    check_shape(wrench, "wrench", (G.shape[0],))
    xi = as_array(xi, "xi", ndim=2)
    check_shape(xi, "xi", (G.shape[1], None))
    delta_e = _vector(delta_e, xi.shape[1], "delta_e")
    return np.linalg.pinv(G) @ wrench + delta_e @ xi.T


def internal_force_map(G, J, E, C_h, K_c) -> np.ndarray:
    """ξ (n_f × n_e): internal contact forces per unit synergy change, object held fixed.

    With the object blocked, contact forces are Δf = K_c J Δq and the joints yield
    Δq = Ê Δe − C_h Jᵀ Δf, so Δf = K_c J (I + C_h Jᵀ K_c J)⁻¹ Ê Δe. The part of it in the null space
    of G (projector I − G⁺G) squeezes the object without moving it: that is ξ.

    Args:
        G: (6, n_f) grasp matrix. J: (n_f, n_joints) contact Jacobian, m/rad. E: (n_joints, n_e).
        C_h: joint compliance, rad/(N·m) (scalar, diagonal or matrix). K_c: contact stiffness, N/m
            (scalar, (n_f,) diagonal or matrix).
    """
    G = as_array(G, "G", ndim=2)
    J = as_array(J, "J", ndim=2)
    E = as_array(E, "E", ndim=2)
    n_f, n_q = J.shape
    check_shape(G, "G", (None, n_f))
    check_shape(E, "E", (n_q, None))
    C = _matrix(C_h, n_q, "C_h")
    K = _matrix(K_c, n_f, "K_c")
    df = K @ J @ np.linalg.solve(np.eye(n_q) + C @ J.T @ K @ J, E)
    null = np.eye(n_f) - np.linalg.pinv(G) @ G
    return null @ df


@dataclass(kw_only=True)
class SoftSynergyHand:
    """Per-finger torques and fingertip forces of a compliant hand blocked by an object.

    `compliance` rad/(N·m) per joint (or a matrix); `moment_arm_m` (n_joints,) the lever from each
    joint to its fingertip contact, so the fingertip normal force is τ / moment_arm. Used by the
    simulated hand: a finger that stops on the object at `q` while its reference is `q_ref`
    presses with the torque the compliance builds up (only closing counts: a finger pulled away from
    the object exerts no force).
    """

    compliance: np.ndarray
    moment_arm_m: np.ndarray

    def __post_init__(self) -> None:
        self.moment_arm_m = as_array(self.moment_arm_m, "moment_arm_m", ndim=1)
        n = self.moment_arm_m.shape[0]
        if np.any(self.moment_arm_m <= 0):
            raise ValueError(f"moment_arm_m: must be > 0, got {self.moment_arm_m}")
        self.compliance = _matrix(self.compliance, n, "compliance")

    def torques(self, q_ref, q) -> np.ndarray:
        """Δτ (N·m, shape (..., n_joints)) for a reference `q_ref` blocked at `q` (rad)."""
        return torque_from_posture(q_ref, q, self.compliance)

    def fingertip_forces(self, q_ref, q, closing_sign: float = 1.0) -> np.ndarray:
        """Normal force (N, >= 0) at each fingertip; `closing_sign` = +1 if closing increases θ."""
        tau = closing_sign * self.torques(q_ref, q)
        return np.maximum(tau, 0.0) / self.moment_arm_m
