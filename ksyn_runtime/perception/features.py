"""Shape and colour features of one segmented object, independent of its yaw on the table.

The paper recognises each cluster from "shape and color characteristics using respective histogram
features" (Sec. III-B) with an SVM. `compute_features(points, colors, plane)` returns one fixed-
length vector made of blocks (`FEATURE_BLOCKS` names them, in order):

- `extent`: the cluster's extents along its principal axes (2nd..98th percentile of the
  projections), sorted largest first, metres. Invariant to any rotation.
- `radial`: histogram of the distances to the centroid (`RADIAL_BINS_M`), fractions of the
  points. Invariant to any rotation.
- `height`: histogram of the heights above the object's lowest point along the table normal
  (`HEIGHT_BINS_M`), and the object's height (98th percentile), metres. Invariant to yaw, the
  rotation about the normal.
- `spread`: histogram of the horizontal distances to the vertical axis through the centroid
  (`SPREAD_BINS_M`). Invariant to yaw.
- `hue`: hue histogram (`HUE_BINS` bins) of the saturated points weighted by saturation, plus
  the fraction of grey points (saturation < `GREY_SATURATION`), where hue is meaningless.
- `sat` / `val`: saturation and value histograms; `rgb`: the mean colour (0..1).

Histograms are fractions of the points, so they do not depend on the number of points. The table
normal comes from `plane` (a, b, c, d in the points' frame, as `DetectResult.plane`); without it
the normal is estimated as the principal axis closest to the camera's "up" (−y of the optical
frame), which is right for a camera looking down at a table but less exact: pass the plane.
"""

from __future__ import annotations

import numpy as np

RADIAL_BINS_M = np.linspace(0.0, 0.12, 13)
HEIGHT_BINS_M = np.linspace(0.0, 0.24, 13)
SPREAD_BINS_M = np.linspace(0.0, 0.10, 11)
HUE_BINS = 18
SAT_BINS = np.linspace(0.0, 1.0, 6)
VAL_BINS = np.linspace(0.0, 1.0, 6)
GREY_SATURATION = 0.15

FEATURE_BLOCKS: tuple[tuple[str, int], ...] = (
    ("extent", 3),
    ("radial", len(RADIAL_BINS_M) - 1),
    ("height", len(HEIGHT_BINS_M)),          # bins + the height itself
    ("spread", len(SPREAD_BINS_M) - 1),
    ("hue", HUE_BINS + 1),                   # bins + the grey fraction
    ("sat", len(SAT_BINS) - 1),
    ("val", len(VAL_BINS) - 1),
    ("rgb", 3),
)
N_FEATURES: int = sum(n for _, n in FEATURE_BLOCKS)
#: Fewer points than this give an all-NaN-free but uninformative vector; callers should skip them.
MIN_POINTS = 10


