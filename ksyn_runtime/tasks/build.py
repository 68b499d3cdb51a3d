"""Build a py_trees tree from a checked `TaskSpec` and set it up on a cell.

Each node kind maps to the py_trees class of the same meaning (`sequence` -> `Sequence`,
`force_success` -> `FailureIsSuccess`, ...), so a ksyn tree is an ordinary py_trees tree that
py_trees' own tools can display and tick. Only `timeout` differs: `ClockTimeout` measures its
duration on the cell's clock, so a simulated cell running faster than real time times out in
simulated seconds.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

from py_trees import common, composites, decorators
from py_trees.behaviour import Behaviour

from ksyn_runtime.clock import Clock, WallClock
from ksyn_runtime.tasks.spec import NodeSpec, TaskSpec


class ClockTimeout(decorators.Timeout):
    """py_trees' `Timeout` on a `ksyn_runtime.clock.Clock` (given in `setup(clock=...)`)."""

    def __init__(self, name: str, child: Behaviour, duration: float) -> None:
        super().__init__(name=name, child=child, duration=duration)
        self.clock: Clock = WallClock()

    def setup(self, **kwargs: Any) -> None:
        clock = kwargs.get("clock") or getattr(kwargs.get("cell"), "clock", None)
        if clock is not None:
            self.clock = clock

    def initialise(self) -> None:
        self.finish_time = self.clock.now() + self.duration
        self.feedback_message = ""

    def update(self) -> common.Status:
        if self.decorated.status == common.Status.RUNNING and self.clock.now() > self.finish_time:
            self.feedback_message = f"timed out after {self.duration:g} s"
            self.decorated.stop(common.Status.INVALID)
            return common.Status.FAILURE
        if self.decorated.status == common.Status.RUNNING:
            self.feedback_message = f"{self.finish_time - self.clock.now():.2f} s left"
        else:
            self.feedback_message = "child finished in time"
        return self.decorated.status


_DECORATORS = {
    "retry": lambda name, child, p: decorators.Retry(name=name, child=child, num_failures=p["n"]),
    "repeat": lambda name, child, p: decorators.Repeat(name=name, child=child, num_success=p["n"]),
    "timeout": lambda name, child, p: ClockTimeout(name=name, child=child, duration=p["seconds"]),
    "inverter": lambda name, child, p: decorators.Inverter(name=name, child=child),
    "force_success": lambda name, child, p: decorators.FailureIsSuccess(name=name, child=child),
    "force_failure": lambda name, child, p: decorators.SuccessIsFailure(name=name, child=child),
}

_namespaces = itertools.count(1)


@dataclass(eq=False)
class BuiltTree:
    """A built tree: the py_trees root, the spec of every behaviour (by id) and its blackboard namespace."""

    root: Behaviour
    specs: dict[Any, NodeSpec] = field(default_factory=dict)
    namespace: str = "/"

    def spec_of(self, behaviour: Behaviour) -> NodeSpec | None:
        return self.specs.get(behaviour.id)

    def setup(self, cell: Any, clock: Clock | None = None) -> None:
        """Hand every behaviour the cell, its clock and the tree's blackboard namespace."""
        kwargs = {"cell": cell, "clock": clock or getattr(cell, "clock", None) or WallClock(),
                  "blackboard_namespace": self.namespace}
        for behaviour in self.root.iterate():
            behaviour.setup(**kwargs)

    def shutdown(self) -> None:
        """Stop whatever still runs (halting skills stops their motion) and release the blackboard."""
        if self.root.status == common.Status.RUNNING:
            self.root.stop(common.Status.INVALID)
        for behaviour in self.root.iterate():
            for client in behaviour.blackboards:
                client.unregister(clear=True)
            behaviour.shutdown()


def build_node(spec: NodeSpec, skills: dict[str, type], specs: dict[Any, NodeSpec]) -> Behaviour:
    """The py_trees behaviour for `spec` (and its children)."""
    children = [build_node(c, skills, specs) for c in spec.children]
    p = spec.params
    if spec.kind == "sequence":
        node: Behaviour = composites.Sequence(name=spec.name, memory=p["memory"], children=children)
    elif spec.kind == "selector":
        node = composites.Selector(name=spec.name, memory=p["memory"], children=children)
    elif spec.kind == "parallel":
        policy = (common.ParallelPolicy.SuccessOnAll(synchronise=p.get("synchronise", False))
                  if p["policy"] == "success_on_all" else common.ParallelPolicy.SuccessOnOne())
        node = composites.Parallel(name=spec.name, policy=policy, children=children)
    elif spec.kind in _DECORATORS:
        node = _DECORATORS[spec.kind](spec.name, children[0], p)
    elif spec.kind == "skill":
        node = skills[spec.skill](name=spec.name, **p)
    else:
        raise ValueError(f"{spec.where}: unknown node kind {spec.kind!r}")
    specs[node.id] = spec
    return node


def build_tree(task: TaskSpec, skills: dict[str, type] | None = None) -> BuiltTree:
    """The py_trees tree of `task`, with a fresh blackboard namespace of its own.

    The namespace keeps two trees in one process (a test, a benchmark) from seeing each other's
    `detection`.
    """
    if skills is None:
        from ksyn_runtime.registry import default_registry

        skills = default_registry().skills()
    specs: dict[Any, NodeSpec] = {}
    root = build_node(task.root, skills, specs)
    return BuiltTree(root, specs, f"/ksyn_tree_{next(_namespaces)}")
