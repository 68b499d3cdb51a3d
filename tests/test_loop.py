"""LoopThread: the control-loop thread every hand and arm backend starts and stops the same way."""

import threading
import time

from ksyn_runtime.loop import LoopThread


def test_loop_runs_until_stopped_and_stop_is_idempotent():
    ticks = []

    def run():
        while loop.running.is_set():
            ticks.append(1)
            time.sleep(0.001)

    loop = LoopThread(run, "test-loop")
    assert not loop.started
    loop.start()
    loop.start()                                   # idempotent: still one thread
    assert sum(t.name == "test-loop" for t in threading.enumerate()) == 1
    deadline = time.monotonic() + 2.0
    while not ticks and time.monotonic() < deadline:
        time.sleep(0.001)
    assert loop.stop() is True and not loop.started
    n = len(ticks)
    time.sleep(0.02)
    assert len(ticks) == n and n > 0               # the loop has ended
    assert loop.stop() is False
