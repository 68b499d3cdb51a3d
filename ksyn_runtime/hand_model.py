"""The INSPIRE RH56 hand as data: joints, limits, speeds, grasp types, closure kinematics, compliance.

Everything the simulated hand, the demonstration generator and the real-hand driver must agree on
about the hand, in SI units (radians, metres, seconds, newtons, amperes). Pure numpy, no I/O.

Joints and limits (``../shared/inspire-protocol.md`` §2.2, the manual's physical ranges): the four
fingers span 19°..176.7°, the thumb bend −13°..53.6°, the thumb rotation 90°..165°. The vendor's
0..1000 angle units map linearly onto these ranges with **1000 = open = the upper limit**
(``rad_from_raw`` / ``raw_from_rad``). At speed 1000 a full unloaded stroke takes about 0.8 s
(``FULL_STROKE_S``), hence the maximum joint speeds ``MAX_SPEED_RAD_S = RANGE_RAD / FULL_STROKE_S``.

Closure kinematics (a documented model, not the vendor's): each closing digit (four fingers, thumb
bend) is lumped into one effective link of length ``LINK_LENGTH_M`` whose angle is the digit's
normalised closure ``s`` (0 open .. 1 closed) times 90°; the real linkage couples the phalanges, so
only the fingertip matters here. The object sits centred on the grasp midplane between the finger
side and the thumb side. A digit's tip lies at the distance

    d(s) = BASE_OFFSET_M − LINK_LENGTH_M · sin(π s / 2)

from that midplane, so it touches an object of width ``w`` when d(s) = w / 2
(``contact_posture``). ``lever_m`` is |∂d/∂θ|, the fingertip's travel per radian of joint motion
(the Jacobian J of the contact), used both to turn a fingertip force into a joint torque (τ = J f)
and a joint deflection into an indentation (δ = J Δq).

Compliance and force (the paper's soft synergies, Eq. 4: Δq = E Δe, Δq = Δq_ref − C_h Δτ): a digit
pressed into an object of contact stiffness k (N/m) sees the joint compliance ``C_H_RAD_PER_NM`` in
series with the object's, seen through the lever J, so its normal force grows with the commanded
closure beyond contact Δq_ref as f = Δq_ref / (C_h J + 1 / (k J)) (the sim plugin's hand evaluates it
with ``ksyn_runtime.synergy.compliance.internal_force_map``).
The motor current is ``FREE_CURRENT_A`` while the actuator moves plus ``CURRENT_PER_NEWTON_A`` per
newton of fingertip force (a constant mechanical advantage is assumed), up to ``STALL_CURRENT_A``.
"""

from __future__ import annotations

import numpy as np

from ksyn_runtime.messages import INSPIRE_JOINTS

JOINT_NAMES: tuple[str, ...] = INSPIRE_JOINTS
N_JOINTS = len(JOINT_NAMES)
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINT_NAMES)}

#: Vendor angle units: 0 = closed (lower limit), 1000 = open (upper limit).
RAW_MAX = 1000

LOWER_DEG = np.array([19.0, 19.0, 19.0, 19.0, -13.0, 90.0])
UPPER_DEG = np.array([176.7, 176.7, 176.7, 176.7, 53.6, 165.0])
LOWER_RAD = np.deg2rad(LOWER_DEG)
UPPER_RAD = np.deg2rad(UPPER_DEG)
RANGE_RAD = UPPER_RAD - LOWER_RAD

#: Fully open hand (vendor 1000 on every actuator): every joint at its upper limit.
OPEN_POSTURE_RAD = UPPER_RAD.copy()

#: Seconds for a full unloaded stroke at speed 1000 (inspire-protocol.md §2.2, SPEED_SET).
FULL_STROKE_S = 0.8
#: Maximum joint speeds, rad/s: the full range in ``FULL_STROKE_S``.
MAX_SPEED_RAD_S = RANGE_RAD / FULL_STROKE_S
#: Time constant of the first-order actuator model (the position loop's lag), seconds. Chosen so a
#: step settles (5 τ) well inside the rate-limited stroke time; not a vendor figure.
ACTUATOR_TAU_S = 0.03

#: Joints that close onto an object (thumb rotation only orients the thumb).
CLOSING_JOINTS: tuple[str, ...] = ("little", "ring", "middle", "index", "thumb_bend")
CLOSING_MASK = np.array([name in CLOSING_JOINTS for name in JOINT_NAMES])

#: Digits each grasp type brings into contact with the object.
GRASP_FINGERS: dict[str, tuple[str, ...]] = {
    "power": ("little", "ring", "middle", "index", "thumb_bend"),
    "tripod": ("middle", "index", "thumb_bend"),
    "precision": ("index", "thumb_bend"),
}
GRASP_TYPES: tuple[str, ...] = tuple(GRASP_FINGERS)

