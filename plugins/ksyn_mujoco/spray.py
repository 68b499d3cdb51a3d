"""The spray bottle's trigger as a mechanism: a sprung lever on a hinge, flush in the bottle's body.

The bottle itself is the catalogue's `spray` (a 3.3 cm radius body 18 cm high and a 4.5 x 3 x 5.5 cm
head on it), a free body with the catalogue's mass and the cell's friction, built like every object
by `ksyn_mujoco.world`. This module adds the trigger to that body: a small bracket on the body and a
lever `TRIGGER_SIZE_M` hanging from a hinge under it, set into a recess of the body so that its face
is flush with the body (`HINGE_RADIUS_M`). It sits where the index and middle fingers of the side
grasp of `tasks/spray_cleanser.yaml` meet the bottle (`HINGE_HEIGHT_M`, `FACING_RAD`): the hand holds
the bottle from the side, the way a person holds a spray bottle, with the fingers wrapped around its
body and the thumb on the other side. A lever standing out of the body there knocked that grasp
apart in simulation; a flush one does not. The hinge is a torsion spring: at rest the spring presses
the lever onto its outer stop with `PRELOAD_NM`, so a finger must push `rest_force_n()` to start it;
pulled, the torque rises with `STIFFNESS_NM_PER_RAD` up to the inner stop after `TRAVEL_RAD`
(17 degrees, about 9 mm where the fingers press). Let go, it springs back. The lever swings into the
bottle's outline (into its recess); it never touches its own bottle.

The trigger is pulled by pushing it towards the bottle's axis. The fingers that press it are
whatever the physics puts there: nothing in the hand or the skills knows about it. The camera
(`ksyn_mujoco.camera`) draws the catalogue's shape; bracket and lever stand out of it by less than
1 cm, so perception sees the same bottle.

`Trigger.add(spec, mj, body, friction, mount_radius_m)` builds it into the bottle's `mujoco.MjSpec`
body; `Trigger.bind(model)` finds its ids; `Trigger.state(data)` reports the angle (rad, pulled
positive), the travel of the point where the fingers press (m) and the spring's torque (N m): world
truth, for the log only (`ksyn_mujoco.worldlog`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

#: The lever (width, thickness, length down from the hinge), m.
TRIGGER_SIZE_M = (0.020, 0.005, 0.045)
#: The hinge: this far from the bottle's axis (m; the body's radius is 3.3 cm) and this high above the
#: table (m; the body's top and the head's bottom are at 18 cm), facing this way about the bottle's axis
#: (rad from the bottle's +x; -pi/2 is the head's broad front face). Where the index and middle of the
#: side grasp of `tasks/spray_cleanser.yaml` meet the bottle: 9 to 12 cm high, 46 to 56 degrees from
#: its x axis towards its front (measured in simulation; since the hand stops each digit as a whole the
#: index presses there and the middle lets go).
HINGE_RADIUS_M = 0.031
HINGE_HEIGHT_M = 0.135
FACING_RAD = math.radians(-52.0)
#: The bracket on the bottle's body carrying the hinge (width, height, m) and its mass (kg).
BRACKET_SIZE_M = (0.030, 0.012)
BRACKET_MASS_KG = 0.005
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

    def add(self, spec: Any, mj: Any, body: Any, friction: float, mount_radius_m: float = 0.033) -> None:
        """Build bracket and lever on its sprung hinge into the bottle's `body` (an `MjsBody` of `spec`).

        `mount_radius_m` is the bottle's radius at the hinge (the body's), where the bracket starts.
        """
        w, t, length = TRIGGER_SIZE_M
        fr = [friction, 0.005, 0.0001]
        sw, sh = BRACKET_SIZE_M
        turn = FACING_RAD + math.pi / 2                 # the lever's frame: its local -y faces out
        quat = [math.cos(turn / 2), 0.0, 0.0, math.sin(turn / 2)]
        c, s = math.cos(turn), math.sin(turn)

        def place(y: float, z: float) -> list[float]:   # a point at local (0, y, z) in the bottle's frame
            return [-s * y, c * y, z]

        depth = HINGE_RADIUS_M + t / 2 - mount_radius_m
        body.add_geom(type=mj.mjtGeom.mjGEOM_BOX, size=[sw / 2, depth / 2, sh / 2], quat=quat,
                      pos=place(-(mount_radius_m + depth / 2), HINGE_HEIGHT_M + sh / 2), mass=BRACKET_MASS_KG,
                      friction=fr, rgba=[0.10, 0.40, 0.85, 1.0], contype=1, conaffinity=3, condim=4, priority=1)
        lever = body.add_body(name=self.joint_name, pos=place(-HINGE_RADIUS_M, HINGE_HEIGHT_M), quat=quat)
        degree = 180.0 / math.pi if spec.compiler.degree else 1.0      # a spec's angles are degrees by default
        # the spring's zero lies beyond the outer stop: at rest it presses the lever onto it with the preload
        lever.add_joint(name=self.joint_name, type=mj.mjtJoint.mjJNT_HINGE, axis=[1.0, 0.0, 0.0],
                        stiffness=STIFFNESS_NM_PER_RAD, springref=-PRELOAD_NM / STIFFNESS_NM_PER_RAD * degree,
                        range=[0.0, TRAVEL_RAD * degree], limited=mj.mjtLimited.mjLIMITED_TRUE,
                        damping=DAMPING_NMS_PER_RAD, armature=INERTIA_KGM2, solref_limit=[0.004, 1.0])
        lever.add_geom(type=mj.mjtGeom.mjGEOM_BOX, size=[w / 2, t / 2, length / 2], pos=[0.0, 0.0, -length / 2],
                       mass=MASS_KG, friction=fr, rgba=[0.10, 0.40, 0.85, 1.0],
                       contype=1, conaffinity=3, condim=4, priority=1)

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
