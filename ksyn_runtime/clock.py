"""Clocks: wall time on the cell, scaled simulated time in the simulator.

Backends and skills take a ``Clock`` so that a simulated cell can run faster than real time in tests
(``SimClock(rate=10)`` advances 10 simulated seconds per wall second). Watchdogs that guard against a
dead process always use wall time (``time.monotonic``), never a ``Clock``.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Seconds since an arbitrary origin."""

    def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` of this clock's time."""


class WallClock:
    """Real time (``time.monotonic``)."""

    rate = 1.0

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class SimClock:
    """Simulated time running ``rate`` times faster than wall time (rate 1 = real time)."""

    def __init__(self, rate: float = 1.0) -> None:
        if not rate > 0:
            raise ValueError(f"SimClock rate must be > 0, got {rate}")
        self.rate = float(rate)
        self._wall0 = time.monotonic()
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return (time.monotonic() - self._wall0) * self.rate

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds / self.rate)
