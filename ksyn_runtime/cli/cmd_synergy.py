"""`ksyn train synergies` and `ksyn model info`.

Examples:

    ksyn sim demos --out demos/                       # simulated demonstrations (not human data)
    ksyn train synergies demos/train --out inspire.ksyn.npz
    ksyn model info inspire.ksyn.npz [--json]

`ksyn bench synergies` (the paper's comparison, Fig. 7) belongs to the baselines plugin.
"""

from __future__ import annotations

import argparse
import json
import sys

from ksyn_runtime.cli.flags import count
from ksyn_runtime.errors import ModelFileError, UserInputError
from ksyn_runtime.hookspecs import CommandSpec


def _progress(quiet: bool):
    from ksyn_runtime.progress import reporter

    return reporter(sys.stderr, quiet)


# ---- train synergies -----------------------------------------------------------------------------
def _configure_train(p: argparse.ArgumentParser) -> None:
    p.add_argument("demos", nargs="+", metavar="DEMOS", help="demonstration CSV files or folders of them")
    p.add_argument("--out", required=True, metavar="FILE", help="model file to write (.npz)")
    p.add_argument("--components", type=count(1, 64), default=2, metavar="N", help="synergies kept (default 2)")
    p.add_argument("--gaussians", type=count(1, 100), default=6, metavar="K", help="GMR components per primitive (default 6)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")


def _run_train(args: argparse.Namespace) -> int:
    from ksyn_runtime.synergy.demos import load_demos, published_spec
    from ksyn_runtime.synergy.training import SINGLE_DEMO_NOTE, TrainingSettings, train_model

    if args.gaussians < 1:
        raise UserInputError(f"--gaussians must be >= 1, got {args.gaussians}")
    from ksyn_runtime.paths import output_file, write_output

    demos = load_demos(args.demos)
    out = output_file(args.out, "--out", [d.source for d in demos if d.source])
    settings = TrainingSettings(n_components=args.components, n_gaussians=args.gaussians)
    model = train_model(demos, settings, published_spec(demos[0].hand))
    path = write_output(out, model.to_bytes(), "model")
    sub = model.subspace
    single = model.metadata.get("single_demo_primitives") or []
    if single:
        print(f"ksyn: note: {SINGLE_DEMO_NOTE.format(names=', '.join(single))}", file=sys.stderr)
    if args.json:
        print(json.dumps({"status": "OK", "out": str(path), "demos": len(demos), "objects": len(model.objects),
                          "components": sub.n_components,
                          "explained_variance": float(sub.explained_variance_ratio_total),
                          "primitives": list(model.primitives), "single_demo_primitives": list(single)}))
        return 0
    print(f"trained on {len(demos)} demonstrations of {len(model.objects)} objects: "
          f"{sub.n_components} synergies explain {100 * sub.explained_variance_ratio_total:.1f} % of the variance; "
          f"primitives {', '.join(model.primitives)}")
    print(f"wrote {path}")
    return 0


# ---- model info ----------------------------------------------------------------------------------
def _configure_info(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help="a model file (.npz): synergy or perception")
    p.add_argument("--hand", help="refuse a model for another hand (e.g. inspire)")
    p.add_argument("--json", action="store_true", help="print the description as JSON")


def _run_info(args: argparse.Namespace) -> int:
    from ksyn_runtime import modelfile
    from ksyn_runtime.perception.classifier import FORMAT as PERCEPTION_FORMAT
    from ksyn_runtime.synergy.model import SynergyModel

    try:
        fmt = modelfile.read_any(args.file).meta.data.get("format")
    except ModelFileError:
        fmt = None                     # SynergyModel.load says what is wrong with the file
    if fmt == PERCEPTION_FORMAT:
        return _perception_info(args)
    model = SynergyModel.load(args.file, hand=args.hand)
    d = model.describe()
    if args.json:
        print(json.dumps(d))
        return 0
    evr = d["explained_variance_ratio"]
    print(f"model       {args.file}")
    print(f"hand        {d['hand']}  ({d['n_joints']} joints: {', '.join(d['joint_names'])})")
    print(f"components  {d['n_components']}  (explain {100 * d['explained_variance_ratio_total']:.1f} % of the "
          f"variance; per component " + ", ".join(f"{100 * v:.1f} %" for v in evr) + ")")
    for p in d["primitives"]:
        print(f"primitive   {p['name']:<12} {p['kind']:<13} {p['n_points']} reference points")
    print(f"objects     {len(d['objects'])}: {', '.join(d['objects'])}")
    extra = d.get("extra") if isinstance(d.get("extra"), dict) else {}
    counts = extra.get("demo_counts") if isinstance(extra.get("demo_counts"), dict) else {}
    if isinstance(extra.get("n_demos"), int):
        print(f"demos       {extra['n_demos']}")
    for field_name, label in (("object", "of objects"), ("primitive", "primitives"), ("source", "from sources")):
        group = counts.get(field_name)
        if isinstance(group, dict) and group:
            print(f"  {label:<14}" + ", ".join(f"{k} ({v})" for k, v in group.items()))
    single = extra.get("single_demo_primitives")
    if isinstance(single, list) and single:
        print(f"  {'one demo of':<14}" + ", ".join(str(p) for p in single)
              + " (no variability across demonstrations learned)")
    sources = extra.get("sources")
    if isinstance(sources, list) and sources and not counts:
        print(f"trained on  {'; '.join(str(s) for s in sources)}")
    print("versions    " + ", ".join(f"{k} {v}" for k, v in d["versions"].items()))
    return 0


def _perception_info(args: argparse.Namespace) -> int:
    from ksyn_runtime.perception.classifier import Classifier

    if args.hand:
        raise UserInputError("--hand applies to synergy models; this is a perception model", args.file)
    clf = Classifier.load(args.file)
    d = {**clf.meta, "n_features": clf.n_features, "n_support_vectors": int(clf.arrays["n_support"].sum())}
    if args.json:
        print(json.dumps(d))
        return 0
    print(f"model       {args.file}  (perception: {d['format']} version {d['format_version']})")
    print(f"classes     {len(clf.classes)}: {', '.join(clf.classes)}")
    print(f"svm         RBF, gamma {clf.gamma:.4g}, {d['n_support_vectors']} support vectors, "
          f"{clf.n_features} features, temperature {clf.temperature:.3g}")
    print(f"unknown     below probability {clf.unknown_threshold:g} or above novelty {clf.novelty_limit:g}")
    return 0


COMMANDS = [
    CommandSpec(path=("train", "synergies"), help="train a synergy model from demonstrations",
                description=__doc__, configure=_configure_train, run=_run_train),
    CommandSpec(path=("model", "info"), help="describe a model file (synergy or perception)",
                configure=_configure_info, run=_run_info,
                description="Describe a model file: its hand and joints, synergies, primitives, the demonstrations "
                            "it was trained on (objects, primitives, sources) or, for perception, its classes.",
                examples=("ksyn model info human.ksyn.npz", "ksyn model info models/perception.npz --json",
                          "ksyn model info inspire.ksyn.npz --hand inspire")),
]
