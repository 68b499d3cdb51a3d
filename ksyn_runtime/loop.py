"""A backend's control loop on its own daemon thread, started and stopped the same way everywhere.

Hand and arm backends (simulated or real) run their control loop beside the bus: `connect()`
starts it, `disconnect()` stops it and then makes the device safe. The loop function checks
`running` each cycle and returns when it is cleared.
"""

from __future__ import annotations

import threading
from collections.abc import Callable


class LoopThread:
    """Runs `target()` on a daemon thread named `name` while `running` is set."""

    def __init__(self, target: Callable[[], None], name: str) -> None:
        self._target = target
        self.name = name
        self.running = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def started(self) -> bool:
        """True between `start()` and `stop()`."""
        return self._thread is not None

    def start(self) -> None:
        """Start the loop (idempotent)."""
        if self._thread is not None:
            return
        self.running.set()
        self._thread = threading.Thread(target=self._target, name=self.name, daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> bool:
        """Ask the loop to end and wait up to `timeout_s`; False if it was not running."""
        thread, self._thread = self._thread, None
        if thread is None:
            return False
        self.running.clear()
        if thread is not threading.current_thread():
            thread.join(timeout=timeout_s)
        return True