#: Thumb rotation per grasp type (opposition), radians: across the palm for pinches, less for power.
THUMB_ROTATION_RAD: dict[str, float] = {
    "power": float(np.deg2rad(120.0)),
    "tripod": float(np.deg2rad(100.0)),
    "precision": float(np.deg2rad(95.0)),
}
#: Unengaged fingers curl this much closure beyond the engaged digits' mean, to clear the object.
UNENGAGED_EXTRA_CLOSURE = 0.35
#: How far past the contact posture a demonstrator (and a grasp plan) closes the engaged digits,
#: radians: enough for every digit to reach the grasp's current threshold on soft objects too, so
#: the grasp ends on current (as in the paper), not at the end of the plan.
GRASP_SQUEEZE_RAD = 0.4

# ---- closure kinematics (see the module docstring) ----
#: Effective link length per joint, metres (thumb rotation: 0, it never touches).
LINK_LENGTH_M = np.array([0.070, 0.080, 0.085, 0.085, 0.070, 0.0])
#: Distance of each digit's open fingertip from the grasp midplane, metres.
BASE_OFFSET_M = np.array([0.065, 0.065, 0.065, 0.065, 0.065, 0.0])
#: Largest object width the open hand fits around, metres.
MAX_WIDTH_M = float(2 * BASE_OFFSET_M[CLOSING_MASK].min())

# ---- compliance and motor model ----
#: Joint compliance C_h (diagonal), rad per N·m: 2.38 N at a 4.4 cm lever deflects a finger by
#: about 3°. Chosen, not measured: small enough that the paper's largest force rise is within reach
#: of Eq. 4 (see the sim plugin's hand calibration), soft enough that objects' stiffness still matters.
C_H_RAD_PER_NM = np.full(N_JOINTS, 0.5)
#: Motor current while the actuator moves unloaded, amperes.
FREE_CURRENT_A = np.full(N_JOINTS, 0.05)
#: Motor current per newton of fingertip normal force, amperes per newton.
CURRENT_PER_NEWTON_A = np.full(N_JOINTS, 0.10)
#: Stall current (the actuator cannot push harder), amperes; the vendor's protection is 1.5 A.
STALL_CURRENT_A = np.full(N_JOINTS, 1.2)
#: Largest fingertip force the actuator can produce, newtons (at stall current, not moving).
MAX_FORCE_N = STALL_CURRENT_A / CURRENT_PER_NEWTON_A
#: The paper's grasp force (Sec. IV: "modulated from 2.38 N"), which the default current
#: threshold corresponds to: the grasp stops on current, and this is where.
GRASP_FORCE_N = 2.38


def _posture(theta: np.ndarray, name: str = "theta") -> np.ndarray:
    theta = np.asarray(theta, dtype=float)
    if theta.shape[-1:] != (N_JOINTS,):
        raise ValueError(f"{name} must have shape (..., {N_JOINTS}) in {JOINT_NAMES} order, got {theta.shape}")
    if not np.all(np.isfinite(theta)):
        raise ValueError(f"{name} holds NaN or inf: {theta}")
    return theta


def rad_from_raw(raw: np.ndarray) -> np.ndarray:
    """Joint angles in radians from vendor angle units (0..1000, 1000 = open = upper limit).

    ``raw``: array-like, shape (..., 6). Values are not clamped.
    """
    raw = np.asarray(raw, dtype=float)
    return LOWER_RAD + raw / RAW_MAX * RANGE_RAD


def raw_from_rad(theta: np.ndarray) -> np.ndarray:
    """Vendor angle units (float, 0..1000 inside the limits) from joint angles in radians."""
    return (_posture(theta) - LOWER_RAD) / RANGE_RAD * RAW_MAX


