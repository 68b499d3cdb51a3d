"""`ksyn_runtime.procs.stop_process`: a child that takes its signal ends by it; one that ignores it is killed."""

from __future__ import annotations

import signal
import subprocess
import sys

from ksyn_runtime.procs import stop_process


def _child(code: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", code + "\nprint('up', flush=True)\nimport time\ntime.sleep(60)"],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "up"
    return proc


def test_a_child_that_takes_the_signal_ends_by_it():
    assert stop_process(_child(""), signal.SIGTERM, timeout_s=10.0) == -signal.SIGTERM


def test_a_child_that_ignores_the_signal_is_killed_after_the_wait():
    ignoring = _child("import signal\nsignal.signal(signal.SIGTERM, signal.SIG_IGN)")
    assert stop_process(ignoring, signal.SIGTERM, timeout_s=0.3) == -signal.SIGKILL


def test_a_child_that_already_ended_keeps_its_exit_code():
    done = subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"])
    done.wait()
    assert stop_process(done) == 3
