"""The `arm` backend `mujoco`: moves the shared world's wrist target under speed and acceleration limits.

The hand hangs on a free wrist body welded to a mocap target (`ksyn_mujoco.world`). Each physics
step the controller moves the target along the straight line to the goal with a speed that ramps at
most `max_accel_mps2`, never exceeds min(goal speed, `max_speed_mps`) and slows down in time to stop
at the goal (v <= sqrt(2 a d)); the orientation turns along the shortest arc at most
`max_angular_speed_rad_s`. The state reports the physical wrist (the tool frame), not the target:
a hand blocked by the table or pulled by a heavy object lags its target. A goal ends "done" once
the target is there and the wrist within `reach_tol_m` of it. Workspace limits and goal checks are
the kinematic arm's (`ksyn_sim.arm.SimArm.workspace_problem`, shared by import). With `approach:
from_above` a goal below the tool is reached over the goal first, then straight down (the fingers
come down around an object instead of sweeping into it); other goals go in a straight line.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np

from ksyn_mujoco.world import acquire_world, release_world, rotate_vector
from ksyn_runtime.clock import Clock
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.messages import ArmGoal, ArmState, Pose


class MujocoArm:
    """Arm backend over the cell's MuJoCo world (module docstring).

    Parameters (cell `arm.params`): `home_m` ([0.30, 0, 0.40]), `max_speed_mps` (1.0),
    `max_accel_mps2` (2.0), `max_angular_speed_rad_s` (2.0), `reach_tol_m` (0.005), the kinematic
    arm's workspace (`shoulder_m`, `reach_m`, `min_reach_m`, `min_z_m`).
    """

    def __init__(self, *, clock: Clock | None = None, cell: dict | None = None, home_m: Any = (0.30, 0.0, 0.40),
                 max_speed_mps: float = 1.0, max_accel_mps2: float = 2.0, max_angular_speed_rad_s: float = 2.0,
                 reach_tol_m: float = 0.005, approach: str = "straight", **workspace: Any) -> None:
        from ksyn_sim.arm import SimArm

        for name, value in (("max_speed_mps", max_speed_mps), ("max_accel_mps2", max_accel_mps2),
                            ("max_angular_speed_rad_s", max_angular_speed_rad_s), ("reach_tol_m", reach_tol_m)):
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise UserInputError(f"arm mujoco: {name} must be a number > 0, got {value!r}")
        if approach not in ("straight", "from_above"):
            raise UserInputError(f"arm mujoco: approach must be 'straight' or 'from_above', got {approach!r}")
        self.approach = approach
        self.waypoints: list[np.ndarray] = []
        self.limits = SimArm(clock=clock, home_m=home_m, max_speed_mps=max_speed_mps,
                             max_angular_speed_rad_s=max_angular_speed_rad_s, **workspace)
        self.max_speed, self.max_accel = float(max_speed_mps), float(max_accel_mps2)
        self.max_angular = float(max_angular_speed_rad_s)
        self.reach_tol = float(reach_tol_m)
        from ksyn_mujoco.world import WorldSettings

        WorldSettings.from_cell(cell)                     # a bad world: an error now, not at connect
        self._cell, self._clock = cell, clock
        self.world = None
        self._lock = threading.Lock()
        home = np.asarray(home_m, float).reshape(3)
        self.target_p, self.target_q = home.copy(), np.array([1.0, 0.0, 0.0, 0.0])
        self.goal_p, self.goal_q, self.speed = home.copy(), self.target_q.copy(), 0.0
        self.v = 0.0
        self._offset = np.zeros(3)                        # the world's held_offset the targets are in
        self.goal_id, self.status, self.fault = "", "none", ""

    def connect(self) -> None:
        """Join the cell's world, put the wrist at home, start the world (idempotent)."""
        if self.world is None:
            w = self.world = acquire_world(self._cell, self._clock, self)
            with w.lock:
                w.place_wrist(self.target_p, self.target_q)
                w.controllers.append(self._control)
        self.world.start()

    def disconnect(self) -> None:
        """Stop the wrist and leave the world (the last backend stops it). Idempotent."""
        w = self.world
        if w is None:
            return
        self.stop()
        self.world = None
        release_world(w, self, self._control)

    def _need_world(self) -> None:
        if self.world is None:
            from ksyn_runtime.errors import DeviceNotConnectedError

            raise DeviceNotConnectedError("arm mujoco: call connect() first")

    def move(self, goal: ArmGoal) -> None:
        """Start moving to `goal`, or abort it with a fault saying why (the kinematic arm's checks)."""
        self._need_world()
        with self.world.lock:
            problem = self.limits._goal_problem(goal, self.target_p)
            self.goal_id = goal.goal_id
            if problem:
                self.goal_p, self.goal_q, self.v = self.target_p.copy(), self.target_q.copy(), 0.0
                self.waypoints = [self.goal_p]
                self.status, self.fault = "aborted", f"arm goal {goal.goal_id!r}: {problem}"
                return
            q = np.asarray(goal.pose.orientation, float)
            self.goal_p = np.asarray(goal.pose.position_m, float).reshape(3).copy()
            self.goal_q = q / np.linalg.norm(q)
            self.speed = min(float(goal.speed_mps), self.max_speed)
            self.waypoints = [self.goal_p]
            if self.approach == "from_above" and self.goal_p[2] < self.target_p[2] - 0.01:
                self.waypoints = [np.array([self.goal_p[0], self.goal_p[1], self.target_p[2]]), self.goal_p]
            self.status, self.fault = "active", ""

    def stop(self) -> None:
        """Stop the target where it is; an active goal ends "aborted"."""
        if self.world is None:
            return
        with self.world.lock:
            self.goal_p, self.goal_q, self.v = self.target_p.copy(), self.target_q.copy(), 0.0
            self.waypoints = [self.goal_p]
            if self.status == "active":
                self.status, self.fault = "aborted", "stopped"

    def state(self) -> ArmState:
        self._need_world()
        with self.world.lock:
            p, q = self.world.tool_pose()
            return ArmState(stamp_s=self.world.stamp(), pose=Pose(position_m=p, orientation=q, frame_id="base"),
                            goal_id=self.goal_id, goal_status=self.status, fault=self.fault)

    def _control(self, model: Any, data: Any, t: float) -> None:
        from ksyn_sim.arm import quaternion_slerp, rotation_angle_rad

        dt = model.opt.timestep
        shift = self.world.held_offset - self._offset
        if shift.any():                                   # the tool frame moved onto a held object: the wrist stays
            moved = rotate_vector(self.target_q, shift)
            self.target_p, self.goal_p = self.target_p + moved, self.goal_p + moved
            self.waypoints = [w + moved for w in self.waypoints]
            self._offset = self.world.held_offset.copy()
        if len(self.waypoints) > 1 and float(np.linalg.norm(self.waypoints[0] - self.target_p)) <= 1e-9:
            self.waypoints.pop(0)
        aim = self.waypoints[0] if self.waypoints else self.goal_p
        d = aim - self.target_p
        dist = float(np.linalg.norm(d))
        if dist > 1e-9:
            v_max = min(self.speed if self.status == "active" else self.max_speed, math.sqrt(2 * self.max_accel * dist))
            self.v = min(self.v + self.max_accel * dt, v_max)
            step = min(self.v * dt, dist)
            self.target_p = self.target_p + d / dist * step
        else:
            self.v = 0.0
        angle = rotation_angle_rad(self.target_q, self.goal_q)
        if angle > 1e-6:
            self.target_q = quaternion_slerp(self.target_q, self.goal_q, min(1.0, self.max_angular * dt / angle))
        self.world.set_wrist_target(self.target_p, self.target_q)
        if self.status == "active" and len(self.waypoints) <= 1 and dist <= 1e-9 and angle <= 1e-3:
            p, _ = self.world.tool_pose()
            if float(np.linalg.norm(p - self.goal_p)) <= self.reach_tol:
                self.status = "done"
