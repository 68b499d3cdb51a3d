"""A finished run log as the monitor page's timeline: the page's state at any time `t` of the run.

`Timeline.load(path)` reads the log's tree snapshots, hand states and log lines once (bounded:
`MAX_SNAPSHOTS` kept snapshots, hand samples at `state.PLOT_HZ`, `MAX_LOG_EVENTS` events), then
`state_at(t)` answers the slider. Samples come from `bus_samples`, which reads the bus channels of
today's logs (`ksyn/<cell>/...`, ksyn codec) and, where the reader has `iter_bus` (the foxglove-sdk
log format), goes through it instead.
"""

from __future__ import annotations

import bisect
import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ksyn_runtime.monitor.state import (
    PLOT_HZ,
    PLOT_WINDOW_S,
    TREE_EVENTS_NODE,
    _field,
    _text,
    clean_snapshot,
    hand_summary,
    plot_row,
    running_skill,
    transitions,
)

#: Bounds of what a timeline keeps of one log.
MAX_SNAPSHOTS = 100_000
MAX_LOG_EVENTS = 20_000
#: A snapshot whose statuses did not change is kept at most this often (s).
SNAPSHOT_PERIOD_S = 0.05
WANTED = ("tree", "hand/state", "log")


def split_key(key: str) -> tuple[str, str] | None:
    """`ksyn/<cell>/<tail>` -> `(cell, tail)` for the tails the monitor shows, else None."""
    parts = key.lstrip("/").split("/", 2)
    if len(parts) != 3 or parts[0] != "ksyn" or parts[2] not in WANTED:
        return None
    return parts[1], parts[2]


def bus_samples(path: str | Path) -> Iterator[tuple[str, int, Any]]:
    """`(key, log_time_ns, value)` of the recorded bus samples the monitor shows, in file order."""
    from ksyn_runtime import recording

    iter_bus = getattr(recording, "iter_bus", None)
    if iter_bus is not None:                    # the foxglove-sdk log format (reads older logs too)
        for s in iter_bus(path, lambda k: split_key(k) is not None):
            yield s.key, s.log_time_ns, s.value
        return
    from ksyn_runtime import codec

    for msg in recording.iter_messages(path):
        if msg.message_encoding != recording.RAW_ENCODING or split_key(msg.topic) is None:
            continue
        try:
            yield msg.topic, msg.log_time_ns, codec.decode(msg.data)
        except codec.CodecError:
            continue


@dataclass
class Timeline:
    """Tree snapshots, hand samples and events of one log, on the log's clock from its first tree snapshot."""

    source: str = ""
    cell: str = ""
    snap_t: list[float] = field(default_factory=list)
    snaps: list[dict[str, Any]] = field(default_factory=list)
    hand_t: list[float] = field(default_factory=list)
    hands: list[dict[str, Any]] = field(default_factory=list)
    event_t: list[float] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    duration_s: float = 0.0

    @classmethod
    def load(cls, path: str | Path) -> Timeline:
        """Read `path` once (a truncated log gives its readable prefix)."""
        tl = cls(source=str(path))
        t0 = None
        last_kept: dict[str, Any] | None = None
        prev: dict[str, Any] | None = None
        for key, t_ns, value in bus_samples(path):
            cell, tail = split_key(key)
            t0 = t_ns if t0 is None else t0
            t = (t_ns - t0) / 1e9
            tl.cell = tl.cell or cell
            tl.duration_s = max(tl.duration_s, t)
            if tail == "tree":
                snap = clean_snapshot(value)
                if snap is None:
                    continue
                if prev is not None and (prev["task"] != snap["task"] or snap["tick"] < prev["tick"]):
                    prev = None
                for level, message in transitions(prev, snap):
                    tl._event(t, level, "tree", message)
                prev = snap
                changed = last_kept is None or [n["status"] for n in snap["nodes"]] != \
                    [n["status"] for n in last_kept["nodes"]]
                if len(tl.snaps) < MAX_SNAPSHOTS and (changed or t - tl.snap_t[-1] >= SNAPSHOT_PERIOD_S):
                    tl.snap_t.append(t)
                    tl.snaps.append(snap)
                    last_kept = snap
            elif tail == "hand/state":
                if not tl.hand_t or t - tl.hand_t[-1] >= 1.0 / PLOT_HZ:
                    tl.hand_t.append(t)
                    tl.hands.append(hand_summary(t, value))
            elif tail == "log" and _field(value, "node", "") != TREE_EVENTS_NODE:   # leaf events: from snapshots
                tl._event(t, _text(_field(value, "level", "info")), _text(_field(value, "node", "")),
                          _text(_field(value, "message", value)))
        if prev is not None and tl.snaps and tl.snaps[-1] is not prev:      # the final state is always kept
            tl.snap_t.append(tl.duration_s)
            tl.snaps.append(prev)
        start = min(tl.snap_t) if tl.snap_t else 0.0          # the run starts with its first snapshot
        for times, items in ((tl.snap_t, tl.snaps), (tl.hand_t, tl.hands), (tl.event_t, tl.events)):
            order = sorted((i for i in range(len(times)) if times[i] >= start), key=times.__getitem__)
            times[:], items[:] = [round(times[i] - start, 6) for i in order], [items[i] for i in order]
        for h, t in zip(tl.hands, tl.hand_t, strict=True):
            h["t_s"] = round(t, 3)
        for seq, (e, t) in enumerate(zip(tl.events, tl.event_t, strict=True), 1):
            e["t_s"], e["seq"] = round(t, 3), seq
        tl.duration_s = max(0.0, tl.duration_s - start)
        return tl

    def _event(self, t: float, level: str, node: str, message: str) -> None:
        if len(self.events) < MAX_LOG_EVENTS:
            self.event_t.append(t)
            self.events.append({"seq": len(self.events) + 1, "t_s": round(t, 3), "level": level, "node": node,
                                "message": message})

    def state_at(self, t: float) -> dict[str, Any]:
        """The page's state at `t` seconds into the log (clamped to the log)."""
        t = min(max(float(t), 0.0), self.duration_s)
        i = bisect.bisect_right(self.snap_t, t) - 1
        snap = self.snaps[i] if i >= 0 else None
        j = bisect.bisect_right(self.hand_t, t)
        lo = bisect.bisect_left(self.hand_t, t - PLOT_WINDOW_S)
        k = bisect.bisect_right(self.event_t, t)
        return {"mode": "log", "source": self.source, "cell": self.cell, "t_s": round(t, 3),
                "duration_s": round(self.duration_s, 3), "tree": snap, "running": running_skill(snap),
                "blackboard": snap["blackboard"] if snap else {}, "hand": self.hands[j - 1] if j else None,
                "plot": [plot_row(h) for h in self.hands[lo:j]], "events": self.events[max(0, k - 200):k]}

    def state_json(self, t: float) -> str:
        return json.dumps(self.state_at(t), separators=(",", ":"), allow_nan=False)
