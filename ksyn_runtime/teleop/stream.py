"""From retargeted URDF joints to the cell's hand: joint map, clamping at the hand's limits, speed limit.

`JointMap` turns a URDF joint vector into the hand spec's joints through each joint's closure (see
`ksyn_runtime.teleop.config`) and clamps the result at the spec's limits, saying which joints it
clamped. `SpeedLimiter` bounds each joint's change per step by the hand's maximum speed times the
step, so the commanded posture never asks the hand for more than it can do.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ksyn_runtime.teleop.config import VectorRetargetConfig

#: A joint beyond the hand's limits by less than this (radians) is clamped without being reported:
#: the retargeting's bounds are widened by 1e-3 rad, which is not the person asking for more.
CLAMP_REPORT_RAD = 0.01


class JointMap:
    """URDF joints (in `urdf_joint_names` order) -> the hand spec's joints, clamped at its limits.

    `spec` is the cell's hand spec (joint names, `lower_rad`, `upper_rad`, `from_closure`). A spec joint
    the configuration does not map stays at closure 0 (open).
    """

    def __init__(self, spec: Any, config: VectorRetargetConfig, urdf_joint_names: tuple[str, ...]) -> None:
        unknown = sorted(set(config.joint_map) - set(spec.joint_names))
        if unknown:
            raise ValueError(f"retargeting {config.hand!r}: joint_map names {', '.join(unknown)}, not joints of "
                             f"hand {spec.name!r} ({', '.join(spec.joint_names)})")
        self.spec = spec
        self.joint_names: tuple[str, ...] = tuple(spec.joint_names)
        n = len(self.joint_names)
        self.mapped = np.zeros(n, dtype=bool)
        self.urdf_idx = np.zeros(n, dtype=int)
        self.open = np.zeros(n)
        self.span = np.ones(n)
        for j, name in enumerate(self.joint_names):
            if name in config.joint_map:
                urdf_joint, open_rad, closed_rad = config.joint_map[name]
                self.mapped[j] = True
                self.urdf_idx[j] = urdf_joint_names.index(urdf_joint)
                self.open[j], self.span[j] = open_rad, closed_rad - open_rad
        self.lower = np.asarray(spec.lower_rad, dtype=float)
        self.upper = np.asarray(spec.upper_rad, dtype=float)

    def closure(self, q_urdf: np.ndarray) -> np.ndarray:
        """Each spec joint's closure (0 open, 1 closed; outside [0, 1] beyond the URDF's range)."""
        q = np.asarray(q_urdf, dtype=float)
        return np.where(self.mapped, (q[self.urdf_idx] - self.open) / self.span, 0.0)

    def __call__(self, q_urdf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The spec joints (n,) for URDF joints `q_urdf`, clamped, and the mask of the joints clamped by
        more than `CLAMP_REPORT_RAD`."""
        theta = np.asarray(self.spec.from_closure(self.closure(q_urdf)), dtype=float)
        clamped = np.clip(theta, self.lower, self.upper)
        return clamped, np.abs(clamped - theta) > CLAMP_REPORT_RAD

    def to_urdf(self, theta: np.ndarray, n_urdf: int) -> np.ndarray:
        """URDF target joints (n_urdf,) for spec joints `theta` (the inverse map; others 0)."""
        s = np.asarray(self.spec.closure(theta), dtype=float)
        q = np.zeros(n_urdf)
        q[self.urdf_idx[self.mapped]] = (self.open + s * self.span)[self.mapped]
        return q


class SpeedLimiter:
    """Bounds each joint's change per step to `max_speed_rad_s` * dt; the first posture passes."""

    def __init__(self, max_speed_rad_s: np.ndarray, fraction: float = 1.0) -> None:
        if not 0.0 < fraction <= 1.0:
            raise ValueError(f"speed fraction must be in (0, 1], got {fraction!r}")
        self.max_speed = np.asarray(max_speed_rad_s, dtype=float) * fraction
        self.last: np.ndarray | None = None

    def __call__(self, theta: np.ndarray, dt_s: float) -> tuple[np.ndarray, bool]:
        """The limited posture and whether the limit acted."""
        theta = np.asarray(theta, dtype=float)
        if self.last is None:
            self.last = theta.copy()
            return theta.copy(), False
        step = self.max_speed * max(float(dt_s), 0.0)
        out = self.last + np.clip(theta - self.last, -step, step)
        limited = bool(np.any(np.abs(out - theta) > 1e-12))
        self.last = out
        return out.copy(), limited

    def reset(self) -> None:
        self.last = None
