"""Grasping skills: `pre_grasp` (approach and preshape) and `synergy_grasp` (close on a synergy plan).

`synergy_grasp` is the paper's grasp step: it sends the detected object's extent and pose to the
synergy backend, which maps it to a synergy end-point (Eq. 7) and adapts the learned KMP to it
(Eq. 2); the hand then follows θ = E e + θ0 (Eq. 8) in its own loop and stops each finger when its
force or motor current passes the threshold (soft synergies, Eq. 4). The skill only watches the
hand's feedback, feeding its watchdog meanwhile, and leaves the reached synergy values on the
blackboard for `manipulate`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from py_trees.common import Status

from ksyn_runtime.messages import HandGoal, SynergyTrajectory
from ksyn_runtime.skills.base import NO_STATE, Skill, new_goal_id
from ksyn_runtime.skills.motion import ArmGoalWatcher, detection_position
from ksyn_runtime.skills.params import Float, OneOf, Param, Quaternion, Str, Vector

#: The grasp primitives of the paper (Fig. 3 demonstrations; `objects.ObjectModel.grasp`).
GRASP_PRIMITIVES = ("power", "precision", "tripod")
#: A digit force (N) at or above this, sensed while closing, means the fingers touched something.
TOUCHED_N = 0.2


def detection_request(detection: Any) -> dict[str, Any]:
    """The object part of a synergy plan request, from a `Detection`."""
    extent = detection.extent_base if detection.extent_base is not None else detection.extent_camera
    req: dict[str, Any] = {"label": detection.label, "extent_m": [float(x) for x in extent]}
    if detection.centroid_base is not None:
        req["centroid_base"] = [float(x) for x in detection.centroid_base]
    return req


class HandGoalWatcher(Skill):
    """Shared by skills that stream a synergy plan to the hand as one `HandGoal`."""

    hand_goal_id = ""
    _seen_state: Any = None
    _seen_status = "pending"
    #: The hand state of the last look at our goal that ended RUNNING with nothing left to wait for
    #: but news (or the deadline): the same state object again means the same answer.
    _quiet_state: Any = NO_STATE

    def send_plan(self, plan: SynergyTrajectory, detection: Any | None, **limits: Any) -> None:
        self.hand_goal_id = new_goal_id(self.SKILL_NAME or "hand")
        self.hand_refusal = ""
        self._seen_state = None
        self._quiet_state = NO_STATE
        extent = None
        if detection is not None:
            extent = detection.extent_base if detection.extent_base is not None else detection.extent_camera
        goal = HandGoal(goal_id=self.hand_goal_id, joint_names=tuple(plan.joint_names), t_s=np.asarray(plan.t, float),
                        position_rad=np.asarray(plan.theta, float), synergy=np.asarray(plan.mean, float),
                        object_label=getattr(detection, "label", ""),
                        object_extent_m=None if extent is None else np.asarray(extent, float), **limits)
        self.hand_ack = self.cell.hand.follow(goal)

    def hand_goal_state(self) -> tuple[str, Any]:
        """(goal status, state) of our goal; status is "pending" until the hand reports our goal id.

        Called every tick while the goal runs, it also feeds the hand's watchdog (`poll_hand`).
        A goal the hand refused (its ack is an error) is "aborted", and `self.hand_refusal` says why.
        """
        return self.goal_status_of(self.poll_hand())

    def goal_status_of(self, state: Any) -> tuple[str, Any]:
        """`hand_goal_state` for a `state` just polled."""
        if state is self._seen_state and state is not None and self._seen_status != "pending":
            return self._seen_status, state                        # no news since the last tick
        self._seen_state = state
        self._seen_status = self._goal_status(state)
        return self._seen_status, state

    def _goal_status(self, state: Any) -> str:
        if state is None or state.goal_id != self.hand_goal_id:
            ack = getattr(self, "hand_ack", None)
            if ack is not None and ack.done():
                try:
                    ack.result()
                except Exception as exc:  # the hand's node refused the goal: say why
                    self.hand_refusal = f"hand refused the goal: {exc}"
                    return "aborted"
            return "pending"
        return state.goal_status

    def hand_fault(self, state: Any) -> str:
        return getattr(self, "hand_refusal", "") or getattr(state, "fault", "") or "no reason given"

    def stop_hand_if_moving(self) -> None:
        if self.hand_goal_id and self.hand_goal_state()[0] in ("pending", "active"):
            self.cell.hand.stop()


class PreGraspApproach(ArmGoalWatcher, HandGoalWatcher):
    """Move the arm to `offset_m` from the detected object while the hand takes its preshape.

    The preshape is a grasp primitive (the posture `preshape_fraction` of the way along the grasp
    plan for this object) or explicit synergy values mapped by the plan's E and θ0 (Eq. 8).

    With `via_m` the arm goes to that point first (relative to the object, like `offset_m`) and then
    straight to `offset_m`: a side grasp comes in along the palm's normal, beside the object, instead
    of down onto it (an arm that approaches goals from above goes down beside the object to the via
    point, then across to the grasp).
    """

    SKILL_NAME = "pre_grasp"
    SUMMARY = "approach the detected object and preshape the hand"
    READS = ("input",)
    PARAMETERS = {
        "input": Param(Str(), "detection", "blackboard key of the detection to approach"),
        "offset_m": Param(Vector(3, Float(-1.0, 1.0, "m")), [0.0, 0.0, 0.10],
                          "approach position relative to the object's centroid, base frame (m)"),
        "preshape": Param(OneOf((Str(GRASP_PRIMITIVES), Vector(None, Float(-5.0, 5.0)))), "tripod",
                          "grasp primitive, or synergy values [e1, e2, ...]"),
        "orientation": Param(Quaternion(), None,
                             "tool orientation quaternion (w, x, y, z) to approach with; default: keep"),
        "via_m": Param(Vector(3, Float(-1.0, 1.0, "m")), None,
                       "a point relative to the object's centroid (base frame, m) to go through first; "
                       "default: straight to offset_m"),
        "preshape_fraction": Param(Float(0.0, 1.0), 0.3, "how far along the grasp plan the preshape is"),
        "preshape_s": Param(Float(0.0, 30.0, "s", exclusive_lo=True), 0.5, "time to reach the preshape"),
        "speed_mps": Param(Float(0.0, 2.0, "m/s", exclusive_lo=True), 0.25, "arm speed"),
        "timeout_s": Param(Float(0.0, 600.0, "s", exclusive_lo=True), 30.0, "time allowed for the approach"),
    }

    @classmethod
    def check_cell(cls, values: dict[str, Any], limits: Any) -> list[tuple[str, str]]:
        """The preshape's primitive (tripod for explicit values, whose plan gives E and theta0) must be
        one of the cell's model, and explicit values synergy values of it."""
        preshape = values.get("preshape", "tripod")
        problem = limits.primitive_problem(preshape if isinstance(preshape, str) else "tripod", "grasp primitive")
        if problem:
            return [("preshape", problem)]
        if isinstance(preshape, list):
            problem = limits.synergy_problem(preshape, "preshape")
            if problem:
                return [("preshape", problem)]
        return []

    def initialise(self) -> None:
        self.t0 = self.clock.now()
        self.deadline = self.t0 + self.params["timeout_s"]
        self.shown: tuple[str, str] = ("", "")
        self.arm_goal_id = self.hand_goal_id = ""
        self._quiet_arm = self._quiet_state = NO_STATE
        self.problem = ""
        self.pending: Any = None
        self.detection = self.read("input")
        position = detection_position(self.detection)
        if position is None:
            self.problem = (f"no detection with a base-frame pose under {self.params['input']!r} "
                            "(run detect first; is the camera transform in the cell config?)")
            return
        self.target = position + np.asarray(self.params["offset_m"], float)
        orientation = self.params["orientation"]
        self.orientation = self.current_orientation() if orientation is None else orientation
        via = self.params["via_m"]
        self.legs = [self.target] if via is not None else []
        first = self.target if via is None else position + np.asarray(via, float)
        self.send_arm(first, self.orientation, self.params["speed_mps"])
        primitive = self.params["preshape"] if isinstance(self.params["preshape"], str) else "tripod"
        req = detection_request(self.detection) | {"primitive": primitive}
        self.pending = self.cell.synergy.plan_grasp(req, self.params["timeout_s"])

    def preshape_goal(self, plan: SynergyTrajectory) -> SynergyTrajectory:
        """A two-point plan from the plan's start to the preshape posture in `preshape_s`."""
        theta = np.asarray(plan.theta, float)
        mean = np.asarray(plan.mean, float)
        if isinstance(self.params["preshape"], str):
            i = int(round(self.params["preshape_fraction"] * (len(theta) - 1)))
            target, e = theta[i], mean[i]
        else:
            e = np.asarray(self.params["preshape"], float)
            E = np.asarray(plan.E, float)
            if E.shape[1] != e.size:
                raise ValueError(f"preshape has {e.size} synergy values, the model has {E.shape[1]}")
            target = E @ e + np.asarray(plan.theta0, float)      # Eq. 8
        state = self.cell.hand.state()
        start = theta[0] if state is None else state.position_rad
        n = mean.shape[1]
        return SynergyTrajectory(t=np.array([0.0, self.params["preshape_s"]]), mean=np.array([mean[0], e]),
                                 cov=np.zeros((2, n, n)), E=plan.E, theta0=plan.theta0,
                                 theta=np.array([start, target], dtype=float), primitive=plan.primitive,
                                 joint_names=plan.joint_names)

    def update(self) -> Status:
        if self.problem:
            return self.fail(self.problem)
        if self.pending is not None:
            if not self.pending.done():
                return self.running("planning the preshape")
            try:
                plan = self.pending.result()
                self.send_plan(self.preshape_goal(plan), self.detection)
            except Exception as exc:  # remote planning error or a wrong number of synergy values
                self.stop_arm_if_moving()
                return self.fail(f"cannot preshape: {exc}")
            finally:
                self.pending = None
        arm_state = self.cell.arm.state()
        state = self.poll_hand()
        if arm_state is self._quiet_arm and state is self._quiet_state and self.clock.now() <= self.deadline:
            return Status.RUNNING              # no news from arm or hand: nothing to re-evaluate
        self._quiet_arm = self._quiet_state = NO_STATE
        arm, fault = self.arm_status_of(arm_state)
        hand, state = self.goal_status_of(state)
        if arm == "aborted":
            self.stop_hand_if_moving()
            return self.fail(f"arm aborted the approach: {fault or 'no reason given'}")
        if hand in ("aborted", "watchdog"):
            self.stop_arm_if_moving()
            return self.fail(f"hand {hand} during preshape: {self.hand_fault(state)}")
        if arm == "done" and self.legs:             # at the via point: on to the grasp
            self.send_arm(self.legs.pop(0), self.orientation, self.params["speed_mps"])
            return self.running("approaching from the via point")
        if arm == "done" and hand in ("done", "contact"):
            t = self.target
            return self.succeed(f"at [{t[0]:.3f}, {t[1]:.3f}, {t[2]:.3f}] m, hand preshaped")
        if self.clock.now() > self.deadline:
            self.stop_arm_if_moving()
            self.stop_hand_if_moving()
            return self.fail(f"approach not finished within {self.params['timeout_s']:g} s "
                             f"(arm {arm}, hand {hand})")
        if (arm, hand) != self.shown:           # format the feedback only when it changes
            self.shown = (arm, hand)
            self.feedback_message = f"approaching (arm {arm}, hand {hand})"
        if arm_state is not None and arm_state.goal_id == self.arm_goal_id and hand != "pending":
            self._quiet_arm, self._quiet_state = arm_state, state
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID:
            self.cancel(getattr(self, "pending", None))
            self.stop_arm_if_moving()
            self.stop_hand_if_moving()


