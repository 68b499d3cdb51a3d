"""The perception pipeline of Algorithm 1: cloud files, filters, table plane, clustering, pose.

Pure functions over numpy arrays (no bus, no clock); ``detect`` chains them and times each stage.
Recognition (``features``, ``classifier``) is optional: without a classifier every detection is
"unknown" and segmentation still works. Example::

    from ksyn_runtime.perception import detect, read_cloud

    cloud, fields = read_cloud("scene.pcd")
    result = detect(cloud)
    for d in result.detections:
        print(d.label, d.n_points, d.centroid_camera, d.extent_camera)

Heavy optional dependencies (Open3D for PLY files, scikit-learn for training) are imported only
by the functions that need them.
"""

from ksyn_runtime.messages import Cloud, Detection, DetectResult
from ksyn_runtime.perception.clustering import (
    estimate_normals_knn,
    euclidean_clusters,
    neighbour_pairs,
    refine_clusters,
    smallest_eigenvectors,
)
from ksyn_runtime.perception.evaluation import SegmentationScore, mosd_objects, segmentation_score
from ksyn_runtime.perception.filters import (
    crop_box,
    finite_indices,
    finite_mask,
    pass_through,
    radius_outlier_removal,
    statistical_outlier_removal,
    voxel_downsample,
)
from ksyn_runtime.perception.io import load_cloud, read_cloud, read_pcd, read_ply, write_pcd
from ksyn_runtime.perception.pipeline import PipelineParams, detect
from ksyn_runtime.perception.plane import PlaneFit, fit_plane, fit_plane_ransac, signed_distance
from ksyn_runtime.perception.pose import (
    cam2base_from_transforms,
    centroid,
    oriented_extent,
    transform_from_spec,
    transform_points,
)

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
    "estimate_normals_knn",
    "euclidean_clusters",
    "finite_indices",
    "finite_mask",
    "fit_plane",
    "fit_plane_ransac",
    "load_cloud",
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
