"""``ksyn sim ...`` commands of the simulated cell.

Example::

    ksyn sim demos --out demos/ --seed 0 --per-object 5
    ksyn train synergies demos/train --out inspire.ksyn.npz

``sim demos`` writes simulated teleoperation demonstrations (``ksyn_sim.demos``; not human data) of
the paper's 24 training objects to ``OUT/train/`` and of its 6 test objects to ``OUT/test/``.
"""

from __future__ import annotations

import argparse

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import CommandSpec


def _configure_demos(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR", help="folder to write the CSV files into")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--per-object", type=int, default=5, metavar="K",
                        help="demonstrations per object and primitive (default 5)")
    parser.add_argument("--objects", nargs="+", metavar="NAME",
                        help="only these objects (default: the 24 training and 6 test objects)")


def _run_demos(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ksyn_runtime.objects import OBJECTS
    from ksyn_sim.demos import generate_demos, write_demos

    if args.per_object < 1:
        raise UserInputError(f"--per-object must be >= 1, got {args.per_object}")
    for name in args.objects or ():
        if name not in OBJECTS or OBJECTS[name].split == "prop":
            known = ", ".join(n for n, o in OBJECTS.items() if o.split != "prop")
            raise UserInputError(f"--objects: unknown object {name!r}; known: {known}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserInputError("--out must be a folder, not a file", str(out))
    demos = generate_demos(args.objects, per_object=args.per_object, seed=args.seed)
    paths = write_demos(out, demos)
    n_train = sum(d.meta["split"] == "train" for d in demos)
    print(f"wrote {len(paths)} simulated demonstrations to {out}/ "
          f"({n_train} of training objects in train/, {len(paths) - n_train} of test objects in test/)")
    return 0


COMMANDS = [
    CommandSpec(path=("sim", "demos"), help="write simulated teleoperation demonstrations (CSV)",
                description=__doc__, configure=_configure_demos, run=_run_demos),
]
