"""How a person's hand is retargeted onto the INSPIRE hand (vector retargeting, `ksyn teach`).

The figures are those of dex-retargeting's `inspire_hand_right.yml` teleoperation setup (AnyTeleop,
Qin et al.; MIT): five vectors from the palm base to the thumb, index, middle, ring and pinky tips,
human keypoints 0 -> 4, 8, 12, 16, 20, a person's hand scaled by 1.15, Huber delta 0.02 m, norm
delta 4e-3, low-pass alpha 0.2, the six actuated URDF joints optimised (the others are mimic
joints). The URDF is the spec's (`SPEC.urdf`, the shipped `third_party/inspire_hand` description).

The second setup is dex-retargeting's `inspire_hand_right_dexpilot.yml` (`method: dexpilot`): the
same joints, wrist link `base`, the five tips, scaling 1.15, low-pass alpha 0.2, and the DexPilot
optimiser's own defaults (Huber delta 0.03 m, norm delta 4e-3, projection 0.03 / 0.05 m, eta1
1e-4, eta2 0.03; the yml sets none of them and dex-retargeting passes only the projection distances).

Joint map: the URDF counts each joint from 0 = open (straight fingers, thumb not rotated) to its
upper limit = closed; the hand's own angles count the other way (open at the upper limit). Each
spec joint's closure s in [0, 1] corresponds to the URDF angle s * upper.
"""

from __future__ import annotations

from ksyn_runtime.teleop.config import VectorRetargetConfig, dexpilot_vectors

#: URDF joint per hand joint and its closed angle (the URDF's upper limit), radians.
_URDF_JOINTS: dict[str, tuple[str, float]] = {
    "little": ("pinky_proximal_joint", 1.47),
    "ring": ("ring_proximal_joint", 1.47),
    "middle": ("middle_proximal_joint", 1.47),
    "index": ("index_proximal_joint", 1.47),
    "thumb_bend": ("thumb_proximal_pitch_joint", 0.6),
    "thumb_rotation": ("thumb_proximal_yaw_joint", 1.308),
}


_TARGET_JOINTS = ("pinky_proximal_joint", "ring_proximal_joint", "middle_proximal_joint", "index_proximal_joint",
                  "thumb_proximal_pitch_joint", "thumb_proximal_yaw_joint")
_TIPS = ("thumb_tip", "index_tip", "middle_tip", "ring_tip", "pinky_tip")


def make_config() -> VectorRetargetConfig:
    """The INSPIRE right hand's vector retargeting setup (see the module docstring)."""
    return VectorRetargetConfig(
        hand="inspire",
        description="dex-retargeting inspire_hand_right (vector): base -> five fingertips, scaling 1.15",
        target_joints=_TARGET_JOINTS,
        origin_links=("base", "base", "base", "base", "base"),
        task_links=_TIPS,
        human_indices=((0, 0, 0, 0, 0), (4, 8, 12, 16, 20)),
        scaling=1.15, huber_delta=0.02, norm_delta=4e-3, low_pass_alpha=0.2, side="right",
        joint_map={name: (joint, 0.0, closed) for name, (joint, closed) in _URDF_JOINTS.items()},
    )


def make_dexpilot_config() -> VectorRetargetConfig:
    """The INSPIRE right hand's DexPilot setup (see the module docstring)."""
    return VectorRetargetConfig(
        hand="inspire", method="dexpilot",
        description="dex-retargeting inspire_hand_right_dexpilot: tip-to-tip and base -> tip vectors, "
                    "pinch projection, scaling 1.15",
        target_joints=_TARGET_JOINTS, **dexpilot_vectors("base", _TIPS),
        scaling=1.15, huber_delta=0.03, norm_delta=4e-3, low_pass_alpha=0.2, side="right",
        project_dist=0.03, escape_dist=0.05, eta1=1e-4, eta2=3e-2,
        joint_map={name: (joint, 0.0, closed) for name, (joint, closed) in _URDF_JOINTS.items()},
    )
