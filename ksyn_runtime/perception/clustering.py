"""Euclidean clustering (Eq. 5) and the refinement that separates touching objects.

Eq. 5 groups a point y with a point x when d(x, y) <= ε, and keeps groups of at least MinPts
points: the clusters are the connected components of the ε-neighbourhood graph. We build that graph
with one k-d tree pair query (`scipy.spatial.cKDTree.query_pairs`) and label its components with
`scipy.sparse.csgraph.connected_components`; both are compiled loops, which measured among the
fastest options on this machine (DESIGN.md §10), several times faster than scikit-learn's DBSCAN.

Objects that touch are one component of that graph. `refine_clusters` takes them apart at
*discontinuities*: an ε-edge is discontinuous where the surface folds inwards (the normals at its
ends differ by more than an angle and (n_i − n_j)·(p_i − p_j) < 0, the convexity test of LCCP
segmentation: where a can stands on a tin or leans on a box), or, optionally, where the colour
jumps. Cutting single edges leaves a few noisy bridges across every crease, so the cut removes
*points*: those with more than a few percent of discontinuous edges. The rest falls apart into
pieces; the large ones that stand on their own (on the table, or on top of another piece) become
objects, and every other point rejoins the piece it is continuous with, so a split never loses
points. A cluster that does not fall into two such pieces is left exactly as it was: a mug's
concave inside is not an object, because it neither reaches the table nor rests on the outside.

Measured on mOSD (`tests/test_perception_mosd.py`): plain Euclidean clustering scores a mean F1 of
0.93 (a Pringles can standing on a biscuit tin is merged with it); with the refinement 0.98.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

__all__ = ["estimate_normals", "estimate_normals_knn", "euclidean_clusters", "neighbour_graph", "neighbour_pairs",
           "refine_clusters", "smallest_eigenvectors"]


def neighbour_pairs(points, eps: float) -> np.ndarray:
    """All pairs (i, j), i < j, of points within `eps` (m): int array of shape (n_pairs, 2)."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    return cKDTree(p).query_pairs(eps, output_type="ndarray")


def neighbour_graph(n: int, pairs: np.ndarray) -> csr_matrix:
    """The ε-graph of `pairs` as a symmetric n × n CSR matrix of ones, self-loops included.

    Built directly in canonical form (columns sorted in each row) from one sort of the edge keys:
    scipy's COO to CSR conversion sorts and sums duplicates at several times the cost. Shared by
    `euclidean_clusters` and `estimate_normals`, so the graph of a frame is built once.
    """
    pairs = np.asarray(pairs).reshape(-1, 2)
    dtype = np.int32 if n * (n + 1) < 2**31 else np.int64
    a, b = pairs[:, 0].astype(dtype), pairs[:, 1].astype(dtype)
    key = np.sort(np.concatenate([a * n + b, b * n + a, np.arange(n, dtype=dtype) * (n + 1)]))
    rows, cols = np.divmod(key, dtype(max(n, 1)))
    indptr = np.searchsorted(rows, np.arange(n + 1, dtype=dtype))
    return csr_matrix((np.ones(len(key)), cols, indptr), shape=(n, n))


def _components(n: int, pairs: np.ndarray | None = None, graph: csr_matrix | None = None) -> np.ndarray:
    """Connected-component labels of the graph (`pairs` or a `neighbour_graph`), by lowest member."""
    if graph is None:
        graph = neighbour_graph(n, pairs)
    return connected_components(graph, directed=False)[1]


def _relabel_by_size(raw: np.ndarray, min_points: int, max_points: int | None) -> np.ndarray:
    """Labels 0, 1, ... by decreasing size; clusters outside [min_points, max_points] become -1."""
    counts = np.bincount(raw)
    ok = counts >= min_points
    if max_points is not None:
        ok &= counts <= max_points
    order = np.argsort(-counts, kind="stable")
    order = order[ok[order]]
    new = np.full(len(counts), -1, dtype=np.int64)
    new[order] = np.arange(len(order))
    return new[raw]


