"""The per-hand configuration of vector retargeting, as a hand plugin publishes it.

A hand plugin that ships a robot description publishes one `VectorRetargetConfig` per hand through
the `ksyn_retargeting` hook: which robot links span the vectors to match (`origin_links` to
`task_links`), which human keypoints span the person's (`human_indices`, MediaPipe order), the
scale from the person's hand to the robot's, the loss and filter settings, the URDF joints that are
optimised, and how each joint of the cell's hand spec maps onto a URDF joint (`joint_map`).

The map is affine through the joint's closure: a spec joint at closure s (0 open, 1 closed, see
`HandSpec.closure`) corresponds to the URDF joint at `open + s * (closed - open)` radians, so the
robot description's angle convention (often 0 = straight) need not be the hand's (the INSPIRE's
angles count from the closed side, open at the upper limit).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from ksyn_runtime.teleop.wrist import N_KEYPOINTS

#: Bounds on a configuration (it comes from a plugin, but may also come from a file one day).
MAX_VECTORS = 64
MAX_JOINTS = 64


@dataclass(frozen=True, kw_only=True)
class VectorRetargetConfig:
    """How to retarget a human hand onto one robot hand (see the module docstring).

    `target_joints` are URDF joint names, the optimisation's variables in that order; mimic joints of
    the URDF follow their source joint and must not be listed. `joint_map` maps each joint of the
    hand spec to `(urdf_joint, open_rad, closed_rad)`. `huber_delta` (m) is where the loss on a
    vector's error turns from quadratic to linear, `norm_delta` the weight of the penalty on change
    from the last solution, `low_pass_alpha` the filter's gain in (0, 1] (1 = no filtering).
    `urdf` (absolute path) overrides the hand spec's robot description when given.
    """

    hand: str
    target_joints: tuple[str, ...]
    origin_links: tuple[str, ...]
    task_links: tuple[str, ...]
    human_indices: tuple[tuple[int, ...], tuple[int, ...]]
    joint_map: Mapping[str, tuple[str, float, float]]
    scaling: float = 1.0
    huber_delta: float = 0.02
    norm_delta: float = 4e-3
    low_pass_alpha: float = 0.2
    side: str = "right"
    urdf: str | None = None
    description: str = ""
    extra: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        name = self.hand
        n = len(self.origin_links)
        if not 1 <= n <= MAX_VECTORS or len(self.task_links) != n:
            raise ValueError(f"retargeting {name!r}: origin_links and task_links must have the same length "
                             f"1..{MAX_VECTORS}")
        idx = tuple(tuple(int(i) for i in row) for row in self.human_indices)
        if len(idx) != 2 or any(len(row) != n for row in idx):
            raise ValueError(f"retargeting {name!r}: human_indices must be 2 rows of {n} keypoint indices")
        if any(not 0 <= i < N_KEYPOINTS for row in idx for i in row):
            raise ValueError(f"retargeting {name!r}: human_indices must lie in 0..{N_KEYPOINTS - 1}")
        object.__setattr__(self, "human_indices", idx)
        joints = tuple(str(j) for j in self.target_joints)
        if not 1 <= len(joints) <= MAX_JOINTS or len(set(joints)) != len(joints):
            raise ValueError(f"retargeting {name!r}: target_joints must be 1..{MAX_JOINTS} unique names")
        object.__setattr__(self, "target_joints", joints)
        object.__setattr__(self, "origin_links", tuple(map(str, self.origin_links)))
        object.__setattr__(self, "task_links", tuple(map(str, self.task_links)))
        jm = {}
        for spec_joint, value in dict(self.joint_map).items():
            urdf_joint, open_rad, closed_rad = value
            if str(urdf_joint) not in joints:
                raise ValueError(f"retargeting {name!r}: joint_map[{spec_joint!r}] names {urdf_joint!r}, "
                                 f"which is not one of target_joints")
            if not (math.isfinite(open_rad) and math.isfinite(closed_rad)) or open_rad == closed_rad:
                raise ValueError(f"retargeting {name!r}: joint_map[{spec_joint!r}] needs finite, different "
                                 f"open and closed angles")
            jm[str(spec_joint)] = (str(urdf_joint), float(open_rad), float(closed_rad))
        object.__setattr__(self, "joint_map", jm)
        for key, value, lo, hi in (("scaling", self.scaling, 1e-3, 1e3), ("huber_delta", self.huber_delta, 1e-6, 1.0),
                                   ("norm_delta", self.norm_delta, 0.0, 1e3),
                                   ("low_pass_alpha", self.low_pass_alpha, 1e-6, 1.0)):
            if not (isinstance(value, int | float) and math.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"retargeting {name!r}: {key} must be a number in [{lo:g}, {hi:g}], got {value!r}")
        if self.side not in ("right", "left"):
            raise ValueError(f"retargeting {name!r}: side must be 'right' or 'left', got {self.side!r}")
