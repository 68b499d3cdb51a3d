"""The spray bottle's trigger as a mechanism: a sprung lever on a hinge in front of the bottle's head.

The bottle itself is the catalogue's `spray` (a 3.3 cm radius body 18 cm high and a 4.5 x 3 x 5.5 cm
head on it), a free body with the catalogue's mass and the cell's friction, built like every object
by `ksyn_mujoco.world`. This module adds the trigger to that body: a plate `TRIGGER_SIZE_M` hanging
from a hinge along the head's front face (the face at the head's -y, its broad side), just below the
head's top. The hinge is a torsion spring: at rest the spring presses the lever onto its outer stop
with `PRELOAD_NM`, so a finger must push `rest_force_n()` to start it; pulled, the torque rises with
`STIFFNESS_NM_PER_RAD` up to the inner stop after `TRAVEL_RAD` (17 degrees, about 9 mm at the
fingers' height on the lever), where the lever meets the head. Let go, it springs back.

The trigger is pulled by pushing it into the head (towards the bottle's +y). The fingers that
press it are whatever the physics puts there: nothing in the hand or the skills knows about it.
The camera (`ksyn_mujoco.camera`) draws the catalogue's shape; the lever lies within a few millimetres
of the head's face, so perception sees the same bottle.

`Trigger.add(spec, mj, body, friction)` builds it into the bottle's `mujoco.MjSpec` body;
`Trigger.bind(model)` finds its ids; `Trigger.state(data)` reports the angle (rad, pulled positive),
the travel of the point where the fingers press (m) and the spring's torque (N m): world truth, for
the log only (`ksyn_mujoco.worldlog`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

#: The lever (width along the face, thickness, length down from the hinge), m.
TRIGGER_SIZE_M = (0.042, 0.005, 0.045)
#: The hinge: on the head's front face (the head is 3 cm deep: its face is 1.5 cm from the axis), this far
#: in front of it (m) and this high above the table (m; the head spans 18 to 23.5 cm).
HINGE_GAP_M = 0.004
HINGE_HEIGHT_M = 0.232
#: Where on the lever the fingers press (m below the hinge): the travel the log reports is there.
PRESS_LEVER_M = 0.03
#: Travel between the stops (rad): 17 degrees, a real trigger's.
TRAVEL_RAD = math.radians(17.0)
#: The torsion spring (N m/rad) and its torque at rest on the outer stop (N m): at the press point the
#: pull starts at 1.3 N and reaches 3.2 N at the inner stop.
STIFFNESS_NM_PER_RAD = 0.2
PRELOAD_NM = 0.04
#: Damping (N m s/rad) and the lever's mass (kg).
DAMPING_NMS_PER_RAD = 0.002
MASS_KG = 0.01
#: The trigger's reflected inertia (kg m^2): MuJoCo's limit stiffness scales with the effective inertia,
#: so a bare 10 g lever would sink into its stops under the preload.
INERTIA_KGM2 = 1e-4


@dataclass
class TriggerState:
    """The trigger now: angle (rad, pulled positive), travel at the press point (m), spring torque (N m)."""

    angle_rad: float
    travel_m: float
    torque_nm: float


def spring_torque_nm(angle_rad: float) -> float:
    """The spring's torque resisting the pull at `angle_rad` (N m): the preload plus stiffness x angle."""
    return PRELOAD_NM + STIFFNESS_NM_PER_RAD * angle_rad


def rest_force_n(lever_m: float = PRESS_LEVER_M) -> float:
    """The push (N) at `lever_m` below the hinge that starts the trigger moving."""
    return spring_torque_nm(0.0) / lever_m


def travel_m(angle_rad: float, lever_m: float = PRESS_LEVER_M) -> float:
    """How far the point `lever_m` below the hinge has moved at `angle_rad` (the chord, m)."""
    return 2.0 * lever_m * math.sin(max(angle_rad, 0.0) / 2.0)


class Trigger:
    """The trigger of the bottle `label` (module docstring)."""

    def __init__(self, label: str = "spray") -> None:
        self.label = label
        self._ids: dict[str, int] = {}

    @property
    def joint_name(self) -> str:
        return self.label + "_trigger"

    def add(self, spec: Any, mj: Any, body: Any, friction: float, head_half_depth_m: float = 0.015) -> None:
        """Build the lever on its sprung hinge into the bottle's `body` (an `MjsBody` of `spec`)."""
        w, t, length = TRIGGER_SIZE_M
        hinge_y = -(head_half_depth_m + HINGE_GAP_M + t / 2)
        lever = body.add_body(name=self.joint_name, pos=[0.0, hinge_y, HINGE_HEIGHT_M])
        degree = 180.0 / math.pi if spec.compiler.degree else 1.0      # a spec's angles are degrees by default
        # the spring's zero lies beyond the outer stop: at rest it presses the lever onto it with the preload
        lever.add_joint(name=self.joint_name, type=mj.mjtJoint.mjJNT_HINGE, axis=[1.0, 0.0, 0.0],
                        stiffness=STIFFNESS_NM_PER_RAD, springref=-PRELOAD_NM / STIFFNESS_NM_PER_RAD * degree,
                        range=[0.0, TRAVEL_RAD * degree], limited=mj.mjtLimited.mjLIMITED_TRUE,
                        damping=DAMPING_NMS_PER_RAD, armature=INERTIA_KGM2, solref_limit=[0.004, 1.0])
        lever.add_geom(type=mj.mjtGeom.mjGEOM_BOX, size=[w / 2, t / 2, length / 2], pos=[0.0, 0.0, -length / 2],
                       mass=MASS_KG, friction=[friction, 0.005, 0.0001], rgba=[0.10, 0.40, 0.85, 1.0],
                       contype=1, conaffinity=3, condim=4)

    def bind(self, model: Any) -> None:
        """Find the trigger's ids in the compiled `model`."""
        j = model.joint(self.joint_name).id
        self._ids = {"qpos": int(model.jnt_qposadr[j]), "dof": int(model.jnt_dofadr[j]),
                     "body": model.body(self.joint_name).id}

    def angle(self, data: Any) -> float:
        """The lever's angle from the outer stop (rad, pulled positive)."""
        return float(data.qpos[self._ids["qpos"]])

    def state(self, data: Any) -> TriggerState:
        a = self.angle(data)
        return TriggerState(a, travel_m(a), spring_torque_nm(a))
