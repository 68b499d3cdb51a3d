"""The kernelized-synergies math core (the paper's Eqs. 1–4, 7 and 8): pure numpy, no I/O.

* `SynergySubspace` — PCA synergies, `project` (Eq. 1) and `reconstruct` (Eq. 8).
* `GMR` — Gaussian mixture regression: a reference trajectory from demonstrations.
* `KMP` — kernelized movement primitives: adapt the reference to via-/end-points (Eq. 2).
* `fuse` — priorities: product of Gaussians with precisions scaled by Υ (Eq. 3).
* `compliance` — soft synergies and grasp forces (Eq. 4).
* `mapping` — virtual-object mapping from an object's size and pose to a synergy end point (Eq. 7).
* `SynergyModel` — the trained bundle that plans grasps and manipulations.

Every public function validates its input and raises `ValueError` naming the argument, index and
problem (NaN/inf, shapes, time order, non-positive-definite covariances).
"""

from ksyn_runtime.messages import SynergyTrajectory
from ksyn_runtime.synergy.compliance import (
    SoftSynergyHand,
    contact_forces,
    internal_force_map,
    joint_displacement,
    posture_from_torque,
    torque_from_posture,
)
from ksyn_runtime.synergy.fusion import fuse
from ksyn_runtime.synergy.gmr import GMR
from ksyn_runtime.synergy.kmp import KMP
from ksyn_runtime.synergy.mapping import (
    HandGeometry,
    fit_hand_geometry,
    integrate_end_point,
    synergy_rate,
    virtual_object_contacts,
)
from ksyn_runtime.synergy.model import Primitive, SynergyModel
from ksyn_runtime.synergy.subspace import SynergySubspace

__all__ = [
    "GMR",
    "HandGeometry",
    "KMP",
    "Primitive",
    "SoftSynergyHand",
    "SynergyModel",
    "SynergySubspace",
    "SynergyTrajectory",
    "contact_forces",
    "fit_hand_geometry",
    "fuse",
    "integrate_end_point",
    "internal_force_map",
    "joint_displacement",
    "posture_from_torque",
    "synergy_rate",
    "torque_from_posture",
    "virtual_object_contacts",
]
