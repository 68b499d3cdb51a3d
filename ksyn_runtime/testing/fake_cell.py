"""A fake cell with instant, scriptable clients: for skill tests, runner tests and `ksyn bench tree`.

It has the shape of the cell `ksyn_runtime.bus.open_cell` yields (`perception`, `synergy`,
`hand`, `arm` clients, `clock`, `publish_tree`, `set_outcome`) but no bus, no threads and
no physics: requests answer after `latency_s` of the cell clock, hand and arm goals finish after
their duration. With a `ksyn_runtime.clock.ManualClock` (advanced by the runner's `sleep`) a whole
task runs in microseconds and deterministically.

    cell = FakeCell(scene=("bulb", "socket"))
    cell.hand.calls          # every call the skills made, for assertions
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ksyn_runtime.clock import ManualClock
from ksyn_runtime.messages import (
    ArmGoal,
    ArmState,
    Detection,
    DetectResult,
    HandCommand,
    HandGoal,
    HandState,
    Pose,
    SynergyTrajectory,
)


class FakePending:
    """A bus request's answer: done once the clock passes `ready_at`; `error` is raised by result()."""

    def __init__(self, clock: Any, value: Any = None, error: Exception | None = None,
                 latency_s: float = 0.0) -> None:
        self.clock = clock
        self.value = value
        self.error = error
        self.ready_at = clock.now() + latency_s
        self.cancelled = False

    def done(self) -> bool:
        return self.cancelled or self.clock.now() >= self.ready_at

    def result(self) -> Any:
        if self.cancelled:
            raise TimeoutError("request cancelled")
        if self.error is not None:
            raise self.error
        return self.value

    def cancel(self) -> None:
        self.cancelled = True


#: Where the fake scene puts objects (base frame, m), by label.
SCENE_POSITIONS = {"bulb": (0.45, 0.05, 0.05), "socket": (0.45, -0.20, 0.03), "lemon": (0.40, 0.0, 0.03),
                   "glass": (0.40, -0.25, 0.06), "spray": (0.50, 0.10, 0.11), "board": (0.70, 0.0, 0.10)}


def fake_detection(label: str, score: float = 0.9) -> Detection:
    """A detection of `label` at its SCENE_POSITIONS place (default: in front of the robot)."""
    c = np.asarray(SCENE_POSITIONS.get(label, (0.45, 0.0, 0.05)), float)
    extent = np.array([0.06, 0.06, 0.08])
    return Detection(label=label, score=score, centroid_camera=c + [0.0, 0.0, 0.6], extent_camera=extent,
                     centroid_base=c, extent_base=extent, axes_base=np.eye(3), n_points=500)


@dataclass
class _Recorder:
    calls: list[tuple[str, Any]] = field(default_factory=list)

    def record(self, what: str, arg: Any = None) -> None:
        self.calls.append((what, arg))

    def names(self) -> list[str]:
        return [c[0] for c in self.calls]


class FakePerception(_Recorder):
    def __init__(self, clock: Any, scene: tuple[str, ...], latency_s: float = 0.0,
                 error: Exception | None = None) -> None:
        super().__init__()
        self.clock = clock
        self.detections = [fake_detection(label) for label in scene]
        self.latency_s = latency_s
        self.error = error

    def detect(self, label: str, timeout_s: float) -> FakePending:
        self.record("detect", label)
        result = DetectResult(detections=list(self.detections),
                              reason="" if self.detections else "no clusters above the table")
        return FakePending(self.clock, result, self.error, self.latency_s)


#: The fake hand's joints (any six names: the fake cell checks no hand spec).
FAKE_JOINTS: tuple[str, ...] = tuple(f"joint{i}" for i in range(6))
E_FAKE = np.array([[0.8, 0.1], [0.8, 0.1], [0.8, 0.2], [0.7, 0.5], [0.4, -0.6], [0.1, 0.9]])


def _trajectory(points: list[tuple[float, list[float]]], primitive: str, n: int = 20) -> SynergyTrajectory:
    """A piecewise-linear synergy trajectory through `points` (t, e), mapped by E_FAKE (Eq. 8)."""
    ts = np.array([p[0] for p in points], float)
    es = np.array([p[1] for p in points], float)
    t = np.linspace(ts[0], ts[-1], n)
    mean = np.column_stack([np.interp(t, ts, es[:, j]) for j in range(es.shape[1])])
    E = E_FAKE[:, : mean.shape[1]]
    theta0 = np.full(6, 0.2)
    return SynergyTrajectory(t=t - t[0], mean=mean, cov=np.tile(np.eye(mean.shape[1]) * 1e-4, (n, 1, 1)),
                             E=E, theta0=theta0, theta=mean @ E.T + theta0, primitive=primitive,
                             joint_names=FAKE_JOINTS)


