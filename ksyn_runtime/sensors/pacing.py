"""Frame pacing for sensors that make their own frames (simulated camera, file replay).

A real camera paces itself; a simulated or replayed one must not hand out frames faster than its
`rate_hz` on the cell's clock, or a consumer polling `read` would spin. `FramePacer.wait`
blocks until the next frame is due and returns its stamp, or returns None at once when the frame is
not due within the caller's timeout. A consumer that falls behind gets the next frame immediately
and the schedule restarts from then (no burst of catch-up frames).
"""

from __future__ import annotations

from typing import Any


class FramePacer:
    """Due times `1 / rate_hz` apart on `clock` (a `ksyn_runtime.clock.Clock`)."""

    def __init__(self, rate_hz: float, clock: Any) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.period_s = 1.0 / float(rate_hz)
        self.clock = clock
        self._next_s: float | None = None

    def reset(self) -> None:
        """The next frame is due at once."""
        self._next_s = None

    def wait(self, timeout_s: float) -> float | None:
        """Sleep until the next frame is due and return its stamp (s), or None if it is not due in time."""
        now = self.clock.now()
        if self._next_s is None:
            self._next_s = now
        wait = self._next_s - now
        if wait > timeout_s:
            return None
        self.clock.sleep(wait)
        stamp = max(self._next_s, now)
        self._next_s = stamp + self.period_s
        return stamp
