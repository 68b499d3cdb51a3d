"""The INSPIRE RH56 hand as data (`SPEC`, published through the `ksyn_hands` hook) and its vendor units.

Joints and limits (`../shared/inspire-protocol.md` section 2.2, the manual's physical ranges): the
four fingers span 19..176.7 degrees, the thumb bend -13..53.6, the thumb rotation 90..165. The
vendor's 0..1000 angle units map linearly onto these ranges with 1000 = open = the upper limit
(`rad_from_raw` / `raw_from_rad`): every closing joint closes by lowering its angle. At speed 1000
a full unloaded stroke takes about 0.8 s (`FULL_STROKE_S`), hence the maximum joint speeds.

Closure kinematics (see `ksyn_runtime.hands.spec`): each digit is one effective link of
`LINK_LENGTH_M`, its open fingertip 0.065 m from the grasp midplane (fingers from +x, the thumb from
-x). Compliance C_h = 0.5 rad/(N m) per joint: 2.38 N at a 4.4 cm lever deflects a finger by about
3 degrees; chosen, not measured (see `ksyn_sim.hand_calibration`). Motor current 0.05 A while moving
plus 0.10 A per newton, stall at 1.2 A (the vendor's protection is 1.5 A). The paper's grasp force
2.38 N (Sec. IV) is where the default current threshold stops a grasp.
"""

from __future__ import annotations

from importlib import resources

import numpy as np

from ksyn_runtime.hands.spec import HandSpec

#: Actuator order (inspire-protocol.md section 2): every 6-vector of this hand is in this order.
JOINT_NAMES: tuple[str, ...] = ("little", "ring", "middle", "index", "thumb_bend", "thumb_rotation")

#: Vendor angle units: 0 = closed (lower limit), 1000 = open (upper limit).
RAW_MAX = 1000
LOWER_RAD = np.deg2rad([19.0, 19.0, 19.0, 19.0, -13.0, 90.0])
UPPER_RAD = np.deg2rad([176.7, 176.7, 176.7, 176.7, 53.6, 165.0])
RANGE_RAD = UPPER_RAD - LOWER_RAD
#: Seconds for a full unloaded stroke at speed 1000 (inspire-protocol.md section 2.2, SPEED_SET).
FULL_STROKE_S = 0.8

#: The robot description shipped with this plugin (third_party/inspire_hand, MIT, see its README).
URDF_RESOURCE = ("third_party", "inspire_hand", "inspire_hand_right.urdf")


def urdf_path() -> str | None:
    """Absolute path of the shipped INSPIRE URDF (None if the package data is missing)."""
    ref = resources.files("ksyn_inspire").joinpath(*URDF_RESOURCE)
    return str(ref) if ref.is_file() else None


def make_spec() -> HandSpec:
    """The INSPIRE RH56 `HandSpec` (the module docstring gives the figures and their sources)."""
    return HandSpec(
        name="inspire",
        description="INSPIRE RH56: four fingers and a thumb (bend + rotation), one actuator each",
        joint_names=JOINT_NAMES,
        lower_rad=LOWER_RAD, upper_rad=UPPER_RAD,
        max_speed_rad_s=RANGE_RAD / FULL_STROKE_S,
        open_posture_rad=UPPER_RAD,
        closing_sign=[-1, -1, -1, -1, -1, 0],
        grasp_fingers={"power": ("little", "ring", "middle", "index", "thumb_bend"),
                       "tripod": ("middle", "index", "thumb_bend"),
                       "precision": ("index", "thumb_bend")},
        grasp_preshape_rad={"power": {"thumb_rotation": float(np.deg2rad(120.0))},
                            "tripod": {"thumb_rotation": float(np.deg2rad(100.0))},
                            "precision": {"thumb_rotation": float(np.deg2rad(95.0))}},
        finger_groups={"fingers": ("little", "ring", "middle", "index"),
                       "thumb": ("thumb_bend", "thumb_rotation")},
        link_length_m=[0.070, 0.080, 0.085, 0.085, 0.070, 0.0],
        base_offset_m=[0.065, 0.065, 0.065, 0.065, 0.065, 0.0],
        contact_direction=[[1, 0, 0]] * 4 + [[-1, 0, 0]] * 2,
        compliance_rad_per_nm=0.5, free_current_a=0.05, current_per_newton_a=0.10, stall_current_a=1.2,
        grasp_force_n=2.38, actuator_tau_s=0.03,
        unengaged_extra_closure=0.35, grasp_squeeze_rad=0.4,
        urdf=urdf_path(),
        urdf_joints={"little": "pinky_proximal_joint", "ring": "ring_proximal_joint",
                     "middle": "middle_proximal_joint", "index": "index_proximal_joint",
                     "thumb_bend": "thumb_proximal_pitch_joint", "thumb_rotation": "thumb_proximal_yaw_joint"},
    )


SPEC = make_spec()


def rad_from_raw(raw: np.ndarray) -> np.ndarray:
    """Joint angles (rad) from vendor angle units (0..1000, 1000 = open = upper limit), not clamped."""
    return LOWER_RAD + np.asarray(raw, dtype=float) / RAW_MAX * RANGE_RAD


def raw_from_rad(theta: np.ndarray) -> np.ndarray:
    """Vendor angle units (float, 0..1000 inside the limits) from joint angles (rad), shape (..., 6)."""
    return (SPEC.check_posture(theta) - LOWER_RAD) / RANGE_RAD * RAW_MAX
