"""What the monitor page shows, built from bus values: the tree, the running skill, the blackboard,
the hand's joints and grip force over time, and the event log.

`MonitorState` is fed by the bus (live) or by a log (`logview`), one decoded value at a time, and
hands out the page's state as one JSON text per change (computed once, shared by every browser).
It is pure bookkeeping: no I/O, no bus, bounded memory (`PLOT_WINDOW_S` of plot samples at most
`PLOT_HZ`, the last `MAX_EVENTS` events).
"""

from __future__ import annotations

import json
import math
import threading
from collections import deque
from typing import Any

#: Seconds of hand samples kept for the plot, and the plot's sample rate (Hz) at most.
PLOT_WINDOW_S = 10.0
PLOT_HZ = 25.0
#: Events (skill starts and ends, bus log lines) kept.
MAX_EVENTS = 200
#: Longest text of one feedback or log message sent to the page.
MAX_TEXT = 300
STATUSES = ("INVALID", "RUNNING", "SUCCESS", "FAILURE")
#: Node name of the runner's leaf events on `ksyn/<cell>/log` (for Foxglove's Log panel); the page
#: derives the same events from the snapshots (also when it attaches mid-run), so it skips these.
TREE_EVENTS_NODE = "tree"


def _text(value: Any) -> str:
    s = str(value if value is not None else "")
    return s if len(s) <= MAX_TEXT else s[:MAX_TEXT - 3] + "..."


def _field(value: Any, name: str, default: Any = None) -> Any:
    """A field of a message object or of its JSON form (dict)."""
    if isinstance(value, dict):
        return value.get(name, default)
    return getattr(value, name, default)


def _numbers(value: Any) -> list[float | None]:
    import numpy as np

    try:
        arr = np.asarray([math.nan if x is None else x for x in value] if isinstance(value, list) else value, float)
    except (TypeError, ValueError):
        return []
    return [round(float(x), 5) if math.isfinite(x) else None for x in arr.reshape(-1)[:32]]


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and -2**53 < value < 2**53


def clean_snapshot(snap: Any) -> dict[str, Any] | None:
    """A tree snapshot reduced to what the page draws (None if it is not one); statuses checked, texts bounded."""
    if not isinstance(snap, dict) or not isinstance(snap.get("nodes"), list):
        return None
    nodes = []
    for n in snap["nodes"][:2000]:
        if not isinstance(n, dict):
            return None
        status = str(n.get("status", "INVALID"))
        parent = n.get("parent", -1)
        parent = parent if _is_int(parent) and 0 <= parent < len(nodes) else -1     # parents come first
        nodes.append({"name": _text(n.get("name", "")), "kind": _text(n.get("kind", "")),
                      "parent": parent,
                      "status": status if status in STATUSES else "INVALID", "feedback": _text(n.get("feedback", ""))})
    board = snap.get("blackboard") if isinstance(snap.get("blackboard"), dict) else {}
    status = str(snap.get("status", "INVALID"))
    tick, t_s = snap.get("tick"), snap.get("t_s")
    return {"task": _text(snap.get("task", "")), "tick": tick if _is_int(tick) else 0,
            "t_s": float(t_s) if isinstance(t_s, int | float) and not isinstance(t_s, bool) and math.isfinite(t_s)
            else 0.0, "status": status if status in STATUSES else "INVALID",
            "nodes": nodes, "blackboard": {_text(k): _text(v) for k, v in list(board.items())[:64]}}


def running_skill(snap: dict[str, Any] | None) -> dict[str, str] | None:
    """The deepest RUNNING node without children (the skill that is working), with its feedback."""
    if not snap:
        return None
    nodes = snap["nodes"]
    parents = {n["parent"] for n in nodes}
    for i in range(len(nodes) - 1, -1, -1):
        n = nodes[i]
        if n["status"] == "RUNNING" and i not in parents:
            return {"name": n["name"], "kind": n["kind"], "feedback": n["feedback"]}
    return None


def transitions(prev: dict[str, Any] | None, snap: dict[str, Any]) -> list[tuple[str, str]]:
    """Leaf status changes between two snapshots of one tree as `(level, message)` events."""
    nodes = snap["nodes"]
    parents = {n["parent"] for n in nodes}
    before = prev["nodes"] if prev and len(prev["nodes"]) == len(nodes) else None
    out = []
    for i, n in enumerate(nodes):
        if i in parents:
            continue
        old = before[i]["status"] if before is not None else "INVALID"
        if n["status"] == old:
            continue
        if n["status"] == "RUNNING":
            out.append(("info", f"> {n['name']} [{n['kind']}]"))
        elif n["status"] == "SUCCESS":
            out.append(("info", f"+ {n['name']}: {n['feedback']}"))
        elif n["status"] == "FAILURE":
            out.append(("error", f"x {n['name']}: {n['feedback']}"))
    return out


