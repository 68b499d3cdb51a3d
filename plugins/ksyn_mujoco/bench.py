"""`ksyn bench mujoco`: start-up time and real-time factor of the MuJoCo world, in this process.

Three runs of the same simulated duration on one world: bare `mj_step` (the baseline), the cell's
hand and arm controllers stepping with the hand closing and the wrist moving, and the same with a
camera frame every 1/`sensor.rate_hz` simulated seconds (the rate detect uses; the ray cast is made
once before, its time is `camera_cast_s`, and again only when an object moved). The real-time factor
is simulated seconds per wall second; `ratio_vs_bare` compares each run to the baseline.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from ksyn_runtime.messages import ArmGoal, HandCommand, Pose

DEFAULT_CELL = Path(__file__).resolve().parents[2] / "tasks" / "cells" / "mujoco.yaml"


def bench_mujoco(seconds: float = 5.0, cell_path: str | None = None) -> dict[str, Any]:
    """Measure start-up and real-time factors (see the module docstring); returns a JSON-ready dict."""
    import mujoco

    from ksyn_mujoco.arm import MujocoArm
    from ksyn_mujoco.camera import MujocoCamera
    from ksyn_mujoco.hand import MujocoHand
    from ksyn_runtime.cellconfig import load_cell
    from ksyn_runtime.clock import ManualClock
    from ksyn_runtime.errors import UserInputError

    cell = load_cell(cell_path or DEFAULT_CELL)
    if not any(b.plugin == "mujoco" for b in cell.backends.values()):
        raise UserInputError(f"cell {cell.name!r} has no MuJoCo backend (no hand, arm or sensor with plugin: mujoco): "
                             "there is no world to measure; give a MuJoCo cell, e.g. tasks/cells/mujoco.yaml")
    cd = cell.to_dict()
    cd["name"] = f"bench-{time.monotonic_ns()}"
    clock = ManualClock()
    t0 = time.perf_counter()
    arm = MujocoArm(clock=clock, cell=cd)
    hand = MujocoHand(clock=clock, cell=cd, watchdog_s=1e9)
    camera = MujocoCamera(clock=clock, cell=cd)
    for backend in (arm, hand):
        backend.connect()                      # the manual clock never moves: the world thread idles
    startup_s = time.perf_counter() - t0
    world = hand.world
    t = time.perf_counter()
    camera.connect()                           # the first ray cast (again whenever an object moved)
    cast_s = time.perf_counter() - t
    try:
        dt = world.model.opt.timestep
        n = max(1, int(seconds / dt))
        t = time.perf_counter()
        for _ in range(n):
            mujoco.mj_step(world.model, world.data)
        bare = time.perf_counter() - t
        closed = hand.facts.lower_rad + 0.6 * (hand.facts.upper_rad - hand.facts.lower_rad)
        hand.command(HandCommand(mode="position", position_rad=closed, speed=0.5, joint_names=hand.joint_names))
        arm.move(ArmGoal(goal_id="bench", pose=Pose(position_m=np.array([0.45, 0.0, 0.30])), speed_mps=0.25))
        t = time.perf_counter()
        world.step(n)
        controlled = time.perf_counter() - t
        period = 1.0 / max(cell.backends["sensor"].rate_hz, 1e-3)
        frames = max(1, int(seconds / period))
        per = max(1, n // frames)
        t = time.perf_counter()
        done = 0
        while done < n:
            world.step(min(per, n - done))
            done += per
            camera._renderer_now().frame(camera._rng)
        with_camera = time.perf_counter() - t
    finally:
        for backend in (camera, hand, arm):
            backend.disconnect()
    sim_s = n * dt

    def run(wall: float) -> dict[str, float]:
        return {"wall_s": round(wall, 4), "real_time_factor": round(sim_s / wall, 2),
                "ratio_vs_bare": round(wall / bare, 3)}

    return {"sim_seconds": round(sim_s, 3), "timestep_s": dt, "startup_s": round(startup_s, 3),
            "bare": run(bare), "controllers": run(controlled), "with_camera": run(with_camera),
            "camera_frames": frames, "camera_cast_s": round(cast_s, 3)}