class FakeSynergy(_Recorder):
    def __init__(self, clock: Any, latency_s: float = 0.0, error: Exception | None = None) -> None:
        super().__init__()
        self.clock = clock
        self.latency_s = latency_s
        self.error = error
        self._plans: dict[tuple, SynergyTrajectory] = {}

    def plan_grasp(self, request: dict[str, Any], timeout_s: float) -> FakePending:
        self.record("plan_grasp", request)
        end = request.get("end_point") or [0.1, 0.3]
        key = ("grasp", request.get("primitive", ""), tuple(end), request.get("duration_s", 1.0))
        if key not in self._plans:           # instant: the same request gets the same plan object
            self._plans[key] = _trajectory([(0.0, [0.0] * len(end)), (key[3], end)], key[1])
        return FakePending(self.clock, self._plans[key], self.error, self.latency_s)

    def plan_manipulation(self, request: dict[str, Any], timeout_s: float) -> FakePending:
        self.record("plan_manipulation", request)
        points = [(v["t"], v["e"]) for v in request["via_points"]]
        if len(points) == 1:
            points = [(0.0, request["start"]), points[0]]
        key = ("manipulation", request.get("primitive", ""), tuple((t, tuple(e)) for t, e in points))
        if key not in self._plans:
            self._plans[key] = _trajectory(points, key[1])
        return FakePending(self.clock, self._plans[key], self.error, self.latency_s)


_FORCE_SHARE = np.array([0.0, 0.0, 1 / 3, 1 / 3, 1 / 3, 0.0])   # tripod: middle, index, thumb
_CURRENT = np.full(6, 0.1)
_CONTACT = ["contact"] * 6
_REACHED = ["reached"] * 6


class FakeHand(_Recorder):
    """Goals finish after their last time stamp; grasp goals end in "contact" at `grip_n`.

    The state moves in `steps` equal steps of the goal's duration (an instant client changes only
    when there is news): a manipulation goal (no `stop_on_contact`) raises the grip force by steps
    to `final_grip_n`. `outcome` forces a goal status ("aborted", "done" without contact, ...).
    """

    joint_names = FAKE_JOINTS

    def __init__(self, clock: Any, grip_n: float = 2.38, final_grip_n: float = 3.57,
                 outcome: str | None = None, steps: int = 8) -> None:
        super().__init__()
        self.clock = clock
        self.grip_n = grip_n
        self.final_grip_n = final_grip_n
        self.outcome = outcome
        self.steps = steps
        self.goal: HandGoal | None = None
        self.t_goal = 0.0
        self.t_end = 1.0
        self.held = False
        self.position = np.zeros(6)
        self.status = "none"
        self.force = 0.0
        self._state: HandState | None = None
        self._next_change = 0.0
        self._manual = isinstance(clock, ManualClock)
        self._force_of: float | None = None     # the grip force `_force_n` was computed for
        self._force_n = _FORCE_SHARE * 0.0

    def follow(self, goal: HandGoal) -> None:
        self.record("follow", goal)
        self._next_change = 0.0
        self.goal, self.t_goal, self.status = goal, self.clock.now(), "active"
        self.t_end = max(float(goal.t_s[-1]), 1e-9)

    def command(self, cmd: HandCommand) -> None:
        self.record(cmd.mode, cmd)
        if cmd.mode == "open":
            self.position, self.held, self.force = np.zeros(6), False, 0.0
            self._next_change = 0.0

    def stop(self) -> None:
        self.record("stop")
        self._next_change = 0.0
        if self.status == "active":
            self.status = "aborted"

    def state(self) -> HandState:
        now = self.clock.t if self._manual else self.clock.now()
        if now < self._next_change:
            return self._state             # nothing changed since the last call: as cheap as a cache read
        g = self.goal
        i = 0
        self._next_change = float("inf")
        if g is not None:
            n = len(g.t_s)
            step = min(self.steps, int((now - self.t_goal) / self.t_end * self.steps))
            frac = step / self.steps
            i = int(frac * (n - 1) + 0.5)
            if self.status == "active":
                self.position = g.position_rad[i]
                if self.held and not g.stop_on_contact:
                    self.force = self.grip_n + frac * (self.final_grip_n - self.grip_n)
                if step >= self.steps:
                    if self.outcome:
                        self.status = self.outcome
                    elif g.stop_on_contact:
                        self.status, self.held, self.force = "contact", True, self.grip_n
                    else:
                        self.status = "done"
                else:                                 # the time of the next step
                    self._next_change = self.t_goal + (step + 1) / self.steps * self.t_end
        if self.force != self._force_of:       # per-finger forces only when the grip force changed
            self._force_of, self._force_n = self.force, _FORCE_SHARE * self.force
        self._state = HandState(
            stamp_s=now, joint_names=FAKE_JOINTS, position_rad=self.position, target_rad=self.position,
            force_n=self._force_n, current_a=_CURRENT,
            finger_status=_CONTACT if self.held else _REACHED,
            goal_id="" if g is None else g.goal_id, goal_status=self.status, grip_force_n=self.force,
            synergy=None if g is None or g.synergy is None else g.synergy[i],
            fault="simulated fault" if self.status == "aborted" else "")
        return self._state


