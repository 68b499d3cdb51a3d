"""Recognition data rendered by the simulated camera, and the default perception model of a simulated cell.

As the paper (Sec. III-B): each of the 24 training objects in 10 orientations, 240 instances. Each
instance is the object alone on the table at a random position and yaw, rendered by the simulated
D435 (`ksyn_sim.camera`, with its depth and colour noise), and segmented in one of two ways:

- `"pipeline"` (default): the real `detect` (plane, clustering, refinement, feature
  subsampling) on a window of the frame with plenty of table around the object; the cluster
  overlapping the object's pixels best (IoU >= 0.5) is the instance, and its features are the ones
  `detect` computed (a stand-in classifier taps them). The model learns what the runtime sees.
- `"ground-truth"` (fast, for tests): the pixels whose ray hit the object (the ray caster's hit
  ids), minus the points no higher above the table than `detect`'s object band starts
  (`_table_margin_m`), subsampled as `detect` subsamples. Only the pixels around the object
  are cast.

Features are computed with the table plane, as `detect` does. The core asks for this data through
the `ksyn_training_data` hook (kind "perception") and fits or scores the model itself
(`ksyn_runtime.perception.recognition`). `default_model_path` is the cached default model the plugin
answers `ksyn_default_model` with (kind "perception"), trained on first use.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ksyn_runtime.errors import ModelFileError
from ksyn_runtime.objects import TRAINING_OBJECTS
from ksyn_runtime.perception.classifier import Classifier
from ksyn_runtime.perception.features import MIN_POINTS, N_FEATURES, compute_features
from ksyn_runtime.perception.recognition import DEFAULT_C, SEGMENTATIONS, VIEWPOINTS, Dataset
from ksyn_runtime.progress import report_count
from ksyn_sim import camera
from ksyn_sim import scene as scene_mod

#: Table pixels around the object in "pipeline" mode, so that the plane fit has enough of the table.
PIPELINE_MARGIN_PX = 60
#: Where on the table training objects stand (base frame, metres): the middle of the camera's view.
X_RANGE_M = (0.32, 0.60)
Y_RANGE_M = (-0.22, 0.22)
#: Viewpoints: "fixed" is the shipped scenes' camera (0.78 m from the table centre, 45 degrees
#: down); "random" draws a camera per instance around it, so that a cell whose camera sits a
#: little differently still sees familiar objects: elevation, azimuth (about the table's +x
#: side), distance and the look-at point's jitter below.
ELEVATION_DEG = (35.0, 60.0)
AZIMUTH_DEG = (-25.0, 25.0)
DISTANCE_M = (0.65, 0.95)
LOOK_AT_JITTER_M = 0.05
TABLE_CENTRE_M = (0.45, 0.0)


def random_cam2base(rng: np.random.Generator) -> np.ndarray:
    """A camera pose drawn from the "random" viewpoint ranges, looking at the table's middle."""
    el, az = np.radians(rng.uniform(*ELEVATION_DEG)), np.radians(rng.uniform(*AZIMUTH_DEG))
    target = np.array([TABLE_CENTRE_M[0], TABLE_CENTRE_M[1], 0.0])
    target[:2] += rng.uniform(-LOOK_AT_JITTER_M, LOOK_AT_JITTER_M, 2)
    direction = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return scene_mod.cam2base_look_at(target + rng.uniform(*DISTANCE_M) * direction, target)


#: The settings of the default model (also the key of its cache file).
DEFAULT_TRAINING: dict[str, Any] = {"n_orientations": 10, "seed": 0, "C": DEFAULT_C, "segmentation": "pipeline",
                                    "viewpoints": "random", "data_version": 4}

Progress = Callable[[str], None]


def table_plane_camera(cam2base: np.ndarray, table_z_m: float) -> np.ndarray:
    """The table plane (a, b, c, d) in the camera frame, normal up, camera on the positive side."""
    T = np.asarray(cam2base, float)
    R, t = T[:3, :3], T[:3, 3]
    n = R.T @ np.array([0.0, 0.0, 1.0])
    point = R.T @ (np.array([0.0, 0.0, table_z_m]) - t)
    plane = np.append(n, -n @ point)
    return plane if plane[3] > 0 else -plane


def _table_margin_m(table_heights: np.ndarray) -> float:
    """How high above the table `detect` starts taking points as objects.

    `PipelineParams.min_height_m`, or when that is None (adaptive) the rule `detect` applies:
    six robust standard deviations of the table's heights, clipped to 4..15 mm.
    """
    from ksyn_runtime.perception.pipeline import PipelineParams

    fixed = PipelineParams().min_height_m
    if fixed is not None:
        return float(fixed)
    sigma = 1.4826 * float(np.median(np.abs(table_heights - np.median(table_heights)))) if len(table_heights) else 0
    return float(np.clip(6.0 * sigma, 0.004, 0.015))