def clamp_posture(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Clamp ``theta`` (shape (..., 6), radians) to the joint limits.

    Returns the clamped posture and a boolean mask of the entries that were changed, so callers can
    log what they clamped.
    """
    theta = _posture(theta)
    clamped = np.clip(theta, LOWER_RAD, UPPER_RAD)
    return clamped, clamped != theta


def closure_from_rad(theta: np.ndarray) -> np.ndarray:
    """Normalised closure per joint, 0 at the upper (open) limit, 1 at the lower (closed) one."""
    return (UPPER_RAD - _posture(theta)) / RANGE_RAD


def rad_from_closure(closure: np.ndarray) -> np.ndarray:
    """Joint angles (radians) from normalised closure (0 open .. 1 closed), shape (..., 6)."""
    return UPPER_RAD - np.asarray(closure, dtype=float) * RANGE_RAD


def tip_distance_m(theta: np.ndarray) -> np.ndarray:
    """Distance of each digit's tip from the grasp midplane, metres, shape (..., 6).

    d(s) = BASE_OFFSET_M − LINK_LENGTH_M · sin(π s / 2); negative once a tip passes the midplane.
    Thumb rotation never touches: its entry is +inf.
    """
    s = closure_from_rad(theta)
    d = BASE_OFFSET_M - LINK_LENGTH_M * np.sin(0.5 * np.pi * s)
    return np.where(CLOSING_MASK, d, np.inf)


def lever_m(theta: np.ndarray) -> np.ndarray:
    """|∂d/∂θ|: fingertip travel towards the midplane per radian of closing, metres per radian.

    The contact Jacobian J of each digit at ``theta`` (0 for thumb rotation).
    """
    s = closure_from_rad(theta)
    j = LINK_LENGTH_M * 0.5 * np.pi * np.cos(0.5 * np.pi * s) / RANGE_RAD
    return np.where(CLOSING_MASK, j, 0.0)


def _check_grasp(grasp: str) -> tuple[str, ...]:
    try:
        return GRASP_FINGERS[grasp]
    except KeyError:
        raise ValueError(f"unknown grasp type {grasp!r}; known: {', '.join(GRASP_TYPES)}") from None


def engaged_mask(grasp: str) -> np.ndarray:
    """Boolean mask (6,) of the digits ``grasp`` brings into contact."""
    fingers = _check_grasp(grasp)
    return np.array([name in fingers for name in JOINT_NAMES])


def contact_closure(width_m: float) -> np.ndarray:
    """Closure (6,) at which each closing digit's tip touches an object of ``width_m``.

    Solves d(s) = width / 2; 0 when the object is as wide as the open hand or wider, 1 when it is
    too thin to be reached. Thumb rotation: 0.
    """
    half = float(width_m) / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(LINK_LENGTH_M > 0, (BASE_OFFSET_M - half) / LINK_LENGTH_M, 0.0)
    s = 2 / np.pi * np.arcsin(np.clip(ratio, 0.0, 1.0))
    return np.where(CLOSING_MASK, s, 0.0)


def contact_posture(width_m: float, grasp: str) -> np.ndarray:
    """The posture (6,) radians at which the engaged digits of ``grasp`` touch an object of width ``width_m``.

    Engaged digits sit at their contact closure (``contact_closure``); unengaged fingers curl
    ``UNENGAGED_EXTRA_CLOSURE`` beyond the engaged digits' mean closure, clear of the object; the
    thumb rotation takes ``THUMB_ROTATION_RAD[grasp]``. ``width_m`` is the object's grasp width
    (the side the hand closes around), metres, 0 ≤ width.
    """
    engaged = engaged_mask(grasp)
    if not np.isfinite(width_m) or width_m < 0:
        raise ValueError(f"object width must be a finite number of metres ≥ 0, got {width_m!r}")
    s = contact_closure(width_m)
    tucked = min(1.0, float(s[engaged].mean()) + UNENGAGED_EXTRA_CLOSURE)
    closure = np.where(engaged, s, np.where(CLOSING_MASK, tucked, 0.0))
    theta = rad_from_closure(closure)
    theta[JOINT_INDEX["thumb_rotation"]] = THUMB_ROTATION_RAD[grasp]
    return theta


def grasp_posture(width_m: float, grasp: str, squeeze_rad: float = GRASP_SQUEEZE_RAD) -> np.ndarray:
    """The commanded end posture (6,) radians of a grasp: the contact posture closed further.

    The engaged digits close ``squeeze_rad`` beyond ``contact_posture`` (clamped to the joint
    limits); the hand, blocked by the object, stops there on its current threshold. This is the
    posture a demonstration of ``grasp`` on an object of ``width_m`` ends at.
    """
    theta = contact_posture(width_m, grasp)
    theta = np.where(engaged_mask(grasp) & CLOSING_MASK, theta - float(squeeze_rad), theta)
    return np.clip(theta, LOWER_RAD, UPPER_RAD)


def closing_oriented(E: np.ndarray) -> np.ndarray:
    """``E`` (6, n_synergies) with each column's sign chosen so that increasing e closes the hand.

    PCA leaves the sign of a synergy arbitrary. The paper's via-points (e.g. the bulb's e_m1
    −0.19 → −0.05, e_m2 0.21 → 0.37) press harder as e grows, so a column whose entries over the
    closing joints sum to more than zero (θ grows = opens) is negated.
    """
    E = np.array(E, dtype=float)
    if E.ndim != 2 or E.shape[0] != N_JOINTS:
        raise ValueError(f"E must have shape ({N_JOINTS}, n_synergies), got {E.shape}")
    sign = np.where(E[CLOSING_MASK].sum(axis=0) > 0, -1.0, 1.0)
    return E * sign


def current_from_force(force_n: np.ndarray, moving: np.ndarray | bool = False) -> np.ndarray:
    """Motor current (A, shape (6,)) for fingertip forces ``force_n`` (N), capped at the stall current."""
    force = np.maximum(np.asarray(force_n, dtype=float), 0.0)
    current = CURRENT_PER_NEWTON_A * force + np.where(moving, FREE_CURRENT_A, 0.0)
    return np.minimum(current, STALL_CURRENT_A)


def force_from_current(current_a: np.ndarray, moving: np.ndarray | bool = False) -> np.ndarray:
    """Fingertip force (N) that a motor current (A) corresponds to; the inverse of ``current_from_force``."""
    current = np.asarray(current_a, dtype=float) - np.where(moving, FREE_CURRENT_A, 0.0)
    return np.maximum(current, 0.0) / CURRENT_PER_NEWTON_A


#: Default current threshold per joint for the grasp stop (amperes, while moving): the current of a
#: moving digit pressing with ``GRASP_FORCE_N``.
GRASP_CURRENT_THRESHOLD_A = current_from_force(np.full(N_JOINTS, GRASP_FORCE_N), moving=True)
