"""A flood of malformed bus payloads stays out of the run log: one line per cause, then counted summaries."""

from __future__ import annotations

import re
import time

import bus_fakes
import pytest

from ksyn_runtime import codec
from ksyn_runtime.bus import key, open_cell
from ksyn_runtime.bus.ratelimit import LogLimiter
from ksyn_runtime.cellconfig import parse_cell
from ksyn_runtime.registry import get_plugin_manager


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_first_line_in_full_then_one_counted_summary_per_interval():
    clock = FakeClock()
    lim = LogLimiter(5.0, clock)
    assert lim.note("a", "bad 1", "bad things on a") == ["bad 1"]
    lines = []
    for i in range(2, 47):                # 45 more, 0.25 s apart: a summary every 5 s, the rest held back
        clock.t += 0.25
        lines += lim.note("a", f"bad {i}", "bad things on a")
    assert lines == ["20 more bad things on a in 5.0 s (last: bad 21)",
                     "20 more bad things on a in 5.0 s (last: bad 41)"]
    assert lim.note("b", "other", "b") == ["other"]        # another cause is not held back by a's
    clock.t += 0.5
    assert lim.flush() == ["5 more bad things on a in 1.8 s (last: bad 46)"]
    assert lim.flush() == []


def test_distinct_causes_are_bounded():
    lim = LogLimiter(5.0, FakeClock())
    first = [line for i in range(LogLimiter.MAX_CAUSES + 100) for line in lim.note(f"k{i}", f"m{i}")]
    assert len(first) == LogLimiter.MAX_CAUSES + 1       # one more line for the shared bucket
    assert len(lim.flush()) == 1


@pytest.fixture
def registry():
    return get_plugin_manager(extra_plugins=[("fake", bus_fakes.make_plugin())], autoload=False)


def test_a_flood_of_malformed_commands_writes_two_log_lines_not_thousands(registry):
    logs: list[dict] = []
    with open_cell(parse_cell(bus_fakes.fake_cell_yaml()), registry=registry) as cell:
        s = cell.session
        sub = s.declare_subscriber(key("t", "log"), lambda smp: logs.append(codec.decode(smp.payload.to_bytes())))
        for _ in range(400):
            s.put(key("t", "hand", "command"), b"garbage")
            time.sleep(0.0005)
        node = cell.nodes["hand"]
        deadline = time.monotonic() + 5.0
        while node.stats.malformed + node.stats.overflow < 400 and time.monotonic() < deadline:
            time.sleep(0.01)
        n = node.stats.malformed
        assert n >= 100
        node.close()                       # the held-back count is written when the node closes
        time.sleep(0.2)
        sub.undeclare()
    lines = [m["message"] for m in logs if "malformed" in m["message"]]
    assert len(lines) <= 3, lines
    assert lines[0].startswith("dropped malformed payload on ksyn/t/hand/command")
    held = sum(int(re.match(r"(\d+) more malformed samples on ksyn/t/hand/command", x)[1]) for x in lines[1:])
    assert 1 + held == n
