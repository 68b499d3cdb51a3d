"""The perception pipeline of Algorithm 1: cloud files, filters, table plane, clustering, pose.

Pure functions over numpy arrays (no bus, no clock); `detect` chains them and times each stage.
Recognition (`features`, `classifier`) is optional: without a classifier every detection is
"unknown" and segmentation still works. Example:

    from ksyn_runtime.perception import detect, read_cloud

    cloud, fields = read_cloud("scene.pcd")
    result = detect(cloud)
    for d in result.detections:
        print(d.label, d.n_points, d.centroid_camera, d.extent_camera)

Heavy optional dependencies (Open3D for PLY files, scikit-learn for training) are imported only
by the functions that need them.
"""

from __future__ import annotations

import importlib
from typing import Any

#: Where each public name lives; imported on first use (PEP 562), so that importing one module of
#: this package (the backend, say) does not load SciPy and the whole pipeline with it.
_EXPORTS: dict[str, str] = {
    "Cloud": "ksyn_runtime.messages",
    "Detection": "ksyn_runtime.messages",
    "DetectResult": "ksyn_runtime.messages",
    **dict.fromkeys(["estimate_normals", "estimate_normals_knn", "euclidean_clusters", "neighbour_pairs",
                     "refine_clusters", "smallest_eigenvectors"], "ksyn_runtime.perception.clustering"),
    **dict.fromkeys(["SegmentationScore", "mosd_objects", "segmentation_score"],
                    "ksyn_runtime.perception.evaluation"),
    **dict.fromkeys(["crop_box", "finite_indices", "finite_mask", "pass_through", "radius_outlier_removal",
                     "statistical_outlier_removal", "voxel_downsample"], "ksyn_runtime.perception.filters"),
    **dict.fromkeys(["load_cloud", "read_cloud", "read_pcd", "read_ply", "write_pcd"],
                    "ksyn_runtime.perception.io"),
    **dict.fromkeys(["PipelineParams", "detect", "min_object_height"], "ksyn_runtime.perception.pipeline"),
    **dict.fromkeys(["PlaneFit", "fit_plane", "fit_plane_ransac", "signed_distance"],
                    "ksyn_runtime.perception.plane"),
    **dict.fromkeys(["cam2base_from_transforms", "centroid", "oriented_extent", "transform_from_spec",
                     "transform_points"], "ksyn_runtime.perception.pose"),
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'ksyn_runtime.perception' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


__all__ = [
    "Cloud",
    "DetectResult",
    "Detection",
    "PipelineParams",
    "PlaneFit",
    "SegmentationScore",
    "cam2base_from_transforms",
    "centroid",
    "crop_box",
    "detect",
    "estimate_normals",
    "estimate_normals_knn",
    "euclidean_clusters",
    "finite_indices",
    "finite_mask",
    "fit_plane",
    "fit_plane_ransac",
    "load_cloud",
    "min_object_height",
    "mosd_objects",
    "neighbour_pairs",
    "oriented_extent",
    "pass_through",
    "radius_outlier_removal",
    "read_cloud",
    "read_pcd",
    "read_ply",
    "refine_clusters",
    "segmentation_score",
    "signed_distance",
    "smallest_eigenvectors",
    "statistical_outlier_removal",
    "transform_from_spec",
    "transform_points",
    "voxel_downsample",
    "write_pcd",
]