class _FeatureTap:
    """A stand-in classifier for `detect`: keeps the feature rows it is given and labels each
    cluster with its row number, so the features of a detection are exactly the runtime's."""

    def __init__(self) -> None:
        self.features = np.zeros((0, N_FEATURES))

    def predict(self, features: np.ndarray) -> list[tuple[str, float, dict[str, float]]]:
        self.features = np.asarray(features).reshape(-1, N_FEATURES)
        return [(str(i), 1.0, {}) for i in range(len(self.features))]


Segment = tuple[np.ndarray, np.ndarray, np.ndarray]      # points (n, 3), colours (n, 3), plane (4,)


def render_segments(name: str, x: float, y: float, yaw_rad: float, seed: int, *, pipeline: bool = False,
                    cam2base: np.ndarray | None = None) -> dict[str, Any]:
    """One render of `name` alone on the table, segmented by ground truth and (if asked) by `detect`.

    Returns `{"ground-truth": (points, colours, plane), "pipeline": (points, colours, plane) or
    None, "pipeline_features": (F,) or None}` in the camera frame. The pipeline entries are None
    when not asked for or when no cluster overlaps the object's pixels at IoU >= 0.5;
    `pipeline_features` are the very features `detect` computed for that cluster. `cam2base`:
    the camera pose (default: the shipped scenes' camera).
    """
    scene = scene_mod.make_scene([{"name": name, "x": x, "y": y, "yaw_rad": yaw_rad}], cam2base=cam2base)
    margin = PIPELINE_MARGIN_PX if pipeline else 6
    renderer = camera.SceneRenderer(scene, window=camera.object_window(scene, 0, margin_px=margin))
    cloud, labels = renderer.frame(np.random.default_rng(seed))
    truth = labels == 1
    plane = table_plane_camera(scene["cam2base"], scene["table"]["height_m"])
    pts = cloud.points[truth].astype(np.float64)
    table = cloud.points[labels == 0].astype(np.float64)
    keep = pts @ plane[:3] + plane[3] > _table_margin_m(table @ plane[:3] + plane[3])
    out: dict[str, Any] = {"ground-truth": (pts[keep], cloud.colors[truth][keep], plane),
                           "pipeline": None, "pipeline_features": None}
    if pipeline:
        from ksyn_runtime.perception.pipeline import detect

        tap = _FeatureTap()
        result = detect(cloud, classifier=tap)
        best, best_iou = None, 0.5
        n_truth = np.count_nonzero(truth)
        for det in result.detections:
            inter = np.count_nonzero(truth[det.indices])
            iou = inter / (len(det.indices) + n_truth - inter)
            if iou >= best_iou:
                best, best_iou = det, iou
        if best is not None and result.plane is not None:
            out["pipeline"] = (cloud.points[best.indices].astype(np.float64), cloud.colors[best.indices],
                               np.asarray(result.plane, float))
            out["pipeline_features"] = tap.features[int(best.label)]
    return out


def render_instance(name: str, x: float, y: float, yaw_rad: float, seed: int,
                    segmentation: str = "ground-truth") -> Segment:
    """One object alone on the table: its segmented points, colours and the table plane (camera frame).

    With `segmentation="pipeline"`: `detect`'s best-matching cluster, or 0 points when it
    found none.
    """
    if segmentation not in SEGMENTATIONS:
        raise ValueError(f"unknown segmentation {segmentation!r}; use one of {', '.join(SEGMENTATIONS)}")
    seg = render_segments(name, x, y, yaw_rad, seed, pipeline=segmentation == "pipeline")[segmentation]
    return seg if seg is not None else (np.zeros((0, 3)), np.zeros((0, 3), np.uint8), np.zeros(4))


def ground_truth_features(segment: Segment, seed: int = 0) -> np.ndarray:
    """Features of a ground-truth segment, subsampled as `detect` subsamples a cluster."""
    from ksyn_runtime.perception.pipeline import PipelineParams

    pts, cols, plane = segment
    n_max = PipelineParams().feature_max_points
    if len(pts) > n_max:
        rows = np.sort(np.random.default_rng(seed).choice(len(pts), n_max, replace=False))
        pts, cols = pts[rows], cols[rows]
    return compute_features(pts, cols, plane)


