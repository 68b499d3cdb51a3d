"""Filters and the RANSAC plane: PCL's published numbers, and brute-force properties."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ksyn_runtime.perception.filters import (
    crop_box,
    finite_indices,
    pass_through,
    radius_outlier_removal,
    statistical_outlier_removal,
    voxel_downsample,
)
from ksyn_runtime.perception.io import read_pcd
from ksyn_runtime.perception.plane import fit_plane, fit_plane_ransac, signed_distance

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def _points(name: str) -> np.ndarray:
    path = DATA / "pcl" / name
    if not path.is_file():
        pytest.skip(f"shared test data {path} is absent (a fresh clone has no ../shared)")
    return read_pcd(path)[0].points


# ---- PCL's published numbers (../shared/data/README.md) ----------------------------------------

def test_radius_outlier_removal_on_milk_carton_keeps_240801():
    """PCL: RadiusOutlierRemoval r = 0.02, MinNeighborsInRadius 14: 240801 kept, 606 removed."""
    pts = _points("milk_cartoon_all_small_clorox.pcd")
    kept = radius_outlier_removal(pts, 0.02, 14)
    assert len(kept) == 240801
    assert len(finite_indices(pts)) - len(kept) == 606


def test_radius_outlier_removal_on_bunny_keeps_307():
    """PCL: the same filter on bun0 keeps 307 of 397."""
    assert len(radius_outlier_removal(_points("bun0.pcd"), 0.02, 14)) == 307


def test_statistical_outlier_removal_on_bunny_keeps_352():
    """PCL: StatisticalOutlierRemoval meanK 50, StddevMulThresh 1.0 on bun0 keeps 352."""
    assert len(statistical_outlier_removal(_points("bun0.pcd"), 50, 1.0)) == 352


def test_voxel_grid_on_bunny_gives_103_then_14_and_100_after_pass_through():
    """PCL: VoxelGrid leaf 0.02 on bun0: 103 points; after z in [0.05, 0.1]: 14; outside it: 100."""
    pts = _points("bun0.pcd")
    assert len(voxel_downsample(pts, 0.02)[0]) == 103
    assert len(voxel_downsample(pts[pass_through(pts, "z", 0.05, 0.1)], 0.02)[0]) == 14
    assert len(voxel_downsample(pts[pass_through(pts, "z", 0.05, 0.1, negative=True)], 0.02)[0]) == 100


def test_pass_through_on_table_scene_mug_keeps_139897():
    """PCL: PassThrough z in [0, 1.5] on table_scene_mug keeps 139897 (NaN dropped)."""
    assert len(pass_through(_points("table_scene_mug_stereo_textured.pcd"), "z", 0.0, 1.5)) == 139897


def test_ransac_plane_on_sac_plane_test():
    """PCL: threshold 0.03: > 2000 inliers, (a/d, b/d, c/d) ~ (-0.8964, -0.5868, -1.208) +- 0.1."""
    fit = fit_plane_ransac(_points("sac_plane_test.pcd"), 0.03)
    a, b, c, d = fit.coefficients
    assert len(fit.inliers) > 2000
    np.testing.assert_allclose([a / d, b / d, c / d], [-0.8964, -0.5868, -1.208], atol=0.1)


@pytest.mark.parametrize("threshold", [0.01, 0.03])
def test_ransac_plane_on_table_scene_mug_matches_pcl_cylinder_tutorial(threshold):
    """PCL tutorial's table plane (-0.0162, 0.8377, 0.5459, -0.5288), up to sign, to 0.005.

    PCL fits normal-weighted RANSAC at 0.03; our least-squares refits on a 1 cm band reach the
    same plane from plain RANSAC.
    """
    pts = _points("table_scene_mug_stereo_textured.pcd")
    fit = fit_plane_ransac(pts[pass_through(pts, "z", 0.0, 1.5)], threshold, refit_threshold=0.01)
    expected = -np.array([-0.0162, 0.8377, 0.5459, -0.5288])   # our sign: camera side positive
    np.testing.assert_allclose(fit.coefficients, expected, atol=0.005)


# ---- properties against brute force ------------------------------------------------------------

clouds = arrays(np.float64, st.tuples(st.integers(2, 60), st.just(3)),
                elements=st.floats(-0.125, 0.125, allow_nan=False, width=32))


@settings(max_examples=40, deadline=None)
@given(clouds, st.floats(0.005, 0.08), st.integers(0, 5))
def test_radius_outlier_removal_equals_brute_force(pts, radius, min_neighbors):
    """Kept iff more than min_neighbors points (itself included) lie within radius."""
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    expected = np.flatnonzero((d <= radius).sum(axis=1) > min_neighbors)
    np.testing.assert_array_equal(radius_outlier_removal(pts, radius, min_neighbors), expected)


@settings(max_examples=40, deadline=None)
@given(clouds.filter(lambda p: len(p) >= 5), st.integers(1, 4), st.floats(0.0, 2.0))
def test_statistical_outlier_removal_equals_brute_force(pts, k, std_mul):
    """Mean distance to the k nearest others; kept when <= mean + std_mul * std (ddof=1)."""
    d = np.sort(np.linalg.norm(pts[:, None] - pts[None], axis=2), axis=1)[:, 1:k + 1].mean(axis=1)
    threshold = d.mean() + std_mul * d.std(ddof=1)
    got = set(statistical_outlier_removal(pts, k, std_mul).tolist())
    expected = set(np.flatnonzero(d <= threshold).tolist())
    ties = set(np.flatnonzero(np.isclose(d, threshold, rtol=1e-9, atol=1e-12)).tolist())
    assert got ^ expected <= ties      # only rounding at the threshold itself may differ


@settings(max_examples=40, deadline=None)
@given(clouds, st.floats(0.01, 0.1))
def test_voxel_centroids_are_the_means_of_their_leaves(pts, leaf):
    """Each output point is the mean of the input points mapped to it; every leaf is distinct."""
    cents, _, voxel_of = voxel_downsample(pts, leaf)
    assert len(cents) == len(np.unique(voxel_of))
    for v in range(len(cents)):
        np.testing.assert_allclose(cents[v], pts[voxel_of == v].mean(axis=0), atol=1e-12)
    ijk = np.floor(pts.astype(np.float32) * np.float32(1 / np.float32(leaf))).astype(int)
    assert len({tuple(r) for r in ijk}) == len(cents)


def test_voxel_colours_are_averaged():
    """Colours of one leaf are averaged and rounded."""
    pts = np.array([[0.001, 0.001, 0.001], [0.002, 0.002, 0.002], [0.5, 0.5, 0.5]])
    cols = np.array([[0, 10, 255], [3, 20, 255], [9, 9, 9]], np.uint8)
    _, out, _ = voxel_downsample(pts, 0.1, colors=cols)
    assert out.tolist() == [[2, 15, 255], [9, 9, 9]]


def test_pass_through_and_crop_drop_nan_and_are_inclusive():
    """Bounds are inclusive, NaN rows never pass, negative keeps the finite outside points."""
    pts = np.array([[0, 0, 0.5], [0, 0, 1.0], [0, 0, 1.5], [np.nan, 0, 1.0], [0, 0, 2.0]])
    assert pass_through(pts, "z", 0.5, 1.5).tolist() == [0, 1, 2]
    assert pass_through(pts, 2, 0.5, 1.5, negative=True).tolist() == [4]
    assert crop_box(pts, [-1, -1, 1.0], [1, 1, 2.0]).tolist() == [1, 2, 4]


@settings(max_examples=30, deadline=None)
@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.2, 1), st.floats(0.3, 2.0), st.integers(0, 2**31 - 1))
def test_ransac_recovers_a_noisy_plane_among_outliers(a, b, c, d, seed):
    """60 % inliers within 2 mm of a plane, 40 % uniform outliers: normal within 1 degree."""
    rng = np.random.default_rng(seed)
    n = np.array([a, b, c]) / np.linalg.norm([a, b, c])
    e1 = np.cross(n, [1, 0, 0] if abs(n[0]) < 0.9 else [0, 1, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    uv = rng.uniform(-1, 1, size=(1200, 2))
    on = (-d * n) + uv[:, :1] * e1 + uv[:, 1:] * e2 + rng.normal(0, 0.002, (1200, 1)) * n
    pts = np.concatenate([on, rng.uniform(-2, 2, size=(800, 3))])
    fit = fit_plane_ransac(pts, 0.01, rng=seed)
    cos = abs(fit.coefficients[:3] @ n)
    assert cos > np.cos(np.radians(1.0))
    assert fit.coefficients[3] >= 0
    assert np.abs(signed_distance(on, fit.coefficients)).max() < 0.02


def test_ransac_is_deterministic_for_a_seed_and_handles_degenerate_input():
    """Same seed, same plane; fewer than 3 points or all identical points: None."""
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-1, 1, (500, 2)), rng.normal(0, 0.001, 500)]
    f1, f2 = fit_plane_ransac(pts, 0.01, rng=5), fit_plane_ransac(pts, 0.01, rng=5)
    np.testing.assert_array_equal(f1.coefficients, f2.coefficients)
    assert fit_plane_ransac(pts[:2], 0.01) is None
    assert fit_plane_ransac(np.ones((10, 3)), 0.01) is None


def test_least_squares_plane_of_exact_points():
    """fit_plane returns the exact plane of exact points, unit normal, origin on the positive side."""
    pts = np.array([[0, 0, 1.0], [1, 0, 1.0], [0, 1, 1.0], [1, 1, 1.0]])
    np.testing.assert_allclose(fit_plane(pts), [0, 0, -1, 1], atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.0, 0.6))
def test_ransac_on_a_mask_equals_ransac_on_the_masked_rows(seed, nan_share):
    """`valid=mask` fits exactly what fitting `points[mask]` fits, with indices into `points`."""
    rng = np.random.default_rng(seed)
    pts = np.c_[rng.uniform(-1, 1, (3000, 2)), rng.normal(0, 0.003, 3000)].astype(np.float32)
    pts[:300, 2] += rng.uniform(0.02, 0.2, 300).astype(np.float32)        # things on the table
    mask = rng.uniform(size=3000) >= nan_share
    pts[~mask & (rng.uniform(size=3000) < 0.5)] = np.nan                  # invalid pixels
    rows = np.flatnonzero(mask)
    plain = fit_plane_ransac(pts[rows], 0.01, n_score=1000, n_refit=1500, rng=seed)
    with np.errstate(invalid="ignore"):
        masked = fit_plane_ransac(pts, 0.01, n_score=1000, n_refit=1500, rng=seed, valid=mask)
    np.testing.assert_array_equal(masked.coefficients, plain.coefficients)
    # the full-cloud distance pass may round a row's last float32 bit differently (BLAS blocks)
    d = signed_distance(pts[rows], plain.coefficients)
    np.testing.assert_allclose(masked.distance[rows], d, rtol=0, atol=1e-7)
    differ = np.setxor1d(masked.inliers, rows[plain.inliers])
    assert np.all(np.abs(np.abs(masked.distance[differ]) - 0.01) < 1e-7)
    assert np.all(mask[masked.inliers])


@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 400), st.just(3)), elements=st.floats(-1, 1)),
       st.floats(0.01, 0.5))
def test_voxel_grid_ranks_match_a_sort_of_the_leaf_keys(pts, leaf):
    """Centroids are the means of the points sharing a leaf, leaves in ascending key order."""
    cents, _, voxel_of = voxel_downsample(pts, leaf)
    ijk = np.floor(pts.astype(np.float32) * (np.float32(1) / np.float32(leaf))).astype(np.int64)
    _, expected = np.unique(ijk[:, ::-1], axis=0, return_inverse=True)     # z, then y, then x
    np.testing.assert_array_equal(voxel_of, expected.reshape(-1))
    for v in range(len(cents)):
        np.testing.assert_allclose(cents[v], pts[voxel_of == v].mean(axis=0), atol=1e-12)
