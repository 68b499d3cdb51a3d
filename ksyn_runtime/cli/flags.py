"""Argument types for bounded flags: finite numbers in a range, counts with a ceiling.

A flag is a user's input like a cell value: `--rate inf`, `--timeout-ms 1e7` or `--repeat 10**12`
must be a one-line error and exit 2, not an OverflowError traceback or an hour-long wait.

    p.add_argument("--rate", type=number(0, 1000, lo_open=True))       # (0, 1000]
    p.add_argument("--repeat", type=count(1, 10_000))
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable


def _interval(lo: float, hi: float, lo_open: bool, hi_open: bool, unit: str) -> str:
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}" + (f" {unit}" if unit else "")


def number(lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False,
           unit: str = "") -> Callable[[str], float]:
    """An argparse `type` accepting a finite float in the interval from `lo` to `hi`."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text[:40]!r}") from None
        if not math.isfinite(value) or value < lo or value > hi or (lo_open and value == lo) or \
                (hi_open and value == hi):
            raise argparse.ArgumentTypeError(f"must be a finite number in {_interval(lo, hi, lo_open, hi_open, unit)}, "
                                             f"got {text[:40]}")
        return value

    parse.__name__ = "number"
    return parse


def count(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse `type` accepting an integer in [`lo`, `hi`]."""

    def parse(text: str) -> int:
        try:
            value = int(text) if len(text) <= 20 else None
        except ValueError:
            value = None
        if value is None or not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be an integer in [{lo}, {hi}], got {text[:40]}")
        return value

    parse.__name__ = "count"
    return parse


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose mistakes are one line (`ksyn run: error: ... (see 'ksyn run --help')`), exit 2."""

    def error(self, message: str):  # type: ignore[override]
        """Print the one line, then leave through the CLI's error path (exit 2; with `--json`, the error line)."""
        from ksyn_runtime.errors import ReportedError

        print(f"{self.prog}: error: {message} (see '{self.prog} --help')", file=sys.stderr)
        raise ReportedError(f"{self.prog}: {message}")