class CloseHandOnSynergy(HandGoalWatcher):
    """Close the hand along a synergy grasp plan until the fingers stop on contact (Eq. 2, 4, 7, 8)."""

    SKILL_NAME = "synergy_grasp"
    SUMMARY = "close the hand along a synergy grasp plan until contact"
    TITLE_PARAM = "primitive"
    READS = ("input",)
    WRITES = ("output",)
    PARAMETERS = {
        "primitive": Param(Str(GRASP_PRIMITIVES), help="grasp primitive"),
        "force_threshold_n": Param(Float(0.0, 50.0, "N", exclusive_lo=True), None,
                                   "stop a finger when its force passes this (N)"),
        "current_threshold_a": Param(Float(0.0, 10.0, "A", exclusive_lo=True), None,
                                     "stop a finger when its motor current passes this (A)"),
        "end_point": Param(Vector(None, Float(-5.0, 5.0)), None,
                           "synergy end-point [e1, e2, ...]; default: from the object (Eq. 7)"),
        "duration_s": Param(Float(0.0, 60.0, "s", exclusive_lo=True), 1.5, "duration of the grasp plan"),
        "timeout_s": Param(Float(0.0, 600.0, "s", exclusive_lo=True), 15.0, "time allowed for the grasp"),
        "input": Param(Str(), "detection", "blackboard key of the detection to grasp"),
        "output": Param(Str(), "grasp", "blackboard key the grasp result is written to"),
    }

    @classmethod
    def check_combination(cls, values: dict[str, Any]) -> list[tuple[str, str]]:
        if values.get("force_threshold_n") is not None and values.get("current_threshold_a") is not None:
            return [("current_threshold_a", "give at most one of 'force_threshold_n' and 'current_threshold_a'")]
        return []

    @classmethod
    def check_cell(cls, values: dict[str, Any], limits: Any) -> list[tuple[str, str]]:
        """The primitive must be one of the cell's model, an explicit end-point synergy values of it."""
        problem = limits.primitive_problem(values.get("primitive"), "grasp primitive")
        if problem:
            return [("primitive", problem)]
        if values.get("end_point") is not None:
            problem = limits.synergy_problem(values["end_point"], "end_point")
            if problem:
                return [("end_point", problem)]
        return []

    def initialise(self) -> None:
        self.t0 = self.clock.now()
        self.deadline = self.t0 + self.params["timeout_s"]
        self.hand_goal_id = ""
        self.problem = ""
        self.pending: Any = None
        self.plan: SynergyTrajectory | None = None
        self.f_shown = -1.0
        self.peak_force_n = 0.0               # the largest digit force sensed while our goal ran
        self.detection = self.read("input")
        if self.detection is None:
            self.problem = f"no detection under {self.params['input']!r} (run detect first)"
            return
        req = detection_request(self.detection) | {"primitive": self.params["primitive"],
                                                   "duration_s": self.params["duration_s"]}
        if self.params["end_point"] is not None:
            req["end_point"] = list(self.params["end_point"])
        self.pending = self.cell.synergy.plan_grasp(req, self.params["timeout_s"])

    def limits(self, n_joints: int) -> dict[str, Any]:
        f, a = self.params["force_threshold_n"], self.params["current_threshold_a"]
        return {"force_limit_n": None if f is None else np.full(n_joints, f),
                "current_limit_a": None if a is None else np.full(n_joints, a),
                "stop_on_contact": True}

    def update(self) -> Status:
        if self.problem:
            return self.fail(self.problem)
        if self.pending is not None:
            if not self.pending.done():
                return self.running(f"planning a {self.params['primitive']} grasp")
            try:
                self.plan = self.pending.result()
            except Exception as exc:  # the synergy backend's error, said as it said it
                return self.fail(f"grasp planning failed: {exc}")
            finally:
                self.pending = None
            self.send_plan(self.plan, self.detection, **self.limits(np.asarray(self.plan.theta).shape[1]))
        state = self.poll_hand()
        if state is self._quiet_state and self.clock.now() <= self.deadline:
            return Status.RUNNING              # no news from the hand: nothing to re-evaluate
        self._quiet_state = NO_STATE
        status, state = self.goal_status_of(state)
        force = 0.0 if state is None else float(state.grip_force_n)
        if state is not None and state.goal_id == self.hand_goal_id and len(state.force_n):
            self.peak_force_n = max(self.peak_force_n, float(np.max(state.force_n)))
        if status in ("contact", "done") and force > 0.0:
            synergy = state.synergy if state.synergy is not None else self.plan.mean[-1]
            self.write("output", {"plan": self.plan, "synergy": np.asarray(synergy, float),
                                  "grip_force_n": force, "goal_id": self.hand_goal_id})
            return self.succeed(f"grasped, grip force {force:.2f} N")
        if status == "contact":          # the digits stopped on contact, yet nothing presses now
            return self.fail("grip lost: the fingers stopped on contact but no grip force remains "
                             "(the object slipped out or was pushed away)")
        if status == "done" and self.peak_force_n >= TOUCHED_N:
            return self.fail(f"grip lost while closing: the fingers touched the object (up to "
                             f"{self.peak_force_n:.2f} N) but it slipped out or was pushed away, and the hand "
                             f"closed along the whole plan with nothing held")
        if status == "done":
            return self.fail("hand closed along the whole plan without touching the object")
        if status in ("aborted", "watchdog"):
            return self.fail(f"hand goal {status}: {self.hand_fault(state)}")
        if self.clock.now() > self.deadline:
            self.cell.hand.stop()
            return self.fail(f"no contact within {self.params['timeout_s']:g} s (hand goal {status})")
        if force != self.f_shown:             # format the feedback only when it changes
            self.f_shown = force
            self.feedback_message = f"closing (grip force {force:.2f} N)"
        if status == "active":
            self._quiet_state = state
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID:
            self.cancel(getattr(self, "pending", None))
            self.stop_hand_if_moving()
