"""`detect`: Algorithm 1 of the paper on one cloud, every stage timed.

Stages (`DetectResult.timing_ms` keys, plus "total"):

1. `finite`: mask out NaN rows (invalid pixels of an organized cloud) and the points outside the
   workspace; a mask only, the rows are never copied.
2. `plane`: batched RANSAC on the *full* finite cloud (scored on a random subset, refined by least
   squares; its inlier pass gives every point's height for step 3): the table. Fitting it before anything else, instead of first running an outlier filter
   and a voxel grid over the whole frame as the Open3D tutorial does, is what makes the pipeline
   fast: the table is ~90 % of a tabletop frame, and every later stage only sees the rest.
3. `select`: the points between `min_height_m` and `max_height_m` above the table.
4. `voxel`: a voxel grid (centroids) over those points only.
5. `cluster`: Euclidean clustering with ε and MinPts (Eq. 5) on the voxels; isolated outliers
   fall into clusters below MinPts and vanish, so no separate outlier filter is needed.
6. `refine`: split clusters of touching or stacked objects at concave folds
   (`clustering.refine_clusters`), with normals fitted to the same ε-neighbourhoods.
7. `features` / `classify`: shape and colour histograms of each cluster's input points and the
   SVM (skipped without a classifier: labels are "unknown").
8. `pose`: centroid and oriented extent in the camera frame, and in the base frame (Eq. 6).

Each detection carries the indices of its points in the *input* cloud (voxels map back to the
points they were made of). Bad input never raises: the result is empty with a `reason`.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from ksyn_runtime.blas import blas_threads
from ksyn_runtime.messages import Cloud, Detection, DetectResult
from ksyn_runtime.perception import clustering, filters, pose
from ksyn_runtime.perception import plane as plane_mod

__all__ = ["PipelineParams", "detect", "min_object_height"]


@dataclass(frozen=True, kw_only=True)
class PipelineParams:
    """Settings of `detect`; every length in metres, in the cloud's (camera) frame.

    The defaults suit a RealSense D435 or a Kinect looking at a table from 0.5–1.5 m.
    """

    #: Workspace box (camera frame): points outside are ignored. None: no crop.
    crop_min_m: tuple[float, float, float] | None = None
    crop_max_m: tuple[float, float, float] | None = None
    #: Points farther than this from the camera (z) are ignored; None: no limit.
    max_depth_m: float | None = 3.0
    #: RANSAC inlier distance for the table plane, and the band of its least-squares refits.
    plane_threshold_m: float = 0.01
    plane_hypotheses: int = 128
    plane_score_points: int = 4096
    plane_refits: int = 2
    #: Seed of the RANSAC sampling: the same seed and cloud give the same plane.
    seed: int = 0
    #: Fewest table inliers for a plane to count as the table.
    min_plane_points: int = 500
    #: Object points lie this high above the table (lower ones are the table's noise) ...
    #: None: six times the table's noise (robust σ of its inliers' distances), clipped to
    #: [4 mm, 15 mm]: 4 mm on the simulated D435 (a 1 cm phone stays visible), ~1 cm on a Kinect.
    min_height_m: float | None = None
    #: ... and no higher than this (things above are not on the table).
    max_height_m: float = 0.5
    #: Voxel grid leaf for clustering (7.5 mm: the same mOSD F1 and bench clusters as 5 mm, with
    #: a third of the voxels to cluster and refine).
    voxel_m: float = 0.0075
    #: ε of Eq. 5, the neighbour radius between voxels.
    cluster_eps_m: float = 0.02
    #: MinPts: the fewest voxels a cluster may have.
    min_cluster_voxels: int = 10
    #: The fewest input points a cluster may have (far-away specks have enough voxels but few points).
    min_cluster_points: int = 50
    #: The most voxels a cluster may have (larger ones are not objects); None: no limit.
    max_cluster_voxels: int | None = 20000
    #: Split touching or stacked objects at concave folds (`clustering.refine_clusters`).
    refine: bool = True
    concave_angle_deg: float = 30.0
    #: Also split where the mean colours of neighbouring voxels differ by more than this RGB
    #: distance (0..441); None: off, as printed packaging has colour edges of its own.
    refine_color_threshold: float | None = None
    boundary_fraction: float = 0.08
    #: A refined piece must have this many voxels to become an object of its own.
    refine_min_voxels: int = 25
    #: Features are computed on at most this many of a cluster's points (a seeded random subset:
    #: the histograms are fractions, so they barely change, and the cost drops several-fold).
    feature_max_points: int = 1500
    #: Detections with a classifier score below this are dropped (0: keep all, "unknown" too).
    min_score: float = 0.0

    def __post_init__(self) -> None:
        positive = ("plane_threshold_m", "voxel_m", "cluster_eps_m", "feature_max_points")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and value > 0):
                raise ValueError(f"PipelineParams.{name} must be a positive number, got {value!r}")
        if self.plane_hypotheses < 1 or self.min_cluster_voxels < 1:
            raise ValueError("PipelineParams.plane_hypotheses and min_cluster_voxels must be >= 1")
        if (self.crop_min_m is None) != (self.crop_max_m is None):
            raise ValueError("PipelineParams: give both crop_min_m and crop_max_m, or neither")

    @classmethod
    def from_dict(cls, values: dict[str, Any] | None) -> PipelineParams:
        """Params from a dict (a cell's perception params); unknown keys raise `ValueError`."""
        values = dict(values or {})
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown pipeline parameter(s) {', '.join(sorted(unknown))}; "
                             f"known: {', '.join(sorted(known))}")
        for key in ("crop_min_m", "crop_max_m"):
            if values.get(key) is not None:
                values[key] = tuple(float(v) for v in values[key])
        return replace(cls(), **values)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class _Timer:
    def __init__(self) -> None:
        self.timing_ms: dict[str, float] = {}
        self._start = self._last = time.perf_counter()

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.timing_ms[stage] = self.timing_ms.get(stage, 0.0) + (now - self._last) * 1e3
        self._last = now

    def total(self) -> dict[str, float]:
        self.timing_ms["total"] = (time.perf_counter() - self._start) * 1e3
        return self.timing_ms


