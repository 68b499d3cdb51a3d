"""Child processes at the edge: stop one politely, then for certain.

The benches and tests start `ksyn serve` and `ksyn hand emulate` children; each must end with them,
even when a child ignores its signal.
"""

from __future__ import annotations

import signal
import subprocess


def stop_process(proc: subprocess.Popen, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> int:
    """Send `sig` to a running `proc`, wait up to `timeout_s`, then kill it; returns its exit code."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode
