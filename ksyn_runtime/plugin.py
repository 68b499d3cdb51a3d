"""The core's own plugin: the skills and the CLI commands of `ksyn_runtime`.

Registered under the entry point `core` in group `ksyn`, exactly like a third-party plugin.
Command modules are imported here, at hook-call time, and each keeps its heavy imports (open3d,
scikit-learn, zenoh) inside its `run` so that `ksyn --help` stays fast.
"""

from __future__ import annotations

import importlib
import sys

from ksyn_runtime import hookimpl

#: Modules of `ksyn_runtime.cli` that each define `COMMANDS: list[CommandSpec]`.
COMMAND_MODULES = (
    "ksyn_runtime.cli.cmd_tasks",        # run, validate, show, schema
    "ksyn_runtime.cli.cmd_plugins",      # plugins
    "ksyn_runtime.cli.cmd_serve",        # serve
    "ksyn_runtime.cli.cmd_security",     # security init
    "ksyn_runtime.cli.cmd_log",          # log info
    "ksyn_runtime.cli.cmd_monitor",      # monitor
    "ksyn_runtime.cli.cmd_perception",   # detect, eval segmentation
    "ksyn_runtime.cli.cmd_recognition",  # train perception, eval perception
    "ksyn_runtime.cli.cmd_synergy",      # train synergies, model info
    "ksyn_runtime.cli.cmd_bench",        # bench kmp, bench tree, bench bus, bench watchdog, bench pcd
    "ksyn_runtime.cli.cmd_teach",        # teach, bench teleop
)

#: Modules that define `BACKENDS: list[BackendSpec]` (core backends: perception, synergy).
BACKEND_MODULES = (
    "ksyn_runtime.perception.backend",
    "ksyn_runtime.synergy.backend",
)


def _gather(modules: tuple[str, ...], attr: str) -> list:
    out = []
    for name in modules:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:     # not written (yet): say so, keep the rest
                print(f"ksyn: warning: core module {name} is missing", file=sys.stderr)
                continue
            raise
        out.extend(getattr(module, attr))
    return out


@hookimpl
def ksyn_commands():
    return _gather(COMMAND_MODULES, "COMMANDS")


@hookimpl
def ksyn_backends():
    return _gather(BACKEND_MODULES, "BACKENDS")


@hookimpl
def ksyn_skills():
    from ksyn_runtime.skills import SKILLS

    return list(SKILLS.items())