def euclidean_clusters(points, eps: float, min_points: int = 1, max_points: int | None = None, *,
                       pairs: np.ndarray | None = None, graph: csr_matrix | None = None) -> np.ndarray:
    """Eq. 5: connected components of the ε-graph with at least `min_points` points.

    Args:
        points: array-like, shape (n_points, 3), finite, metres.
        eps: ε, the neighbour radius in metres.
        min_points: MinPts, the smallest cluster kept (smaller ones, isolated outliers included,
            are labelled -1).
        max_points: the largest cluster kept (None: no limit).
        pairs: the ε-pairs if already computed (`neighbour_pairs`), to share the k-d tree query.
        graph: their `neighbour_graph` if already built (then `pairs` is not needed).

    Returns:
        Labels, int64 shape (n_points,): 0 for the largest cluster, 1 for the next, ..., -1 noise.
    """
    p = np.asarray(points)
    n = len(p)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    if graph is None:
        graph = neighbour_graph(n, neighbour_pairs(p, eps) if pairs is None else pairs)
    return _relabel_by_size(_components(n, graph=graph), min_points, max_points)


def smallest_eigenvectors(cov: np.ndarray) -> np.ndarray:
    """Unit eigenvectors of the smallest eigenvalue of symmetric 3×3 matrices, shape (n, 3).

    Closed form instead of `numpy.linalg.eigh`, which costs ~5 µs per matrix in a batch: the
    eigenvalue by the trigonometric solution of the characteristic cubic (Smith 1961), the vector as
    the longest cross product of two rows of (C − λI), which is orthogonal to both. Matrices whose
    smallest eigenvalue is not simple (points on a line or a single point) give NaN.
    """
    c = np.asarray(cov, dtype=np.float64)
    a00, a11, a22 = c[:, 0, 0], c[:, 1, 1], c[:, 2, 2]
    a01, a02, a12 = c[:, 0, 1], c[:, 0, 2], c[:, 1, 2]
    # element-wise on the six entries: no (n, 3, 3) temporaries, no batched LU for the determinant
    q = (a00 + a11 + a22) / 3.0
    p1 = a01 ** 2 + a02 ** 2 + a12 ** 2
    p2 = (a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2.0 * p1
    p = np.sqrt(p2 / 6.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        d00, d11, d22 = a00 - q, a11 - q, a22 - q
        det = d00 * (d11 * d22 - a12 * a12) - a01 * (a01 * d22 - a12 * a02) + a02 * (a01 * a12 - d11 * a02)
        r = np.clip(det / p ** 3 / 2.0, -1.0, 1.0)
        phi = np.arccos(r) / 3.0
        smallest = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
        m00, m11, m22 = a00 - smallest, a11 - smallest, a22 - smallest
        # the cross products of the rows (m00, a01, a02), (a01, m11, a12), (a02, a12, m22)
        crosses = np.stack([
            np.stack([a01 * a12 - a02 * m11, a02 * a01 - m00 * a12, m00 * m11 - a01 * a01]),
            np.stack([a01 * m22 - a02 * a12, a02 * a02 - m00 * m22, m00 * a12 - a01 * a02]),
            np.stack([m11 * m22 - a12 * a12, a12 * a02 - a01 * m22, a01 * a12 - m11 * a02]),
        ])                                                    # (3 crosses, 3 components, n)
        norms = np.sqrt(crosses[:, 0] ** 2 + crosses[:, 1] ** 2 + crosses[:, 2] ** 2)    # (3, n)
        best = norms.argmax(axis=0)
        cols = np.arange(len(c))
        best_norm = norms[best, cols]
        vec = (crosses[best, :, cols] / best_norm[:, None])
    bad = ~(best_norm > 1e-12 * np.maximum(p2, 1e-300))
    vec[bad] = np.nan
    return vec


def estimate_normals(points, pairs: np.ndarray | None, min_neighbours: int = 3, *,
                     graph: csr_matrix | None = None) -> np.ndarray:
    """Unit surface normals from the ε-neighbourhoods given by `pairs` (PCA of each neighbourhood).

    Reuses the clustering's pair list, so no second k-d tree query: with A the neighbourhood matrix
    (itself included), the sums A·p and A·(p pᵀ) give every neighbourhood's mean and covariance in
    two sparse products. Coordinates are centred on their mean first so that E[p pᵀ] − μ μᵀ loses
    no precision. Points with fewer than `min_neighbours` neighbours get NaN. Sign: towards the
    sensor origin. `graph`: the pairs' `neighbour_graph` if already built.
    """
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    if n == 0:
        return np.zeros((0, 3))
    q = p - p.mean(axis=0)
    adjacency = neighbour_graph(n, pairs) if graph is None else graph
    count = np.diff(adjacency.indptr).astype(np.float64)
    outer = (q[:, :, None] * q[:, None, :]).reshape(n, 9)
    sums = adjacency @ np.concatenate([q, outer], axis=1)
    mean = sums[:, :3] / count[:, None]
    cov = sums[:, 3:].reshape(n, 3, 3) / count[:, None, None] - mean[:, :, None] * mean[:, None, :]
    normals = smallest_eigenvectors(cov)
    flip = np.einsum("ij,ij->i", normals, p) > 0
    normals[flip] *= -1
    normals[count < min_neighbours + 1] = np.nan
    return normals


def estimate_normals_knn(points, k: int = 10) -> np.ndarray:
    """Unit surface normals from each point's `k` nearest neighbours (itself included), by PCA.

    Sign: towards the sensor origin. One k-d tree query and one batched 3×3 eigen-decomposition.
    """
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    if n == 0:
        return np.zeros((0, 3))
    k = min(k, n)
    _, nn = cKDTree(p).query(p, k=k)
    nb = p[nn.reshape(n, k)]
    d = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", d, d)
    normals = smallest_eigenvectors(cov)
    flip = np.einsum("ij,ij->i", normals, p) > 0
    normals[flip] *= -1
    if k < 3:
        normals[:] = np.nan
    return normals


def refine_clusters(points, labels: np.ndarray, pairs: np.ndarray, *, normals=None,
                    concave_angle_deg: float | None = 30.0, normal_angle_deg: float | None = None,
                    colors=None, color_threshold: float | None = None,
                    boundary_fraction: float = 0.08, min_points: int = 50,
                    min_fraction: float = 0.08, plane=None, ground_m: float = 0.02,
                    stack_m: float = 0.02) -> np.ndarray:
    """Split clusters of touching objects along surface-fold or colour discontinuities.

    An ε-edge inside a cluster is *discontinuous* when its ends differ by one of the enabled
    criteria below. A point is a *boundary* point when more than `boundary_fraction` of its edges
    are discontinuous. Removing the boundary points (rather than single edges, which leaves a few
    noisy bridges across every crease) splits touching objects into separate pieces; the boundary
    points and small pieces then rejoin the piece they touch. Only a cluster that falls into at
    least two large pieces is split.

    Args:
        points: shape (n_points, 3), the clustered points, camera frame (sensor at the origin).
        labels: their cluster labels from `euclidean_clusters` (-1 = noise).
        pairs: the ε-pairs the clusters were built from.
        normals: shape (n_points, 3) or None (`estimate_normals_knn`, towards the sensor). NaN
            normals never make an edge discontinuous.
        concave_angle_deg: an edge is discontinuous when its ends' normals differ by more than this
            angle *and* the surface folds inwards there, (n_i - n_j) · (p_i - p_j) < 0 (the
            convexity criterion of Stein et al.'s LCCP segmentation): where one object stands on
            or leans against another the surface folds inwards, while an object's own edges (a
            box's corners, a can's rim) fold outwards and stay joined. None: off.
        normal_angle_deg: discontinuous when the normals differ by more than this, either way.
        colors: uint8 shape (n_points, 3) or None, with `color_threshold`: discontinuous when the
            RGB distance of the ends exceeds it (0..441). Off by default: printed boxes have
            colour edges of their own.
        boundary_fraction: the share of a point's edges that must be discontinuous.
        min_points, min_fraction: a piece is large when it has at least `min_points` points and
            `min_fraction` of its cluster.
        plane: the table (a, b, c, d), positive side up, or None. With it, a piece counts as an
            object only if it stands on its own: its bottom (2nd percentile of height) within
            `ground_m` of the table (objects side by side), or at least at the top (98th
            percentile) of another such piece minus `stack_m` (a can standing on a tin).
            Anything else, such as the inner wall of a mug or a bowl (concave by nature, so it
            falls apart from the outer wall), rejoins its cluster.

    Returns:
        New labels, int64 shape (n_points,), renumbered by decreasing size (-1 stays noise).
    """
    labels = np.asarray(labels)
    n = len(labels)
    if n == 0 or len(pairs) == 0:
        return labels.copy()
    a, b = pairs[:, 0], pairs[:, 1]
    same = (labels[a] == labels[b]) & (labels[a] >= 0)
    cut = np.zeros(len(pairs), dtype=bool)
    if normals is not None and (concave_angle_deg is not None or normal_angle_deg is not None):
        nm = np.asarray(normals, dtype=np.float32)
        cos = np.einsum("ij,ij->i", nm[a], nm[b])      # NaN compares False below: never cut
        if normal_angle_deg is not None:
            cut |= np.abs(cos) < np.cos(np.radians(normal_angle_deg))
        if concave_angle_deg is not None:
            # the convexity test only for the few edges whose normals differ enough
            folded = np.flatnonzero(cos < np.cos(np.radians(concave_angle_deg)))
            p = np.asarray(points, dtype=np.float32)
            fa, fb = a[folded], b[folded]
            concave = np.einsum("ij,ij->i", nm[fa] - nm[fb], p[fa] - p[fb]) < 0
            cut[folded[concave]] = True
    if colors is not None and color_threshold is not None:
        c = np.asarray(colors, dtype=np.float32)
        cut |= np.sum((c[a] - c[b]) ** 2, axis=1) > np.float32(color_threshold) ** 2
    cut &= same
    if not cut.any():
        return labels.copy()
    degree = np.bincount(a[same], minlength=n) + np.bincount(b[same], minlength=n)
    n_cut = np.bincount(a[cut], minlength=n) + np.bincount(b[cut], minlength=n)
    boundary = n_cut > boundary_fraction * np.maximum(degree, 1)
    inner = same & ~boundary[a] & ~boundary[b]
    pieces = _components(n, pairs[inner])
    cluster_size = np.bincount(labels[labels >= 0], minlength=1)
    out = labels.copy()
    next_label = int(labels.max()) + 1
    for cl in np.unique(labels[a[cut]]):     # only clusters with a discontinuity
        members = np.flatnonzero(labels == cl)
        solid = ~boundary[members]
        ids, counts = np.unique(pieces[members[solid]], return_counts=True)
        big = ids[(counts >= min_points) & (counts >= min_fraction * cluster_size[cl])]
        if plane is not None and len(big) >= 2:
            big = _drop_dependent(np.asarray(points), members, solid, pieces, big, plane,
                                  ground_m, stack_m)
        if len(big) < 2:
            continue
        new = np.full(len(members), -1, dtype=np.int64)
        for k, piece in enumerate(big):
            new[solid & (pieces[members] == piece)] = next_label + k
        next_label += len(big)
        out[members] = _grow(members, new, [pairs[same & ~cut], pairs[same]], n)
    return _renumber(out)


def _drop_dependent(points: np.ndarray, members: np.ndarray, solid: np.ndarray, pieces: np.ndarray,
                    big: np.ndarray, plane, ground_m: float, stack_m: float) -> np.ndarray:
    """The large pieces that stand on their own (see `refine_clusters`), largest first."""
    p = points[members].astype(np.float64)
    height = p @ np.asarray(plane[:3], dtype=np.float64) + float(plane[3])
    of_piece = np.where(solid, pieces[members], -1)
    sizes = np.array([(of_piece == k).sum() for k in big])
    order = big[np.argsort(-sizes, kind="stable")]
    bottom = {k: np.percentile(height[of_piece == k], 2) for k in order}
    top = {k: np.percentile(height[of_piece == k], 98) for k in order}
    standing = [order[0]]
    changed = True
    while changed:     # a piece may rest on a piece that rests on the table
        changed = False
        for k in order:
            if k in standing:
                continue
            if bottom[k] <= ground_m or any(bottom[k] >= top[j] - stack_m for j in standing):
                standing.append(k)
                changed = True
    return np.asarray([k for k in order if k in standing])


def _grow(members: np.ndarray, new: np.ndarray, edge_sets: list[np.ndarray], n: int) -> np.ndarray:
    """Give unlabelled members the label of a labelled ε-neighbour, one ring per pass.

    `edge_sets` are tried in order: first the continuous edges (so a boundary point joins the
    piece it is smooth and alike with), then all of them. The members form one connected component
    of the last set, so every member is reached.
    """
    label = np.full(n, -1, dtype=np.int64)
    label[members] = new
    inside = np.zeros(n, dtype=bool)
    inside[members] = True
    for pairs in edge_sets:
        edges = pairs[inside[pairs[:, 0]] & inside[pairs[:, 1]]]
        edges = np.concatenate([edges, edges[:, ::-1]])
        while True:
            open_ = (label[edges[:, 0]] < 0) & (label[edges[:, 1]] >= 0)
            if not open_.any():
                break
            label[edges[open_, 0]] = label[edges[open_, 1]]
    return label[members]


def _renumber(labels: np.ndarray) -> np.ndarray:
    """Labels 0.. by decreasing cluster size, -1 kept."""
    out = np.full(len(labels), -1, dtype=np.int64)
    ok = labels >= 0
    if ok.any():
        _, inverse = np.unique(labels[ok], return_inverse=True)
        out[ok] = _relabel_by_size(inverse.reshape(-1), 1, None)
    return out