def _hist(values: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Fractions per bin of uniform `edges` starting at 0; values beyond the last edge count in the
    last bin (and below the first, in the first)."""
    n_bins = len(edges) - 1
    idx = (values * (n_bins / edges[-1])).astype(np.int64)
    np.clip(idx, 0, n_bins - 1, out=idx)
    return np.bincount(idx, minlength=n_bins) / max(len(values), 1)


def _order_stats(values: np.ndarray, fractions: tuple[float, ...]) -> np.ndarray:
    """Order statistics at `fractions` of the sorted `values` along axis 0 (one partition)."""
    n = len(values)
    ks = sorted({min(n - 1, int(round(f * (n - 1)))) for f in fractions})
    part = np.partition(values, ks, axis=0)
    return np.stack([part[min(n - 1, int(round(f * (n - 1))))] for f in fractions])


def rgb_to_hsv(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hue (0..1, a full turn), saturation and value (0..1) of RGB colours in 0..1, shape (n, 3)."""
    r, g, b = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    mx = np.maximum(np.maximum(r, g), b)       # column-wise: ~5x faster than max over axis 1
    d = mx - np.minimum(np.minimum(r, g), b)
    safe = np.where(d > 0, d, 1.0)
    h = np.where(mx == r, (g - b) / safe, np.where(mx == g, (b - r) / safe + 2.0, (r - g) / safe + 4.0))
    h = np.where(d > 0, (h / 6.0) % 1.0, 0.0)
    s = d / np.where(mx > 0, mx, 1.0)
    return h, s, mx


def _up_vector(centred: np.ndarray, plane: np.ndarray | None) -> np.ndarray:
    """The unit table normal pointing away from the table (towards the camera) in the points' frame."""
    if plane is not None:
        n = np.asarray(plane[:3], float)
        norm = np.linalg.norm(n)
        if norm > 0 and np.isfinite(norm):
            n = n / norm
            # the camera (origin) is above the table: orient the normal towards it
            return n if float(plane[3]) / norm > 0 else -n
    # no plane: the principal axis closest to the optical frame's up (-y)
    _, vecs = np.linalg.eigh(centred.T @ centred)
    cam_up = np.array([0.0, -1.0, 0.0])
    k = int(np.argmax(np.abs(vecs.T @ cam_up)))
    v = vecs[:, k]
    return v if v @ cam_up > 0 else -v


def compute_features(points: np.ndarray, colors: np.ndarray | None, plane: np.ndarray | None = None) -> np.ndarray:
    """The feature vector of one object's points (see the module docstring).

    Args:
        points: array-like, shape (n_points, 3), metres, any frame (camera frame in ksyn); rows
            with NaN are ignored.
        colors: array-like, shape (n_points, 3), uint8 0..255 or float 0..1 RGB, or None (the
            colour blocks are then zero).
        plane: (a, b, c, d) of the table plane in the points' frame, or None (see above).

    Returns:
        array, shape (N_FEATURES,), float64.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    keep = np.isfinite(p[:, 0]) & np.isfinite(p[:, 1]) & np.isfinite(p[:, 2])
    all_finite = bool(keep.all())
    if not all_finite:
        p = p[keep]
    out = np.zeros(N_FEATURES)
    if len(p) < 3:
        return out
    q = p - p.mean(axis=0)
    blocks: list[np.ndarray] = []

    # principal extents, robust to stray points (2nd..98th percentile along each axis)
    _, vecs = np.linalg.eigh(q.T @ q)
    lo, hi = _order_stats(q @ vecs, (0.02, 0.98))
    blocks.append(np.sort(hi - lo)[::-1])
    blocks.append(_hist(np.sqrt(np.einsum("ij,ij->i", q, q)), RADIAL_BINS_M))

    up = _up_vector(q, None if plane is None else np.asarray(plane, float))
    h = q @ up
    h_lo, h_hi = _order_stats(h, (0.01, 0.98))
    blocks.append(np.append(_hist(h - h_lo, HEIGHT_BINS_M), h_hi - h_lo))
    horizontal = q - np.outer(h, up)
    blocks.append(_hist(np.sqrt(np.einsum("ij,ij->i", horizontal, horizontal)), SPREAD_BINS_M))

    if colors is not None:
        rgb = np.asarray(colors).reshape(-1, 3)
        rgb = rgb if all_finite else rgb[keep]
        rgb = rgb.astype(np.float64) / 255.0 if rgb.dtype == np.uint8 or rgb.max() > 1.0 else rgb.astype(np.float64)
        hue, sat, val = rgb_to_hsv(rgb)
        coloured = sat >= GREY_SATURATION
        hue_hist = np.bincount(np.minimum((hue[coloured] * HUE_BINS).astype(np.int64), HUE_BINS - 1),
                               weights=sat[coloured], minlength=HUE_BINS)
        total = hue_hist.sum()
        frac = coloured.mean()
        hue_hist = hue_hist * (frac / total) if total > 0 else hue_hist
        blocks.append(np.append(hue_hist, 1.0 - frac))
        blocks.append(_hist(sat, SAT_BINS))
        blocks.append(_hist(val, VAL_BINS))
        blocks.append(rgb.mean(axis=0))
    else:
        blocks.append(np.zeros(HUE_BINS + 1 + len(SAT_BINS) - 1 + len(VAL_BINS) - 1 + 3))
    return np.concatenate(blocks)
