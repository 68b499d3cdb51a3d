"""Object pose from its points, and the camera -> marker -> base chain of Eq. 6.

The paper takes an object's position as "the centroid of the recognised object's point cloud"
(Sec. III-B) and moves it into the robot base frame with Eq. 6,

    P_o^b = T_m^b T_c^m P_o^c,

where T_c^m (`cam2marker`) maps camera coordinates to the marker's, from a marker seen by the
camera or a calibration, and T_m^b (`marker2base`) is the fixed marker -> base transform. Frame
pairs are named `a2b`: the transform that maps coordinates in frame a to frame b.

Transforms in a cell file (`transforms: {cam2marker: ..., marker2base: ...}`) may be written as

- a 4×4 matrix (list of 4 rows), last row 0 0 0 1;
- `{xyz: [x, y, z], rpy: [roll, pitch, yaw]}`: metres and radians, R = Rz(yaw) Ry(pitch) Rx(roll)
  (fixed axes x, then y, then z: the ROS / URDF convention);
- `{xyz: [x, y, z], quaternion: [w, x, y, z]}` (scalar first; normalised on reading).

The extent is the size of an oriented box: with the table plane known, one axis is the table normal
(objects stand upright, so "height" stays height whatever the camera's tilt) and the two others are
the sides of the smallest rectangle around the points projected on the table.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ksyn_runtime.errors import UserInputError

__all__ = [
    "cam2base_from_transforms",
    "centroid",
    "matrix_from_quaternion",
    "matrix_from_rpy",
    "oriented_extent",
    "transform_from_spec",
    "transform_points",
]


def centroid(points) -> np.ndarray:
    """The mean of the finite points, shape (3,), float64 (NaN when there are none)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    p = p[np.isfinite(p).all(axis=1)]
    return p.mean(axis=0) if len(p) else np.full(3, np.nan)