class FakeArm(_Recorder):
    """Moves finish after distance / speed of the cell clock; `outcome` forces "aborted"."""

    def __init__(self, clock: Any, outcome: str | None = None) -> None:
        super().__init__()
        self.clock = clock
        self.outcome = outcome
        self.pose = Pose(position_m=np.array([0.3, 0.0, 0.4]))
        self.goal: ArmGoal | None = None
        self.t_done = 0.0
        self.status = "none"
        self._key: tuple = ()
        self._state: ArmState | None = None
        self._manual = isinstance(clock, ManualClock)
        self._valid_until = -math.inf      # state() may return `_state` unlooked-at until then

    def move(self, goal: ArmGoal) -> None:
        self.record("move", goal)
        dist = math.dist(np.asarray(goal.pose.position_m, float).tolist(),
                         np.asarray(self.pose.position_m, float).tolist())
        self.goal, self.status = goal, "active"
        self.t_done = self.clock.now() + dist / goal.speed_mps
        self._valid_until = -math.inf

    def stop(self) -> None:
        self.record("stop")
        self._valid_until = -math.inf
        if self.status == "active":
            self.status = "aborted"

    def state(self) -> ArmState:
        now = self.clock.t if self._manual else self.clock.now()
        if now < self._valid_until:
            return self._state             # nothing changed since the last call: as cheap as a cache read
        state = self._look()
        self._valid_until = self.t_done if self.status == "active" else math.inf
        return state

    def _look(self) -> ArmState:
        if self._state is not None and (self.status != "active" or self.clock.now() < self.t_done) \
                and self._key[0] == id(self.goal):
            return self._state             # unchanged since the last look
        if self.status == "active" and self.clock.now() >= self.t_done:
            self.status = self.outcome or "done"
            if self.status == "done":
                self.pose = Pose(position_m=np.asarray(self.goal.pose.position_m, float),
                                 orientation=np.asarray(self.goal.pose.orientation, float))
        key = (id(self.goal), self.status)
        if key != self._key:
            self._key = key
            self._state = ArmState(stamp_s=self.clock.now(), pose=self.pose,
                                   goal_id="" if self.goal is None else self.goal.goal_id,
                                   goal_status=self.status,
                                   fault="workspace limit" if self.status == "aborted" else "")
        return self._state


class FakeCell:
    """The fake cell: clients for every kind, a clock, and records of snapshots and the outcome."""

    def __init__(self, scene: tuple[str, ...] = ("bulb", "socket"), clock: Any = None, name: str = "fake",
                 latency_s: float = 0.0) -> None:
        self.name = name
        self.clock = clock if clock is not None else ManualClock()
        self.perception = FakePerception(self.clock, scene, latency_s)
        self.synergy = FakeSynergy(self.clock, latency_s)
        self.hand = FakeHand(self.clock)
        self.arm = FakeArm(self.clock)
        self.snapshots: list[dict[str, Any]] = []
        self.keep_snapshots = True
        self.outcome: tuple[str, str, str] | None = None

    def publish_tree(self, snapshot: dict[str, Any]) -> None:
        if self.keep_snapshots:
            self.snapshots.append(snapshot)

    def set_outcome(self, status: str, reason: str, failed_node: str) -> None:
        self.outcome = (status, reason, failed_node)

    def __enter__(self) -> FakeCell:
        return self

    def __exit__(self, *exc: Any) -> None:
        return None