def hand_summary(t: float, value: Any) -> dict[str, Any]:
    """A hand state (message or its JSON form) as the page shows it: joints, grip force, fault."""
    q = _numbers(_field(value, "position_rad", []))
    grip = _field(value, "grip_force_n", 0.0)
    grip = float(grip) if isinstance(grip, int | float) and math.isfinite(grip) else None
    names = _field(value, "joint_names", None)
    names = [_text(n) for n in names][:32] if isinstance(names, list | tuple) and names else \
        [f"joint{i}" for i in range(len(q))]
    return {"t_s": round(t, 3), "joint_names": names, "position_rad": q,
            "grip_force_n": None if grip is None else round(grip, 4), "fault": _text(_field(value, "fault", "") or "")}


def plot_row(hand: dict[str, Any]) -> list[float | None]:
    """`[t_s, grip_force_n, q0, q1, ...]`: one plot sample."""
    return [hand["t_s"], hand["grip_force_n"], *hand["position_rad"]]


class MonitorState:
    """The page's state, updated from decoded bus values; `current()` is `(version, json_text)`."""

    def __init__(self, mode: str = "live", source: str = "") -> None:
        self.mode = mode
        self.source = source
        self.cell = ""
        self.snapshot: dict[str, Any] | None = None
        self.hand: dict[str, Any] | None = None
        self.plot: deque[list[float | None]] = deque()
        self.events: deque[dict[str, Any]] = deque(maxlen=MAX_EVENTS)
        self.event_seq = 0
        self.samples = 0
        self.t0: float | None = None
        self._last_plot_t = -math.inf
        self._lock = threading.Lock()
        self._version = 0
        self._cached: tuple[int, str] = (-1, "")

    # -- input ----------------------------------------------------------------------------------------
    def on_value(self, tail: str, value: Any, t_s: float, cell: str = "") -> None:
        """One bus value of `ksyn/<cell>/<tail>` received at `t_s` (seconds, any monotonic origin)."""
        with self._lock:
            if self.t0 is None:
                self.t0 = t_s
            t = t_s - self.t0
            self.cell = cell or self.cell
            self.samples += 1
            if tail == "tree":
                snap = clean_snapshot(value)
                if snap is None:
                    return
                prev = self.snapshot
                if prev is not None and (prev["task"] != snap["task"] or snap["tick"] < prev["tick"]):
                    prev = None                     # a new run on the same bus
                for level, message in transitions(prev, snap):
                    self._event(t, level, "tree", message)
                self.snapshot = snap
            elif tail == "hand/state":
                self._hand(t, value)
            elif tail == "log":
                if _field(value, "node", "") == TREE_EVENTS_NODE:     # the runner's leaf events: derived above
                    return
                self._event(t, _text(_field(value, "level", "info")), _text(_field(value, "node", "")),
                            _text(_field(value, "message", value)))
            else:
                return
            self._version += 1

    def _event(self, t: float, level: str, node: str, message: str) -> None:
        self.event_seq += 1
        self.events.append({"seq": self.event_seq, "t_s": round(t, 3), "level": level, "node": node,
                            "message": message})

    def _hand(self, t: float, value: Any) -> None:
        self.hand = hand_summary(t, value)
        if t - self._last_plot_t >= 1.0 / PLOT_HZ or t < self._last_plot_t:
            self._last_plot_t = t
            self.plot.append(plot_row(self.hand))
            while self.plot and self.plot[0][0] < t - PLOT_WINDOW_S:
                self.plot.popleft()

    # -- output ---------------------------------------------------------------------------------------
    def as_dict(self) -> dict[str, Any]:
        snap = self.snapshot
        return {"mode": self.mode, "source": self.source, "cell": self.cell, "samples": self.samples,
                "tree": snap, "running": running_skill(snap), "blackboard": snap["blackboard"] if snap else {},
                "hand": self.hand, "plot": list(self.plot), "events": list(self.events)}

    def current(self) -> tuple[int, str]:
        """`(version, JSON text)` of the state; the text is built once per version."""
        with self._lock:
            if self._cached[0] != self._version:
                self._cached = (self._version, json.dumps(self.as_dict(), separators=(",", ":"), allow_nan=False))
            return self._cached
