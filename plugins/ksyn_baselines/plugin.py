"""The baselines plugin: the two methods the paper compares kernelized synergies with.

Registered under the entry point `baselines` of group `ksyn`. It provides the synergy backends
`manipulation` (manipulation synergies, the paper's ref. [16]) and `complex` (complex synergies,
ref. [17]); the methods are explained in `ksyn_baselines.methods`. It owns the comparison of the
paper's Fig. 7 (`ksyn_baselines.comparison`) and registers `ksyn bench synergies` for it.
"""

from __future__ import annotations

from ksyn_runtime import hookimpl
from ksyn_runtime.hookspecs import BackendSpec, lazy


@hookimpl
def ksyn_backends():
    return [
        BackendSpec(kind="synergy", name="manipulation",
                    factory=lazy("ksyn_baselines.backend:ManipulationSynergyBackend"),
                    description="manipulation synergies [16]: PCA recomputed per task (baseline)"),
        BackendSpec(kind="synergy", name="complex",
                    factory=lazy("ksyn_baselines.backend:ComplexSynergyBackend"),
                    description="complex synergies [17]: grasp synergies + corrective components (baseline)"),
    ]


@hookimpl
def ksyn_commands():
    from ksyn_baselines.cli import COMMANDS

    return COMMANDS