def make_dataset(objects: Sequence[str] = TRAINING_OBJECTS, n_orientations: int = 10, seed: int = 0,
                 progress: Progress | None = None, segmentation: str = "ground-truth",
                 fallback: bool = False, viewpoints: str = "fixed") -> Dataset:
    """Render `n_orientations` instances of each object and compute their features.

    Yaws are spread over the full turn (one per sector of 2π/n, at a random place in it); positions
    are uniform in `X_RANGE_M` × `Y_RANGE_M` (redrawn until the object is wholly in view); every
    instance has its own noise, and with `viewpoints="random"` its own camera pose. With
    `fallback`, an instance the pipeline misses is taken with its ground-truth segment instead
    (and still listed in `missed`), so that every object keeps its training instances.
    """
    if segmentation not in SEGMENTATIONS:
        raise ValueError(f"unknown segmentation {segmentation!r}; use one of {', '.join(SEGMENTATIONS)}")
    if viewpoints not in VIEWPOINTS:
        raise ValueError(f"unknown viewpoints {viewpoints!r}; use one of {', '.join(VIEWPOINTS)}")
    rng = np.random.default_rng(seed)
    X, y, poses, counts, missed = [], [], [], [], []
    total = len(objects) * n_orientations
    for i, name in enumerate(objects):
        for k in range(n_orientations):
            yaw = 2 * np.pi * (k + rng.random()) / n_orientations
            for _ in range(100):
                cam2base = random_cam2base(rng) if viewpoints == "random" else scene_mod.DEFAULT_CAM2BASE
                px, py = rng.uniform(*X_RANGE_M), rng.uniform(*Y_RANGE_M)
                probe = scene_mod.make_scene([{"name": name, "x": px, "y": py, "yaw_rad": yaw}], cam2base=cam2base)
                if camera.object_in_view(probe, 0, margin_px=4):
                    break
            segs = render_segments(name, px, py, yaw, int(rng.integers(2**31)), pipeline=segmentation == "pipeline",
                                   cam2base=cam2base)
            done = i * n_orientations + k + 1
            report_count(progress, done, total, "rendered instances")
            seg = segs[segmentation]
            if seg is not None and len(seg[0]) >= MIN_POINTS:
                feats = segs["pipeline_features"] if segmentation == "pipeline" else ground_truth_features(seg)
            else:
                missed.append(name)
                seg = segs["ground-truth"] if fallback else None
                if seg is None or len(seg[0]) < MIN_POINTS:
                    continue
                feats = ground_truth_features(seg)
            X.append(feats)
            y.append(name)
            poses.append((float(px), float(py), float(yaw)))
            counts.append(len(seg[0]))
    return Dataset(np.asarray(X).reshape(-1, N_FEATURES), y, poses, counts, missed)


# -- the default model -------------------------------------------------------------------------
#: The code the default model depends on; its source is part of the cache key.
MODEL_SOURCES: tuple[str, ...] = (
    "ksyn_runtime.perception.classifier", "ksyn_runtime.perception.features",
    "ksyn_runtime.perception.recognition", "ksyn_runtime.perception.pipeline",
    "ksyn_runtime.perception.clustering", "ksyn_runtime.objects", "ksyn_sim.recognition", "ksyn_sim.camera",
    "ksyn_sim.models", "ksyn_sim.scene",
)


def default_model_settings() -> dict[str, Any]:
    """The settings of the cached default model (they key its file name)."""
    from ksyn_runtime.perception.pipeline import PipelineParams

    # the pipeline's settings shape the training clusters: a change of its defaults retrains
    return {**DEFAULT_TRAINING, "n_features": N_FEATURES, "pipeline": PipelineParams().to_dict()}


def default_model_path() -> Path:
    """Where the default perception model is cached (`ksyn_runtime.paths.cache_dir()`)."""
    from ksyn_runtime.paths import cache_dir, cache_key

    return cache_dir() / f"{cache_key('perception-svm', default_model_settings(), MODEL_SOURCES)}.npz"


def train_default(progress: Progress | None = None) -> tuple[Classifier, Dataset]:
    """Render the default training set (`DEFAULT_TRAINING`) and fit the model on it."""
    from ksyn_runtime.perception.recognition import fit

    s = DEFAULT_TRAINING
    data = make_dataset(TRAINING_OBJECTS, s["n_orientations"], s["seed"], progress, s["segmentation"],
                        fallback=True, viewpoints=s["viewpoints"])
    meta = {"training": {"n_orientations": s["n_orientations"], "seed": s["seed"], "objects": list(TRAINING_OBJECTS),
                         "segmentation": s["segmentation"], "viewpoints": s["viewpoints"], "missed": data.missed}}
    return fit(data, C=s["C"], seed=s["seed"], meta=meta, progress=progress), data


def ensure_default_model(progress: Progress | None = None) -> Path:
    """The default model's path, training it first (20..40 s on 2 cores) when it is not cached."""
    path = default_model_path()
    if path.is_file():
        try:
            Classifier.load(path)
            return path
        except ModelFileError:
            if progress:
                progress(f"cached perception model {path} is unreadable; retraining")
    if progress:
        progress(f"training the default perception model into {path} (first use only)")
    clf, _ = train_default(progress=progress)
    clf.save(path)
    return path
