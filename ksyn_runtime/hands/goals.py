"""Checks every hand backend applies to incoming goals and commands, in one place, for any `HandSpec`.

A backend (simulated or real) receives `HandGoal`/`HandCommand` messages from the bus; before
anything moves, joint names, shapes, finiteness, time order, per-finger limits and joint limits are
checked here against the hand's spec, so every hand refuses or clamps exactly the same things.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ksyn_runtime.hands.spec import HandSpec
from ksyn_runtime.messages import HandCommand, HandGoal

log = logging.getLogger("ksyn.hand")

COMMAND_MODES: tuple[str, ...] = ("position", "hold", "open", "heartbeat")

#: How far outside a joint limit a target may be before clamping it is logged (rad): a goal that starts from
#: the measured posture inherits a few microradians past a limit from the physics cell's soft joint limits
#: (3.4e-6 rad seen), which is not the plan's doing; 1e-4 rad is still a tenth of the INSPIRE's resolution.
LIMIT_SLACK_RAD = 1e-4
#: Most samples a goal may hold (a 10 min plan at 100 Hz).
MAX_GOAL_STEPS = 60_000
#: Longest goal, s: a grasp or a carry takes seconds; a goal of years is a hostile or broken plan.
MAX_GOAL_S = 3600.0


@dataclass(frozen=True)
class CheckedGoal:
    """A validated goal: time from 0 (s), joint targets clamped to the limits (rad), limits per finger."""

    goal_id: str
    t_s: np.ndarray                      # (n_steps,), starts at 0, non-decreasing
    position_rad: np.ndarray             # (n_steps, n), inside the joint limits
    force_limit_n: np.ndarray | None     # (n,) or None: the backend's default
    current_limit_a: np.ndarray | None   # (n,) or None: the backend's default
    synergy: np.ndarray | None           # (n_steps, n_synergies) or None, for the state only
    stop_on_contact: bool

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])


def check_joint_names(names: Sequence[str] | None, spec: HandSpec, what: str) -> None:
    """ValueError unless `names` is the hand's joint order (a message for another hand is refused)."""
    if names is None or tuple(names) != spec.joint_names:
        raise ValueError(f"{what}: joint_names {list(names or ())} are not those of hand {spec.name!r} "
                         f"({', '.join(spec.joint_names)})")


def clamped(pos: np.ndarray, what: str, spec: HandSpec) -> np.ndarray:
    """`pos` (..., n) clamped to the joint limits, logging which joints were outside and by how much."""
    out, changed = spec.clamp(pos)
    changed &= np.abs(out - pos) > LIMIT_SLACK_RAD       # rounding at a limit is not worth a warning
    if np.any(changed):
        joints = sorted({spec.joint_names[j] for j in np.nonzero(changed)[-1]})
        worst = float(np.max(np.abs(out - pos)))
        log.warning("%s: clamped %s to the joint limits (up to %.4f rad outside)", what, ", ".join(joints), worst)
    return out


def per_finger_limit(value: Any, name: str, goal_id: str, n: int, cap: np.ndarray | None = None,
                     unit: str = "") -> np.ndarray | None:
    """A positive per-finger limit (n,) from a scalar or an n-vector; None stays None.

    Above `cap` (the hand's largest, per joint) a limit is clamped to it with a warning, so a goal
    cannot ask a driver for more than the hand has, and the driver never clips it silently.
    """
    if value is None:
        return None
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    except ValueError:
        raise ValueError(f"hand goal {goal_id!r}: {name} must be a number or {n} numbers, got {value!r}") from None
    if np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise ValueError(f"hand goal {goal_id!r}: {name} must be > 0 per joint, got {value!r}")
    if cap is not None and np.any(arr > cap):
        log.warning("hand goal %r: %s up to %.4g %s clamped to the hand's largest, %.4g %s", goal_id, name,
                    float(np.max(arr)), unit, float(np.max(cap)), unit)
        arr = np.minimum(arr, cap)
    return arr


def check_goal(goal: HandGoal, spec: HandSpec) -> CheckedGoal:
    """Validate `goal` for hand `spec`; ValueError names the goal and what is wrong. Targets are clamped."""
    check_joint_names(goal.joint_names, spec, f"hand goal {goal.goal_id!r}")
    n = spec.n_joints
    t_s = np.asarray(goal.t_s, dtype=float).ravel()
    pos = np.asarray(goal.position_rad, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != n or pos.shape[0] != t_s.size or not 1 <= t_s.size <= MAX_GOAL_STEPS:
        raise ValueError(f"hand goal {goal.goal_id!r}: position_rad must have shape (n_steps, {n}) matching "
                         f"t_s ({t_s.size},), 1 <= n_steps <= {MAX_GOAL_STEPS}, got {pos.shape}")
    if not (np.all(np.isfinite(t_s)) and np.all(np.isfinite(pos))):
        raise ValueError(f"hand goal {goal.goal_id!r}: t_s and position_rad must be finite")
    if np.any(np.diff(t_s) < 0):
        raise ValueError(f"hand goal {goal.goal_id!r}: t_s must not decrease")
    if t_s[-1] - t_s[0] > MAX_GOAL_S:
        raise ValueError(f"hand goal {goal.goal_id!r}: lasts {t_s[-1] - t_s[0]:.4g} s, at most {MAX_GOAL_S:g} s")
    synergy = None if goal.synergy is None else np.asarray(goal.synergy, dtype=float)
    if synergy is not None and (synergy.ndim != 2 or synergy.shape[0] != t_s.size):
        synergy = None                   # for display only: a mismatched one is dropped, not fatal
    return CheckedGoal(goal_id=goal.goal_id, t_s=t_s - t_s[0],
                       position_rad=clamped(pos, f"hand goal {goal.goal_id!r}", spec),
                       force_limit_n=per_finger_limit(goal.force_limit_n, "force_limit_n", goal.goal_id, n,
                                                      spec.max_force_n, "N"),
                       current_limit_a=per_finger_limit(goal.current_limit_a, "current_limit_a", goal.goal_id, n,
                                                        spec.stall_current_a, "A"),
                       synergy=synergy, stop_on_contact=bool(goal.stop_on_contact))


def check_command(cmd: HandCommand, spec: HandSpec) -> np.ndarray | None:
    """Validate `cmd`; returns the clamped target (n,) rad of a "position" command, else None."""
    if cmd.mode not in COMMAND_MODES:
        raise ValueError(f"hand command: unknown mode {cmd.mode!r}; known: {', '.join(COMMAND_MODES)}")
    if cmd.mode == "heartbeat":
        return None
    speed = float(cmd.speed)
    if not (np.isfinite(speed) and speed > 0):
        raise ValueError(f"hand command: speed must be in (0, 1], got {cmd.speed!r}")
    if cmd.mode != "position":
        return None
    if cmd.position_rad is None:
        raise ValueError(f"hand command 'position' needs position_rad ({spec.n_joints} joint angles, rad)")
    check_joint_names(cmd.joint_names, spec, "hand command 'position'")
    target = np.asarray(cmd.position_rad, dtype=float)
    if target.shape != (spec.n_joints,) or not np.all(np.isfinite(target)):
        raise ValueError(f"hand command: position_rad must be {spec.n_joints} finite angles (rad), "
                         f"got {cmd.position_rad!r}")
    return clamped(target, "hand command", spec)
