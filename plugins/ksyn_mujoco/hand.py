"""The `hand` backend `mujoco`: the INSPIRE hand of the shared MuJoCo world, forces from the physics.

Each physics step the controller sets the six position actuators to the reference r(t) of the
active goal (linear between the goal's samples, rate-limited to the spec's joint speeds), in the
spec's radians mapped linearly onto the URDF's joint range. Nothing places an object between the
fingers: a finger touches what the physics puts there.

Forces and currents: `force_n` per digit is the sum of the normal contact forces MuJoCo finds
between that digit's links and anything that is not the hand (object, table); `current_a` is the
spec's current model of that force (free current while moving plus a current per newton, capped at
the stall current). The grasp stop is the real hand's: while closing, a digit whose current reaches
the goal's `current_limit_a` (default for `stop_on_contact` goals: the spec's grasp threshold,
0.288 A = 2.38 N for the INSPIRE) or whose force reaches `force_limit_n` stops: its reference is
frozen where it is, so the actuator keeps pressing with what it pressed then (kp x the lag).
"Moving" in the current model is the drive's motion, as on the real hand and the kinematic cell: a
digit whose reference still advances draws the free current even when its link is blocked by the
object (the linear drive keeps running while the force builds), so a closing digit stops at the
spec's 2.38 N, not at the 2.88 N a blocked-link reading would need.

Goal life cycle: the core's `ksyn_runtime.hands.tracker.GoalTracker`, as every hand backend: a
goal that arrives while digits press on something is applied to them as an increment from their
frozen reference (manipulation about a grasp, Δq = E Δe); interpolation, goal end, synergy echo and
the watchdog (no goal, command or heartbeat for `watchdog_s` of `watchdog_clock` while a goal is
active or a finger moves: hold, goal status "watchdog") are the tracker's. This backend adds the
physics: a `stop_on_contact` goal whose plan ends before a closing digit touched keeps closing that
digit at `squeeze_speed` until it stops or reaches its limit (the tracker's `extra`), and the
reference is rate-limited to the spec's joint speeds.

A digit is its closing joint and the joints that carry it without links of their own (the thumb's
rotation carries the thumb, `World.joint_digit`). The digit stops as a whole: when the thumb stops
on contact, its rotation's reference is frozen too, so the thumb holds where it stopped instead of
being swung on by the rest of the grasp's plan (the grasp plans end by turning the rotation about
0.3 rad back towards open, which pushed the lemon off the middle finger: a pinch instead of the
paper's tripod). And the digit presses as a whole: a manipulation goal applies its increment to the
carrying joint of a pressing digit from where that joint holds, like to the digit's closing joint.

`grip_force_n` is the kinematic cell's contract: the mean force over the grasp's engaged digits,
the digits of the catalogue grasp type of the grasp's object (`ksyn_runtime.objects`; a tripod:
thumb, index, middle) or, for an object the catalogue does not know, the closing digits that
touched something during the last grasp (a `stop_on_contact` goal); an engaged digit that never
touched or lost contact counts 0 (a real loss, shown, so the value is also continuous); 0 with no
contact. Engagement lasts until the next grasp or an open command.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ksyn_mujoco.world import acquire_world, release_world
from ksyn_runtime.clock import Clock
from ksyn_runtime.errors import DeviceNotConnectedError, UserInputError
from ksyn_runtime.hands.tracker import GoalTracker
from ksyn_runtime.messages import HandCommand, HandGoal, HandState

REACHED_TOL_RAD = 0.02
MOVING_EPS_RAD_S = 0.05
#: A contact force below this (N) is noise of the contact solver, not a touch.
TOUCH_N = 0.05
#: A goal whose digits have not arrived this long after its end is aborted (s of sim time).
SETTLE_S = 2.0
#: A sensed held-object offset larger than this (m) is not believed (a contact far from the grasp).
MAX_HELD_OFFSET_M = 0.06


class MujocoHand:
    """Hand backend over the cell's MuJoCo world (module docstring).

    Parameters (cell `hand.params`): `spec` (the hand spec, default the backend's declared inspire),
    `watchdog_s` (0.2 s of `watchdog_clock`, wall time by default), `safety_force_n` (8 N: any goal
    or command stops a digit there), `squeeze_speed` (0.2 of full speed).
    """

    def __init__(self, *, clock: Clock | None = None, cell: dict | None = None, watchdog_s: float = 0.2,
                 safety_force_n: float = 8.0, squeeze_speed: float = 0.2, spec: str | None = None,
                 watchdog_clock: Callable[[], float] = time.monotonic) -> None:
        for name, value in (("watchdog_s", watchdog_s), ("safety_force_n", safety_force_n),
                            ("squeeze_speed", squeeze_speed)):
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise UserInputError(f"hand mujoco: {name} must be a number > 0, got {value!r}")
        from ksyn_mujoco.handspec import hand_facts
        from ksyn_mujoco.world import WorldSettings

        self._cell, self._clock = cell, clock
        self.world: Any = None
        self.facts = hand_facts(WorldSettings.from_cell(cell).hand)      # a bad world: an error now
        if spec is not None and spec != self.facts.name:
            raise UserInputError(f"hand mujoco: the world's hand is {self.facts.name!r}, not {spec!r}")
        self.joint_names = self.facts.joint_names
        self.tracker = GoalTracker(self.facts, watchdog_s=float(watchdog_s), watchdog_clock=watchdog_clock)
        self.safety_force_n = float(safety_force_n)
        self.squeeze_speed = min(float(squeeze_speed), 1.0)
        n = self.facts.n_joints
        self.reference = self.facts.open_posture_rad.copy()
        self.target = self.reference.copy()          # a command's target, reached at the joint speeds
        self.stopped = np.zeros(n, bool)
        self.force = np.zeros(n)
        self.force_limit = np.full(n, self.safety_force_n)
        self.current_limit = np.full(n, np.inf)
        self.squeezing = np.zeros(n, bool)
        self.engaged = np.zeros(n, bool)        # digits that touched during the last grasp
        self.grasp_digits: np.ndarray | None = None   # the catalogue grasp's digits of the last grasp's object
        self.driving = np.zeros(n, bool)        # the drive moves: the reference advanced this step
        self.speed = 1.0
        self.commanded = False
        self.fault = ""

    # ---- lifecycle ------------------------------------------------------------------------------
    def connect(self) -> None:
        """Join the cell's world (built by the first backend that connects) and start it (idempotent)."""
        if self.world is None:
            w = self.world = acquire_world(self._cell, self._clock, self)
            with w.lock:
                w.controllers.append(self._control)
                w.data.ctrl[w.actuator_ids] = w.urdf_from_spec(self.reference)
                w.data.qpos[w.joint_qpos] = w.urdf_from_spec(self.reference)
                w.mj.mj_forward(w.model, w.data)
        self.tracker.feed()
        self.world.start()

    def disconnect(self) -> None:
        """Hold the posture and leave the world (the last backend stops it). Idempotent."""
        w = self.world
        if w is None:
            return
        with w.lock:
            self._hold("aborted")
        self.world = None
        release_world(w, self, self._control)

    def _need_world(self) -> None:
        if self.world is None:
            raise DeviceNotConnectedError("hand mujoco: call connect() first")

    # ---- HandBackend ------------------------------------------------------------------------------
    def follow(self, goal: HandGoal) -> None:
        from ksyn_mujoco.handspec import check_goal

        self._need_world()
        g = check_goal(goal, self.facts)
        with self.world.lock:
            n = self.facts.n_joints
            holding = self.stopped | (self._digit_force() > TOUCH_N)
            self.tracker.start(g, self.world.t, self.reference, holding)
            self.force_limit = np.minimum(self.safety_force_n if g.force_limit_n is None else g.force_limit_n,
                                          self.safety_force_n) * np.ones(n)
            if g.current_limit_a is not None:
                self.current_limit = np.asarray(g.current_limit_a, float)
            elif g.stop_on_contact:
                self.current_limit = self.facts.grasp_current_threshold_a.copy()
            else:
                self.current_limit = np.full(n, np.inf)
            closing = self.facts.closing_mask & (g.position_rad[-1] < g.position_rad[0] - REACHED_TOL_RAD)
            self.squeezing = closing if g.stop_on_contact else np.zeros(n, bool)
            if g.stop_on_contact and not holding.any():
                self.engaged = np.zeros(n, bool)
            if g.stop_on_contact:
                self.grasp_digits = self._catalogue_digits(goal.object_label)
            self.stopped[:] = False
            self.speed, self.commanded, self.fault = 1.0, True, ""

    def command(self, cmd: HandCommand) -> None:
        from ksyn_mujoco.handspec import check_command

        self._need_world()
        target = check_command(cmd, self.facts)
        with self.world.lock:
            if cmd.mode == "heartbeat":
                self.tracker.feed()
                return
            self.tracker.accept()
            if cmd.mode == "open":
                target = self.facts.open_posture_rad.copy()
                self.engaged = np.zeros(self.facts.n_joints, bool)
                self.grasp_digits = None
                self.world.held_offset = np.zeros(3)      # nothing held: the tool frame is the grasp centre
            elif cmd.mode == "hold":
                target = self.world.hand_position()
            self._end_goal("aborted")
            self.target = np.asarray(target, float)
            n = self.facts.n_joints
            self.force_limit = np.full(n, self.safety_force_n)
            self.current_limit = np.full(n, np.inf)
            self.squeezing = np.zeros(n, bool)
            self.stopped[:] = False
            self.speed = min(float(cmd.speed), 1.0)
            self.commanded, self.fault = True, ""

    def stop(self) -> None:
        if self.world is None:
            return
        with self.world.lock:
            self._hold("aborted")

    def state(self) -> HandState:
        self._need_world()
        w = self.world
        with w.lock:
            position = w.hand_position()
            velocity = w.hand_velocity()
            force = self.force.copy()
            moving = self.driving | (np.abs(velocity) > MOVING_EPS_RAD_S) & (
                np.abs(self.reference - position) > REACHED_TOL_RAD)
            current = self.facts.current_from_force(force, moving)
            status = []
            for i in range(self.facts.n_joints):
                if not self.commanded:
                    status.append("idle")
                elif self.stopped[i] or (force[i] > TOUCH_N and not moving[i]):
                    status.append("contact")
                elif moving[i]:
                    status.append("moving")
                else:
                    status.append("reached")
            engaged = self.grip_digits()
            grip = float(force[engaged].mean()) if engaged.any() and (force[engaged] > TOUCH_N).any() else 0.0
            t = self.tracker
            return HandState(stamp_s=w.stamp(), position_rad=position, target_rad=self.reference.copy(),
                             force_n=force, current_a=current, finger_status=status, goal_id=t.goal_id,
                             goal_status=t.status, grip_force_n=grip, synergy=t.synergy(w.t),
                             fault=self.fault or t.watchdog_fault, joint_names=self.joint_names)

    # ---- the controller (world thread, lock held) ---------------------------------------------------
    def _control(self, model: Any, data: Any, t: float) -> None:
        w = self.world
        position = w.hand_position()
        velocity = w.hand_velocity()
        self.force = w.digit_forces()
        step = self.facts.max_speed_rad_s * self.speed * model.opt.timestep
        goal = self.tracker.goal if self.tracker.active else None
        if goal is not None:
            extra = None
            tau = self.tracker.tau(t)
            if goal.stop_on_contact and tau > goal.duration_s:
                more = self.squeezing & ~self.stopped
                extra = -np.where(more, self.squeeze_speed * self.facts.max_speed_rad_s * (tau - goal.duration_s), 0.0)
            aim = self.tracker.reference(t, extra)
        else:
            aim = self.target
        ref = self.reference + np.clip(aim - self.reference, -step, step)
        ref = np.where(self.stopped, self.reference, ref)
        self.driving = np.abs(ref - self.reference) > MOVING_EPS_RAD_S * model.opt.timestep
        self.reference = ref
        moving = np.abs(velocity) > MOVING_EPS_RAD_S
        current = self.facts.current_from_force(self.force, moving | self.driving)
        closing_now = velocity < -MOVING_EPS_RAD_S
        over = ~self.stopped & self.facts.closing_mask & (self.reference < position + REACHED_TOL_RAD) & (
            (current >= self.current_limit) & (closing_now | (self.force > TOUCH_N)) | (self.force >= self.force_limit))
        self.stopped |= over
        self.stopped |= self.stopped[w.joint_digit]          # a stopped digit holds all its drives
        if goal is not None and goal.stop_on_contact:
            self.engaged |= self.facts.closing_mask & (self.force > TOUCH_N)
        data.ctrl[w.actuator_ids] = w.urdf_from_spec(self.reference)
        if goal is not None:
            if goal.stop_on_contact:
                closing = self.squeezing & ~self.stopped & (self.reference > self.facts.lower_rad + REACHED_TOL_RAD)
            else:
                closing = np.zeros(self.facts.n_joints, bool)
            blocked = (self._digit_force() > TOUCH_N) & ~moving
            reached = blocked | (np.abs(aim - position) <= REACHED_TOL_RAD)
            status = self.tracker.outcome(t, self.stopped, closing, reached, settle_s=SETTLE_S)
            if status == "aborted":
                self.fault = self._not_arrived(~(self.stopped | reached))
            if status is not None:
                if goal.stop_on_contact and status == "contact":
                    self._sense_held()
                self._end_goal(status)
        if self.tracker.watchdog(bool(moving.any())):
            self._hold("watchdog")

    def grip_digits(self) -> np.ndarray:
        """The digits `grip_force_n` averages over (n,) bool: the kinematic cell's contract.

        For an object of the catalogue (`ksyn_runtime.objects`) these are the digits of its grasp type
        (a tripod: thumb, index, middle), whether they touched or not: a grasp digit that never touched
        or let go of the object counts 0, a real loss the mean shows. For an object the catalogue does
        not know, the closing digits that touched something during the last grasp.
        """
        digits = self.engaged if self.grasp_digits is None else self.grasp_digits
        return digits & self.facts.closing_mask

    def _catalogue_digits(self, label: str) -> np.ndarray | None:
        """The digits of the catalogue grasp of object `label` (None for an object the catalogue or the hand lacks)."""
        from ksyn_runtime.objects import OBJECTS

        model = OBJECTS.get(label) if label else None
        if model is None or model.grasp not in self.facts.grasp_fingers:
            return None
        return self.facts.engaged_mask(model.grasp)

    def _digit_force(self) -> np.ndarray:
        """The contact force on each joint's digit (N): a joint without links of its own (the thumb's
        rotation, whose links the bend owns) feels the force of the digit it moves, so it counts as blocked
        when that digit presses on something."""
        return self.force[self.world.joint_digit]

    def _sense_held(self) -> None:
        """After a grasp: put the tool frame's vertical axis through the held object, as the hand senses it.

        The tasks' tool frame holds the object straight below it (the kinematic cell's convention); the
        closed hand holds it where the closure's equilibrium and perception's bias put it, not at the
        nominal grasp centre. The hand's contacts tell where (`World.held_point_in_tool`); its offset
        across the approach axis (tool x, y) becomes the tool frame's shift. The depth stays the
        nominal grasp centre's: the carry heights of the tasks are set for it.
        """
        w = self.world
        point = w.held_point_in_tool()
        if point is None:
            return
        offset = np.array([point[0], point[1], 0.0])
        if float(np.linalg.norm(offset)) <= MAX_HELD_OFFSET_M:
            w.held_offset = offset

    def _not_arrived(self, late: np.ndarray) -> str:
        """Why a goal was aborted at its settle time: the digits that neither arrived nor stopped, and their force."""
        names = ", ".join(f"{self.joint_names[i]} ({self.force[i]:.2f} N)" for i in np.flatnonzero(late))
        reason = (f"digits {names or 'none'} neither reached the plan's end nor stopped on contact "
                  f"{SETTLE_S:g} s after it ended (blocked below the stop current, or held back)")
        return reason + self._lost_contact()

    def _lost_contact(self) -> str:
        """The digits that touched something during the grasp and feel nothing now, said as a clause ("" if none):
        what the fingers sense when the object was pushed away (a tall object tipped over) before the grasp closed."""
        lost = self.engaged & self.facts.closing_mask & (self.force <= TOUCH_N)
        if not lost.any():
            return ""
        names = ", ".join(self.joint_names[i] for i in np.flatnonzero(lost))
        return f"; {names} touched the object and lost it (pushed away before the grasp closed)"

    def _hold(self, status: str) -> None:
        self.reference = np.where(self.stopped, self.reference, self.world.hand_position())
        self.target = self.reference.copy()
        self._end_goal(status)

    def _end_goal(self, status: str) -> None:
        if self.tracker.end(status, self.world.t):
            self.target = self.reference.copy()      # stay where the goal left the hand
