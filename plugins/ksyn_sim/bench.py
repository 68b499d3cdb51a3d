"""Perception benchmark (`ksyn bench perception`): `detect` vs the Open3D tutorial pipeline.

Both run in this process on the same rendered 640x480 frame (the scene `bench_5_objects` of the
simulated D435), interleaved (`ksyn_runtime.bench.timing.interleaved`); the ratio is the median
of the baseline over the median of `detect`, and `same_objects` says whether both found the
same objects. The sim plugin owns it because it renders the frame.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: Open3D tutorial pipeline settings (the same frame, the same run).
BASELINE = {"sor_neighbours": 20, "sor_std_ratio": 2.0, "voxel_m": 0.005, "plane_threshold_m": 0.01,
            "plane_iterations": 1000, "dbscan_eps_m": 0.015, "dbscan_min_points": 10,
            "min_cluster_points": 20}
BENCH_SCENE = "bench_5_objects"


def baseline_clusters(cloud: Any) -> list[np.ndarray]:
    """The Open3D tutorial pipeline: SOR on the whole cloud -> voxel -> segment_plane -> DBSCAN.

    Returns the clusters' points (camera frame), largest first.
    """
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


def same_objects(detections: Any, clusters: list[np.ndarray], tol_m: float = 0.02) -> bool:
    """True when both pipelines found the same objects: one-to-one centroids within `tol_m`."""
    if len(detections) != len(clusters):
        return False
    a = np.array([d.centroid_camera for d in detections]).reshape(-1, 3)
    b = np.array([c.mean(axis=0) for c in clusters]).reshape(-1, 3)
    dist = np.linalg.norm(a[:, None] - b[None], axis=2)
    nearest = dist.argmin(axis=1)
    return len(set(nearest.tolist())) == len(a) and bool((dist.min(axis=1) <= tol_m).all())


def bench_perception(*, repeat: int = 35, baseline_repeat: int = 7, warmup: int = 3, seed: int = 0,
                     classifier: Any = None) -> dict[str, Any]:
    """Run the benchmark. Returns the `--json` document (`ksyn_ms_median`, `baseline_ms_median`,
    `ratio`, `same_objects`) and, under the key `_details`, what the text report prints."""
    from ksyn_runtime.bench.timing import interleaved
    from ksyn_runtime.perception.pipeline import detect
    from ksyn_sim.camera import render_scene

    cloud = render_scene(BENCH_SCENE, seed=seed)
    m = interleaved(lambda: detect(cloud, classifier=classifier), lambda: baseline_clusters(cloud),
                    repeat, baseline_repeat, max(warmup, 0))
    result, clusters = m.a_results[-1], m.b_result
    k_med, b_med = float(np.median(m.a_s)) * 1e3, float(np.median(m.b_s)) * 1e3
    stages = [r.timing_ms for r in m.a_results]
    return {"ksyn_ms_median": round(k_med, 2), "baseline_ms_median": round(b_med, 2),
            "ratio": round(b_med / k_med, 2), "same_objects": same_objects(result.detections, clusters),
            "_details": {"stages_ms": {k: float(np.median([s.get(k, 0.0) for s in stages])) for k in stages[0]},
                         "n_detections": len(result.detections), "n_clusters": len(clusters)}}
