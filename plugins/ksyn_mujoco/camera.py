"""The `sensor` backend `mujoco`: RGB-D frames of the shared world at the D435 intrinsics, ray-cast.

The sim plugin's ray-cast camera (`ksyn_sim.camera.SceneRenderer`, Open3D) over the world's current
geometry: each frame re-reads where the physics put every object (x, y and yaw on the table) and
re-casts the rays when something moved more than `MOVE_TOL_M` / `TURN_TOL_RAD` since the last cast;
otherwise it only adds fresh noise. The hand is not drawn, and an object off the table (lifted,
tipped over) is drawn standing at its x, y: perception runs on the table scene before the grasp,
which is when the tasks look. Cheaper than MuJoCo's own renderer on this machine and headless
without any GL library.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np

from ksyn_mujoco.world import acquire_world, release_world
from ksyn_runtime.clock import Clock, WallClock
from ksyn_runtime.errors import DeviceNotConnectedError, UserInputError
from ksyn_runtime.messages import Cloud
from ksyn_runtime.sensors import FramePacer

MOVE_TOL_M = 0.002
TURN_TOL_RAD = 0.02


class MujocoCamera:
    """Sensor backend over the cell's MuJoCo world (module docstring).

    Parameters (cell `sensor.params`): `scene` (the world's scene; a task's `cell: {sensor: {scene}}`
    selects it), `rate_hz` (15), `seed` (0), `width`/`height` (640x480).
    """

    def __init__(self, *, clock: Clock | None = None, cell: dict | None = None, scene: str | None = None,
                 rate_hz: float = 15.0, seed: int = 0, width: int = 640, height: int = 480) -> None:
        if isinstance(rate_hz, bool) or not isinstance(rate_hz, int | float) or rate_hz <= 0:
            raise UserInputError(f"sensor mujoco: rate_hz must be a positive number, got {rate_hz!r}")
        from ksyn_mujoco.world import WorldSettings

        WorldSettings.from_cell(cell)                     # a bad world: an error now, not at connect
        self._cell = cell
        self.world = None
        self.clock = clock or WallClock()
        self.width, self.height = int(width), int(height)
        self._rng = np.random.default_rng(int(seed))
        self._pacer = FramePacer(float(rate_hz), self.clock)
        self._renderer: Any = None
        self._poses: np.ndarray | None = None
        self._seq = 0
        self._connected = False
        self._lock = threading.Lock()

    @property
    def cam2base(self) -> np.ndarray:
        from ksyn_sim.scene import load_scene

        from ksyn_mujoco.world import WorldSettings

        if self.world is not None:
            return np.asarray(self.world.scene["cam2base"], float)
        return np.asarray(load_scene(WorldSettings.from_cell(self._cell).scene)["cam2base"], float)

    def connect(self) -> None:
        if self.world is None:
            self.world = acquire_world(self._cell, self.clock, self)
        self._connected = True
        self._renderer_now()
        self._pacer.reset()
        self.world.start()

    def disconnect(self) -> None:
        if self.world is None:
            return
        self._connected = False
        self._renderer = None
        w, self.world = self.world, None
        release_world(w, self)

    def object_poses(self) -> np.ndarray:
        """(n_objects, 3): x, y, yaw of every object of the world, from the physics."""
        out = []
        with self.world.lock:
            for label in self.world.object_labels:
                p, q = self.world.object_pose(label)
                yaw = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
                out.append((p[0], p[1], yaw))
        return np.array(out, float).reshape(-1, 3)

    def _renderer_now(self) -> Any:
        from ksyn_sim.camera import SceneRenderer
        from ksyn_sim.scene import make_scene

        poses = self.object_poses()
        if self._renderer is not None and self._poses is not None:
            moved = np.abs(poses - self._poses)
            if np.all(moved[:, :2] <= MOVE_TOL_M) and np.all(moved[:, 2] <= TURN_TOL_RAD):
                return self._renderer
        scene = self.world.scene
        objects = [{"name": label, "x": p[0], "y": p[1], "yaw_rad": p[2]}
                   for label, p in zip(self.world.object_labels, poses, strict=True)]
        tab = scene["table"]
        self._renderer = SceneRenderer(make_scene(objects, cam2base=scene["cam2base"],
                                                  table={k: tab[k] for k in ("size_m", "center_m", "height_m", "color")},
                                                  name=scene["name"]), width=self.width, height=self.height)
        _ = self._renderer.static
        self._poses = poses
        return self._renderer

    def read(self, timeout_s: float = 1.0) -> Cloud | None:
        with self._lock:
            if not self._connected:
                raise DeviceNotConnectedError("sensor mujoco: call connect() first")
            stamp = self._pacer.wait(timeout_s)
            if stamp is None:
                return None
            cloud, _ = self._renderer_now().frame(self._rng, stamp_s=stamp, seq=self._seq)
            self._seq += 1
            return cloud
