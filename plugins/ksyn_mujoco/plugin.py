"""The physics cell: hand, arm and camera over one MuJoCo world per cell process.

Registered under the entry point `mujoco` of group `ksyn`. `tasks/cells/mujoco.yaml` selects these
backends. The plugin depends on the sim plugin (its scenes, ray-cast camera and arm workspace
checks) and answers the default-model hooks for a cell with a mujoco backend by asking the sim
plugin's providers as for a simulated cell: the same perception and synergy models serve both.
It adds `ksyn bench mujoco`.
"""

from __future__ import annotations

from ksyn_runtime import hookimpl
from ksyn_runtime.hookspecs import BackendSpec, CommandSpec, lazy

KINDS = ("sensor", "hand", "arm")
#: The three backends share one MuJoCo world per process: `ksyn serve` of one serves them all.
WORLD = "mujoco"


@hookimpl
def ksyn_backends():
    return [
        BackendSpec(kind="sensor", name="mujoco", factory=lazy("ksyn_mujoco.camera:MujocoCamera"), world=WORLD,
                    description="ray-cast RGB-D camera at D435 intrinsics over the MuJoCo world's objects"),
        BackendSpec(kind="hand", name="mujoco", factory=lazy("ksyn_mujoco.hand:MujocoHand"), world=WORLD,
                    description="a published hand (default INSPIRE RH56) from its URDF in MuJoCo: position "
                                "actuators, contact forces, currents", hand_spec="inspire"),
        BackendSpec(kind="arm", name="mujoco", factory=lazy("ksyn_mujoco.arm:MujocoArm"), world=WORLD,
                    description="wrist welded to a mocap target moved under speed and acceleration limits"),
    ]


def mujoco_cell(cell) -> bool:
    """True when `cell` (the dict backends receive) names a mujoco backend."""
    return isinstance(cell, dict) and any(
        isinstance(cell.get(k), dict) and cell[k].get("plugin") == "mujoco" for k in KINDS)


@hookimpl
def ksyn_default_model(kind, hand, cell, progress):
    if not mujoco_cell(cell):
        return None
    from ksyn_sim.provide import default_model

    return default_model(kind, hand, None, progress)


@hookimpl
def ksyn_training_data(kind, hand, cell, options):
    if not mujoco_cell(cell):
        return None
    from ksyn_sim.provide import training_data

    return training_data(kind, hand, None, options)


def _configure_bench(p) -> None:
    from ksyn_runtime.cli.flags import number

    p.add_argument("--seconds", type=number(0.0, 600.0, lo_open=True, unit="s"), default=5.0,
                   help="simulated seconds per run, (0, 600] (default 5)")
    p.add_argument("--cell", default=None, help="cell file (default tasks/cells/mujoco.yaml)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def _run_bench(args) -> int:
    import json

    from ksyn_mujoco.bench import bench_mujoco

    doc = bench_mujoco(seconds=args.seconds, cell_path=args.cell)
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        for k, v in doc.items():
            print(f"{k}: {v}")
    return 0


@hookimpl
def ksyn_commands():
    return [CommandSpec(path=("bench", "mujoco"), help="real-time factor and start-up time of the MuJoCo world",
                        configure=_configure_bench, run=_run_bench,
                        examples=("ksyn bench mujoco --json", "ksyn bench mujoco --seconds 10"))]
