"""`ksyn bench synergies`: the paper's comparison (Fig. 7) of kernelized, manipulation and complex synergies.

Example:
    ksyn bench synergies --plot fig7.png [--json]

The comparison is in `ksyn_baselines.comparison`; the demonstrations come from the plugin that
provides them (the sim plugin's simulated demonstrator).
"""

from __future__ import annotations

import argparse
import json
import sys

from ksyn_runtime.cli.flags import count
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import CommandSpec


# ---- bench synergies -----------------------------------------------------------------------------
def _configure_bench(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--plot", metavar="FILE.png", help="write a Fig. 7-like plot of NSE and PA")
    p.add_argument("--per-object", type=count(1, 1000), default=5, metavar="K",
                   help="simulated demonstrations per object and primitive (default 5)")
    p.add_argument("--components", type=count(1, 64), nargs="+", metavar="N", default=list(range(1, 9)),
                   help="numbers of components to compare (default 1..8)")
    p.add_argument("--quiet", action="store_true", help="no progress messages")


def _run_bench(args: argparse.Namespace) -> int:
    from ksyn_baselines import comparison
    from ksyn_runtime import plots

    if args.plot and not args.plot.lower().endswith(".png"):
        raise UserInputError(f"--plot must name a .png file, got {args.plot!r}")
    if args.plot:
        plots.require()
    if args.per_object < 2:
        raise UserInputError(f"--per-object must be >= 2, got {args.per_object}")
    bad = [n for n in args.components if n < 1]
    if bad:
        raise UserInputError(f"--components must be >= 1, got {bad[0]}")
    from ksyn_runtime.progress import reporter

    progress = reporter(sys.stderr, quiet=args.quiet or args.json)
    train, test = comparison.default_comparison_demos(args.per_object, progress=progress)
    result = comparison.compare(train, test, components=sorted(set(args.components)), progress=progress)
    if args.plot:
        plots.synergy_comparison(result, args.plot)
        result["plot"] = args.plot
    if args.json:
        print(json.dumps(result))
    else:
        print(comparison.format_table(result))
        if args.plot:
            print(f"wrote {args.plot}")
    return 0

COMMANDS = [
    CommandSpec(path=("bench", "synergies"), help="NSE/PA of kernelized vs manipulation vs complex synergies",
                description=__doc__, configure=_configure_bench, run=_run_bench),
]
