"""``ksyn bench kmp``: KMP query and adaptation speed against a naive implementation, same run.

Example::

    ksyn bench kmp                  # a table with ratios and whether each budget of issue 2 holds
    ksyn bench kmp --json           # the figures as JSON (query_us_median, ratio, traj_1khz_ms, ...)
    ksyn bench kmp --check          # exit 1 if a budget is missed

The measuring lives in ``ksyn_runtime.synergy.bench``; this module only parses and prints.
"""

from __future__ import annotations

import argparse
import json

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import CommandSpec


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--repeats", type=int, default=20, help="runs per figure (median taken; default 20)")
    parser.add_argument("--blas-threads", type=int, default=1,
                        help="BLAS threads while measuring (default 1; 0 = library default)")
    parser.add_argument("--check", action="store_true", help="exit 1 if any budget is missed")


def run(args: argparse.Namespace) -> int:
    if args.repeats < 1:
        raise UserInputError(f"--repeats must be >= 1, got {args.repeats}")
    if args.blas_threads < 0:
        raise UserInputError(f"--blas-threads must be >= 0, got {args.blas_threads}")
    from ksyn_runtime.synergy.bench import format_report, run_kmp_bench

    result = run_kmp_bench(repeats=args.repeats, blas_threads=args.blas_threads or None)
    print(json.dumps(result, indent=2) if args.json else format_report(result))
    return 1 if args.check and not result["all_ok"] else 0


COMMANDS = [
    CommandSpec(path=("bench", "kmp"), help="KMP query/adaptation speed vs a naive implementation",
                configure=configure, run=run, description=__doc__.split("\n\n")[0]),
]
