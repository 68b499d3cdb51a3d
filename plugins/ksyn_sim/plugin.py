"""The simulated cell: rendered RGB-D camera, INSPIRE-like hand, kinematic arm, demonstrations.

Registered under the entry point ``sim`` of group ``ksyn``, like any third-party plugin. With no
hardware, ``tasks/cells/sim.yaml`` selects these backends.
"""

from __future__ import annotations

from ksyn_runtime import hookimpl
from ksyn_runtime.hookspecs import BackendSpec, lazy


@hookimpl
def ksyn_backends():
    return [
        BackendSpec(kind="sensor", name="sim", factory=lazy("ksyn_sim.camera:SimCamera"),
                    description="ray-cast RGB-D camera at RealSense D435 intrinsics over a scene YAML"),
        BackendSpec(kind="hand", name="sim", factory=lazy("ksyn_sim.hand:SimHand"),
                    description="INSPIRE RH56-like hand: first-order actuators, contact forces and currents"),
        BackendSpec(kind="arm", name="sim", factory=lazy("ksyn_sim.arm:SimArm"),
                    description="kinematic arm with Cartesian targets and workspace limits"),
    ]


@hookimpl
def ksyn_commands():
    from ksyn_sim.cli import COMMANDS

    return COMMANDS
