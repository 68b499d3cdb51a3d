"""The facts of the simulated hand the MuJoCo cell needs, behind one small adapter.

The house issue moves the hand's facts into a `HandSpec` (`ksyn_runtime.hands.spec`, published by
`ksyn_inspire.spec.SPEC` with `urdf` and `urdf_joints`). Until that lands on main, this module reads
the same facts from `ksyn_runtime.hand_model` and the URDF from `../shared/models/inspire_hand`;
it is the only place of the plugin that knows which of the two exists.

`HandFacts` holds what the world and the hand backend use: joint names and limits (radians, the
spec's convention: the upper limit is open), speeds, the current model, the grasp current threshold,
the URDF and which URDF joint each actuated joint drives (mimic joints follow from the URDF).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: The INSPIRE joints' URDF names (dex-urdf `inspire_hand_right.urdf`).
INSPIRE_URDF_JOINTS: dict[str, str] = {
    "little": "pinky_proximal_joint", "ring": "ring_proximal_joint", "middle": "middle_proximal_joint",
    "index": "index_proximal_joint", "thumb_bend": "thumb_proximal_pitch_joint",
    "thumb_rotation": "thumb_proximal_yaw_joint",
}


@dataclass(frozen=True)
class HandFacts:
    """What the MuJoCo hand needs to know about the hand it simulates (SI units)."""

    name: str
    joint_names: tuple[str, ...]
    lower_rad: np.ndarray
    upper_rad: np.ndarray
    max_speed_rad_s: np.ndarray
    open_posture_rad: np.ndarray
    closing_mask: np.ndarray
    free_current_a: np.ndarray
    current_per_newton_a: np.ndarray
    stall_current_a: np.ndarray
    grasp_force_n: float
    compliance_rad_per_nm: np.ndarray
    urdf: str
    urdf_joints: dict[str, str]

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def grasp_current_threshold_a(self) -> np.ndarray:
        """The current of a moving digit pressing with the grasp force (0.288 A for the INSPIRE)."""
        return self.free_current_a + self.current_per_newton_a * self.grasp_force_n

    @property
    def max_force_n(self) -> np.ndarray:
        """The fingertip force at stall current, N (the actuator's rating)."""
        return self.stall_current_a / self.current_per_newton_a

    def current_from_force(self, force_n: np.ndarray, moving: np.ndarray) -> np.ndarray:
        """Motor current (A) for fingertip forces (N): free current while moving plus a current per newton."""
        f = np.maximum(np.asarray(force_n, float), 0.0)
        return np.minimum(self.current_per_newton_a * f + np.where(moving, self.free_current_a, 0.0),
                          self.stall_current_a)


def _shared_urdf() -> str:
    root = Path(os.environ.get("KSYN_SHARED", Path(__file__).resolve().parents[2].parent / "shared"))
    return str(root / "models" / "inspire_hand" / "inspire_hand_right.urdf")


def hand_facts(name: str = "inspire") -> HandFacts:
    """The facts of hand `name` (only "inspire" until the hand spec lands); ValueError for another."""
    try:
        from ksyn_runtime.hands.spec import HandSpec  # noqa: F401  (the house issue's spec, once landed)

        from ksyn_runtime.registry import default_registry

        spec = default_registry().hand_spec(name)
        return HandFacts(name=spec.name, joint_names=tuple(spec.joint_names), lower_rad=spec.lower_rad,
                         upper_rad=spec.upper_rad, max_speed_rad_s=spec.max_speed_rad_s,
                         open_posture_rad=spec.open_posture_rad, closing_mask=spec.closing_mask,
                         free_current_a=spec.free_current_a, current_per_newton_a=spec.current_per_newton_a,
                         stall_current_a=spec.stall_current_a, grasp_force_n=float(spec.grasp_force_n),
                         compliance_rad_per_nm=spec.compliance_rad_per_nm, urdf=str(spec.urdf),
                         urdf_joints=dict(spec.urdf_joints))
    except ImportError:
        pass
    if name != "inspire":
        raise ValueError(f"hand {name!r}: the MuJoCo cell knows only the inspire hand")
    from ksyn_runtime import hand_model as hm

    return HandFacts(name="inspire", joint_names=tuple(hm.JOINT_NAMES), lower_rad=hm.LOWER_RAD.copy(),
                     upper_rad=hm.UPPER_RAD.copy(), max_speed_rad_s=hm.MAX_SPEED_RAD_S.copy(),
                     open_posture_rad=hm.OPEN_POSTURE_RAD.copy(), closing_mask=hm.CLOSING_MASK.copy(),
                     free_current_a=hm.FREE_CURRENT_A.copy(), current_per_newton_a=hm.CURRENT_PER_NEWTON_A.copy(),
                     stall_current_a=hm.STALL_CURRENT_A.copy(), grasp_force_n=float(hm.GRASP_FORCE_N),
                     compliance_rad_per_nm=hm.C_H_RAD_PER_NM.copy(), urdf=_shared_urdf(),
                     urdf_joints=dict(INSPIRE_URDF_JOINTS))


def object_parts(name: str) -> tuple:
    """The render primitives (`Part`s) of catalogue object `name`: shapes, sizes, offsets, colours.

    They live in `ksyn_runtime.objects` on main and move to `ksyn_sim.shapes` with the house issue.
    """
    try:
        from ksyn_sim.shapes import object_parts as parts_of
    except ImportError:
        from ksyn_runtime.objects import OBJECTS

        return tuple(OBJECTS[name].parts)
    return tuple(parts_of(name))


def check_goal(goal, facts: HandFacts):
    """The hand goal checked and clamped (`ksyn_runtime.hand_goals.check_goal`, later `hands.goals`)."""
    try:
        from ksyn_runtime.hands.goals import check_goal as check
    except ImportError:
        from ksyn_runtime.hand_goals import check_goal as check

        return check(goal)
    from ksyn_runtime.registry import default_registry

    return check(goal, default_registry().hand_spec(facts.name))


def check_command(cmd, facts: HandFacts):
    """The hand command checked; the clamped target of a "position" command, else None."""
    try:
        from ksyn_runtime.hands.goals import check_command as check
    except ImportError:
        from ksyn_runtime.hand_goals import check_command as check

        return check(cmd)
    from ksyn_runtime.registry import default_registry

    return check(cmd, default_registry().hand_spec(facts.name))
