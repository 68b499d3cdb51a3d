"""The one timing helper of the benchmarks: wall times of repeated calls, garbage collector off.

Every `ksyn bench ...` command measures with these functions so that all figures mean the same
thing: `time.perf_counter` around each call, the collector disabled while timing (as `timeit`
does), medians reported. A loop too tight for a function call per iteration (a tree tick, a KMP
query) is timed as a whole with `Stopwatch`. Timing belongs in benchmarks only, never in tests.
"""

from __future__ import annotations

import contextlib
import gc
import statistics
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any


class Stopwatch:
    """Wall time of a `with` block, in seconds (`s`), for loops timed as a whole.

    Example:
        with Stopwatch() as sw:
            for _ in range(n):
                tree.tick_once()
        per_tick_s = sw.s / n
    """

    def __init__(self) -> None:
        self.s = 0.0
        self._t0 = 0.0

    def __enter__(self) -> Stopwatch:
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, *exc: object) -> None:
        self.s = time.perf_counter() - self._t0


class CpuStopwatch(Stopwatch):
    """Wall time (`s`) and this process's CPU time over all threads (`cpu_s`) of a `with` block.

    For work that runs in background threads (the recorder's writer, native compressors), where the
    CPU spent, not the wall time, is the figure.
    """

    def __init__(self) -> None:
        super().__init__()
        self.cpu_s = 0.0
        self._c0 = 0.0

    def __enter__(self) -> CpuStopwatch:
        self._c0 = time.process_time()
        super().__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        super().__exit__(*exc)
        self.cpu_s = time.process_time() - self._c0


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """Collect once, then keep the garbage collector off until the block ends."""
    enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def samples_s(fn: Callable[[], Any], repeat: int, *, warmup: int = 0) -> list[float]:
    """Seconds of each of `repeat` calls of `fn`, after `warmup` untimed calls."""
    for _ in range(warmup):
        fn()
    out: list[float] = []
    with gc_paused():
        for _ in range(repeat):
            t0 = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t0)
    return out


def median_s(fn: Callable[[], Any], repeat: int, *, warmup: int = 0) -> float:
    """The median of `samples_s(fn, repeat, warmup=warmup)`, seconds."""
    return float(statistics.median(samples_s(fn, max(int(repeat), 1), warmup=warmup)))


@dataclass
class Interleaved:
    """What `interleaved` measured: seconds per call of each function and their last results."""

    a_s: list[float]
    b_s: list[float]
    a_results: list[Any]
    b_result: Any


def interleaved(a: Callable[[], Any], b: Callable[[], Any], n_a: int, n_b: int, warmup: int = 0) -> Interleaved:
    """Wall times of `n_a` calls of `a` and `n_b` calls of `b`, interleaved in rounds.

    Fair on a shared machine when `b` is much slower than `a`: both get untimed warm-up calls
    (`warmup` of `a`, one of `b` if `warmup` > 0), and the timed calls alternate in rounds (one call
    of `b`, then its share of calls of `a`), so that a burst of load from other processes hits both
    medians alike instead of only the function that ran during it. Every result of `a` is kept
    (`a_results`), of `b` only the last.
    """
    for _ in range(warmup):
        a()
    if warmup:
        b()
    out = Interleaved([], [], [], None)
    rounds = max(n_b, 1)
    with gc_paused():
        for round_ in range(rounds):
            if round_ < n_b:
                t0 = time.perf_counter()
                out.b_result = b()
                out.b_s.append(time.perf_counter() - t0)
            for _ in range((n_a * (round_ + 1)) // rounds - len(out.a_s)):
                t0 = time.perf_counter()
                out.a_results.append(a())
                out.a_s.append(time.perf_counter() - t0)
    return out


def rate_hz(step: Callable[[], Any], seconds: float, *, warmup: int = 1) -> float:
    """Calls of `step` per second, calling it for about `seconds` of wall time after `warmup` calls.

    Meant for loops that wait on I/O (a serial link), so the collector stays on.
    """
    for _ in range(warmup):
        step()
    n = 0
    t0 = time.perf_counter()
    while (dt := time.perf_counter() - t0) < seconds:
        step()
        n += 1
    return n / dt if dt > 0 else 0.0
