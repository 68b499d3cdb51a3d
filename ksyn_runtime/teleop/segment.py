"""Cutting a teaching session into demonstrations: start / stop / discard marks, or the whole session.

A pure state machine over timestamped events; the terminal keys (or `--segment whole`) feed it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: Keys of the interactive terminal and what they do.
KEYS: dict[str, str] = {"s": "start", "e": "stop", "d": "discard", "q": "quit"}
MAX_SEGMENTS = 1000


@dataclass
class Segmenter:
    """Collects demonstration segments `(t_start, t_stop)` from start / stop / discard events.

    `start` opens a segment (a second start restarts it), `stop` closes and keeps it, `discard`
    drops the open segment (or, when none is open, the last kept one). `finish(t)` closes an open
    segment at `t`; `whole(t0, t1)` makes the single segment of a whole session.
    """

    segments: list[tuple[float, float]] = field(default_factory=list)
    open_since: float | None = None

    def event(self, action: str, t: float) -> str:
        """Apply `action` at time `t`; returns a one-line description for the operator."""
        if action == "start":
            restarted = self.open_since is not None
            self.open_since = t
            return "recording restarted" if restarted else "recording"
        if action == "stop":
            if self.open_since is None:
                return "not recording"
            if len(self.segments) >= MAX_SEGMENTS:
                self.open_since = None
                return f"at most {MAX_SEGMENTS} demonstrations a session: not kept"
            self.segments.append((self.open_since, t))
            self.open_since = None
            return f"kept demonstration {len(self.segments)}"
        if action == "discard":
            if self.open_since is not None:
                self.open_since = None
                return "discarded the demonstration being recorded"
            if self.segments:
                self.segments.pop()
                return f"discarded demonstration {len(self.segments) + 1}"
            return "nothing to discard"
        raise ValueError(f"unknown segment action {action!r}")

    def finish(self, t: float) -> list[tuple[float, float]]:
        """Close a segment still open at `t` (kept) and return every segment."""
        if self.open_since is not None:
            self.event("stop", t)
        return list(self.segments)

    def whole(self, t0: float, t1: float) -> list[tuple[float, float]]:
        """The single segment of a whole session."""
        self.segments = [(t0, t1)]
        self.open_since = None
        return list(self.segments)