def detect(cloud: Cloud, label: str | None = None, *, params: PipelineParams | None = None,
           classifier: Any = None, transforms: Any = None) -> DetectResult:
    """Find the objects on the table in `cloud` (Algorithm 1), best first.

    Args:
        cloud: the frame; `points` (n_points, 3) in the camera frame, NaN rows allowed.
        label: keep only detections of this label (None: all).
        params: pipeline settings (default `PipelineParams()`).
        classifier: an object with `predict(features (k, F)) -> [(label, score, probs)]`
            (`ksyn_runtime.perception.classifier.Classifier`), or None: labels are "unknown",
            scores 1.0, and segmentation still works.
        transforms: camera -> base as a 4×4 matrix, or a cell's `transforms` mapping
            (`pose.cam2base_from_transforms`); None: the `*_base` fields stay None.

    Returns:
        `DetectResult` with detections sorted by score, then size; `reason` when empty.
    """
    with blas_threads():   # every product here is small (n x 3 by 3 x k); see ksyn_runtime.blas
        return _detect(cloud, label, params or PipelineParams(), classifier, transforms)


def _detect(cloud: Cloud, label: str | None, params: PipelineParams, classifier: Any,
            transforms: Any) -> DetectResult:
    timer = _Timer()
    cam2base = _cam2base(transforms)

    def empty(reason: str, plane: np.ndarray | None = None) -> DetectResult:
        return DetectResult(detections=[], plane=plane, timing_ms=timer.total(), reason=reason)

    points = np.asarray(cloud.points) if cloud is not None and cloud.points is not None else np.zeros((0, 3))
    if points.ndim != 2 or points.shape[1] != 3:
        return empty(f"points must have shape (n_points, 3), got {points.shape}")
    if len(points) == 0:
        return empty("empty cloud: no points")
    if points.dtype != np.float32 and points.dtype != np.float64:
        points = points.astype(np.float32)
    colors = cloud.colors
    if colors is not None and len(colors) != len(points):
        colors = None

    # 1. finite points inside the workspace: a mask only, no copy of the rows it keeps
    with np.errstate(invalid="ignore"):
        keep = filters.finite_mask(points)
        if params.max_depth_m is not None:
            keep &= points[:, 2] <= params.max_depth_m
        if params.crop_min_m is not None:
            keep &= (points >= np.asarray(params.crop_min_m)).all(axis=1)
            keep &= (points <= np.asarray(params.crop_max_m)).all(axis=1)
    n_valid = int(np.count_nonzero(keep))
    timer.lap("finite")
    if n_valid == 0:
        return empty("no valid points: every point is NaN or outside the workspace")

    # 2. the table plane on the full cloud
    with np.errstate(invalid="ignore"):
        fit = plane_mod.fit_plane_ransac(points, params.plane_threshold_m, n_hypotheses=params.plane_hypotheses,
                                         n_score=params.plane_score_points, n_refits=params.plane_refits,
                                         rng=params.seed, valid=keep)
    timer.lap("plane")
    if fit is None or len(fit.inliers) < min(params.min_plane_points, max(3, n_valid // 10)):
        return empty(f"no table plane: fewer than {params.min_plane_points} points within "
                     f"{params.plane_threshold_m} m of any plane")
    coefficients = fit.coefficients

    # 3. points above the table (the fit's distances: NaN rows compare False)
    height = fit.distance
    min_height = min_object_height(height[fit.inliers[::max(1, len(fit.inliers) // 20000)]], params)
    with np.errstate(invalid="ignore"):
        is_above = (height > min_height) & (height < params.max_height_m) & keep
    obj_idx = np.flatnonzero(is_above)
    timer.lap("select")
    if len(obj_idx) < params.min_cluster_voxels:
        return empty(f"no clusters: only {len(obj_idx)} points above the table", coefficients)
    obj_pts = np.take(points, obj_idx, axis=0)

    # 4. voxel grid over them only
    use_color = params.refine and params.refine_color_threshold is not None and colors is not None
    centroids, voxel_colors, voxel_of = filters.voxel_downsample(
        obj_pts, params.voxel_m, colors=np.take(colors, obj_idx, axis=0) if use_color else None)
    timer.lap("voxel")

    # 5. Euclidean clustering (Eq. 5)
    pairs = clustering.neighbour_pairs(centroids, params.cluster_eps_m)
    graph = clustering.neighbour_graph(len(centroids), pairs)     # built once, for clusters and normals
    labels = clustering.euclidean_clusters(centroids, params.cluster_eps_m, params.min_cluster_voxels,
                                           params.max_cluster_voxels, graph=graph)
    timer.lap("cluster")
    if labels.max(initial=-1) < 0:
        return empty(f"no clusters: no group of {params.min_cluster_voxels} voxels within "
                     f"{params.cluster_eps_m} m of each other above the table", coefficients)

    # 6. split touching objects
    if params.refine:
        normals = clustering.estimate_normals(centroids, pairs, graph=graph)
        labels = clustering.refine_clusters(
            centroids, labels, pairs, normals=normals, concave_angle_deg=params.concave_angle_deg,
            boundary_fraction=params.boundary_fraction, min_points=params.refine_min_voxels,
            plane=coefficients, colors=voxel_colors, color_threshold=params.refine_color_threshold)
        timer.lap("refine")

    point_label = labels[voxel_of]
    order = np.argsort(point_label, kind="stable")
    sorted_labels = point_label[order]
    n_clusters = int(labels.max()) + 1
    bounds = np.searchsorted(sorted_labels, np.arange(-1, n_clusters + 1))
    members = [order[bounds[k + 1]:bounds[k + 2]] for k in range(n_clusters)]   # rows of obj_pts
    cluster_ids = [k for k in range(n_clusters) if len(members[k]) >= params.min_cluster_points]
    members = [members[k] for k in cluster_ids]
    if not members:
        return empty(f"no clusters: none of {n_clusters} cluster(s) has {params.min_cluster_points} points",
                     coefficients)

    # 7. features and classification
    predictions: list[tuple[str, float, dict[str, float]]]
    if classifier is not None:
        from ksyn_runtime.perception.features import compute_features

        gen = np.random.default_rng(params.seed)
        sampled = [m if len(m) <= params.feature_max_points
                   else np.sort(gen.choice(m, params.feature_max_points, replace=False)) for m in members]
        feats = np.stack([compute_features(np.take(obj_pts, m, axis=0),
                                           None if colors is None else np.take(colors, obj_idx[m], axis=0),
                                           coefficients) for m in sampled])
        timer.lap("features")
        predictions = list(classifier.predict(feats))
        timer.lap("classify")
    else:
        predictions = [("unknown", 1.0, {}) for _ in members]

    # 8. pose, camera and base frames (Eq. 6)
    up = coefficients[:3]
    detections = []
    for k, m, (name, score, probs) in zip(cluster_ids, members, predictions, strict=True):
        if label is not None and name != label:
            continue
        if score < params.min_score:
            continue
        pts = np.take(obj_pts, m, axis=0).astype(np.float64)
        c_cam = np.array(pts.T, order="C").mean(axis=1)     # rows: a contiguous, faster mean
        extent, axes = pose.oriented_extent(pts, up, hull_points=centroids[labels == k])
        # members are in row order (stable sort) and obj_idx is increasing: indices come sorted
        det = Detection(label=name, score=float(score), centroid_camera=c_cam, extent_camera=extent,
                        axes_camera=axes, n_points=len(m), indices=obj_idx[m],
                        probabilities=dict(probs))
        if cam2base is not None:
            det.centroid_base = pose.transform_points(cam2base, c_cam)
            det.extent_base = extent.copy()
            det.axes_base = cam2base[:3, :3] @ axes
        detections.append(det)
    detections.sort(key=lambda d: (-d.score, -d.n_points))
    timer.lap("pose")
    reason = ""
    if not detections:
        reason = f"no object labelled {label!r}" if label is not None else "no detection passed min_score"
    return DetectResult(detections=detections, plane=coefficients, timing_ms=timer.total(), reason=reason)


def min_object_height(table_heights: np.ndarray, params: PipelineParams | None = None) -> float:
    """How high above the table (m) `detect` starts taking points as objects.

    `params.min_height_m` when set; otherwise six robust standard deviations (1.4826 × the median
    absolute deviation) of `table_heights`, the signed distances of (a sample of) the table's
    inliers, clipped to [4 mm, 15 mm]. Training uses the same rule, so that it sees what `detect`
    sees.
    """
    params = params or PipelineParams()
    if params.min_height_m is not None:
        return float(params.min_height_m)
    h = np.asarray(table_heights, dtype=np.float64).reshape(-1)
    if len(h) == 0:
        return 0.015
    sigma = 1.4826 * _median(np.abs(h - _median(h)))
    return float(np.clip(6.0 * sigma, 0.004, 0.015))


def _median(values: np.ndarray) -> float:
    """`np.median` of a 1-D array, bit for bit, from one partition (~6x faster: no NaN scan of
    a sorted copy); NaN when any value is NaN, as `np.median`."""
    n = len(values)
    k = n // 2
    if n % 2:
        part = np.partition(values, k)
        middle = part[k]
    else:
        part = np.partition(values, [k - 1, k])
        middle = np.mean(part[k - 1:k + 1])
    return float("nan") if np.isnan(part[-1]) or np.isnan(middle) else float(middle)


def _cam2base(transforms: Any) -> np.ndarray | None:
    if transforms is None:
        return None
    if isinstance(transforms, np.ndarray) or isinstance(transforms, list | tuple):
        return pose.transform_from_spec(transforms, "cam2base")
    return pose.cam2base_from_transforms(transforms)
