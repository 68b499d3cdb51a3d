"""RANSAC plane fitting: find the table under the objects (Algorithm 1, "remove the planar component").

The search is vectorised: all hypotheses (planes through three random points) are drawn at once and
scored together on a random subset of the points, a matrix product of (n_score, 3) by (3, n_hyp).
The best one is then scored on every point and refined by least squares on its inliers (the normal
is the direction of least variance of the inliers), which is both more accurate than the
three-point plane and cheap: one 3×3 eigen-decomposition per refit.

Coefficients are (a, b, c, d) with a x + b y + c z + d = 0 and (a, b, c) a unit normal. The sign is
chosen so that the sensor origin lies on the positive side (d > 0): for a table seen from above,
points with a positive signed distance are *above* the table, where the objects are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PlaneFit", "fit_plane", "fit_plane_ransac", "signed_distance"]


@dataclass(frozen=True)
class PlaneFit:
    """A fitted plane: `coefficients` (a, b, c, d), `inliers` (indices into the input)."""

    coefficients: np.ndarray
    inliers: np.ndarray
    n_hypotheses: int
    #: Signed distance (m) of every input point to the plane (NaN rows give NaN), in the points'
    #: dtype: the pass that found the inliers, kept so that a caller need not compute it again.
    distance: np.ndarray | None = None


def signed_distance(points, coefficients) -> np.ndarray:
    """Signed distance (m) of each point to the plane; positive on the sensor's side."""
    p = np.asarray(points)
    c = np.asarray(coefficients, dtype=p.dtype if p.dtype.kind == "f" else np.float64)
    return p @ c[:3] + c[3]


def fit_plane(points) -> np.ndarray:
    """Least-squares plane through `points` (shape (n_points >= 3, 3)): (a, b, c, d), d >= 0.

    The normal is the eigenvector of the smallest eigenvalue of the points' covariance (total
    least squares: it minimises the sum of squared orthogonal distances).
    """
    p = np.asarray(points)
    if len(p) < 3:
        raise ValueError(f"a plane needs at least 3 points, got {len(p)}")
    # coordinates as rows (3, n): the mean and the products run along contiguous memory, ~6x
    # faster than reducing the (n, 3) array over its first axis
    q = np.array(p.reshape(-1, 3).T, dtype=np.float64, order="C")
    centroid = q.mean(axis=1)
    q -= centroid[:, None]
    _, vectors = np.linalg.eigh(q @ q.T)
    normal = vectors[:, 0]
    return _oriented(np.append(normal, -normal @ centroid))


def _oriented(c: np.ndarray) -> np.ndarray:
    """Scale to a unit normal and flip so that the origin is on the positive side."""
    c = c / np.linalg.norm(c[:3])
    return -c if c[3] < 0 else c


def fit_plane_ransac(points, threshold: float, *, n_hypotheses: int = 128, n_score: int = 4096,
                     n_refits: int = 2, refit_threshold: float | None = None,
                     n_refit: int = 20000, rng: np.random.Generator | int | None = 0,
                     valid: np.ndarray | None = None) -> PlaneFit | None:
    """The plane with the most points within `threshold` (m), by batched RANSAC + refits.

    Args:
        points: array-like, shape (n_points, 3), finite, metres.
        threshold: inlier distance, metres.
        n_hypotheses: three-point planes drawn (all scored in one batch).
        n_score: points the hypotheses are scored on (a random subset; all if fewer).
        n_refits: least-squares refits on the inliers after the best hypothesis.
        refit_threshold: the band (m) of points each refit uses (default `threshold`); a tighter
            band keeps a noisy sensor's thick table slab from tilting the refit.
        n_refit: refits use the band's points among at most this many random points (the
            least-squares plane of 20000 points is as good as that of 200000, ten times sooner).
        rng: a `numpy.random.Generator` or a seed; the same seed gives the same plane.
        valid: boolean mask, shape (n_points,): fit only these rows (the others may be NaN). The
            same as fitting `points[valid]`, with indices into `points`, without copying the
            valid rows out of an organized cloud.

    Returns:
        The fit, or None when there are fewer than 3 points or every hypothesis is degenerate.
    """
    p = np.asarray(points)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (n_points, 3), got {p.shape}")
    rows = None if valid is None else np.flatnonzero(valid)
    n = len(p) if rows is None else len(rows)
    if n < 3:
        return None
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)

    def pick(size) -> np.ndarray:
        """Random rows among the valid ones."""
        drawn = gen.integers(0, n, size=size)
        return drawn if rows is None else rows[drawn]

    samples = p[pick((n_hypotheses, 3))].astype(np.float64)
    normals = np.cross(samples[:, 1] - samples[:, 0], samples[:, 2] - samples[:, 0])
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-12
    if not ok.any():
        return None
    normals = normals[ok] / norms[ok, None]
    offsets = -np.einsum("ij,ij->i", normals, samples[ok, 0])
    score_pts = p if rows is None and n <= n_score else np.take(p, pick(n_score) if n > n_score else rows, axis=0)
    # in place: the (n_score, n_hyp) distance matrix is the largest array of the search
    dist = score_pts.astype(np.float32) @ normals.T.astype(np.float32)
    dist += offsets.astype(np.float32)
    np.abs(dist, out=dist)
    counts = (dist <= threshold).view(np.uint8).sum(axis=0, dtype=np.int32)     # 3x faster than bool sums
    best = int(np.argmax(counts))
    coefficients = _oriented(np.append(normals[best], offsets[best]))
    band = threshold if refit_threshold is None else refit_threshold
    # Refits select their band on a fixed random subset: a full pass over every point per refit
    # costs more than the whole hypothesis search.
    sub = p if rows is None and n <= n_refit else np.take(p, pick(n_refit) if n > n_refit else rows, axis=0)
    for _ in range(n_refits):
        core = sub[_inliers(sub, coefficients, band)]
        if len(core) < 3:
            break
        coefficients = fit_plane(core)
    distance = signed_distance(p, coefficients)
    near = distance <= threshold          # |d| <= t without the |d| temporary (negation is exact)
    near &= distance >= -threshold
    if valid is not None:
        near &= np.asarray(valid, dtype=bool)
    return PlaneFit(coefficients=coefficients, inliers=np.flatnonzero(near), n_hypotheses=int(ok.sum()),
                    distance=distance)


def _inliers(p: np.ndarray, coefficients: np.ndarray, threshold: float) -> np.ndarray:
    c = coefficients.astype(np.float32) if p.dtype == np.float32 else coefficients
    return np.flatnonzero(np.abs(p @ c[:3] + c[3]) <= threshold)
