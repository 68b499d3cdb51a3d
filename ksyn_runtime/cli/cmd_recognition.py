"""`ksyn train perception` and `ksyn eval perception`: the object-recognition model.

Examples:

    ksyn train perception --out models/perception.npz            # 24 objects x 10 orientations
    ksyn eval perception models/perception.npz --plot confusion.png
    ksyn eval perception models/perception.npz --json

The instances come from the plugin that provides recognition data (`ksyn_training_data`): the
`sim` plugin renders every training object alone on the simulated table, segments it with
`detect` (or by the ray caster's hit ids, `--segmentation ground-truth`) and computes the shape
and colour features; training fits the SVM on them, evaluation asks for fresh instances (another
seed: other positions, yaws and noise) and prints the accuracy and the normalised confusion matrix
(the paper's Fig. 9). The work is in `ksyn_runtime.perception.recognition`.
"""

from __future__ import annotations

import json
import sys
import time

from ksyn_runtime.cli.flags import count
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import CommandSpec


def _progress(quiet: bool):
    from ksyn_runtime.progress import reporter

    return reporter(sys.stderr, quiet)


def _int_at_least(minimum: int):
    def parse(text: str) -> int:
        import argparse

        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {value}")
        return value
    return parse


def _configure_train(p) -> None:
    p.add_argument("--out", required=True, metavar="FILE", help="where to write the model (.npz, no pickle)")
    p.add_argument("--seed", type=count(0, 2**32 - 1), default=0, help="seed of positions, yaws and noise (default 0)")
    p.add_argument("--orientations", type=_int_at_least(2), default=10, metavar="N",
                   help="instances per object, >= 2 (default 10, as the paper: 24 x 10 = 240)")
    _add_segmentation(p, "how training instances are segmented")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")


def _add_segmentation(p, what: str) -> None:
    p.add_argument("--segmentation", choices=("pipeline", "ground-truth"), default="pipeline",
                   help=f"{what}: 'pipeline' (default) runs detect on each render and takes the cluster "
                        "matching the object, as the runtime sees it; 'ground-truth' takes the ray "
                        "caster's object pixels (faster)")
    p.add_argument("--viewpoints", choices=("random", "fixed"), default="random",
                   help="camera per instance: 'random' (default) around the shipped scenes' camera "
                        "(35-60 degrees down, +-25 degrees around, 0.65-0.95 m), or 'fixed' at it")


def _run_train(args) -> int:
    from ksyn_runtime.paths import output_file
    from ksyn_runtime.perception.recognition import DEFAULT_C, train

    out = output_file(args.out, "--out")
    t0 = time.perf_counter()
    clf, data = train(n_orientations=args.orientations, seed=args.seed, C=DEFAULT_C,
                      segmentation=args.segmentation, viewpoints=args.viewpoints, progress=_progress(args.quiet))
    try:
        clf.save(out)
    except OSError as exc:
        raise UserInputError(f"cannot write the model: {exc.strerror or exc}", str(out)) from None
    if args.json:
        print(json.dumps({"status": "OK", "out": str(out), "instances": len(data.y), "objects": len(clf.classes),
                          "support_vectors": int(clf.arrays["n_support"].sum()),
                          "seconds": round(time.perf_counter() - t0, 3)}))
        return 0
    print(f"trained on {len(data.y)} instances of {len(clf.classes)} objects in {time.perf_counter() - t0:.1f} s; "
          f"{int(clf.arrays['n_support'].sum())} support vectors; wrote {out}")
    return 0


def _configure_eval(p) -> None:
    p.add_argument("model", metavar="FILE", help="a model from 'ksyn train perception'")
    p.add_argument("--plot", metavar="PNG", help="write the normalised confusion matrix as a PNG")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--seed", type=count(0, 2**32 - 1), default=None,
                   help="seed of the fresh renders (default: the training seed + 1000)")
    p.add_argument("--orientations", type=_int_at_least(1), default=10, metavar="N",
                   help="fresh instances per object (default 10)")
    _add_segmentation(p, "how the fresh instances are segmented")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def _run_eval(args) -> int:
    from ksyn_runtime import plots
    from ksyn_runtime.perception.classifier import Classifier
    from ksyn_runtime.perception.recognition import EVAL_SEED_OFFSET, evaluate

    if args.plot:
        plots.require()
    clf = Classifier.load(args.model)
    unknown = [c for c in clf.classes if c not in _known_objects()]
    if unknown:
        raise UserInputError(f"the model's classes {unknown} are not objects of ksyn_runtime.objects, so "
                             "they cannot be rendered", args.model)
    training = clf.meta.get("training")
    trained_seed = training.get("seed") if isinstance(training, dict) else None
    if isinstance(trained_seed, bool) or not isinstance(trained_seed, int):
        trained_seed = 0
    seed = args.seed if args.seed is not None else trained_seed + EVAL_SEED_OFFSET
    t0 = time.perf_counter()
    try:
        result = evaluate(clf, n_orientations=args.orientations, seed=seed, segmentation=args.segmentation,
                          viewpoints=args.viewpoints, progress=_progress(args.quiet or args.json))
    except ValueError as exc:
        raise UserInputError(str(exc), args.model) from None
    result["seconds"] = round(time.perf_counter() - t0, 2)
    result["model"] = str(args.model)
    if args.plot:
        plots.confusion_matrix(result, args.plot)
        result["plot"] = args.plot
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"accuracy {result['accuracy']:.1%} on {result['n']} fresh instances (seed {seed}, {args.segmentation} "
          f"segmentation, {args.viewpoints} viewpoints); top-1 {result['top1_accuracy']:.1%}, unknown {result['unknown_rate']:.1%} "
          f"(paper: 84% on 240 instances)")
    if result["missed"]:
        print(f"segmentation missed {result['missed']} instances ({', '.join(result['missed_objects'])}); "
              f"they are not in the accuracy; counted as wrong: {result['end_to_end_accuracy']:.1%}")
    worst = sorted(((k, v) for k, v in result["per_class_accuracy"].items() if v is not None),
                   key=lambda kv: kv[1])[:5]
    print("lowest per-class accuracy: " + ", ".join(f"{k} {v:.0%}" for k, v in worst))
    for m in result["mistakes"][:20]:
        print(f"  {m['truth']} -> {m['label']} (p = {m['score']:.2f})")
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


def _known_objects() -> set[str]:
    from ksyn_runtime.objects import OBJECTS

    return set(OBJECTS)


COMMANDS: list[CommandSpec] = [
    CommandSpec(path=("train", "perception"), help="train the object-recognition SVM on rendered objects",
                configure=_configure_train, run=_run_train, description=__doc__),
    CommandSpec(path=("eval", "perception"), help="accuracy and confusion matrix of a recognition model",
                configure=_configure_eval, run=_run_eval, description=__doc__),
]
