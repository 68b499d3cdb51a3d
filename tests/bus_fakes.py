"""Fake backends for the bus tests: small, deterministic, with the Protocols' shapes.

Also a plugin module (`FakePlugin`) registering them under the name `fake` for every kind, and
`fake_cell_yaml()` a cell using them, so tests run with no sim plugin and no autoload.
"""

from __future__ import annotations

import threading
import time
import types

import numpy as np

from ksyn_runtime import hookimpl
from ksyn_runtime.hookspecs import BackendSpec
from ksyn_runtime.messages import (
    ArmState,
    Cloud,
    Detection,
    DetectResult,
    HandState,
    Pose,
    SynergyTrajectory,
)

#: The fake hand's joints (six, like the simulated default hand's).
FAKE_JOINTS: tuple[str, ...] = ("little", "ring", "middle", "index", "thumb_bend", "thumb_rotation")


class _Base:
    def __init__(self, clock=None, cell=None, **params):
        self.clock, self.cell, self.params = clock, cell, params
        self.connected = False
        self.calls: list[str] = []

    def connect(self):
        self.connected = True
        self.calls.append("connect")

    def disconnect(self):
        self.connected = False
        self.calls.append("disconnect")


class FakeSensor(_Base):
    """A 4-point cloud whose first point's z is the frame counter (so frames are distinguishable)."""

    def __init__(self, n_points: int = 4, **kw):
        super().__init__(**kw)
        self.n_points = n_points
        self.seq = 0

    def read(self, timeout_s: float = 1.0):
        self.seq += 1
        pts = np.zeros((self.n_points, 3), np.float32)
        pts[:, 2] = 0.5
        pts[0, 2] = self.seq
        return Cloud(points=pts, colors=np.full((self.n_points, 3), 200, np.uint8), seq=self.seq,
                     stamp_s=time.monotonic())


class FakePerception(_Base):
    """Finds one object at the centroid of the cloud; raises for label 'explode'."""

    def detect(self, cloud, label=None):
        if label == "explode":
            raise RuntimeError("perception exploded on purpose")
        c = cloud.points.mean(axis=0).astype(float)
        det = Detection(label=label or "bulb", score=0.9, centroid_camera=c, extent_camera=np.array([0.06, 0.06, 0.1]),
                        centroid_base=c + 1.0, extent_base=np.array([0.06, 0.06, 0.1]), n_points=len(cloud.points))
        return DetectResult(detections=[det], plane=np.array([0.0, 0.0, 1.0, -0.5]), timing_ms={"total": 1.0})


class FakeSynergy(_Base):
    """Straight-line plans from `start` to the request's `end_point` (two synergies)."""

    def _plan(self, request, primitive):
        end = np.asarray(request.get("end_point", [-0.18, 0.21]), float)
        t = np.linspace(0, float(request.get("duration_s", 1.0)), 11)
        mean = np.outer(t / t[-1], end)
        E = np.zeros((6, 2))
        E[:4, 0] = 1.0
        E[4:, 1] = 1.0
        theta0 = np.full(6, 0.2)
        return SynergyTrajectory(t=t, mean=mean, cov=np.zeros((11, 2, 2)), E=E, theta0=theta0,
                                 theta=mean @ E.T + theta0, primitive=primitive, joint_names=FAKE_JOINTS)

    def plan_grasp(self, request):
        return self._plan(request, request.get("primitive", "tripod"))

    def plan_manipulation(self, request):
        return self._plan(request, request.get("primitive", "rotation"))


class FakeHand(_Base):
    """Jumps to the goal's last posture; records every call."""

    joint_names = FAKE_JOINTS

    def __init__(self, **kw):
        super().__init__(**kw)
        self.position = np.zeros(6)
        self.goal_id = ""
        self.goal_status = "none"
        self.lock = threading.Lock()
        self.commands: list = []

    def follow(self, goal):
        with self.lock:
            if not np.all(np.isfinite(goal.position_rad)):
                raise ValueError("goal has non-finite positions")
            self.calls.append(f"follow:{goal.goal_id}")
            self.position = np.asarray(goal.position_rad[-1], float).copy()
            self.goal_id, self.goal_status = goal.goal_id, "done"

    def command(self, cmd):
        with self.lock:
            self.calls.append(f"command:{cmd.mode}")
            self.commands.append(cmd)
            if cmd.mode == "position" and cmd.position_rad is not None:
                self.position = np.asarray(cmd.position_rad, float).copy()

    def stop(self):
        with self.lock:
            self.calls.append("stop")
            if self.goal_status == "active":
                self.goal_status = "aborted"

    def state(self):
        with self.lock:
            return HandState(stamp_s=time.monotonic(), joint_names=FAKE_JOINTS, position_rad=self.position.copy(), target_rad=self.position.copy(),
                             force_n=np.full(6, 0.5), current_a=np.full(6, 0.1), finger_status=["idle"] * 6,
                             goal_id=self.goal_id, goal_status=self.goal_status, grip_force_n=2.38)


class FakeArm(_Base):
    def __init__(self, **kw):
        super().__init__(**kw)
        self.pose = Pose(position_m=np.array([0.3, 0.0, 0.4]))
        self.goal_id = ""

    def move(self, goal):
        self.calls.append(f"move:{goal.goal_id}")
        self.pose, self.goal_id = goal.pose, goal.goal_id

    def stop(self):
        self.calls.append("stop")

    def state(self):
        return ArmState(stamp_s=time.monotonic(), pose=self.pose, goal_id=self.goal_id,
                        goal_status="done" if self.goal_id else "none")


FACTORIES = {"sensor": FakeSensor, "perception": FakePerception, "synergy": FakeSynergy, "hand": FakeHand,
             "arm": FakeArm}
#: Every backend built through the registry, by kind (the last one wins), so tests can inspect them.
CREATED: dict[str, object] = {}


def _recording(kind):
    def factory(**kw):
        obj = FACTORIES[kind](**kw)
        CREATED[kind] = obj
        return obj
    return factory


def make_plugin() -> types.ModuleType:
    """A plugin module providing every fake backend under the name `fake`."""
    module = types.ModuleType("bus_fakes_plugin")

    @hookimpl
    def ksyn_backends():
        return [BackendSpec(kind=k, name="fake", factory=_recording(k)) for k in FACTORIES]

    module.ksyn_backends = ksyn_backends
    return module


def fake_cell_yaml(name: str = "t", **extra: str) -> str:
    """A cell file text using the fake backends everywhere."""
    lines = [f"name: {name}", "clock: {type: wall}",
             "sensor: {plugin: fake, rate_hz: 20}", "perception: {plugin: fake}", "synergy: {plugin: fake}",
             "hand: {plugin: fake, rate_hz: 100}", "arm: {plugin: fake, rate_hz: 50}"]
    lines += [f"{k}: {v}" for k, v in extra.items()]
    return "\n".join(lines) + "\n"
