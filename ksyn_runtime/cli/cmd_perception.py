"""``ksyn detect`` and ``ksyn eval segmentation``.

Examples::

    ksyn detect scene.pcd --json                  # objects on the table, camera frame
    ksyn detect scene.pcd --model default --label lemon --indices --json
    ksyn eval segmentation ../shared/data/mosd/*.pcd

``detect`` prints, with ``--json``, exactly ``{"detections": [{"label", "score", "centroid",
"extent", "points", ["indices"]}], "plane": [a, b, c, d], "timing_ms": {stage: ms, "total": ms}}``:
``centroid`` and ``extent`` in the camera frame (m), ``points`` the number of points, ``indices``
(only with ``--indices``) into the file's points in file order. Without ``--model`` no recognition
runs and every label is "unknown"; ``--model default`` uses the default model a plugin provides
(the sim plugin's, trained on first use). A file that cannot be read, or holds no usable cloud (empty, all NaN, no table plane,
nothing on the table) exits 2 with a message naming the file; ``--label`` with no such object
exits 1.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import CommandSpec


def _rounded(values, digits: int = 5) -> list[float]:
    return [round(float(v), digits) for v in values]


# ---- ksyn detect -----------------------------------------------------------------------------

def _configure_detect(p) -> None:
    p.add_argument("file", metavar="FILE", help="a point cloud (.pcd or .ply), camera frame")
    p.add_argument("--label", metavar="L", help="only objects recognised as L (needs --model)")
    p.add_argument("--model", metavar="M",
                   help="recognition model file, or 'default' for the cached default model "
                        "(none: every label is 'unknown')")
    p.add_argument("--indices", action="store_true", help="include each object's point indices (file order)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def _load_model(model: str | None):
    if model is None:
        return None
    from ksyn_runtime.perception.backend import load_classifier

    if model == "default":
        return load_classifier(None, progress=lambda m: print(f"  {m}", file=sys.stderr, flush=True))
    if not Path(model).is_file():
        raise UserInputError("model file not found", model)
    return load_classifier(model)


def _run_detect(args) -> int:
    from ksyn_runtime.perception.io import read_cloud
    from ksyn_runtime.perception.pipeline import detect

    cloud, _ = read_cloud(args.file)
    classifier = _load_model(args.model)
    if args.label is not None and classifier is None:
        raise UserInputError("--label needs a recognition model (--model FILE or --model default); "
                             "without one every label is 'unknown'")
    result = detect(cloud, args.label, classifier=classifier)
    if not result.detections and (args.label is None or result.plane is None):
        raise UserInputError(f"nothing detected: {result.reason}", args.file)
    doc = {
        "detections": [
            {"label": d.label, "score": round(float(d.score), 4), "centroid": _rounded(d.centroid_camera),
             "extent": _rounded(d.extent_camera), "points": int(d.n_points),
             **({"indices": [int(i) for i in d.indices]} if args.indices else {})}
            for d in result.detections],
        "plane": _rounded(result.plane, 6),
        "timing_ms": {k: round(v, 3) for k, v in result.timing_ms.items()},
    }
    if args.json:
        print(json.dumps(doc))
    else:
        a, b, c, d = doc["plane"]
        print(f"{args.file}: {len(doc['detections'])} object(s); table plane "
              f"{a:+.4f} x {b:+.4f} y {c:+.4f} z {d:+.4f} = 0; {doc['timing_ms']['total']:.1f} ms")
        for k, det in enumerate(doc["detections"]):
            cx, cy, cz = det["centroid"]
            ex, ey, ez = det["extent"]
            print(f"  {k}: {det['label']:<16} score {det['score']:.2f}  {det['points']:>6} points  "
                  f"centroid ({cx:+.3f}, {cy:+.3f}, {cz:+.3f}) m  extent {ex:.3f} x {ey:.3f} x {ez:.3f} m")
    if not result.detections:
        print(f"ksyn: {args.file}: {result.reason}", file=sys.stderr)
        return 1
    return 0


# ---- ksyn eval segmentation -------------------------------------------------------------------

def _configure_eval(p) -> None:
    p.add_argument("files", nargs="+", metavar="FILE", help="labelled clouds (mOSD .pcd with a 'label' field)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def _run_eval(args) -> int:
    from ksyn_runtime.perception.evaluation import evaluate_files

    doc = evaluate_files(args.files)
    if args.json:
        print(json.dumps(doc))
        return 0
    print(f"{'scene':<28} {'objects':>7} {'found':>6} {'matched':>7} {'F1':>6}   best IoU per object")
    for s in doc["scenes"]:
        print(f"{Path(s['file']).name:<28} {s['objects']:>7} {s['detections']:>6} {s['matched']:>7} "
              f"{s['f1']:>6.3f}   {' '.join(f'{v:.2f}' for v in s['ious'])}")
    print(f"mean F1 over {len(doc['scenes'])} scene(s): {doc['mean_f1']:.3f} (match: IoU >= 0.5 of points)")
    return 0


COMMANDS = [
    CommandSpec(path=("detect",), help="find the objects on the table in a PCD/PLY file",
                configure=_configure_detect, run=_run_detect, description=__doc__),
    CommandSpec(path=("eval", "segmentation"), help="object-level F1 on labelled mOSD clouds",
                configure=_configure_eval, run=_run_eval),
]
