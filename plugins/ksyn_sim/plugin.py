"""The simulated cell: rendered RGB-D camera, a hand of any published spec, kinematic arm, demonstrations.

Registered under the entry point `sim` of group `ksyn`, like any third-party plugin. With no
hardware, `tasks/cells/sim.yaml` selects these backends. The plugin also provides, for a simulated
cell, the default perception and synergy models and their training data (`ksyn_sim.provide`), and
the commands `ksyn sim demos` and `ksyn bench perception`.
"""

from __future__ import annotations

from ksyn_runtime import hookimpl
from ksyn_runtime.hookspecs import BackendSpec, lazy


@hookimpl
def ksyn_backends():
    return [
        BackendSpec(kind="sensor", name="sim", factory=lazy("ksyn_sim.camera:SimCamera"),
                    description="ray-cast RGB-D camera at RealSense D435 intrinsics over a scene YAML"),
        BackendSpec(kind="hand", name="sim", factory=lazy("ksyn_sim.hand:SimHand"), hand_spec="inspire",
                    description="any published hand spec (cell hand.params.spec, default inspire): first-order actuators, contact forces and currents"),
        BackendSpec(kind="arm", name="sim", factory=lazy("ksyn_sim.arm:SimArm"),
                    description="kinematic arm with Cartesian targets and workspace limits"),
    ]


@hookimpl
def ksyn_commands():
    from ksyn_sim.cli import COMMANDS

    return COMMANDS


@hookimpl
def ksyn_default_model(kind, hand, cell, progress):
    from ksyn_sim.provide import default_model

    return default_model(kind, hand, cell, progress)


@hookimpl
def ksyn_training_data(kind, hand, cell, options):
    from ksyn_sim.provide import training_data

    return training_data(kind, hand, cell, options)
