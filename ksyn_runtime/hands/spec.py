"""A hand as data: joints, limits, speeds, grasp types, closure kinematics, compliance and currents.

A hand plugin publishes one `HandSpec` per hand it knows through the `ksyn_hands` hook; the core
(goal checks, the goal tracker, demonstrations, training, Eq. 7 mapping) and the simulated hand only
ever read a spec, so a new hand is a new spec and not a change to the core. SI units throughout
(radians, metres, seconds, newtons, amperes); vendor units stay in the plugin's driver. Pure numpy.

Closure. Each joint has a closing direction `closing_sign` (-1: closing lowers the angle, +1:
closing raises it, 0: the joint does not close onto an object, e.g. a thumb rotation). Its
normalised closure s is 0 at the open-side limit and 1 at the closed-side limit (for a joint with
sign 0 the upper limit counts as the open side).

Closure kinematics (a documented model, not a vendor's): each closing joint is lumped into one
effective link of length `link_length_m` whose angle is s times 90 degrees; its fingertip lies at

    d(s) = base_offset_m - link_length_m * sin(pi s / 2)

from the grasp midplane, so it touches an object of width w (centred on the midplane) when
d(s) = w / 2 (`contact_posture`). `lever_m` is |dd/dtheta|, the contact Jacobian J of the digit: it
turns a fingertip force into a joint torque (tau = J f) and a joint deflection into an indentation.

Compliance and current: the joint compliance `compliance_rad_per_nm` (C_h of Eq. 4), and a motor
current of `free_current_a` while moving plus `current_per_newton_a` per newton of fingertip
force, up to `stall_current_a`. `grasp_force_n` is the force the default grasp current threshold
corresponds to (the paper's 2.38 N for the INSPIRE hand).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ksyn_runtime.synergy.mapping import HandGeometry

#: Bounds on what a spec may hold (a spec can come from a model file's metadata).
MAX_JOINTS = 64
MAX_NAME_LEN = 64
#: Most grasp types, finger groups or URDF joint mappings a spec may name.
MAX_GROUPS = 64

_ARRAY_FIELDS: tuple[str, ...] = (
    "lower_rad", "upper_rad", "max_speed_rad_s", "open_posture_rad", "closing_sign", "link_length_m",
    "base_offset_m", "compliance_rad_per_nm", "free_current_a", "current_per_newton_a", "stall_current_a",
)


def _vector(value: Any, n: int, name: str, hand: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"hand spec {hand!r}: {name} must be {n} finite numbers, got {value!r}")
    arr = arr.copy()
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, kw_only=True, eq=False)
class HandSpec:
    """One hand, as every part of ksyn needs to know it (see the module docstring).

    Vectors are per joint, in `joint_names` order; a scalar given for a vector field is broadcast.
    `grasp_fingers` maps a grasp type to the joints that touch the object, `grasp_preshape_rad` a
    grasp type to fixed values of non-closing joints (e.g. thumb opposition), `finger_groups` names
    groups of joints for prioritized manipulation (Eq. 3). `urdf` is the absolute path of the robot
    description the plugin ships (or None), `urdf_joints` maps spec joints to URDF joint names.
    `contact_direction` (n, 3) is the unit vector from the grasp axis towards each digit in the hand
    frame (x across the palm); None = +x for every joint.
    """

    name: str
    joint_names: tuple[str, ...]
    description: str = ""
    lower_rad: np.ndarray
    upper_rad: np.ndarray
    max_speed_rad_s: np.ndarray
    open_posture_rad: np.ndarray
    closing_sign: np.ndarray
    grasp_fingers: Mapping[str, tuple[str, ...]]
    grasp_preshape_rad: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    finger_groups: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    link_length_m: np.ndarray
    base_offset_m: np.ndarray
    compliance_rad_per_nm: Any = 0.5
    free_current_a: Any = 0.05
    current_per_newton_a: Any = 0.10
    stall_current_a: Any = 1.2
    grasp_force_n: float = 2.38
    actuator_tau_s: float = 0.03
    unengaged_extra_closure: float = 0.35
    grasp_squeeze_rad: float = 0.4
    contact_direction: Any = None
    urdf: str | None = None
    urdf_joints: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        name = str(self.name)
        if not name or len(name) > MAX_NAME_LEN:
            raise ValueError(f"hand spec: name must be 1..{MAX_NAME_LEN} characters, got {self.name!r}")
        joints = tuple(str(j) for j in self.joint_names)
        if not 1 <= len(joints) <= MAX_JOINTS or len(set(joints)) != len(joints):
            raise ValueError(f"hand spec {name!r}: joint_names must be 1..{MAX_JOINTS} unique names, got {joints}")
        if any(not 1 <= len(j) <= MAX_NAME_LEN for j in joints):
            raise ValueError(f"hand spec {name!r}: joint names must be 1..{MAX_NAME_LEN} characters")
        for group in ("grasp_fingers", "grasp_preshape_rad", "finger_groups", "urdf_joints"):
            if len(getattr(self, group) or ()) > MAX_GROUPS:
                raise ValueError(f"hand spec {name!r}: {group} may name at most {MAX_GROUPS} entries")
        n = len(joints)
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "joint_names", joints)
        for f in _ARRAY_FIELDS:
            object.__setattr__(self, f, _vector(getattr(self, f), n, f, name))
        if np.any(self.lower_rad >= self.upper_rad):
            raise ValueError(f"hand spec {name!r}: lower_rad must be below upper_rad for every joint")
        if np.any(self.max_speed_rad_s <= 0):
            raise ValueError(f"hand spec {name!r}: max_speed_rad_s must be > 0")
        if not set(np.unique(self.closing_sign)) <= {-1.0, 0.0, 1.0}:
            raise ValueError(f"hand spec {name!r}: closing_sign must hold -1, 0 or +1 per joint")
        if np.any(self.open_posture_rad < self.lower_rad) or np.any(self.open_posture_rad > self.upper_rad):
            raise ValueError(f"hand spec {name!r}: open_posture_rad must lie inside the joint limits")
        for f in ("compliance_rad_per_nm", "current_per_newton_a", "stall_current_a"):
            if np.any(getattr(self, f) <= 0):
                raise ValueError(f"hand spec {name!r}: {f} must be > 0")
        if np.any(self.link_length_m < 0) or np.any(self.base_offset_m < 0):
            raise ValueError(f"hand spec {name!r}: link_length_m and base_offset_m must be >= 0")
        known = set(joints)

        def joint_tuple(group: str, values: Any) -> tuple[str, ...]:
            out = tuple(str(v) for v in values)
            bad = [v for v in out if v not in known]
            if bad or not out:
                raise ValueError(f"hand spec {name!r}: {group} names unknown joints {bad or '(none)'}")
            return out

        if not self.grasp_fingers:
            raise ValueError(f"hand spec {name!r}: grasp_fingers needs at least one grasp type")
        fingers = {str(g): joint_tuple(f"grasp_fingers[{g!r}]", v) for g, v in self.grasp_fingers.items()}
        for g, v in fingers.items():
            if not any(self.closing_sign[self.joint_index(j)] != 0 for j in v):
                raise ValueError(f"hand spec {name!r}: grasp {g!r} engages no closing joint")
        preshape = {}
        for g, values in dict(self.grasp_preshape_rad).items():
            if g not in fingers:
                raise ValueError(f"hand spec {name!r}: grasp_preshape_rad names unknown grasp {g!r}")
            joint_tuple(f"grasp_preshape_rad[{g!r}]", values)
            preshape[str(g)] = {str(j): float(v) for j, v in values.items()}
        groups = {str(g): joint_tuple(f"finger_groups[{g!r}]", v) for g, v in dict(self.finger_groups).items()}
        object.__setattr__(self, "grasp_fingers", fingers)
        object.__setattr__(self, "grasp_preshape_rad", preshape)
        object.__setattr__(self, "finger_groups", groups)
        object.__setattr__(self, "urdf_joints", {str(k): str(v) for k, v in dict(self.urdf_joints).items()})
        for f in ("grasp_force_n", "actuator_tau_s", "grasp_squeeze_rad"):
            value = float(getattr(self, f))
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"hand spec {name!r}: {f} must be a number > 0, got {getattr(self, f)!r}")
            object.__setattr__(self, f, value)
        object.__setattr__(self, "unengaged_extra_closure", float(self.unengaged_extra_closure))
        if self.contact_direction is None:
            u = np.tile([1.0, 0.0, 0.0], (n, 1))
        else:
            u = np.asarray(self.contact_direction, dtype=float)
            if u.shape != (n, 3) or not np.all(np.isfinite(u)) or np.any(np.linalg.norm(u, axis=1) == 0):
                raise ValueError(f"hand spec {name!r}: contact_direction must be {n} non-zero 3-vectors")
            u = u / np.linalg.norm(u, axis=1, keepdims=True)
        u.flags.writeable = False
        object.__setattr__(self, "contact_direction", u)

    # ---- joints ---------------------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def joint_index(self, name: str) -> int:
        """Index of joint `name`; ValueError lists the joints (with a suggestion)."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            hint = difflib.get_close_matches(name, self.joint_names, n=1)
            more = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise ValueError(f"hand {self.name!r} has no joint {name!r}{more}; joints: "
                             f"{', '.join(self.joint_names)}") from None

    @property
    def range_rad(self) -> np.ndarray:
        return self.upper_rad - self.lower_rad

    @property
    def closing_mask(self) -> np.ndarray:
        """Joints that close onto an object."""
        return self.closing_sign != 0

    @property
    def grasp_types(self) -> tuple[str, ...]:
        return tuple(self.grasp_fingers)

    def check_posture(self, theta: Any, name: str = "theta") -> np.ndarray:
        """`theta` as a float array of shape (..., n) in joint order; ValueError otherwise."""
        theta = np.asarray(theta, dtype=float)
        if theta.shape[-1:] != (self.n_joints,):
            raise ValueError(f"{name} must have shape (..., {self.n_joints}) in the order "
                             f"{', '.join(self.joint_names)}, got {theta.shape}")
        if not np.all(np.isfinite(theta)):
            raise ValueError(f"{name} holds NaN or inf: {theta}")
        return theta

    def clamp(self, theta: Any) -> tuple[np.ndarray, np.ndarray]:
        """`theta` (..., n) clamped to the joint limits, and the mask of the entries changed."""
        theta = self.check_posture(theta)
        out = np.clip(theta, self.lower_rad, self.upper_rad)
        return out, out != theta

    # ---- closure kinematics ---------------------------------------------------------------------
    @property
    def _open_side(self) -> np.ndarray:
        return np.where(self.closing_sign > 0, self.lower_rad, self.upper_rad)

    @property
    def closure_direction(self) -> np.ndarray:
        """(n,) +1 or -1: the sign of dtheta that raises the closure (-1 for non-closing joints)."""
        return np.where(self.closing_sign > 0, 1.0, -1.0)

    @property
    def closed_limit_rad(self) -> np.ndarray:
        """(n,) the closed-side joint limit."""
        return np.where(self.closing_sign > 0, self.upper_rad, self.lower_rad)

    def closure(self, theta: Any) -> np.ndarray:
        """Normalised closure per joint, 0 at the open-side limit, 1 at the closed-side limit."""
        return (self.check_posture(theta) - self._open_side) * self.closure_direction / self.range_rad

    def from_closure(self, s: Any) -> np.ndarray:
        """Joint angles (rad) from normalised closure, shape (..., n); the inverse of `closure`."""
        return self._open_side + np.asarray(s, dtype=float) * self.closure_direction * self.range_rad

    def tip_distance_m(self, theta: Any) -> np.ndarray:
        """Distance of each digit's tip from the grasp midplane (m); +inf for non-closing joints."""
        d = self.base_offset_m - self.link_length_m * np.sin(0.5 * np.pi * self.closure(theta))
        return np.where(self.closing_mask, d, np.inf)

    def lever_m(self, theta: Any) -> np.ndarray:
        """|dd/dtheta|, fingertip travel per radian (the contact Jacobian J); 0 for non-closing joints."""
        s = self.closure(theta)
        j = self.link_length_m * 0.5 * np.pi * np.cos(0.5 * np.pi * s) / self.range_rad
        return np.where(self.closing_mask, j, 0.0)

    @property
    def max_width_m(self) -> float:
        """Largest object width the open hand fits around, metres."""
        return float(2 * self.base_offset_m[self.closing_mask].min())

    def _fingers(self, grasp: str) -> tuple[str, ...]:
        try:
            return self.grasp_fingers[grasp]
        except KeyError:
            raise ValueError(f"unknown grasp type {grasp!r} for hand {self.name!r}; known: "
                             f"{', '.join(self.grasp_types)}") from None

    def engaged_mask(self, grasp: str) -> np.ndarray:
        """Boolean mask (n,) of the closing joints `grasp` brings into contact."""
        fingers = self._fingers(grasp)
        return np.array([j in fingers for j in self.joint_names]) & self.closing_mask

    def contact_closure(self, width_m: float) -> np.ndarray:
        """Closure (n,) at which each closing digit touches an object of `width_m` (0 if not closing)."""
        half = float(width_m) / 2
        link = self.link_length_m
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(link > 0, (self.base_offset_m - half) / np.where(link > 0, link, 1.0), 0.0)
        s = 2 / np.pi * np.arcsin(np.clip(ratio, 0.0, 1.0))
        return np.where(self.closing_mask, s, 0.0)

    def contact_posture(self, width_m: float, grasp: str) -> np.ndarray:
        """The posture (n,) rad at which the digits `grasp` engages touch an object of `width_m`.

        Engaged digits sit at their contact closure; the other closing digits curl
        `unengaged_extra_closure` beyond the engaged ones' mean closure, clear of the object; the
        joints of `grasp_preshape_rad[grasp]` take their values, the other non-closing joints
        their open posture.
        """
        engaged = self.engaged_mask(grasp)
        if not (math.isfinite(width_m) and width_m >= 0):
            raise ValueError(f"object width must be a finite number of metres >= 0, got {width_m!r}")
        s = self.contact_closure(width_m)
        tucked = min(1.0, float(s[engaged].mean()) + self.unengaged_extra_closure)
        closure = np.where(engaged, s, np.where(self.closing_mask, tucked, 0.0))
        theta = np.where(self.closing_mask, self.from_closure(closure), self.open_posture_rad)
        for joint, value in self.grasp_preshape_rad.get(grasp, {}).items():
            theta[self.joint_index(joint)] = value
        return theta

    def grasp_posture(self, width_m: float, grasp: str, squeeze_rad: float | None = None) -> np.ndarray:
        """The commanded end posture (n,) of a grasp: the engaged digits closed past contact.

        They close `squeeze_rad` (default `grasp_squeeze_rad`) beyond `contact_posture`, clamped to
        the limits; the hand, blocked by the object, stops there on its current threshold.
        """
        squeeze = self.grasp_squeeze_rad if squeeze_rad is None else float(squeeze_rad)
        theta = self.contact_posture(width_m, grasp)
        theta = theta + np.where(self.engaged_mask(grasp), self.closure_direction * squeeze, 0.0)
        return np.clip(theta, self.lower_rad, self.upper_rad)

    def closing_oriented(self, E: Any) -> np.ndarray:
        """`E` (n, n_synergies) with each column's sign chosen so that increasing e closes the hand.

        PCA leaves a synergy's sign arbitrary; the paper's via-points press harder as e grows, so a
        column whose closing-direction components sum to less than zero is negated.
        """
        E = np.array(E, dtype=float)
        if E.ndim != 2 or E.shape[0] != self.n_joints:
            raise ValueError(f"E must have shape ({self.n_joints}, n_synergies), got {E.shape}")
        toward = (E * self.closing_sign[:, None]).sum(axis=0)
        return E * np.where(toward < 0, -1.0, 1.0)

    # ---- forces and currents --------------------------------------------------------------------
    def current_from_force(self, force_n: Any, moving: Any = False) -> np.ndarray:
        """Motor current (A, (n,)) for fingertip forces `force_n` (N), capped at the stall current."""
        force = np.maximum(np.asarray(force_n, dtype=float), 0.0)
        current = self.current_per_newton_a * force + np.where(moving, self.free_current_a, 0.0)
        return np.minimum(current, self.stall_current_a)

    def force_from_current(self, current_a: Any, moving: Any = False) -> np.ndarray:
        """Fingertip force (N) a motor current (A) corresponds to; the inverse of `current_from_force`."""
        current = np.asarray(current_a, dtype=float) - np.where(moving, self.free_current_a, 0.0)
        return np.maximum(current, 0.0) / self.current_per_newton_a

    @property
    def grasp_current_threshold_a(self) -> np.ndarray:
        """Default grasp stop per joint (A): the current of a moving digit pressing with `grasp_force_n`."""
        return self.current_from_force(np.full(self.n_joints, self.grasp_force_n), moving=True)

    @property
    def max_force_n(self) -> np.ndarray:
        """Largest fingertip force per joint (N): the stall current, not moving."""
        return self.stall_current_a / self.current_per_newton_a

    # ---- Eq. 7 ----------------------------------------------------------------------------------
    def geometry(self) -> HandGeometry:
        """The hand's contact model for virtual-object mapping (Eq. 7), from the closure kinematics.

        Contact coordinates are the tip distances from the grasp axis: P_open = `base_offset_m` at
        the open posture, and A_m the tip's travel per radian there (the lever at the open-side
        limit, signed: closing moves the tip toward the axis). No pad: the spec's contact model
        touches at d = w / 2. Non-closing joints get A_m = 0 (the pseudo-inverse leaves them alone).
        """
        from ksyn_runtime.synergy.mapping import HandGeometry

        theta_open = self.open_posture_rad.copy()
        lever_open = self.link_length_m * 0.5 * np.pi / self.range_rad
        transfer = np.where(self.closing_mask, -self.closing_sign * lever_open, 0.0)
        p_open = self.base_offset_m - self.link_length_m * np.sin(0.5 * np.pi * self.closure(theta_open))
        return HandGeometry(joint_names=self.joint_names, theta_open=theta_open, open_distance_m=p_open,
                            transfer_m_per_rad=np.diag(transfer), directions=np.asarray(self.contact_direction),
                            compliance=np.asarray(self.compliance_rad_per_nm), pad_m=0.0)

    # ---- files ----------------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        """Plain JSON-able dict (kept in model files so a model knows the hand it was made for)."""
        out: dict[str, Any] = {"name": self.name, "joint_names": list(self.joint_names),
                               "description": self.description}
        for f in _ARRAY_FIELDS:
            out[f] = getattr(self, f).tolist()
        out["grasp_fingers"] = {g: list(v) for g, v in self.grasp_fingers.items()}
        out["grasp_preshape_rad"] = {g: dict(v) for g, v in self.grasp_preshape_rad.items()}
        out["finger_groups"] = {g: list(v) for g, v in self.finger_groups.items()}
        for f in ("grasp_force_n", "actuator_tau_s", "unengaged_extra_closure", "grasp_squeeze_rad"):
            out[f] = getattr(self, f)
        out["contact_direction"] = np.asarray(self.contact_direction).tolist()
        out["urdf_joints"] = dict(self.urdf_joints)
        return out

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> HandSpec:
        """The spec `to_json` wrote; ValueError names a missing or bad key. `urdf` is not stored."""
        if not isinstance(d, Mapping):
            raise ValueError(f"hand spec: expected a JSON object, got {type(d).__name__}")
        required = ("name", "joint_names", "lower_rad", "upper_rad", "max_speed_rad_s", "open_posture_rad",
                    "closing_sign", "grasp_fingers", "link_length_m", "base_offset_m")
        missing = [k for k in required if k not in d]
        if missing:
            raise ValueError(f"hand spec: missing keys {', '.join(missing)}")
        allowed = {f for f in cls.__dataclass_fields__ if f != "urdf"}
        unknown = sorted(set(d) - allowed)
        if unknown:
            raise ValueError(f"hand spec: unknown keys {', '.join(unknown)}")
        return cls(**dict(d))

    def same_hand(self, other: HandSpec) -> bool:
        """True when `other` describes the same joints, limits and closing directions."""
        return (self.joint_names == other.joint_names
                and np.allclose(self.lower_rad, other.lower_rad) and np.allclose(self.upper_rad, other.upper_rad)
                and np.array_equal(self.closing_sign, other.closing_sign))

