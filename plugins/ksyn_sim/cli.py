"""`ksyn sim ...` commands of the simulated cell, `ksyn bench perception` and `ksyn bench recorder`.

Example:

    ksyn sim demos --out demos/ --seed 0 --per-object 5
    ksyn train synergies demos/train --out inspire.ksyn.npz
    ksyn bench perception --json

`sim demos` writes simulated teleoperation demonstrations (`ksyn_sim.demos`; not human data) of
the paper's 24 training objects to `OUT/train/` and of its 6 test objects to `OUT/test/`.
"""

from __future__ import annotations

import argparse
import json
import sys

from ksyn_runtime.cli.flags import count
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import CommandSpec


def _configure_demos(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR", help="folder to write the CSV files into")
    parser.add_argument("--seed", type=count(0, 2**32 - 1), default=0, help="random seed (default 0)")
    parser.add_argument("--per-object", type=count(1, 1000), default=5, metavar="K",
                        help="demonstrations per object and primitive (default 5)")
    parser.add_argument("--objects", nargs="+", metavar="NAME",
                        help="only these objects (default: the 24 training and 6 test objects)")
    parser.add_argument("--hand", default="inspire", metavar="SPEC",
                        help="the published hand to demonstrate with (default inspire; see 'ksyn plugins')")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")


def _run_demos(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ksyn_runtime.objects import OBJECTS
    from ksyn_sim.demos import generate_demos, write_demos
    from ksyn_sim.hand import resolve_spec

    if args.per_object < 1:
        raise UserInputError(f"--per-object must be >= 1, got {args.per_object}")
    for name in args.objects or ():
        if name not in OBJECTS or OBJECTS[name].split == "prop":
            known = ", ".join(n for n, o in OBJECTS.items() if o.split != "prop")
            raise UserInputError(f"--objects: unknown object {name!r}; known: {known}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserInputError("--out must be a folder, not a file", str(out))
    spec = resolve_spec(args.hand)
    try:
        demos = generate_demos(args.objects, per_object=args.per_object, seed=args.seed, spec=spec)
    except ValueError as exc:                 # e.g. a hand without one of the catalogue's grasp types
        raise UserInputError(f"--hand {spec.name}: {exc}") from None
    paths = write_demos(out, demos)
    n_train = sum(d.meta["split"] == "train" for d in demos)
    if args.json:
        print(json.dumps({"status": "OK", "out": str(out), "files": len(paths), "train": n_train,
                          "test": len(paths) - n_train}))
        return 0
    print(f"wrote {len(paths)} simulated demonstrations to {out}/ "
          f"({n_train} of training objects in train/, {len(paths) - n_train} of test objects in test/)")
    return 0


# ---- bench perception ----------------------------------------------------------------------------
def _configure_bench(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--repeat", type=count(1, 10_000), default=35, metavar="N", help="timed ksyn detect runs (default 35)")
    p.add_argument("--baseline-repeat", type=count(1, 10_000), default=7, metavar="N",
                   help="timed Open3D tutorial pipeline runs (default 7)")
    p.add_argument("--warmup", type=count(0, 1000), default=3, metavar="N",
                   help="untimed runs of each pipeline first (imports, caches, allocator; default 3 and 1)")
    p.add_argument("--seed", type=count(0, 2**32 - 1), default=0, help="noise seed of the rendered frame")
    p.add_argument("--model", metavar="M", help="recognition model (default: the cached default model)")


def _run_bench(args: argparse.Namespace) -> int:
    from ksyn_runtime.perception.backend import load_classifier
    from ksyn_sim.bench import BENCH_SCENE, bench_perception

    if args.repeat < 1 or args.baseline_repeat < 1:
        raise UserInputError("--repeat and --baseline-repeat must be >= 1")
    from ksyn_runtime.progress import reporter

    classifier = load_classifier(args.model, progress=reporter(sys.stderr))
    doc = bench_perception(repeat=args.repeat, baseline_repeat=args.baseline_repeat, warmup=args.warmup,
                           seed=args.seed, classifier=classifier)
    details = doc.pop("_details")
    if args.json:
        print(json.dumps(doc))
    else:
        k_med, b_med = doc["ksyn_ms_median"], doc["baseline_ms_median"]
        print(f"scene {BENCH_SCENE} (640x480, seed {args.seed}): ksyn detect {k_med:.1f} ms median of "
              f"{args.repeat}, Open3D tutorial pipeline {b_med:.1f} ms median of {args.baseline_repeat}: "
              f"ratio {b_med / k_med:.1f}; same objects: {doc['same_objects']} "
              f"({details['n_detections']} vs {details['n_clusters']})")
        print("  stages (median ms): " + ", ".join(f"{k} {v:.1f}" for k, v in details["stages_ms"].items()))
    return 0


# ---- bench recorder ------------------------------------------------------------------------------
def _configure_bench_recorder(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=10.0, metavar="S",
                        help="length of the stream at the sim cell's rates, 1..120 s (default 10)")
    parser.add_argument("--log", metavar="FILE", help="use every bus sample of this recorded run instead")
    parser.add_argument("--rounds", type=int, default=2, metavar="N", help="interleaved rounds, 1..10 (default 2)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _run_bench_recorder(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ksyn_runtime.bench import recorder

    if not 1 <= args.seconds <= 120:
        raise UserInputError(f"--seconds {args.seconds}: expected 1..120")
    if not 1 <= args.rounds <= 10:
        raise UserInputError(f"--rounds {args.rounds}: expected 1..10")
    if args.log is not None:
        if not Path(args.log).is_file():
            raise UserInputError("no such log file", args.log)
        stream = recorder.log_stream(args.log)
    else:
        from ksyn_sim.camera import render_scene

        stream = recorder.cell_stream(args.seconds, lambda k: render_scene("mount_bulb", seed=k))
    if not stream:
        raise UserInputError("the log has no bus samples", args.log)
    doc = recorder.run(stream, rounds=args.rounds)
    if args.json:
        print(json.dumps(doc))
        return 0
    o, n = doc["old"], doc["new"]
    print(f"stream: {doc['stream_s']:.1f} s, {doc['samples']} samples, {doc['stream_mb_per_s']:.2f} MB/s on the bus")
    print(f"old writer (raw codec channels): {o['mb_per_s']:.3f} MB/s, CPU {100 * o['cpu_share']:.1f} % of a core")
    print(f"new writer (foxglove-sdk):       {n['mb_per_s']:.3f} MB/s, CPU {100 * n['cpu_share']:.1f} % of a core")
    print(f"ratio new/old: size {doc['size_ratio']:.3f}, CPU {doc['cpu_ratio']:.2f}; goals <= 1 MB/s: "
          f"{'met' if doc['goals']['size_le_1_mb_s'] else 'MISSED'}, <= 5 % CPU: "
          f"{'met' if doc['goals']['cpu_le_5_percent'] else 'MISSED'}")
    return 0


COMMANDS = [
    CommandSpec(path=("sim", "demos"), help="write simulated teleoperation demonstrations (CSV)",
                group_help={"sim": "simulated-cell tools (demonstrations)"},
                description=__doc__, configure=_configure_demos, run=_run_demos),
    CommandSpec(path=("bench", "perception"),
                help="detect vs the Open3D tutorial pipeline on a rendered 640x480 frame",
                configure=_configure_bench, run=_run_bench,
                examples=("ksyn bench perception --json", "ksyn bench perception --repeat 100 --seed 3")),
    CommandSpec(path=("bench", "recorder"),
                help="log size (MB/s) and the recorder's CPU share, the foxglove-sdk writer vs the raw-codec one",
                configure=_configure_bench_recorder, run=_run_bench_recorder,
                examples=("ksyn bench recorder --json", "ksyn bench recorder --log runs/x.mcap")),
]
