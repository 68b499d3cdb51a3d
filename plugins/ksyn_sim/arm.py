"""The simulated arm: a kinematic tool frame that moves in straight lines inside a workspace.

No dynamics and no joints: the tool (hand) frame moves from where it is to the goal pose along the
straight line between them at a constant speed, min(goal `speed_mps`, `max_speed_mps`), while its
orientation turns along the shortest arc (quaternion slerp, (w, x, y, z)) at the same share of the
way, limited to `max_angular_speed_rad_s`. The pose at any instant is evaluated exactly from the
clock, so a `SimClock` faster than real time is followed at any rate.

Workspace (base frame, metres): a reach shell around `shoulder_m` — a goal farther than
`reach_m` or nearer than `min_reach_m` is out — and above `min_z_m` (the table). The straight
path must stay out of the inner sphere too (the outer sphere and the half-space are convex, so the
path stays inside them when its ends do). A goal that breaks a limit, or that is malformed (non-finite
numbers, a zero quaternion, a speed ≤ 0), is not started: its status is "aborted" and `fault` says
where the goal is and which limit it breaks. `stop()` halts the tool where it is ("aborted", fault
"stopped").
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np

from ksyn_runtime.clock import Clock, WallClock
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.loop import LoopThread
from ksyn_runtime.messages import ArmGoal, ArmState, Pose


def _unit_quaternion(q: Any) -> np.ndarray | None:
    """`q` (w, x, y, z) normalised, or None when it is not 4 finite numbers with a norm > 0."""
    try:
        q = np.asarray(q, dtype=float).reshape(4)
    except (TypeError, ValueError):
        return None
    n = float(np.linalg.norm(q))
    if not math.isfinite(n) or n < 1e-9:
        return None
    return q / n


def quaternion_slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    """Spherical interpolation between unit quaternions (w, x, y, z) along the shortest arc, s ∈ [0, 1]."""
    dot = float(np.dot(q0, q1))
    if dot < 0:                     # q and −q are the same rotation: take the short way
        q1, dot = -q1, -dot
    if dot > 0.9995:                # nearly equal: linear interpolation is exact enough and stable
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = math.acos(min(dot, 1.0))
    return (math.sin((1 - s) * theta) * q0 + math.sin(s * theta) * q1) / math.sin(theta)


def rotation_angle_rad(q0: np.ndarray, q1: np.ndarray) -> float:
    """The angle of the rotation from q0 to q1, radians in [0, π]."""
    return 2.0 * math.acos(min(1.0, abs(float(np.dot(q0, q1)))))


class SimArm:
    """The `arm` backend `sim` (see the module docstring).

    Parameters (cell `arm.params`): `home_m` ([0.30, 0.0, 0.40]) and `home_orientation`
    ([1, 0, 0, 0]) the start pose; `max_speed_mps` (1.0); `max_angular_speed_rad_s` (2.0);
    `shoulder_m` ([0, 0, 0]), `reach_m` (0.85), `min_reach_m` (0.10), `min_z_m` (−0.02);
    `poll_s` (0.02, wall seconds between the thread's updates).
    """

    def __init__(self, *, clock: Clock | None = None, cell: dict | None = None,
                 home_m: Any = (0.30, 0.0, 0.40), home_orientation: Any = (1.0, 0.0, 0.0, 0.0),
                 max_speed_mps: float = 1.0, max_angular_speed_rad_s: float = 2.0,
                 shoulder_m: Any = (0.0, 0.0, 0.0), reach_m: float = 0.85, min_reach_m: float = 0.10,
                 min_z_m: float = -0.02, poll_s: float = 0.02) -> None:
        self.clock: Clock = clock or WallClock()
        self.shoulder = self._vector(shoulder_m, "shoulder_m")
        for name, value in (("max_speed_mps", max_speed_mps), ("max_angular_speed_rad_s", max_angular_speed_rad_s),
                            ("reach_m", reach_m), ("poll_s", poll_s)):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise UserInputError(f"arm sim: {name} must be a number > 0, got {value!r}")
        if not (isinstance(min_reach_m, int | float) and 0 <= min_reach_m < reach_m):
            raise UserInputError(f"arm sim: min_reach_m must be in [0, reach_m={reach_m}), got {min_reach_m!r}")
        if not (isinstance(min_z_m, int | float) and math.isfinite(min_z_m)):
            raise UserInputError(f"arm sim: min_z_m must be a number of metres, got {min_z_m!r}")
        self.max_speed_mps = float(max_speed_mps)
        self.max_angular_speed = float(max_angular_speed_rad_s)
        self.reach_m, self.min_reach_m, self.min_z_m = float(reach_m), float(min_reach_m), float(min_z_m)
        self.poll_s = float(poll_s)
        home = self._vector(home_m, "home_m")
        home_q = _unit_quaternion(home_orientation)
        if home_q is None:
            raise UserInputError(f"arm sim: home_orientation must be a quaternion (w, x, y, z), got {home_orientation!r}")
        problem = self.workspace_problem(home)
        if problem:
            raise UserInputError(f"arm sim: home_m {problem}")
        self._lock = threading.Lock()
        self._loop = LoopThread(self._run, "ksyn-sim-arm")
        # motion segment: from (p0, q0) at t0 to (p1, q1) at t0 + duration
        self._p0, self._q0 = home, home_q
        self._p1, self._q1 = home.copy(), home_q.copy()
        self._t0, self._duration = 0.0, 0.0
        self._goal_id, self._status, self._fault = "", "none", ""

    # ---- limits ---------------------------------------------------------------------------------
    def workspace_problem(self, position: np.ndarray, start: np.ndarray | None = None) -> str:
        """Why `position` (or the straight path from `start` to it) is outside the workspace, or ""."""
        p = np.asarray(position, float)
        where = f"({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m"
        r = float(np.linalg.norm(p - self.shoulder))
        if r > self.reach_m:
            return f"{where} is {r:.3f} m from the shoulder, beyond the reach of {self.reach_m:.3f} m"
        if r < self.min_reach_m:
            return f"{where} is {r:.3f} m from the shoulder, inside the minimum reach of {self.min_reach_m:.3f} m"
        if p[2] < self.min_z_m:
            return f"{where} is below the table limit z = {self.min_z_m:.3f} m"
        if start is not None:
            d = p - start
            length2 = float(d @ d)
            s = 0.0 if length2 == 0 else float(np.clip((self.shoulder - start) @ d / length2, 0.0, 1.0))
            closest = float(np.linalg.norm(start + s * d - self.shoulder))
            if closest < self.min_reach_m:
                return (f"the straight path to {where} passes {closest:.3f} m from the shoulder, inside the "
                        f"minimum reach of {self.min_reach_m:.3f} m")
        return ""

    # ---- lifecycle ------------------------------------------------------------------------------
    def connect(self) -> None:
        """Start the arm's thread (idempotent)."""
        if self._loop.started:
            return
        with self._lock:
            now = self.clock.now()
            self._t0 = now           # a segment of zero length: at home, now
        self._loop.start()

    def disconnect(self) -> None:
        """Stop where the arm is and end the thread (idempotent)."""
        self._loop.stop()
        self.stop()

    # ---- ArmBackend -----------------------------------------------------------------------------
    def move(self, goal: ArmGoal) -> None:
        """Start moving to `goal` (replacing any motion), or abort it with a fault saying why."""
        with self._lock:
            now = self.clock.now()
            p_now, q_now = self._pose_at(now)
            self._finish(now)
            problem = self._goal_problem(goal, p_now)
            self._goal_id = goal.goal_id
            if problem:
                self._hold(p_now, q_now, now)
                self._status, self._fault = "aborted", f"arm goal {goal.goal_id!r}: {problem}"
                return
            p1 = np.asarray(goal.pose.position_m, float).reshape(3)
            q1 = _unit_quaternion(goal.pose.orientation)
            assert q1 is not None
            speed = min(float(goal.speed_mps), self.max_speed_mps)
            duration = max(float(np.linalg.norm(p1 - p_now)) / speed,
                           rotation_angle_rad(q_now, q1) / self.max_angular_speed)
            self._p0, self._q0, self._p1, self._q1 = p_now, q_now, p1, q1
            self._t0, self._duration = now, duration
            self._status, self._fault = ("active" if duration > 0 else "done"), ""

    def stop(self) -> None:
        """Stop where the arm is; an active goal ends "aborted"."""
        with self._lock:
            now = self.clock.now()
            self._finish(now)
            p, q = self._pose_at(now)
            self._hold(p, q, now)
            if self._status == "active":
                self._status, self._fault = "aborted", "stopped"

    def state(self) -> ArmState:
        """The tool pose and goal progress at this instant."""
        with self._lock:
            now = self.clock.now()
            self._finish(now)
            p, q = self._pose_at(now)
            return ArmState(stamp_s=now, pose=Pose(position_m=p, orientation=q, frame_id="base"),
                            goal_id=self._goal_id, goal_status=self._status, fault=self._fault)

    # ---- internals ------------------------------------------------------------------------------
    def _goal_problem(self, goal: ArmGoal, start: np.ndarray) -> str:
        if goal.pose.frame_id not in ("base", ""):
            return f"pose is in frame {goal.pose.frame_id!r}; the arm takes poses in the base frame"
        try:
            p = np.asarray(goal.pose.position_m, dtype=float).reshape(3)
        except (TypeError, ValueError):
            return f"position_m must be 3 numbers (m), got {goal.pose.position_m!r}"
        if not np.all(np.isfinite(p)):
            return f"position_m must be finite, got {p.tolist()}"
        if _unit_quaternion(goal.pose.orientation) is None:
            return f"orientation must be a non-zero quaternion (w, x, y, z), got {goal.pose.orientation!r}"
        speed = goal.speed_mps
        if not (isinstance(speed, int | float) and math.isfinite(speed) and speed > 0):
            return f"speed_mps must be > 0, got {speed!r}"
        return self.workspace_problem(p, start)

    def _pose_at(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        if self._duration <= 0:
            return self._p1.copy(), self._q1.copy()
        s = float(np.clip((now - self._t0) / self._duration, 0.0, 1.0))
        return self._p0 + s * (self._p1 - self._p0), quaternion_slerp(self._q0, self._q1, s)

    def _finish(self, now: float) -> None:
        if self._status == "active" and now - self._t0 >= self._duration:
            self._status = "done"

    def _hold(self, p: np.ndarray, q: np.ndarray, now: float) -> None:
        self._p0, self._q0, self._p1, self._q1 = p, q, p.copy(), q.copy()
        self._t0, self._duration = now, 0.0

    @staticmethod
    def _vector(value: Any, name: str) -> np.ndarray:
        try:
            v = np.asarray(value, dtype=float).reshape(3)
        except (TypeError, ValueError):
            raise UserInputError(f"arm sim: {name} must be 3 numbers (m), got {value!r}") from None
        if not np.all(np.isfinite(v)):
            raise UserInputError(f"arm sim: {name} must be finite, got {value!r}")
        return v

    def _run(self) -> None:
        while self._loop.running.is_set():
            with self._lock:
                self._finish(self.clock.now())
            time.sleep(self.poll_s)
