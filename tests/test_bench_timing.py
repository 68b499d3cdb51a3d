"""The benchmarks' timing helper: how often it calls what, in which order (no timing is asserted)."""

from __future__ import annotations

import gc

import pytest

from ksyn_runtime.bench.timing import Stopwatch, gc_paused, interleaved, median_s, rate_hz, samples_s


def test_samples_call_warmup_then_repeat_times():
    calls = []
    out = samples_s(lambda: calls.append(1), 5, warmup=2)
    assert len(out) == 5 and len(calls) == 7 and all(t >= 0 for t in out)
    assert median_s(lambda: None, 0) >= 0          # at least one call


@pytest.mark.parametrize(("n_a", "n_b"), [(35, 7), (10, 3), (3, 5), (1, 1)])
def test_interleaved_spreads_the_fast_calls_over_the_rounds(n_a, n_b):
    """One call of b per round, then its share of a: every round but none gets its share, in order."""
    order = []
    m = interleaved(lambda: order.append("a") or len(order), lambda: order.append("b") or "B", n_a, n_b, warmup=2)
    assert len(m.a_s) == len(m.a_results) == n_a and len(m.b_s) == n_b and m.b_result == "B"
    assert order[:3] == ["a", "a", "b"]                 # warm-up: `warmup` of a, one of b
    timed = order[3:]
    assert timed[0] == "b" and timed.count("b") == n_b and timed.count("a") == n_a
    rounds = "".join(timed).split("b")[1:]
    assert sum(map(len, rounds)) == n_a and max(map(len, rounds)) - min(map(len, rounds)) <= 1


def test_gc_is_off_while_timing_and_restored():
    states = []
    samples_s(lambda: states.append(gc.isenabled()), 3)
    assert states == [False] * 3 and gc.isenabled()
    gc.disable()
    try:
        with gc_paused():
            pass
        assert not gc.isenabled()                       # it was off before: stays off
    finally:
        gc.enable()


def test_rate_counts_calls():
    calls = []
    hz = rate_hz(lambda: calls.append(1), 0.01, warmup=3)
    assert hz > 0 and len(calls) >= 4


def test_stopwatch_sets_its_time_when_the_block_ends():
    with Stopwatch() as sw:
        sum(range(10_000))
        inside = sw.s
    assert inside == 0.0 and sw.s > 0.0
