"""The per-hand configuration of vector retargeting, as a hand plugin publishes it.

Two methods share it (`method`): `vector`, the vectors a hand plugin lists, and `dexpilot`
(DexPilot, Handa et al., as dex-retargeting generalises it): the vectors between every pair of
fingertips and from the wrist to each tip (`dexpilot_vectors` builds that layout), with a
pinch-aware target and weight per frame (see `ksyn_runtime.teleop.retarget`).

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
#: The retargeting methods (`VectorRetargetConfig.method`); the first is the default.
METHODS = ("vector", "dexpilot")
#: MediaPipe keypoints of the wrist and of the thumb, index, middle, ring and pinky tips.
HUMAN_WRIST = 0
HUMAN_TIPS = (4, 8, 12, 16, 20)


def dexpilot_vectors(wrist_link: str, tip_links: tuple[str, ...], human_tips: tuple[int, ...] = HUMAN_TIPS,
                     human_wrist: int = HUMAN_WRIST) -> dict[str, tuple]:
    """DexPilot's vectors for a hand with fingertips `tip_links` (thumb first, 2 to 5 of them).

    First the tip-to-tip vectors, for each finger i and each later finger j the vector from tip j to
    tip i (i = thumb first: the thumb's pinch vectors lead), then the wrist-to-tip vectors; as
    `VectorRetargetConfig` keyword arguments `origin_links`, `task_links`, `human_indices`. This is
    dex-retargeting's `DexPilotOptimizer.generate_link_indices` order, on which the per-frame
    projection relies.
    """
    n = len(tip_links)
    if not 2 <= n <= 5 or len(human_tips) != n:
        raise ValueError(f"DexPilot needs 2 to 5 fingertips (and as many human tips), got {n}")
    links, human = (wrist_link, *tip_links), (human_wrist, *human_tips)
    origin = [j for i in range(1, n) for j in range(i + 1, n + 1)] + [0] * n
    task = [i for i in range(1, n) for _ in range(i + 1, n + 1)] + list(range(1, n + 1))
    return {"origin_links": tuple(links[k] for k in origin), "task_links": tuple(links[k] for k in task),
            "human_indices": (tuple(human[k] for k in origin), tuple(human[k] for k in task))}


@dataclass(frozen=True, kw_only=True)
class VectorRetargetConfig:
    """How to retarget a human hand onto one robot hand (see the module docstring).

    `target_joints` are URDF joint names, the optimisation's variables in that order; mimic joints of
    the URDF follow their source joint and must not be listed. `joint_map` maps each joint of the
    hand spec to `(urdf_joint, open_rad, closed_rad)`. `huber_delta` (m) is where the loss on a
    vector's error turns from quadratic to linear, `norm_delta` the weight of the penalty on change
    from the last solution, `low_pass_alpha` the filter's gain in (0, 1] (1 = no filtering).
    `urdf` (absolute path) overrides the hand spec's robot description when given.

    `method` is `vector` or `dexpilot`. A `dexpilot` setup has `dexpilot_vectors`' layout, and its
    projection: a thumb-finger pair of the person closer than `project_dist` (m) is pinching until it
    is farther than `escape_dist`; while it pinches the robot's pair is pulled to `eta1` (m) apart with
    weight 200, and a finger-finger pair of two pinching fingers closer than 0.03 m to `eta2` apart
    with weight 400 (the others 1; the wrist-to-tip vectors 15: one more than the number of pair
    vectors plus fingers, so the hand's overall shape stays). dex-retargeting's defaults.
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
    method: str = "vector"
    project_dist: float = 0.03
    escape_dist: float = 0.05
    eta1: float = 1e-4
    eta2: float = 3e-2

    @property
    def n_fingers(self) -> int:
        """A `dexpilot` setup's fingers (n pair vectors n (n - 1) / 2 plus n wrist vectors); 0 for `vector`."""
        if self.method != "dexpilot":
            return 0
        n_vec = len(self.origin_links)
        return next((n for n in range(2, 6) if n * (n + 1) // 2 == n_vec), 0)

    @property
    def tip_vectors(self) -> tuple[int, ...]:
        """The vectors from the wrist to a fingertip (all of a `vector` setup's; a `dexpilot` one's last n)."""
        n_vec = len(self.origin_links)
        return tuple(range(n_vec - self.n_fingers, n_vec)) if self.n_fingers else tuple(range(n_vec))

    def __post_init__(self) -> None:
        name = self.hand
        if self.method not in METHODS:
            raise ValueError(f"retargeting {name!r}: method must be one of {', '.join(METHODS)}, got {self.method!r}")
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
        for key, value, lo, hi in (("project_dist", self.project_dist, 0.0, 1.0),
                                   ("escape_dist", self.escape_dist, 0.0, 1.0), ("eta1", self.eta1, 0.0, 1.0),
                                   ("eta2", self.eta2, 0.0, 1.0)):
            if not (isinstance(value, int | float) and math.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"retargeting {name!r}: {key} must be a number in [{lo:g}, {hi:g}], got {value!r}")
        if self.escape_dist < self.project_dist:
            raise ValueError(f"retargeting {name!r}: escape_dist must be >= project_dist")
        if self.method == "dexpilot":
            n = self.n_fingers
            wrist = self.origin_links[-1] if n else ""
            tips = self.task_links[-n:] if n else ()
            if not n or dexpilot_vectors(wrist, tips, self.human_indices[1][-n:], self.human_indices[0][-1]) != {
                    "origin_links": self.origin_links, "task_links": self.task_links,
                    "human_indices": self.human_indices}:
                raise ValueError(f"retargeting {name!r}: a dexpilot setup needs the vectors of dexpilot_vectors() "
                                 f"(tip-to-tip pairs, then wrist to each of 2 to 5 tips)")
        if self.side not in ("right", "left"):
            raise ValueError(f"retargeting {name!r}: side must be 'right' or 'left', got {self.side!r}")