def oriented_extent(points, up=None, *, hull_points=None) -> tuple[np.ndarray, np.ndarray]:
    """Side lengths (m) and axes of an oriented box around `points`.

    Args:
        points: array-like, shape (n_points, 3), finite.
        up: the table normal (3,), pointing up, or None. With it the box's third axis is `up` and
            the first two are the sides of the smallest rectangle around the points projected on
            the table; without it all three are the points' principal axes.
        hull_points: optional fewer points of the same object (e.g. its voxel centroids) to find
            the rectangle's direction on; the extent is still measured on `points`.

    Returns:
        `(extent, axes)`: extent shape (3,), the box's side lengths along `axes` shape (3, 3)
        (columns, right-handed), the horizontal axes first, longest first.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0:
        return np.zeros(3), np.eye(3)
    # coordinates as rows (3, n): means, products and min/max along contiguous memory, several
    # times faster than reducing (n, 3) over its first axis
    q = np.array(p.T, order="C")
    mean = q.mean(axis=1)
    q -= mean[:, None]
    if up is None:
        _, vectors = np.linalg.eigh(q @ q.T)
        axes = vectors[:, ::-1].copy()
    else:
        n = np.asarray(up, dtype=np.float64)
        n = n / np.linalg.norm(n)
        helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = np.cross(n, helper)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        h = q if hull_points is None else np.asarray(hull_points, dtype=np.float64).reshape(-1, 3).T - mean[:, None]
        angle = _min_area_angle((np.stack([e1, e2]) @ h).T)
        major = np.cos(angle) * e1 + np.sin(angle) * e2
        axes = np.stack([major, np.cross(n, major), n], axis=1)
    if np.linalg.det(axes) < 0:
        axes[:, 1] *= -1
    proj = axes.T @ q
    extent = proj.max(axis=1) - proj.min(axis=1)
    if up is not None and extent[1] > extent[0]:     # longest horizontal side first
        axes = np.stack([axes[:, 1], -axes[:, 0], axes[:, 2]], axis=1)
        extent = extent[[1, 0, 2]]
    return extent, axes


def _min_area_angle(flat: np.ndarray) -> float:
    """Direction (rad) of a side of the smallest rectangle around 2-D points (rotating calipers).

    The smallest-area enclosing rectangle has a side along an edge of the convex hull, so only the
    hull's edge directions are tried. PCA axes would be wrong here: a camera sees a box's top and
    two of its sides, whose points pull the principal axes towards the diagonal.
    """
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = flat[ConvexHull(flat).vertices]
    except (QhullError, ValueError):      # collinear or too few points: their principal direction
        _, vectors = np.linalg.eigh(flat.T @ flat) if len(flat) else (None, np.eye(2))
        return float(np.arctan2(vectors[1, -1], vectors[0, -1]))
    edges = np.roll(hull, -1, axis=0) - hull
    angles = np.mod(np.arctan2(edges[:, 1], edges[:, 0]), np.pi / 2)
    c, s = np.cos(angles), np.sin(angles)
    u = hull @ np.stack([c, s])              # (n_hull, n_angles)
    v = hull @ np.stack([-s, c])
    area = np.ptp(u, axis=0) * np.ptp(v, axis=0)
    return float(angles[int(np.argmin(area))])


def transform_points(T, points) -> np.ndarray:
    """Apply the 4×4 transform `T` to `points` (shape (3,) or (n_points, 3))."""
    T = np.asarray(T, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]


def matrix_from_rpy(rpy) -> np.ndarray:
    """Rotation matrix R = Rz(yaw) Ry(pitch) Rx(roll) from (roll, pitch, yaw) in radians."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def matrix_from_quaternion(q) -> np.ndarray:
    """Rotation matrix from a quaternion (w, x, y, z), normalised first."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _vector(value: Any, n: int, what: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise UserInputError(f"{what} must be {n} numbers, got {value!r}") from None
    if v.shape != (n,) or not np.isfinite(v).all():
        raise UserInputError(f"{what} must be {n} finite numbers, got {value!r}")
    return v


def transform_from_spec(spec: Any, name: str = "transform") -> np.ndarray:
    """A 4×4 transform from a cell file's value (4×4 list, {xyz, rpy} or {xyz, quaternion}).

    Raises `UserInputError` naming `name` and what is wrong.
    """
    if isinstance(spec, Mapping):
        unknown = set(spec) - {"xyz", "rpy", "quaternion"}
        if unknown:
            raise UserInputError(f"{name}: unknown key(s) {', '.join(sorted(map(str, unknown)))}; "
                                 "use xyz with rpy or quaternion (w, x, y, z), or a 4x4 matrix")
        if "rpy" in spec and "quaternion" in spec:
            raise UserInputError(f"{name}: give rpy or quaternion, not both")
        T = np.eye(4)
        T[:3, 3] = _vector(spec.get("xyz", [0, 0, 0]), 3, f"{name}.xyz")
        if "quaternion" in spec:
            q = _vector(spec["quaternion"], 4, f"{name}.quaternion (w, x, y, z)")
            if np.linalg.norm(q) < 1e-9:
                raise UserInputError(f"{name}.quaternion must not be zero")
            T[:3, :3] = matrix_from_quaternion(q)
        else:
            T[:3, :3] = matrix_from_rpy(_vector(spec.get("rpy", [0, 0, 0]), 3, f"{name}.rpy (radians)"))
        return T
    try:
        T = np.asarray(spec, dtype=np.float64)
    except (TypeError, ValueError):
        raise UserInputError(f"{name} must be a 4x4 matrix or {{xyz, rpy}}, got {spec!r}") from None
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise UserInputError(f"{name} must be a 4x4 matrix of finite numbers, got shape {T.shape}")
    if not np.allclose(T[3], [0, 0, 0, 1]):
        raise UserInputError(f"{name}: the last row of a 4x4 transform must be 0 0 0 1, got {T[3].tolist()}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
        raise UserInputError(f"{name}: the upper-left 3x3 block is not a rotation matrix")
    return T


def cam2base_from_transforms(transforms: Mapping[str, Any] | None) -> np.ndarray | None:
    """T_c^b = T_m^b T_c^m (Eq. 6) from a cell's `transforms` section, or None without one.

    Accepts `cam2marker` and `marker2base` (either may be missing: identity), or a direct
    `cam2base` alone. When both forms are there (a loaded cell's dict carries all three), the
    chain of Eq. 6 wins.
    """
    if not transforms:
        return None
    if not isinstance(transforms, Mapping):
        raise UserInputError(f"transforms must be a mapping with cam2marker and marker2base, got {transforms!r}")
    unknown = set(transforms) - {"cam2marker", "marker2base", "cam2base"}
    if unknown:
        raise UserInputError(f"transforms: unknown key(s) {', '.join(sorted(map(str, unknown)))}; "
                             "expected cam2marker and marker2base (or cam2base)")
    if "cam2base" in transforms and "cam2marker" not in transforms and "marker2base" not in transforms:
        return transform_from_spec(transforms["cam2base"], "transforms.cam2base")
    cam2marker = transform_from_spec(transforms.get("cam2marker", np.eye(4)), "transforms.cam2marker")
    marker2base = transform_from_spec(transforms.get("marker2base", np.eye(4)), "transforms.marker2base")
    return marker2base @ cam2marker
