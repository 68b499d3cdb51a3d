"""Task trees: YAML files with line numbers -> checked specs -> py_trees trees -> a run.

    spec = load_task("tasks/mount_bulb.yaml")        # every error at once, file:line:col
    tree = build_tree(spec)                          # a py_trees tree (BuiltTree.root)
    result = run_tree(tree, cell, task=spec.name)    # tick it on an open cell

The format is documented in `ksyn_runtime.tasks.spec`; `ksyn schema` prints its JSON Schema.
Names are imported lazily (PEP 562): the skills' parameter types use `tasks.yamlmarks` while the
validator uses the skills, and `import ksyn_runtime.tasks` stays cheap for `ksyn --help`.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Node": "yamlmarks", "load_marked": "yamlmarks", "loads_marked": "yamlmarks",
    "NodeSpec": "spec", "TaskSpec": "spec",
    "check_task": "validate", "load_task": "validate",
    "BuiltTree": "build", "build_tree": "build", "ClockTimeout": "build",
    "task_schema": "schema",
    "RunResult": "runner", "run_tree": "runner", "run_task": "runner",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"ksyn_runtime.tasks.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'ksyn_runtime.tasks' has no attribute {name!r}")
