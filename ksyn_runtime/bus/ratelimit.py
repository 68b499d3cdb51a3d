"""Warnings that a stranger cannot multiply: one line per cause, then counted summaries.

A peer that floods a node with malformed payloads must not flood the run log too. `LogLimiter`
lets the first occurrence of a cause through in full; later ones within `interval_s` are only
counted, and the next occurrence after the interval (or `flush()`, when the node closes) writes one
summary line: "41 more malformed samples on ksyn/sim/hand/command in 5.0 s (last: ...)".

    limiter = LogLimiter(5.0)
    for line in limiter.note("malformed ksyn/sim/hand/command", "dropped malformed payload ...", "..."):
        log.warning(line)
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass


@dataclass
class _Cause:
    since: float                # when the last line about it was written
    what: str = ""              # how summaries name the occurrences
    suppressed: int = 0
    last: str = ""


class LogLimiter:
    """Per-cause rate limiting of log lines with a count of what was held back (thread-safe)."""

    #: Most distinct causes tracked; past it, new causes share one bucket (a flood of distinct keys).
    MAX_CAUSES = 256

    def __init__(self, interval_s: float = 5.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.interval_s = float(interval_s)
        self.clock = clock
        self._causes: dict[str, _Cause] = {}
        self._lock = threading.Lock()

    def note(self, cause: str, message: str, what: str = "") -> list[str]:
        """The lines to log now for one occurrence of `cause` (`message` in full the first time).

        `what` names the occurrences in summaries ("malformed samples on KEY"); default `cause`.
        """
        now = self.clock()
        with self._lock:
            if cause not in self._causes and len(self._causes) >= self.MAX_CAUSES:
                cause, what = "<other causes>", "other warnings"
            entry = self._causes.get(cause)
            if entry is None:
                self._causes[cause] = _Cause(since=now, what=what or cause)
                return [message]
            entry.suppressed += 1
            entry.last = message
            if now - entry.since < self.interval_s:
                return []
            line = self._summary(entry, now)
            entry.since, entry.suppressed = now, 0
            return [line]

    def flush(self) -> list[str]:
        """Summary lines of every cause with occurrences not yet reported (e.g. when a node closes)."""
        now = self.clock()
        with self._lock:
            out = [self._summary(e, now) for e in self._causes.values() if e.suppressed]
            for e in self._causes.values():
                e.suppressed, e.since = 0, now
            return out

    @staticmethod
    def _summary(entry: _Cause, now: float) -> str:
        return f"{entry.suppressed} more {entry.what} in {now - entry.since:.1f} s (last: {entry.last})"
