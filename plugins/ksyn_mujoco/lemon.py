"""The lemon as a mechanism: a rigid core under a skin of sprung pads that gives under a squeeze.

The lemon (catalogue `lemon`: an ellipsoid of 3.6 x 2.6 x 2.6 cm semi-axes, 0.1 kg) is a free body.
Its core is the ellipsoid shrunk by `CORE_INSET_M`: it stops a finger that presses a pad through its
travel. It stands on the table on a flat foot under the core (`FOOT_RADIUS_M`), at the full lemon's
height, so the skin is where the catalogue's (and the camera's) lemon is.

Over the core lie `PAD_COUNT` skin pads, spread evenly over the surface (a Fibonacci lattice of
directions). Each pad is a small sphere tangent to the lemon's surface at its point, on a slide
joint along the surface normal there: a spring of `PAD_STIFFNESS_N_PER_M` with damping,
`PAD_TRAVEL_M` of travel inward and none outward. A finger pressing a pad with force F pushes it in
by F / k (4 N: 3.3 mm), and the pad springs back when the finger lets go.

The stiffness is the contact stiffness the kinematic cell's hand feels for the lemon (fitted there
so that the paper's translation primitive raises the grip 2.38 -> 4.16 N): on both cells a squeeze
of the lemon meets the same spring. A real lemon's peel gives a few millimetres under a few newtons,
as this one does.

Only the hand touches the pads (their collision bits meet the hand's and nothing else's), so the
table, the other objects and the pads themselves never press them; only the table touches the foot.
The body's mass is the catalogue's (or the cell's override): the pads carry `PAD_MASS_FRACTION` of
it, the core the rest.

`Lemon.add(spec, mj, ...)` builds it into a `mujoco.MjSpec`; `Lemon.bind(model)` finds its pad joints
in the compiled model; `Lemon.state(data)` reports the compression (the deepest pad's travel, m) and
how many pads are pressed. The world log carries that state next to the poses (world truth, for
tests; no skill reads it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Skin pads over the lemon's surface.
PAD_COUNT = 40
#: Each pad's sphere radius, m: small enough to follow the lemon's curvature, large enough that
#: neighbouring pads overlap (their spacing is about 1.6 cm) so a fingertip always meets one.
PAD_RADIUS_M = 0.012
#: A pad's spring, N/m: the kinematic cell's lemon contact stiffness (`ksyn_sim.hand`'s fitted 1193.5).
PAD_STIFFNESS_N_PER_M = 1200.0
#: How far a pad can be pushed in, m, and how far inside the skin the rigid core lies.
PAD_TRAVEL_M = 0.008
CORE_INSET_M = 0.009
#: Share of the lemon's mass in its pads (peel and pulp near the surface).
PAD_MASS_FRACTION = 0.3
#: A pad's reflected inertia along its slide (kg) and its damping (N s/m): the spring's period
#: (2 pi sqrt((m + armature) / k), about 30 ms) stays far above the 2 ms physics step, and the
#: damping is near critical, so a pad follows a finger without ringing.
PAD_ARMATURE_KG = 0.02
PAD_DAMPING_NS_PER_M = 8.0
#: The travel's end stop (MuJoCo's limit time constant, s; the fastest the 2 ms step resolves): a
#: finger pressing harder than the spring's end force (k x travel, 9.6 N) meets the core.
PAD_LIMIT_TIMECONST_S = 0.004
#: A pad pushed in further than this (m) counts as pressed.
PRESSED_M = 0.0002
#: Collision bits: the hand's geoms have contype 2 and conaffinity 1, so a pad with contype 4 and
#: conaffinity 2 meets the hand only (not the table, other objects or other pads).
PAD_CONTYPE, PAD_CONAFFINITY = 4, 2
#: The foot (a flat disc from the core's bottom down to the skin's) meets the table only (contype 1).
FOOT_CONTYPE, FOOT_CONAFFINITY = 8, 1
FOOT_RADIUS_M = 0.015


@dataclass
class LemonState:
    """The skin's state: compression (the deepest pad's travel, m), mean travel of the pressed pads (m), pads pressed."""

    compression_m: float
    mean_pressed_m: float
    pressed: int


def pad_directions(n: int) -> np.ndarray:
    """`n` unit vectors spread evenly over the sphere (a Fibonacci lattice), shape (n, 3)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def surface_point(semi_axes: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The point of the ellipsoid `semi_axes` in `direction` from its centre, and the outward unit normal there."""
    a = np.asarray(semi_axes, float)
    u = np.asarray(direction, float)
    p = u / math.sqrt(float(np.sum((u / a) ** 2)))
    normal = p / (a * a)
    return p, normal / np.linalg.norm(normal)


class Lemon:
    """The lemon of one world (module docstring); `label` is its body's name."""

    def __init__(self, label: str = "lemon") -> None:
        self.label = label
        self._qpos: np.ndarray = np.zeros(0, int)

    def add(self, spec: Any, mj: Any, position: tuple[float, float, float], yaw_rad: float,
            semi_axes: tuple[float, float, float], mass_kg: float, friction: float,
            rgba: tuple[float, float, float, float]) -> Any:
        """Build the lemon resting on the table at `position` (x, y, table z); returns its free body."""
        a = np.asarray(semi_axes, float)
        core_axes = a - CORE_INSET_M
        centre = np.array([0.0, 0.0, a[2]])                  # the skin's bottom on the table
        body = spec.worldbody.add_body(name=self.label, pos=[position[0], position[1], position[2] + 0.0005],
                                       quat=[math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2)])
        body.add_freejoint(name=self.label + "_free")
        fr = [friction, 0.005, 0.0001]
        body.add_geom(name=self.label + "_core", type=mj.mjtGeom.mjGEOM_ELLIPSOID, size=core_axes.tolist(),
                      pos=centre.tolist(), mass=mass_kg * (1.0 - PAD_MASS_FRACTION), friction=fr,
                      rgba=list(rgba), contype=1, conaffinity=3, condim=4)
        body.add_geom(name=self.label + "_foot", type=mj.mjtGeom.mjGEOM_CYLINDER,
                      size=[FOOT_RADIUS_M, CORE_INSET_M / 2, 0.0], pos=[0.0, 0.0, CORE_INSET_M / 2], mass=1e-4,
                      friction=fr, rgba=list(rgba), contype=FOOT_CONTYPE, conaffinity=FOOT_CONAFFINITY, condim=4)
        pad_mass = mass_kg * PAD_MASS_FRACTION / PAD_COUNT
        for i, u in enumerate(pad_directions(PAD_COUNT)):
            p, n = surface_point(a, u)
            pad = body.add_body(name=f"{self.label}_pad{i}", pos=(centre + p - PAD_RADIUS_M * n).tolist())
            pad.add_joint(name=f"{self.label}_pad{i}", type=mj.mjtJoint.mjJNT_SLIDE, axis=n.tolist(),
                          stiffness=PAD_STIFFNESS_N_PER_M, damping=PAD_DAMPING_NS_PER_M,
                          armature=PAD_ARMATURE_KG, range=[-PAD_TRAVEL_M, 0.0],
                          limited=mj.mjtLimited.mjLIMITED_TRUE, solref_limit=[PAD_LIMIT_TIMECONST_S, 1.0])
            pad.add_geom(type=mj.mjtGeom.mjGEOM_SPHERE, size=[PAD_RADIUS_M, 0.0, 0.0], mass=pad_mass,
                         friction=fr, rgba=list(rgba), contype=PAD_CONTYPE, conaffinity=PAD_CONAFFINITY,
                         condim=4)
        return body

    def bind(self, model: Any) -> None:
        """Find the pads' joints in the compiled `model`."""
        self._qpos = np.array([model.jnt_qposadr[model.joint(f"{self.label}_pad{i}").id]
                               for i in range(PAD_COUNT)], int)

    def travel(self, data: Any) -> np.ndarray:
        """Each pad's travel inward (m, >= 0)."""
        return np.maximum(-np.asarray(data.qpos[self._qpos], float), 0.0)

    def state(self, data: Any) -> LemonState:
        """The compression (deepest pad, m), the pressed pads' mean travel (m) and how many are pressed."""
        if self._qpos.size == 0:
            return LemonState(0.0, 0.0, 0)
        t = self.travel(data)
        pressed = t > PRESSED_M
        return LemonState(float(t.max()), float(t[pressed].mean()) if pressed.any() else 0.0, int(pressed.sum()))
