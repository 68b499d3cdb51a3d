"""Progress of long work (first-use model training, rendering, replay): a bar on a terminal, plain lines otherwise.

Long work reports through a `progress` callback that takes a message (`Callable[[str], None]`, as
the plugins' default-model hooks do). A `Reporter` is such a callback that also counts:
`report_count(progress, done, total, what)` draws a redrawn bar when the stream is a terminal,
and prints a plain line at each tenth of the work otherwise (a log file or CI gets a few lines, not
thousands). Plain callbacks (`print`, `log.info`) get a line `what done/total` instead.

    progress = reporter(sys.stderr)
    for i, item in enumerate(items, 1):
        ...
        report_count(progress, i, len(items), "rendered")
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

#: Bar width in characters, and the least wall time between two redraws of it (s).
BAR_WIDTH = 30
REDRAW_S = 0.1
#: Plain-line mode prints at each of these fractions of the work.
PLAIN_STEPS = 10


class Reporter:
    """A progress callback: `reporter(message)` prints a line; `count(done, total, what)` a bar or plain lines."""

    def __init__(self, write: Callable[[str], None], tty: bool = False, stream: TextIO | None = None,
                 prefix: str = "") -> None:
        self.write = write
        self.tty = tty and stream is not None
        self.stream = stream
        self.prefix = prefix
        self._bar: tuple[str, int] | None = None         # (what, total) of the bar on screen
        self._drawn_at = 0.0
        self._step: dict[tuple[str, int], int] = {}

    def __call__(self, message: str) -> None:
        self._end_bar()
        self.write(f"{self.prefix}{message}")

    def count(self, done: int, total: int, what: str) -> None:
        """`done` of `total` units of `what` are finished."""
        total = max(int(total), 1)
        done = min(max(int(done), 0), total)
        key = (what, total)
        step = PLAIN_STEPS * done // total
        last = self._step.get(key, -1)
        if step < last:                     # the same work started again
            last = -1
        if done == total and last == PLAIN_STEPS:
            return                          # its end is shown already (a caller may report it twice)
        if self.tty:
            self._step[key] = step
            now = time.monotonic()
            if done < total and self._bar == (what, total) and now - self._drawn_at < REDRAW_S:
                return
            self._drawn_at = now
            self._bar = (what, total)
            filled = BAR_WIDTH * done // total
            line = f"\r\033[K{self.prefix}{what} [{'#' * filled}{'.' * (BAR_WIDTH - filled)}] {done}/{total}"
            self.stream.write(line)
            if done == total:
                self.stream.write("\n")
                self._bar = None
            self.stream.flush()
            return
        if step > max(last, 0):
            self._step[key] = step
            self.write(f"{self.prefix}{what} {done}/{total} ({100 * done // total} %)")
        elif last < 0:
            self._step[key] = step

    def _end_bar(self) -> None:
        if self._bar is not None and self.stream is not None:
            self.stream.write("\n")
            self.stream.flush()
            self._bar = None


def _isatty(stream: Any) -> bool:
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty and isatty())
    except ValueError:          # a closed stream
        return False


def reporter(stream: TextIO | None = None, quiet: bool = False, prefix: str = "  ") -> Reporter | None:
    """A `Reporter` printing to `stream` (default stderr), a bar if it is a terminal; None when `quiet`."""
    if quiet:
        return None
    stream = stream if stream is not None else sys.stderr

    def write(text: str) -> None:
        print(text, file=stream, flush=True)

    return Reporter(write, tty=_isatty(stream), stream=stream, prefix=prefix)


def log_reporter(logger: logging.Logger) -> Reporter:
    """A `Reporter` whose lines go to `logger.info`, with a bar on stderr when that is a terminal and INFO shows."""
    tty = _isatty(sys.stderr) and logger.isEnabledFor(logging.INFO)
    return Reporter(logger.info, tty=tty, stream=sys.stderr if tty else None, prefix="")


def report_count(progress: Callable[[str], None] | None, done: int, total: int, what: str) -> None:
    """Tell `progress` that `done` of `total` are finished: a bar for a `Reporter`, else a line per tenth."""
    if progress is None:
        return
    count = getattr(progress, "count", None)
    if count is not None:
        count(done, total, what)
        return
    total = max(int(total), 1)
    if done == total or (PLAIN_STEPS * done // total) > (PLAIN_STEPS * (done - 1) // total):
        progress(f"{what} {done}/{total}")
