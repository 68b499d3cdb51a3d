"""The task format, and the checked form of a task (`TaskSpec` of `NodeSpec`).

A task file:

    task: mount_bulb                      # optional; default: the file's stem
    description: Mount a bulb on its socket.
    cell: {sensor: {scene: mount_bulb}}   # optional: settings of the cell this task needs
    params:                               # task parameters with defaults, used as ${name}
      label: bulb                         #   short form: the default
      grasp: {default: [-0.18, 0.21], help: "grasp end-point e_g"}   # long form
      target: {help: "no default: must be given by `with:` or --param"}
    root:                                 # the tree: one node
      sequence:
        memory: true                      # REQUIRED: memory (resume) or reactive (re-tick from 1st)
        children:
          - include: lib/pick.yaml        # a subtree, path relative to this file
            with: {label: "${label}"}     # its parameters
          - wait: {seconds: 0.5}          # a skill with its parameters
            name: settle                  # optional node name, next to the kind key

A node is a mapping with exactly one kind key (and optionally `name`; `with` for `include`):

=================  ==========================================================================
`sequence`       `{memory: bool, children: [node, ...]}` (py_trees `Sequence`)
`selector`       `{memory: bool, children: [node, ...]}` (py_trees `Selector`)
`parallel`       `{policy: success_on_all | success_on_one, synchronise: bool, children}`
`retry`          `{n: int, child: node}` — at most n attempts (py_trees `Retry`)
`timeout`        `{seconds: float, child: node}` — on the cell's clock
`repeat`         `{n: int, child: node}` — n successes in a row (py_trees `Repeat`)
`inverter`       `{child: node}`
`force_success`  `{child: node}` (py_trees `FailureIsSuccess`)
`force_failure`  `{child: node}` (py_trees `SuccessIsFailure`)
`include`        `file.yaml` with `with: {param: value}`
any skill          `{param: value, ...}` (`ksyn schema` lists every skill's parameters)
=================  ==========================================================================

`${name}` anywhere in a value is replaced by the parameter: a string that is exactly `${name}`
takes the parameter's value with its type (a list stays a list); inside longer text it is formatted.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

COMPOSITES = ("sequence", "selector", "parallel")
DECORATORS = ("retry", "timeout", "repeat", "inverter", "force_success", "force_failure")
INCLUDE = "include"
BUILTIN_KINDS = (*COMPOSITES, *DECORATORS, INCLUDE)
#: Keys a node may have next to its kind key.
NODE_EXTRA_KEYS = ("name", "with")
TASK_KEYS = ("task", "description", "params", "cell", "root")
PARALLEL_POLICIES = ("success_on_all", "success_on_one")


@dataclass(eq=False)
class NodeSpec:
    """One checked node: its kind, name, values, children and where it was written.

    `kind` is a composite or decorator word, or `"skill"` (then `skill` names it and `params`
    holds its checked values with defaults). `included_from` names the file of an include.
    """

    kind: str
    name: str
    file: str
    line: int
    col: int
    skill: str | None = None
    params: dict[str, Any] = field(default_factory=dict)
    children: list[NodeSpec] = field(default_factory=list)
    included_from: str | None = None

    def walk(self) -> Iterator[NodeSpec]:
        """This node and its descendants, depth first."""
        yield self
        for child in self.children:
            yield from child.walk()

    @property
    def where(self) -> str:
        return f"{self.file}:{self.line}:{self.col}"


@dataclass(eq=False)
class TaskSpec:
    """A checked task: its name, file, description, parameter values and root node."""

    name: str
    file: str
    description: str
    params: dict[str, Any]
    root: NodeSpec
    files: list[str] = field(default_factory=list)     # the task file and every included file
    cell_patch: dict[str, Any] = field(default_factory=dict)  # the task's `cell:` settings

    def walk(self) -> Iterator[NodeSpec]:
        return self.root.walk()
