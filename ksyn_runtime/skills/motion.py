"""Skills that move the arm or the hand without a synergy plan: `move_arm`, `open_hand`, `wait`.

Both motion skills share the pattern of every ksyn skill: send a goal in `initialise`, watch the
backend's feedback (matched by goal id) in `update`, stop the motion in `terminate` when halted.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from py_trees.common import Status

from ksyn_runtime.messages import ArmGoal, HandCommand, Pose
from ksyn_runtime.skills.base import NO_STATE, Skill, new_goal_id
from ksyn_runtime.skills.params import Float, Param, Quaternion, Str, Vector

IDENTITY_QUATERNION = (1.0, 0.0, 0.0, 0.0)
_STILL = frozenset(("reached", "idle"))
#: The open command (never modified, so one instance serves every open_hand).
OPEN = HandCommand(mode="open")


def detection_position(detection: Any) -> np.ndarray | None:
    """The detection's centroid in the base frame (Eq. 6), or None if perception gave none."""
    c = getattr(detection, "centroid_base", None)
    return None if c is None else np.asarray(c, dtype=float).reshape(3)


class ArmGoalWatcher(Skill):
    """Shared by skills that send one `ArmGoal` and wait for it (`move_arm`, `pre_grasp`)."""

    arm_goal_id = ""
    #: The arm state of the last look that ended RUNNING on a status the state itself gave (not the
    #: ack, which may still change): the same state object again means the same answer.
    _quiet_arm: Any = NO_STATE

    def send_arm(self, position: np.ndarray, orientation: Any, speed_mps: float) -> None:
        self.arm_goal_id = new_goal_id("arm")
        self._quiet_arm = NO_STATE
        pose = Pose(position_m=np.asarray(position, float),
                    orientation=np.asarray(orientation, float))
        self.arm_ack = self.cell.arm.move(ArmGoal(goal_id=self.arm_goal_id, pose=pose, speed_mps=speed_mps))

    def arm_status(self) -> tuple[str, str]:
        """(`"active"`/`"done"`/`"aborted"`, fault) of our goal; "active" until the arm reports it.

        A goal the arm refused (its ack is an error, e.g. outside the workspace) is "aborted".
        """
        return self.arm_status_of(self.cell.arm.state())

    def arm_status_of(self, state: Any) -> tuple[str, str]:
        """`arm_status` for a `state` just polled."""
        if state is None or state.goal_id != self.arm_goal_id:
            ack = getattr(self, "arm_ack", None)
            if ack is not None and ack.done():
                try:
                    ack.result()
                except Exception as exc:  # the arm's node refused the goal: say why
                    return "aborted", f"arm refused the goal: {exc}"
            return "active", ""
        return state.goal_status, state.fault

    def current_orientation(self) -> Any:
        state = self.cell.arm.state()
        return IDENTITY_QUATERNION if state is None else state.pose.orientation

    def current_position(self) -> np.ndarray | None:
        state = self.cell.arm.state()
        return None if state is None else np.asarray(state.pose.position_m, float)

    def stop_arm_if_moving(self) -> None:
        if self.arm_goal_id and self.arm_status()[0] == "active":
            self.cell.arm.stop()


