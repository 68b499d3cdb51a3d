"""Tree benchmark (`ksyn bench tree`): what ksyn's task tree costs per tick against a bare py_trees tree.

Example:
    ksyn bench tree                 # mount_bulb, text report
    ksyn bench tree --json          # one JSON line: ksyn_tick_us, bare_tick_us, ratio, goal, ok

Both trees run in this process, on the same inputs, interleaved round by round:

* **ksyn**: `tasks/mount_bulb.yaml` loaded, checked and built as `ksyn run` builds it, with every
  skill talking to the fake instant clients of `ksyn_runtime.testing` (a manual clock advanced
  20 ms per tick), so the task runs end to end again and again;
* **bare**: the same composites and decorators, each skill replaced by py_trees' `TickCounter` that
  stays RUNNING for exactly as many ticks as the skill did in a steady cycle of the ksyn tree (the
  second: the first starts from the fakes' initial arm pose and runs longer).

Both trees tick one untimed cycle first (warm-up). Each round then ticks whole task cycles of each tree,
alternating, so both go through the same phases. The ratio (goal <= 1.5) is the median round's
per-tick time of ksyn over the median round of bare (`ksyn_tick_us`, `bare_tick_us`); the ratio of
the best rounds (`min_ratio`, the minimum as `timeit` advises) is shown too. The runner's own
per-tick work (snapshot for the bus, live progress) is reported apart.
"""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any

from ksyn_runtime.bench.timing import Stopwatch

GOAL_RATIO = 1.5
DEFAULT_TASK = "mount_bulb"


def _cycle_profile(tree: Any, cell: Any, period_s: float) -> tuple[dict[Any, int], int]:
    """Tick one full cycle of the ksyn tree; per leaf, how many ticks it ended RUNNING."""
    from py_trees.common import Status

    leaves = [b for b in tree.root.iterate() if not b.children]
    running = {b.id: 0 for b in leaves}
    ticks = 0
    while True:
        tree.root.tick_once()
        ticks += 1
        cell.clock.advance(period_s)
        for b in leaves:
            if b.status is Status.RUNNING:
                running[b.id] += 1
        if tree.root.status is Status.SUCCESS:
            return running, ticks
        if tree.root.status is Status.FAILURE or ticks > 1_000_000:
            raise RuntimeError(f"benchmark task failed on the fake cell: {tree.root.tip().feedback_message}")


def bare_copy(node: Any, running: dict[Any, int]) -> Any:
    """The same tree shape in plain py_trees; leaves become TickCounters of the measured length."""
    from py_trees import behaviours, common, composites, decorators

    if not node.children:
        return behaviours.TickCounter(name=node.name, duration=running.get(node.id, 0),
                                      completion_status=common.Status.SUCCESS)
    kids = [bare_copy(c, running) for c in node.children]
    if isinstance(node, composites.Sequence):
        return composites.Sequence(name=node.name, memory=node.memory, children=kids)
    if isinstance(node, composites.Selector):
        return composites.Selector(name=node.name, memory=node.memory, children=kids)
    if isinstance(node, composites.Parallel):
        return composites.Parallel(name=node.name, policy=node.policy, children=kids)
    if isinstance(node, decorators.Retry):
        return decorators.Retry(name=node.name, child=kids[0], num_failures=node.num_failures)
    if isinstance(node, decorators.Repeat):
        return decorators.Repeat(name=node.name, child=kids[0], num_success=node.num_success)
    if isinstance(node, decorators.Timeout):
        return decorators.Timeout(name=node.name, child=kids[0], duration=node.duration)
    return type(node)(name=node.name, child=kids[0])   # Inverter, FailureIsSuccess, SuccessIsFailure


def _time_ticks(root: Any, n: int, clock: Any, period_s: float) -> float:
    """Seconds per tick of `root`, each tick followed by `clock.advance` as the runner's sleep."""
    tick, advance = root.tick_once, clock.advance
    with Stopwatch() as sw:
        for _ in range(n):
            tick()
            advance(period_s)
    return sw.s / n


def bench(task_path: str | Path, cycles: int = 1, rounds: int = 40, period_s: float = 0.02) -> dict[str, Any]:
    """Run the benchmark; the result's keys are those `--json` prints."""
    from ksyn_runtime.registry import default_registry
    from ksyn_runtime.tasks.build import build_tree
    from ksyn_runtime.tasks.runner import Progress, Snapshots
    from ksyn_runtime.tasks.validate import load_task
    from ksyn_runtime.testing import FakeCell, ManualClock

    skills = default_registry().skills()
    task = load_task(task_path, skills=skills)
    labels = [n.params["label"] for n in task.walk() if n.kind == "skill" and "label" in n.params]
    cell = FakeCell(scene=tuple(labels))
    cell.keep_snapshots = False
    tree = build_tree(task, skills)
    tree.setup(cell, cell.clock)
    _cycle_profile(tree, cell, period_s)            # warm-up, from the fakes' initial poses
    running, cycle = _cycle_profile(tree, cell, period_s)
    bare = bare_copy(tree.root, running)
    bare.setup_with_descendants()
    bare_clock = ManualClock()      # the same loop for both trees: tick, then advance a clock
    ticks = cycles * cycle           # whole task cycles: both trees go through the same phases
    _time_ticks(bare, cycle, bare_clock, period_s)  # warm-up of the bare tree
    ksyn_us, bare_us = [], []
    for _ in range(rounds):
        ksyn_us.append(_time_ticks(tree.root, ticks, cell.clock, period_s) * 1e6)
        bare_us.append(_time_ticks(bare, ticks, bare_clock, period_s) * 1e6)
    snaps, live = Snapshots(tree, task.name), Progress(tree, None)
    with Stopwatch() as sw:
        for i in range(ticks):
            cell.publish_tree(snaps.take(i, 0.0, tree.root.status))
            live.update(0.0)
    runner_us = sw.s / ticks * 1e6
    tree.shutdown()
    k, b = statistics.median(ksyn_us), statistics.median(bare_us)
    return {"task": task.name, "nodes": sum(1 for _ in tree.root.iterate()), "ticks_per_cycle": cycle,
            "ticks": ticks * rounds, "ksyn_tick_us": round(k, 2), "bare_tick_us": round(b, 2),
            "ratio": round(k / b, 3), "goal": GOAL_RATIO, "ok": k / b <= GOAL_RATIO,
            "runner_snapshot_us": round(runner_us, 2),
            "median_ratio": round(k / b, 3), "min_ratio": round(min(ksyn_us) / min(bare_us), 3)}
