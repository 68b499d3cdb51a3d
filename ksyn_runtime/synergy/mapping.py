"""Virtual-object mapping: an object's size and pose → the synergy end point of a grasp (Eq. 7).

A virtual object of the detected object's size is placed in the hand's Cartesian space (Fig. 6 of
the paper). Its contact coordinates P are where each finger would touch it; closing the hand onto it
moves the contact coordinates at Ṗ, and Eq. 7 turns that into synergy rates, Euler-integrated at
1 ms to the synergy values of the end point.

**Contact coordinates P** (n_joints,), metres: one per actuated joint, the distance from the hand's
grasp axis to that joint's fingertip contact, measured along the joint's closing direction u_j
(unit vector in the hand frame, pointing from the grasp axis toward the finger). For an object with
extent (x, y, z) in the hand frame (x = across the palm, the direction the hand closes) centred at
`offset_m` from the grasp axis, the finger of joint j touches it at

    P*_j = h(u_j) + offset · u_j + pad,      h(u) = Σ_i |u_i| extent_i / 2

(h is the support function of the object's box: how far it reaches along u; `pad` the fingertip
pad thickness). When every u_j is ±x (as for a hand whose digits close across the palm), P* depends on
the grasp width only. A hand's own geometry comes from its spec (`HandSpec.geometry()`).

**Motion transfer matrix A_m** (n_joints × n_joints), m/rad: how the contact coordinates move with
the joints, Ṗ = A_m q̇ (the hand's contact Jacobian projected on the u_j; diagonal for a hand whose
fingers each have one actuator, negative because closing brings the fingertip toward the axis).
P(θ) = P_open + A_m (θ − θ_open).

**Eq. 7.** The paper prints ė = A_m⁺ C_h Ê⁺ Ṗ without the shape of each factor; ksyn composes the
three maps it names in the order their dimensions allow: the compliance-weighted inverse of the
motion transfer, q̇ = C_h A_mᵀ (A_m C_h A_mᵀ)⁺ Ṗ (the joint rates of least C_h⁻¹-weighted norm that
move the contacts at Ṗ: compliant joints move more), then the synergy projection ė = Ê⁺ q̇. When A_m
is square and invertible the C_h weighting cancels and ė = Ê⁺ A_m⁻¹ Ṗ. The virtual object closes
at constant Ṗ = (P* − P(θ_start)) / duration; `transfer` may be a function of θ (a posture-
dependent A_m), which is why the Euler integration is done step by step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ksyn_runtime.synergy._validate import as_array, check_positive, check_shape
from ksyn_runtime.synergy.subspace import SynergySubspace


@dataclass(kw_only=True)
class HandGeometry:
    """The hand's contact model for virtual-object mapping (see the module docstring).

    Angles in radians (the hand's own joint convention), lengths in metres.
    """

    joint_names: tuple[str, ...]
    theta_open: np.ndarray            # (n,) rad, the open posture the distances are measured at
    open_distance_m: np.ndarray       # (n,) P_open: contact distance from the grasp axis, open hand
    transfer_m_per_rad: np.ndarray    # (n, n) A_m: Ṗ = A_m q̇
    directions: np.ndarray            # (n, 3) u_j, unit vectors in the hand frame
    compliance: np.ndarray = field(default_factory=lambda: np.ones(0))   # (n,) C_h diagonal, rad/(N·m)
    pad_m: float = 0.005              # fingertip pad thickness

    def __post_init__(self) -> None:
        self.joint_names = tuple(self.joint_names)
        n = len(self.joint_names)
        self.theta_open = as_array(self.theta_open, "theta_open", ndim=1)
        check_shape(self.theta_open, "theta_open", (n,))
        self.open_distance_m = as_array(self.open_distance_m, "open_distance_m", ndim=1)
        check_shape(self.open_distance_m, "open_distance_m", (n,))
        A = as_array(self.transfer_m_per_rad, "transfer_m_per_rad", ndim=(1, 2))
        self.transfer_m_per_rad = np.diag(A) if A.ndim == 1 else A
        check_shape(self.transfer_m_per_rad, "transfer_m_per_rad", (n, n))
        u = as_array(self.directions, "directions", ndim=2)
        check_shape(u, "directions", (n, 3))
        norm = np.linalg.norm(u, axis=1)
        if np.any(norm == 0):
            raise ValueError(f"directions: row {int(np.argmin(norm))} is zero; expected unit vectors")
        self.directions = u / norm[:, None]
        c = as_array(self.compliance, "compliance", ndim=1)
        self.compliance = np.ones(n) if c.size == 0 else c
        check_shape(self.compliance, "compliance", (n,))
        if np.any(self.compliance <= 0):
            raise ValueError(f"compliance: must be > 0, got {self.compliance}")
        self.pad_m = float(self.pad_m)

    def contact_coordinates(self, theta) -> np.ndarray:
        """P(θ) = P_open + A_m (θ − θ_open), shape (..., n), metres."""
        theta = as_array(theta, "theta")
        return self.open_distance_m + (theta - self.theta_open) @ self.transfer_m_per_rad.T

    def to_json(self) -> dict:
        """Plain JSON-able dict (for model-file metadata)."""
        return {"joint_names": list(self.joint_names), "theta_open": self.theta_open.tolist(),
                "open_distance_m": self.open_distance_m.tolist(),
                "transfer_m_per_rad": self.transfer_m_per_rad.tolist(),
                "directions": self.directions.tolist(), "compliance": self.compliance.tolist(),
                "pad_m": self.pad_m}

    @classmethod
    def from_json(cls, d: dict) -> HandGeometry:
        keys = ("joint_names", "theta_open", "open_distance_m", "transfer_m_per_rad", "directions",
                "compliance", "pad_m")
        missing = [k for k in keys if k not in d]
        if missing:
            raise ValueError(f"hand geometry: missing keys {missing}")
        return cls(**{k: d[k] for k in keys})


def fit_hand_geometry(extents_m, postures, theta_open, joint_names, directions=None,
                      pad_m: float = 0.005) -> HandGeometry:
    """Calibrate P_open and a diagonal A_m from grasps: object extents (K, 3) and end postures (K, n).

    Per joint, θ_j − θ_open,j is regressed linearly on the contact target h(u_j) + pad; the slope's
    inverse is A_m[j, j] and the intercept gives P_open,j. A joint that does not vary with the object
    size gets A_m[j, j] = 0 (the mapping leaves it to the pseudo-inverse).
    """
    ext = as_array(extents_m, "extents_m", ndim=2)
    check_shape(ext, "extents_m", (None, 3))
    Q = as_array(postures, "postures", ndim=2)
    check_shape(Q, "postures", (ext.shape[0], None))
    n = Q.shape[1]
    theta_open = as_array(theta_open, "theta_open", ndim=1)
    check_shape(theta_open, "theta_open", (n,))
    u = np.array([[1, 0, 0]] * n, float) if directions is None else as_array(directions, "directions", ndim=2)
    check_shape(u, "directions", (n, 3))
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    target = np.abs(u) @ (ext.T / 2) + pad_m                  # (n, K)
    a = np.zeros(n)
    d = np.zeros(n)
    for j in range(n):
        x, y = target[j], Q[:, j] - theta_open[j]
        if np.ptp(x) <= 1e-12:
            d[j] = x.mean()
            continue
        c1, c0 = np.polyfit(x, y, 1)
        if abs(c1) < 1e-9:
            d[j] = x.mean()
            continue
        a[j] = 1.0 / c1
        d[j] = -c0 / c1
    return HandGeometry(joint_names=tuple(joint_names), theta_open=theta_open, open_distance_m=d,
                        transfer_m_per_rad=np.diag(a), directions=u, pad_m=pad_m)


def virtual_object_contacts(extent_m, geometry: HandGeometry, offset_m=None) -> np.ndarray:
    """P*, shape (n,), metres: where each finger touches a virtual box of `extent_m` (hand frame).

    Args:
        extent_m: (3,) side lengths (x across the palm, y, z), metres, all > 0.
        geometry: the hand's contact model.
        offset_m: (3,) object centre relative to the grasp axis, hand frame; None = centred.
    """
    ext = as_array(extent_m, "extent_m", ndim=1)
    check_shape(ext, "extent_m", (3,))
    if np.any(ext <= 0):
        raise ValueError(f"extent_m: sides must be > 0, got {ext}")
    off = np.zeros(3) if offset_m is None else as_array(offset_m, "offset_m", ndim=1)
    check_shape(off, "offset_m", (3,))
    u = geometry.directions
    return np.abs(u) @ (ext / 2) + u @ off + geometry.pad_m


def synergy_rate(P_dot, E, transfer, compliance) -> np.ndarray:
    """Eq. 7: ė = Ê⁺ C_h A_mᵀ (A_m C_h A_mᵀ)⁺ Ṗ (see the module docstring for the reading).

    Args:
        P_dot: (..., n) contact-coordinate rates, m/s.
        E: (n, n_e) synergy matrix.
        transfer: A_m, (n, n), m/rad.
        compliance: C_h, (n,) diagonal or (n, n), rad/(N·m).

    Returns:
        (..., n_e) synergy rates per second.
    """
    E = as_array(E, "E", ndim=2)
    A = as_array(transfer, "transfer", ndim=2)
    n = E.shape[0]
    check_shape(A, "transfer", (None, n))
    C = as_array(compliance, "compliance", ndim=(1, 2))
    C = np.diag(C) if C.ndim == 1 else C
    check_shape(C, "compliance", (n, n))
    P_dot = as_array(P_dot, "P_dot")
    if P_dot.ndim == 0 or P_dot.shape[-1] != A.shape[0]:
        raise ValueError(f"P_dot: expected shape (..., {A.shape[0]}), got {P_dot.shape}")
    return P_dot @ _rate_matrix(E, A, C).T


def _rate_matrix(E: np.ndarray, A: np.ndarray, C: np.ndarray) -> np.ndarray:
    return np.linalg.pinv(E) @ C @ A.T @ np.linalg.pinv(A @ C @ A.T)


def integrate_end_point(subspace: SynergySubspace, geometry: HandGeometry, extent_m, offset_m=None,
                        e_start=None, duration_s: float = 1.0, dt_s: float = 1e-3,
                        transfer: Callable[[np.ndarray], np.ndarray] | None = None,
                        return_path: bool = False):
    """Close the hand onto a virtual object: Euler-integrate Eq. 7 from `e_start` for `duration_s`.

    Args:
        subspace: gives Ê and θ0 = q0 (θ = Ê e + q0).
        geometry: the hand's contact model (joint order must match the subspace's).
        extent_m, offset_m: the object, see `virtual_object_contacts`.
        e_start: (n_e,) synergy values to start from; None = the projection of the open posture.
        duration_s: how long the virtual object takes to close; dt_s: the Euler step (1 ms).
        transfer: optional A_m(θ) for a posture-dependent motion transfer; default the constant one.
        return_path: also return the times (n_steps + 1,) and synergy values (n_steps + 1, n_e).

    Returns:
        The end point e (n_e,), or `(e, t, path)` with `return_path`.
    """
    if subspace.n_joints != len(geometry.joint_names):
        raise ValueError(f"geometry: {len(geometry.joint_names)} joints, subspace has {subspace.n_joints}")
    if subspace.joint_names is not None and tuple(subspace.joint_names) != geometry.joint_names:
        raise ValueError(f"geometry: joint order {geometry.joint_names} differs from the subspace's "
                         f"{subspace.joint_names}")
    duration_s = check_positive(duration_s, "duration_s")
    dt_s = check_positive(dt_s, "dt_s")
    e = subspace.project(geometry.theta_open) if e_start is None else as_array(e_start, "e_start", ndim=1)
    check_shape(e, "e_start", (subspace.n_components,))
    target = virtual_object_contacts(extent_m, geometry, offset_m)
    theta = subspace.reconstruct(e)
    p_dot = (target - geometry.contact_coordinates(theta)) / duration_s
    n_steps = max(1, int(round(duration_s / dt_s)))
    dt_s = duration_s / n_steps          # whole steps that end exactly at duration_s
    C = np.diag(geometry.compliance)
    M = _rate_matrix(subspace.E, geometry.transfer_m_per_rad, C)
    path = [e.copy()] if return_path else None
    e = e.copy()
    for _ in range(n_steps):
        if transfer is not None:
            M = _rate_matrix(subspace.E, as_array(transfer(subspace.reconstruct(e)), "transfer(theta)"), C)
        e += dt_s * (M @ p_dot)
        if return_path:
            path.append(e.copy())
    if return_path:
        return e, np.arange(n_steps + 1) * dt_s, np.asarray(path)
    return e