class MoveArm(ArmGoalWatcher):
    """Move the tool to `position` (base frame) or by `offset` from the tool or a detection."""

    SKILL_NAME = "move_arm"
    SUMMARY = "move the arm to a pose, or by an offset from the tool or from a detection"
    READS = ("relative_to",)
    PARAMETERS = {
        "position": Param(Vector(3, Float(-10.0, 10.0, "m")), None, "target tool position in the base frame (m)"),
        "offset": Param(Vector(3, Float(-10.0, 10.0, "m")), None,
                        "offset (m) from the tool's position, or from `relative_to`"),
        "relative_to": Param(Str(), None, "blackboard key of a detection the offset is taken from"),
        "orientation": Param(Quaternion(), None, "tool orientation quaternion (w, x, y, z); default: keep"),
        "speed_mps": Param(Float(0.0, 2.0, "m/s", exclusive_lo=True), 0.25, "tool speed"),
        "timeout_s": Param(Float(0.0, 600.0, "s", exclusive_lo=True), 30.0, "time allowed for the move"),
        "grip_min_n": Param(Float(0.0, 50.0, "N"), None,
                            "fail when the hand's grip force stays below this (N) while moving: the object is not held"),
        "grip_grace_s": Param(Float(0.0, 10.0, "s"), 0.2, "how long the grip may stay below grip_min_n"),
    }

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name, **params)
        self.offset = None if self.params["offset"] is None else np.array(self.params["offset"], float)

    @classmethod
    def check_combination(cls, values: dict[str, Any]) -> list[tuple[str, str]]:
        """Cross-parameter rules: `[(parameter, message)]`."""
        if (values.get("position") is None) == (values.get("offset") is None):
            return [("position", "give exactly one of 'position' and 'offset'")]
        if values.get("relative_to") is not None and values.get("offset") is None:
            return [("relative_to", "'relative_to' needs an 'offset'")]
        return []

    def initialise(self) -> None:
        self.t0 = self.clock.now()
        self.deadline = self.t0 + self.params["timeout_s"]
        self.arm_goal_id = ""
        self._quiet_arm = NO_STATE
        self.problem = ""
        self.low_since = None
        p = self.params
        if p["position"] is not None:
            target = np.asarray(p["position"], float)
        else:
            if p["relative_to"] is not None:
                base = detection_position(self.read("relative_to"))
                what = f"detection {p['relative_to']!r}"
            else:
                base = self.current_position()
                what = "arm state"
            if base is None:
                self.problem = f"no position to move from: {what} is not available"
                return
            target = base + self.offset
        orientation = p["orientation"] if p["orientation"] is not None else self.current_orientation()
        self.send_arm(target, orientation, p["speed_mps"])
        self.target = target
        x, y, z = target.tolist()
        self.target_text = f"[{x:.3f}, {y:.3f}, {z:.3f}] m"
        self.moving_text = f"moving to {self.target_text}"

    def update(self) -> Status:
        if self.problem:
            return self.fail(self.problem)
        lost = self.grip_lost()
        if lost:
            self.cell.arm.stop()
            return self.fail(lost)
        state = self.cell.arm.state()
        if state is self._quiet_arm and self.clock.now() <= self.deadline:
            return Status.RUNNING              # no news from the arm: nothing to re-evaluate
        self._quiet_arm = NO_STATE
        self.feedback_message = self.moving_text
        status, fault = self.arm_status_of(state)
        if status == "done":
            return self.succeed(f"reached {self.target_text}")
        if status == "aborted":
            return self.fail(f"arm aborted the move: {fault or 'no reason given'}")
        if self.clock.now() > self.deadline:
            self.cell.arm.stop()
            return self.fail(f"arm did not reach {self.target_text} within {self.params['timeout_s']:g} s")
        if state is not None and state.goal_id == self.arm_goal_id:
            self._quiet_arm = state
        return Status.RUNNING

    def grip_lost(self) -> str:
        """Why the move must stop because the hand no longer holds (with `grip_min_n`), or ""."""
        limit = self.params["grip_min_n"]
        if limit is None:
            return ""
        hand = self.poll_hand()
        force = 0.0 if hand is None else float(hand.grip_force_n)
        now = self.clock.now()
        if force >= limit:
            self.low_since = None
            return ""
        if getattr(self, "low_since", None) is None:
            self.low_since = now
        if now - self.low_since <= self.params["grip_grace_s"]:
            return ""
        where = self.current_position()
        at = "" if where is None else f" at z = {where[2]:.3f} m"
        return (f"grip lost while moving{at}: grip force {force:.2f} N below {limit:g} N for more than "
                f"{self.params['grip_grace_s']:g} s (the object slipped or was not lifted)")

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID:
            self.stop_arm_if_moving()


class OpenHand(Skill):
    """Open the hand fully and wait until every finger has stopped moving."""

    SKILL_NAME = "open_hand"
    SUMMARY = "open the hand fully"
    PARAMETERS = {
        "timeout_s": Param(Float(0.0, 60.0, "s", exclusive_lo=True), 5.0, "time allowed to open"),
        "settle_s": Param(Float(0.0, 10.0, "s"), 0.1, "least time before the hand counts as open"),
    }

    def initialise(self) -> None:
        self.t0 = self.clock.now()
        self.settle_s, self.timeout_s = self.params["settle_s"], self.params["timeout_s"]
        self._seen_state: Any = NO_STATE
        self._still = False
        self.cell.hand.command(OPEN)

    def update(self) -> Status:
        state = self.poll_hand()
        elapsed = self.clock.now() - self.t0
        if state is not self._seen_state:          # news from the hand: look at it once
            # A watchdog hold is the last commander's (a killed runner), not a latched fault: our
            # command ends it. Any other fault (driver, link) fails the skill.
            if state is not None and state.fault and state.goal_status != "watchdog":
                return self.fail(f"hand fault: {state.fault}")
            self._seen_state = state
            self._still = state is not None and set(state.finger_status) <= _STILL
        if self._still and elapsed >= self.settle_s:
            return self.succeed("hand open")
        if elapsed > self.timeout_s:
            self.cell.hand.stop()
            moving = [] if state is None else [s for s in state.finger_status if s not in ("reached", "idle")]
            return self.fail(f"hand not open after {self.params['timeout_s']:g} s "
                             f"(finger status: {', '.join(moving) or 'no state'})")
        self.feedback_message = "opening"
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID:
            self.cell.hand.stop()


class Wait(Skill):
    """Succeed after `seconds` of the cell's clock."""

    SKILL_NAME = "wait"
    SUMMARY = "wait a while (cell clock)"
    PARAMETERS = {"seconds": Param(Float(0.0, 3600.0, "s"), help="time to wait (s)")}

    def initialise(self) -> None:
        self.t0 = self.clock.now()

    def update(self) -> Status:
        left = self.params["seconds"] - (self.clock.now() - self.t0)
        if left <= 0:
            return self.succeed(f"waited {self.params['seconds']:g} s")
        return self.running(f"{left:.2f} s left")
