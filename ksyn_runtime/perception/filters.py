"""Point filters with the Point Cloud Library's semantics, over numpy arrays.

Every filter takes `points` (array-like, shape (n_points, 3), metres, any frame) and returns the
*indices* of the points it keeps (int64, ascending), so a caller can chain filters and still say
which input point ended where (`detect` reports indices into the file). `voxel_downsample` is
the exception: it returns the new points and, per input point, the voxel it fell in.

The semantics follow PCL's filters (`pcl/filters`), checked against PCL's published test numbers
in `tests/test_perception_filters.py`:

- `pass_through`: keep `lo <= p[axis] <= hi`; NaN never passes (`PassThrough`).
- `radius_outlier_removal`: keep a point when at least `min_neighbors` *other* points lie within
  `radius` (`RadiusOutlierRemoval::setMinNeighborsInRadius`).
- `statistical_outlier_removal`: mean distance to the `mean_k` nearest neighbours (itself
  excluded); keep when `d <= mean + std_mul * std` over all points (std with ddof=1)
  (`StatisticalOutlierRemoval`).
- `voxel_downsample`: one point per occupied leaf of a grid with its origin at 0, the centroid of
  the leaf's points, leaves in PCL's order (index i + j·nx + k·nx·ny ascending) (`VoxelGrid`).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "crop_box",
    "finite_indices",
    "finite_mask",
    "pass_through",
    "radius_outlier_removal",
    "statistical_outlier_removal",
    "voxel_downsample",
]

_AXES = {"x": 0, "y": 1, "z": 2}


def _as_points(points) -> np.ndarray:
    p = np.asarray(points)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (n_points, 3), got {p.shape}")
    return p


def finite_mask(points) -> np.ndarray:
    """True for the points whose x, y and z are all finite, shape (n_points,)."""
    p = _as_points(points)
    # per column: three contiguous-stride passes are ~10x faster than isfinite(p).all(axis=1)
    return np.isfinite(p[:, 0]) & np.isfinite(p[:, 1]) & np.isfinite(p[:, 2])


def finite_indices(points) -> np.ndarray:
    """Indices of the points whose x, y and z are all finite (PCL's `removeNaNFromPointCloud`)."""
    return np.flatnonzero(finite_mask(points))


def pass_through(points, axis: str | int, lo: float, hi: float, *, negative: bool = False) -> np.ndarray:
    """Indices of the finite points with `lo <= p[axis] <= hi` (or outside it, if `negative`).

    `axis` is "x", "y", "z" or 0..2. As in PCL, a point with a NaN coordinate is dropped either way.
    """
    p = _as_points(points)
    a = _AXES.get(axis, axis) if isinstance(axis, str) else int(axis)
    if a not in (0, 1, 2):
        raise ValueError(f"axis must be x, y, z or 0..2, got {axis!r}")
    finite = finite_mask(p)
    v = p[:, a]
    with np.errstate(invalid="ignore"):
        inside = (v >= lo) & (v <= hi)
    keep = finite & (~inside if negative else inside)
    return np.flatnonzero(keep)


def crop_box(points, lo, hi) -> np.ndarray:
    """Indices of the finite points inside the axis-aligned box `lo <= p <= hi` (each shape (3,))."""
    p = _as_points(points)
    lo = np.asarray(lo, dtype=np.float64).reshape(3)
    hi = np.asarray(hi, dtype=np.float64).reshape(3)
    with np.errstate(invalid="ignore"):
        keep = finite_mask(p) & (p >= lo).all(axis=1) & (p <= hi).all(axis=1)
    return np.flatnonzero(keep)


def radius_outlier_removal(points, radius: float, min_neighbors: int) -> np.ndarray:
    """Indices of the finite points with at least `min_neighbors` other points within `radius`.

    PCL counts the query point itself among its radius-search results, and keeps a point when the
    number of results is greater than `min_neighbors`; so this is "at least min_neighbors + 1
    points, itself included, within radius".
    """
    p = _as_points(points)
    idx = finite_indices(p)
    if len(idx) == 0:
        return idx
    q = p[idx].astype(np.float64)
    tree = cKDTree(q)
    counts = tree.query_ball_point(q, r=radius, return_length=True)
    return idx[counts > min_neighbors]


def statistical_outlier_removal(points, mean_k: int, std_mul: float) -> np.ndarray:
    """Indices of the finite points whose mean distance to `mean_k` neighbours is not an outlier.

    For each point, d = mean distance to its `mean_k` nearest neighbours (itself excluded); keep it
    when `d <= mean(d) + std_mul * std(d, ddof=1)`, as PCL's `StatisticalOutlierRemoval`.
    """
    p = _as_points(points)
    idx = finite_indices(p)
    if len(idx) <= 1:
        return idx
    q = p[idx].astype(np.float64)
    k = min(mean_k + 1, len(q))
    dist, _ = cKDTree(q).query(q, k=k)
    mean_d = dist[:, 1:].mean(axis=1)
    threshold = mean_d.mean() + std_mul * mean_d.std(ddof=1)
    return idx[mean_d <= threshold]


def voxel_downsample(points, leaf: float | tuple[float, float, float], *,
                     colors=None) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """One point per occupied voxel: the centroid of the points in it (PCL `VoxelGrid`).

    Args:
        points: array-like, shape (n_points, 3), finite (filter NaN first).
        leaf: the voxel side length in metres, or three of them (x, y, z).
        colors: optional uint8, shape (n_points, 3); averaged per voxel like the coordinates.

    Returns:
        `(centroids, colors, voxel_of)`: centroids float64 shape (n_voxels, 3) in PCL's leaf
        order; their mean colours (uint8) or None; `voxel_of` shape (n_points,), the row of
        `centroids` each input point went into (how voxel results map back to input points).
    """
    p = _as_points(points)
    if len(p) == 0:
        empty_colors = None if colors is None else np.zeros((0, 3), np.uint8)
        return np.zeros((0, 3)), empty_colors, np.zeros(0, np.int64)
    leaf_arr = np.broadcast_to(np.asarray(leaf, dtype=np.float32), (3,))
    if np.any(leaf_arr <= 0):
        raise ValueError(f"leaf size must be positive, got {leaf!r}")
    # PCL multiplies float32 coordinates by the float32 inverse leaf size and floors; doing the
    # same in float32 reproduces its voxel boundaries bit for bit. Coordinates as rows (3, n):
    # the reductions then run along contiguous memory (~10x faster than over axis 0 of (n, 3)).
    inverse = (np.float32(1.0) / leaf_arr).astype(np.float32)
    ijk = np.floor(np.array(p.T, dtype=np.float32, order="C") * inverse[:, None]).astype(np.int64)
    ijk -= ijk.min(axis=1, keepdims=True)
    dims = ijk.max(axis=1) + 1
    key = (ijk[2] * dims[1] + ijk[1]) * dims[0] + ijk[0]
    voxel_of, counts = _dense_ranks(key, int(np.prod(dims, dtype=np.float64)))
    n_vox = len(counts)
    sums = np.zeros((n_vox, 3))
    _bincount_sum(sums, voxel_of, p)
    centroids = sums / counts[:, None]
    out_colors = None
    if colors is not None:
        c = np.asarray(colors)
        csum = np.zeros((n_vox, 3))
        _bincount_sum(csum, voxel_of, c)
        out_colors = np.clip(np.rint(csum / counts[:, None]), 0, 255).astype(np.uint8)
    return centroids, out_colors, voxel_of


def _dense_ranks(key: np.ndarray, n_keys: int) -> tuple[np.ndarray, np.ndarray]:
    """`np.unique(key, return_inverse=True, return_counts=True)[1:]` for keys in [0, n_keys).

    When the key range is small next to the number of keys, one bincount over the range replaces
    the sort (~2x faster on a tabletop's object points); otherwise it is `np.unique`.
    """
    if n_keys <= 16 * len(key) + 65536:
        counts = np.bincount(key, minlength=n_keys)
        occupied = np.flatnonzero(counts)
        rank = np.empty(n_keys, dtype=np.int64)
        rank[occupied] = np.arange(len(occupied))
        return rank[key], counts[occupied]
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    return inverse.reshape(-1), counts


def _bincount_sum(out: np.ndarray, groups: np.ndarray, values: np.ndarray) -> None:
    """`out[g] += values[i]` per column, with bincount (much faster than `np.add.at`)."""
    for c in range(out.shape[1]):
        out[:, c] = np.bincount(groups, weights=values[:, c].astype(np.float64), minlength=out.shape[0])
