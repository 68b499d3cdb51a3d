"""`ksyn detect` and `ksyn eval segmentation`.

Examples:

    ksyn detect scene.pcd --json                  # objects on the table, camera frame
    ksyn detect scene.pcd --model default --label lemon --indices --json
    ksyn eval segmentation ../shared/data/mosd/*.pcd

`detect` prints, with `--json`, exactly `{"detections": [{"label", "score", "centroid",
"extent", "points", ["indices"]}], "plane": [a, b, c, d], "timing_ms": {"read": ms, stage: ms, "total": ms}}`
(`read`: reading and decoding the file; `total` includes it):
`centroid` and `extent` in the camera frame (m), `points` the number of points, `indices`
(only with `--indices`) into the file's points in file order. Without `--model` no recognition
runs and every label is "unknown"; `--model default` uses the default model a plugin provides
(the sim plugin's, trained on first use). A file that cannot be read, or holds no usable cloud (empty, all NaN, no table plane,
nothing on the table) exits 2 with a message naming the file; `--label` with no such object
exits 1.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

from ksyn_runtime.cli.flags import number
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import CommandSpec


def _rounded(values, digits: int = 5) -> list[float]:
    return [round(float(v), digits) for v in values]


# ---- ksyn detect -----------------------------------------------------------------------------

def _configure_detect(p) -> None:
    p.add_argument("file", metavar="FILE", nargs="?", help="a point cloud (.pcd or .ply), camera frame")
    p.add_argument("--from-log", metavar="LOG",
                   help="re-run the run's perception backend on the logged clouds and compare with the logged "
                        "detections (exit 1 if they differ)")
    p.add_argument("--tolerance-m", type=number(0.0, 1.0, unit="m"), default=0.02, metavar="M",
                   help="with --from-log: largest centroid difference that still agrees, [0, 1] (default 0.02 m)")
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
        from ksyn_runtime.progress import reporter

        return load_classifier(None, progress=reporter(sys.stderr))
    if not Path(model).is_file():
        raise UserInputError("model file not found", model)
    return load_classifier(model)


def _log_perception(log: Path, model: str | None) -> Any:
    """The perception backend the logged run had (its cell.yaml attachment), connected."""
    from ksyn_runtime.cellconfig import parse_cell
    from ksyn_runtime.recording.reader import read_attachments
    from ksyn_runtime.registry import default_registry

    text = read_attachments(log).get("cell.yaml")
    if text is None:
        raise UserInputError("the log has no cell.yaml attachment: cannot rebuild its perception backend", str(log))
    cell = parse_cell(text.decode())
    spec = cell.backends["perception"]
    params = dict(spec.params)
    if model is not None:
        params["model"] = None if model == "default" else model
    backend = default_registry().create("perception", spec.plugin, cell=cell.to_dict(), **params)
    backend.connect()
    return backend


def match_detections(logged: list, rerun: list, tol_m: float) -> dict[str, Any]:
    """Each logged detection's nearest re-run detection of the same label (camera frame); agreement."""
    import numpy as np

    errs = []
    for d in logged:
        same = [r for r in rerun if r.label == d.label]
        errs.append(min((float(np.linalg.norm(np.asarray(r.centroid_camera) - d.centroid_camera)) for r in same),
                        default=float("inf")))
    worst = max(errs, default=0.0)
    return {"logged": [d.label for d in logged], "rerun": [r.label for r in rerun],
            "max_centroid_err_m": round(worst, 5) if np.isfinite(worst) else None,
            "agree": bool(all(e <= tol_m for e in errs))}


def _run_from_log(args) -> int:
    from ksyn_runtime.messages import Cloud, DetectResult
    from ksyn_runtime.recording import iter_bus

    log = Path(args.from_log)
    if not log.is_file():
        raise UserInputError("no such log file", str(log))
    if args.file is not None:
        raise UserInputError("give either FILE or --from-log LOG, not both")
    backend = None
    last_cloud: Cloud | None = None
    frames = []
    try:
        for s in iter_bus(log, match=lambda k: k.endswith(("/sensor/cloud", "/perception/detections"))):
            if isinstance(s.value, Cloud):
                last_cloud = s.value
            elif isinstance(s.value, DetectResult) and last_cloud is not None:
                backend = backend or _log_perception(log, args.model)
                rerun = backend.detect(last_cloud, None)
                frames.append({"log_time_s": round(s.log_time_ns / 1e9, 6), "cloud_seq": last_cloud.seq,
                               **match_detections(s.value.detections, rerun.detections, args.tolerance_m)})
    finally:
        if backend is not None:
            backend.disconnect()
    if not frames:
        raise UserInputError("the log has no detections with a cloud before them", str(log))
    doc = {"log": str(log), "frames": frames, "agree": all(f["agree"] for f in frames)}
    if args.json:
        print(json.dumps(doc))
    else:
        for f in frames:
            err = f["max_centroid_err_m"]
            print(f"t={f['log_time_s']:.3f} cloud {f['cloud_seq']}: logged {', '.join(f['logged']) or '-'}; re-run "
                  f"{', '.join(f['rerun']) or '-'}; max centroid error "
                  f"{'n/a' if err is None else f'{1000 * err:.1f} mm'}: {'agree' if f['agree'] else 'DIFFER'}")
    return 0 if doc["agree"] else 1


def _run_detect(args) -> int:
    from ksyn_runtime.perception.io import read_cloud
    from ksyn_runtime.perception.pipeline import detect

    if args.from_log is not None:
        return _run_from_log(args)
    if args.file is None:
        raise UserInputError("ksyn detect needs FILE (a .pcd or .ply) or --from-log LOG")
    start = time.perf_counter()
    cloud, _ = read_cloud(args.file)
    read_ms = (time.perf_counter() - start) * 1e3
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
        "timing_ms": {k: round(v, 3) for k, v in {
            "read": read_ms, **result.timing_ms, "total": read_ms + result.timing_ms.get("total", 0.0)}.items()},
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
                configure=_configure_eval, run=_run_eval,
                description="Object-level F1 of the segmentation on labelled clouds (a detection matches an object "
                            "at IoU >= 0.5 of its points).",
                examples=("ksyn eval segmentation ../shared/data/mosd/*.pcd --json",)),
]
