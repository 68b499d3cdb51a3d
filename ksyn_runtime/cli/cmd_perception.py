"""``ksyn detect``, ``ksyn eval segmentation`` and ``ksyn bench perception``.

Examples::

    ksyn detect scene.pcd --json                  # objects on the table, camera frame
    ksyn detect scene.pcd --model default --label lemon --indices --json
    ksyn eval segmentation ../shared/data/mosd/*.pcd
    ksyn bench perception --json

``detect`` prints, with ``--json``, exactly ``{"detections": [{"label", "score", "centroid",
"extent", "points", ["indices"]}], "plane": [a, b, c, d], "timing_ms": {stage: ms, "total": ms}}``:
``centroid`` and ``extent`` in the camera frame (m), ``points`` the number of points, ``indices``
(only with ``--indices``) into the file's points in file order. Without ``--model`` no recognition
runs and every label is "unknown"; ``--model default`` uses the cached default model (trained on
first use). A file that cannot be read, or holds no usable cloud (empty, all NaN, no table plane,
nothing on the table) exits 2 with a message naming the file; ``--label`` with no such object
exits 1.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import CommandSpec

#: Open3D tutorial pipeline settings of ``bench perception`` (the same frame, the same run).
BASELINE = {"sor_neighbours": 20, "sor_std_ratio": 2.0, "voxel_m": 0.005, "plane_threshold_m": 0.01,
            "plane_iterations": 1000, "dbscan_eps_m": 0.015, "dbscan_min_points": 10,
            "min_cluster_points": 20}
BENCH_SCENE = "bench_5_objects"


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


def evaluate_files(files: list[str]) -> dict:
    """Per-scene object-level F1 of ``detect`` on labelled mOSD clouds, and their mean."""
    from ksyn_runtime.perception.evaluation import mosd_objects, segmentation_score
    from ksyn_runtime.perception.io import read_cloud
    from ksyn_runtime.perception.pipeline import detect

    scenes = []
    for path in files:
        cloud, fields = read_cloud(path)
        if "label" not in fields:
            raise UserInputError("no 'label' field: not a labelled cloud (mOSD has FIELDS label x y z rgba)", path)
        result = detect(cloud)
        score = segmentation_score(mosd_objects(fields["label"]), [d.indices for d in result.detections],
                                   len(cloud.points))
        scenes.append({"file": str(path), **score.to_dict(),
                       "total_ms": round(result.timing_ms.get("total", 0.0), 2)})
    mean = sum(s["f1"] for s in scenes) / len(scenes)
    return {"scenes": scenes, "mean_f1": mean}


def _run_eval(args) -> int:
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


# ---- ksyn bench perception --------------------------------------------------------------------

def _configure_bench(p) -> None:
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--repeat", type=int, default=35, metavar="N", help="timed ksyn detect runs (default 35)")
    p.add_argument("--baseline-repeat", type=int, default=7, metavar="N",
                   help="timed Open3D tutorial pipeline runs (default 7)")
    p.add_argument("--warmup", type=int, default=3, metavar="N",
                   help="untimed runs of each pipeline first (imports, caches, allocator; default 3 and 1)")
    p.add_argument("--seed", type=int, default=0, help="noise seed of the rendered frame")
    p.add_argument("--model", metavar="M", help="recognition model (default: the cached default model)")


def baseline_clusters(cloud) -> list:
    """The Open3D tutorial pipeline: SOR on the whole cloud -> voxel -> segment_plane -> DBSCAN.

    Returns the clusters' points (camera frame), largest first.
    """
    import numpy as np
    import open3d as o3d

    pts = np.asarray(cloud.points, dtype=np.float64)
    pts = pts[np.isfinite(pts).all(axis=1)]
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pcd, _ = pcd.remove_statistical_outlier(nb_neighbors=BASELINE["sor_neighbours"],
                                            std_ratio=BASELINE["sor_std_ratio"])
    pcd = pcd.voxel_down_sample(BASELINE["voxel_m"])
    _, inliers = pcd.segment_plane(distance_threshold=BASELINE["plane_threshold_m"], ransac_n=3,
                                   num_iterations=BASELINE["plane_iterations"])
    rest = pcd.select_by_index(inliers, invert=True)
    labels = np.asarray(rest.cluster_dbscan(eps=BASELINE["dbscan_eps_m"],
                                            min_points=BASELINE["dbscan_min_points"]))
    points = np.asarray(rest.points)
    clusters = [points[labels == k] for k in range(labels.max(initial=-1) + 1)]
    clusters = [c for c in clusters if len(c) >= BASELINE["min_cluster_points"]]
    return sorted(clusters, key=len, reverse=True)


def same_objects(detections, clusters, tol_m: float = 0.02) -> bool:
    """True when both pipelines found the same objects: one-to-one centroids within ``tol_m``."""
    import numpy as np

    if len(detections) != len(clusters):
        return False
    a = np.array([d.centroid_camera for d in detections]).reshape(-1, 3)
    b = np.array([c.mean(axis=0) for c in clusters]).reshape(-1, 3)
    dist = np.linalg.norm(a[:, None] - b[None], axis=2)
    nearest = dist.argmin(axis=1)
    return len(set(nearest.tolist())) == len(a) and bool((dist.min(axis=1) <= tol_m).all())


def _time_interleaved(ksyn, baseline, n_ksyn: int, n_base: int, warmup: int):
    """Wall times (ms) of ``ksyn()`` and ``baseline()``, ksyn's results and the baseline's last.

    Fair on a shared machine: both pipelines get untimed warm-up runs (``warmup`` of ksyn, one of
    the baseline: a baseline run takes as long as dozens of ksyn runs), and the timed runs are
    interleaved in rounds (one baseline run, then its share of ksyn runs), so that a burst of load
    from other processes hits both medians alike instead of only the pipeline that ran during it.
    The garbage collector is off while timing, for both alike (as ``timeit`` does).
    """
    import gc
    import time

    for _ in range(warmup):
        ksyn()
    if warmup:
        baseline()
    ksyn_ms: list[float] = []
    base_ms: list[float] = []
    results: list = []
    base_result = None
    enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        for round_ in range(max(n_base, 1)):
            if round_ < n_base:
                t0 = time.perf_counter()
                base_result = baseline()
                base_ms.append((time.perf_counter() - t0) * 1e3)
            share = (n_ksyn * (round_ + 1)) // max(n_base, 1) - len(ksyn_ms)
            for _ in range(share):
                t0 = time.perf_counter()
                results.append(ksyn())
                ksyn_ms.append((time.perf_counter() - t0) * 1e3)
    finally:
        if enabled:
            gc.enable()
    return ksyn_ms, base_ms, results, base_result


def _run_bench(args) -> int:
    import numpy as np

    from ksyn_runtime.perception.backend import load_classifier
    from ksyn_runtime.perception.pipeline import detect

    if args.repeat < 1 or args.baseline_repeat < 1:
        raise UserInputError("--repeat and --baseline-repeat must be >= 1")
    try:
        from ksyn_sim.camera import render_scene
    except ImportError as exc:
        raise UserInputError(f"bench perception renders its frame with the sim plugin (ksyn_sim.camera."
                             f"render_scene), which is not importable: {exc}") from exc
    cloud = render_scene(BENCH_SCENE, seed=args.seed)
    classifier = load_classifier(args.model, progress=lambda m: print(f"  {m}", file=sys.stderr, flush=True))
    ksyn_ms, base_ms, results, clusters = _time_interleaved(
        lambda: detect(cloud, classifier=classifier), lambda: baseline_clusters(cloud),
        args.repeat, args.baseline_repeat, max(args.warmup, 0))
    result = results[-1]
    stages = [r.timing_ms for r in results]
    k_med, b_med = float(np.median(ksyn_ms)), float(np.median(base_ms))
    doc = {"ksyn_ms_median": round(k_med, 2), "baseline_ms_median": round(b_med, 2),
           "ratio": round(b_med / k_med, 2), "same_objects": same_objects(result.detections, clusters)}
    if args.json:
        print(json.dumps(doc))
    else:
        per_stage = {k: float(np.median([s.get(k, 0.0) for s in stages])) for k in stages[0]}
        print(f"scene {BENCH_SCENE} (640x480, seed {args.seed}): ksyn detect {k_med:.1f} ms median of "
              f"{args.repeat}, Open3D tutorial pipeline {b_med:.1f} ms median of {args.baseline_repeat}: "
              f"ratio {b_med / k_med:.1f}; same objects: {doc['same_objects']} "
              f"({len(result.detections)} vs {len(clusters)})")
        print("  stages (median ms): " + ", ".join(f"{k} {v:.1f}" for k, v in per_stage.items()))
    return 0


COMMANDS = [
    CommandSpec(path=("detect",), help="find the objects on the table in a PCD/PLY file",
                configure=_configure_detect, run=_run_detect, description=__doc__),
    CommandSpec(path=("eval", "segmentation"), help="object-level F1 on labelled mOSD clouds",
                configure=_configure_eval, run=_run_eval),
    CommandSpec(path=("bench", "perception"),
                help="detect vs the Open3D tutorial pipeline on a rendered 640x480 frame",
                configure=_configure_bench, run=_run_bench),
]
