"""Clocks: wall time on the cell, scaled simulated time in the simulator, manual time in tests.

Backends and skills take a `Clock` so that a simulated cell can run faster than real time in tests
(`SimClock(rate=10)` advances 10 simulated seconds per wall second), and a `ManualClock` runs a
whole task or a backend's motion at exact instants, as fast as the code runs (tests, `ksyn bench
tree`). Watchdogs that guard against a dead process use wall time (`time.monotonic`) in
production; where a component takes its watchdog clock as an argument, tests inject a `ManualClock`.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Seconds since an arbitrary origin."""

    def sleep(self, seconds: float) -> None:
        """Wait `seconds` of this clock's time."""


class WallClock:
    """Real time (`time.monotonic`)."""

    rate = 1.0

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class SimClock:
    """Simulated time running `rate` times faster than wall time (rate 1 = real time)."""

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


class ManualClock:
    """A clock that moves only when `sleep` or `advance` is called: exact, instant, deterministic.

    `rate` is infinite: no wall time passes per unit of this clock's time.
    """

    rate = float("inf")

    def __init__(self, t0: float = 0.0) -> None:
        self.t = float(t0)
        self._lock = threading.Lock()

    def now(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        """Move the clock `seconds` forward (negative or NaN: not at all)."""
        if seconds > 0:
            with self._lock:
                self.t += float(seconds)

    advance = sleep
