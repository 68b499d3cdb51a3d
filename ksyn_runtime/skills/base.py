"""The base class of ksyn skills: declared parameters, cell clients, blackboard keys, safe halting.

A skill is a `py_trees.behaviour.Behaviour` that never blocks a tick: it starts work in
`initialise` (a query to a backend, a goal to the hand), polls in `update` and cancels in
`terminate` (halting a skill that moves the hand or arm stops that motion). It talks to the
backends only through the cell's clients (`ksyn_runtime.bus.open_cell`), handed to it in
`setup(cell=...)`, so the same tree runs in one process or across machines.

Subclasses declare:

    PARAMETERS = {"label": Param(Str(), help="object to find")}   # checked by `ksyn validate`
    READS = ("input",)      # parameters whose value names a blackboard key this skill reads
    WRITES = ("output",)    # ... and writes
    TITLE_PARAM = "label"   # default node name is "<skill> <label>"

and get `self.params` (checked values with defaults), `self.cell`, `self.clock`,
`self.read(key_param)` / `self.write(key_param, value)` on a blackboard client in the tree's
namespace, `self.fail(why)`, `self.feed_watchdog()` and `self.poll_hand()`.

Ticks are the hot path (`ksyn bench tree`): an `update` that sees the same feedback object as on
the tick before, after a look that ended RUNNING, only checks its deadline (`NO_STATE` marks "not
seen yet", as None is a valid "no state yet" from a client).
"""

from __future__ import annotations

import itertools
import time
from typing import Any, ClassVar

import py_trees
from py_trees.common import Access, Status

from ksyn_runtime.clock import Clock, WallClock
from ksyn_runtime.messages import HandCommand
from ksyn_runtime.skills.params import Param, check_plain_params

#: Least wall time between heartbeats to the hand's watchdog: one on every tick at the default 20 ms
#: period, so the hand's 0.2 s watchdog (`backends.DEFAULT_WATCHDOG_S`) rides out a 180 ms stall.
HEARTBEAT_PERIOD_S = 0.015
#: The heartbeat command (never modified, so one instance serves every skill).
HEARTBEAT = HandCommand(mode="heartbeat")

_goal_ids = itertools.count(1)
#: "No feedback looked at yet" (None is a client's "no state yet", so it cannot mark that).
NO_STATE: Any = object()


def new_goal_id(prefix: str) -> str:
    """A goal id unique in this process, e.g. `"grasp-3"`, to match feedback to our goal."""
    return f"{prefix}-{next(_goal_ids)}"


class Skill(py_trees.behaviour.Behaviour):
    """A py_trees behaviour with declared parameters that uses the cell's clients."""

    #: yaml name of the skill (set by the registration table in `ksyn_runtime.skills`).
    SKILL_NAME: ClassVar[str] = ""
    PARAMETERS: ClassVar[dict[str, Param]] = {}
    READS: ClassVar[tuple[str, ...]] = ()
    WRITES: ClassVar[tuple[str, ...]] = ()
    TITLE_PARAM: ClassVar[str | None] = None
    #: One line for `ksyn show` and the schema.
    SUMMARY: ClassVar[str] = ""

    def __init__(self, name: str | None = None, **params: Any) -> None:
        skill = self.SKILL_NAME or type(self).__name__
        self.params: dict[str, Any] = check_plain_params(skill, self.PARAMETERS, params)
        super().__init__(name=name or self.default_name(self.params))
        self.cell: Any = None
        self.clock: Clock = WallClock()
        self.blackboard: py_trees.blackboard.Client | None = None
        self._last_heartbeat = -1.0

    @classmethod
    def default_name(cls, params: dict[str, Any]) -> str:
        """`"<skill> <title parameter>"`, e.g. `"detect bulb"`."""
        base = cls.SKILL_NAME or cls.__name__
        if cls.TITLE_PARAM and isinstance(params.get(cls.TITLE_PARAM), str):
            return f"{base} {params[cls.TITLE_PARAM]}"
        return base

    # -- lifecycle ------------------------------------------------------------------------------
    def setup(self, **kwargs: Any) -> None:
        """Take the cell (`cell=`), its clock and the tree's blackboard namespace."""
        self.cell = kwargs.get("cell")
        clock = kwargs.get("clock") or getattr(self.cell, "clock", None)
        self.clock = clock or WallClock()
        namespace = kwargs.get("blackboard_namespace", "/")
        self.blackboard = self.attach_blackboard_client(name=self.name, namespace=namespace)
        for p in self.READS:
            if self.params[p] is not None:     # an optional key that was not given
                self.blackboard.register_key(self.params[p], access=Access.READ)
        for p in self.WRITES:
            if self.params[p] is not None:
                self.blackboard.register_key(self.params[p], access=Access.WRITE)

    # -- helpers for subclasses -----------------------------------------------------------------
    def read(self, key_param: str) -> Any:
        """The blackboard value named by parameter `key_param`, or None if not written yet."""
        assert self.blackboard is not None, "setup() first"
        try:
            return self.blackboard.get(self.params[key_param])
        except KeyError:            # registered but not written yet
            return None

    def write(self, key_param: str, value: Any) -> None:
        assert self.blackboard is not None, "setup() first"
        self.blackboard.set(self.params[key_param], value, overwrite=True)

    def fail(self, why: str) -> Status:
        """FAILURE with `feedback_message` saying why (the runner reports it)."""
        self.feedback_message = why
        return Status.FAILURE

    def running(self, what: str) -> Status:
        self.feedback_message = what
        return Status.RUNNING

    def succeed(self, what: str) -> Status:
        self.feedback_message = what
        return Status.SUCCESS

    def feed_watchdog(self) -> None:
        """Send a heartbeat to the hand at most every HEARTBEAT_PERIOD_S of wall time.

        Wall time, not the cell clock: the hand's watchdog guards against a dead tree process.
        """
        now = time.monotonic()
        if now - self._last_heartbeat >= HEARTBEAT_PERIOD_S:
            self._last_heartbeat = now
            self.cell.hand.command(HEARTBEAT)

    def poll_hand(self) -> Any:
        """The hand's latest state, after feeding its watchdog: the one hand call a skill makes per tick.

        `feed_watchdog` inlined, as this runs on every tick of every skill that watches the hand.
        """
        now = time.monotonic()
        if now - self._last_heartbeat >= HEARTBEAT_PERIOD_S:
            self._last_heartbeat = now
            self.cell.hand.command(HEARTBEAT)
        return self.cell.hand.state()

    @staticmethod
    def cancel(pending: Any) -> None:
        """Cancel a pending bus request if there is one (safe on None and finished ones)."""
        if pending is not None and not pending.done():
            pending.cancel()
