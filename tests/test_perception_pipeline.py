"""detect(): clustering, touching-object refinement, pose and Eq. 6, bad input, the backend."""

from __future__ import annotations

import numpy as np
import pytest
from _perception_synth import TABLE_Y, box_surface, scene
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.messages import Cloud
from ksyn_runtime.perception import (
    PipelineParams,
    cam2base_from_transforms,
    detect,
    euclidean_clusters,
    oriented_extent,
    smallest_eigenvectors,
    transform_from_spec,
)
from ksyn_runtime.perception.backend import KsynPerception

BOX_A = ((-0.15, 0.80), (0.08, 0.12, 0.06))
BOX_B = ((0.12, 0.85), (0.16, 0.06, 0.12))
BOX_ON_B = ((0.12, 0.85), (0.05, 0.10, 0.05))


def _three_boxes(seed: int = 0):
    objects = [box_surface(*BOX_A), box_surface(*BOX_B), box_surface(*BOX_ON_B, base_height=0.06)]
    return scene(objects, seed=seed)


def _composition(det, truth) -> dict[int, int]:
    ids, counts = np.unique(truth[det.indices], return_counts=True)
    return dict(zip(ids.tolist(), counts.tolist(), strict=True))


def test_detect_finds_each_box_with_indices_into_the_input():
    """Three boxes (one standing on another) -> three detections, each made of one box's points."""
    cloud, truth = _three_boxes()
    result = detect(cloud)
    assert result.reason == ""
    np.testing.assert_allclose(result.plane, [0, -1, 0, TABLE_Y], atol=2e-3)
    assert len(result.detections) == 3
    owners = []
    for det in result.detections:
        comp = _composition(det, truth)
        owner = max(comp, key=comp.get)
        assert comp[owner] / det.n_points > 0.95
        assert det.n_points == len(det.indices) and np.all(np.diff(det.indices) > 0)
        assert det.label == "unknown" and det.score == 1.0
        owners.append(owner)
    assert sorted(owners) == [0, 1, 2]


def test_refinement_is_what_separates_the_stacked_boxes():
    """Plain Euclidean clustering merges the box standing on the other; the refinement splits it."""
    cloud, truth = _three_boxes()
    plain = detect(cloud, params=PipelineParams(refine=False))
    assert len(plain.detections) == 2
    merged = max(plain.detections, key=lambda d: d.n_points)
    assert {1, 2} <= set(_composition(merged, truth))


def test_colour_refinement_splits_touching_boxes_of_equal_height():
    """Two equal boxes 1.5 cm apart (< ε) make no fold; their colours (red, green) tell them apart."""
    left = box_surface((-0.0575, 0.8), (0.1, 0.08, 0.08))
    right = box_surface((0.0575, 0.8), (0.1, 0.08, 0.08))
    cloud, truth = scene([left, right], seed=8)
    assert len(detect(cloud).detections) == 1
    split = detect(cloud, params=PipelineParams(refine_color_threshold=60.0))
    assert len(split.detections) == 2
    for det in split.detections:
        comp = _composition(det, truth)
        assert max(comp.values()) / det.n_points > 0.98


def test_refinement_leaves_single_boxes_alone():
    """Lone boxes of several sizes stay one detection each (their own edges fold outwards)."""
    objects = [box_surface((-0.2, 0.75), (0.06, 0.20, 0.06)), box_surface((0.0, 0.9), (0.2, 0.05, 0.1)),
               box_surface((0.2, 0.7), (0.05, 0.05, 0.05))]
    cloud, truth = scene(objects, seed=4)
    result = detect(cloud)
    assert len(result.detections) == 3


def test_extent_and_centroid_of_a_box_in_camera_frame():
    """A lone box: extent ~ its sides (largest horizontal first, then height), centroid on its faces."""
    (cx, cz), (sx, sh, sz) = BOX_B
    cloud, truth = scene([box_surface(*BOX_B)], seed=1)
    det = detect(cloud, params=PipelineParams(min_height_m=0.01)).detections[0]
    # min_height_m drops the lowest centimetre of the sides, so the height is 1 cm short
    np.testing.assert_allclose(det.extent_camera, [sx, sz, sh - 0.01], atol=0.006)
    np.testing.assert_allclose(det.axes_camera[:, 2], [0, -1, 0], atol=0.01)
    assert abs(det.centroid_camera[0] - cx) < 0.03 and det.centroid_camera[1] < TABLE_Y


def test_automatic_min_height_keeps_a_one_centimetre_object_on_a_quiet_table():
    """With 1 mm sensor noise the height cut is ~6 mm, so a 1 cm thin box (a phone) is still found."""
    phone = box_surface((0.0, 0.8), (0.15, 0.01, 0.075))
    cloud, truth = scene([phone], seed=6)
    result = detect(cloud)
    assert len(result.detections) == 1
    assert np.mean(truth[result.detections[0].indices] == 0) > 0.95
    assert detect(cloud, params=PipelineParams(min_height_m=0.012)).detections == []


def test_eq6_base_frame_pose():
    """P_o^b = T_m^b T_c^m P_o^c: centroid and axes in the base frame follow the chain."""
    cloud, _ = scene([box_surface(*BOX_A)], seed=2)
    transforms = {"cam2marker": {"xyz": [0.1, 0.2, 0.3], "rpy": [0.3, -0.2, 1.0]},
                  "marker2base": {"xyz": [0.5, 0.0, 0.0], "quaternion": [np.cos(0.25), 0, 0, np.sin(0.25)]}}
    det = detect(cloud, transforms=transforms).detections[0]
    T = cam2base_from_transforms(transforms)
    np.testing.assert_allclose(det.centroid_base, T[:3, :3] @ det.centroid_camera + T[:3, 3], atol=1e-12)
    np.testing.assert_allclose(det.axes_base, T[:3, :3] @ det.axes_camera, atol=1e-12)
    np.testing.assert_allclose(det.extent_base, det.extent_camera)
    assert detect(cloud).detections[0].centroid_base is None


def test_rpy_and_quaternion_forms_agree():
    """{xyz, rpy} (R = Rz Ry Rx) and {xyz, quaternion (w, x, y, z)} give the same transform."""
    yaw = 0.7
    a = transform_from_spec({"xyz": [1, 2, 3], "rpy": [0, 0, yaw]})
    b = transform_from_spec({"xyz": [1, 2, 3], "quaternion": [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]})
    np.testing.assert_allclose(a, b, atol=1e-12)
    np.testing.assert_allclose(transform_from_spec(a.tolist()), a)
    roll = transform_from_spec({"rpy": [np.pi / 2, 0, 0]})
    np.testing.assert_allclose(roll[:3, :3] @ [0, 1, 0], [0, 0, 1], atol=1e-12)


def test_sim_cell_transforms_equal_the_scene_camera_pose():
    """The sim cell's cam2marker/marker2base chain is the camera pose the sim scenes render from."""
    expected = np.array([[0, 0.70710678, -0.70710678, 1.0], [1, 0, 0, 0], [0, -0.70710678, -0.70710678, 0.55],
                         [0, 0, 0, 1]])
    T = cam2base_from_transforms({"cam2marker": {"xyz": [0.55, 0.0, 0.55], "rpy": [-2.35619449, 0.0, 1.57079633]},
                                  "marker2base": {"xyz": [0.45, 0.0, 0.0], "rpy": [0.0, 0.0, 0.0]}})
    np.testing.assert_allclose(T, expected, atol=1e-6)


@pytest.mark.parametrize("spec, match", [
    ({"xyz": [1, 2]}, "xyz must be 3 finite numbers"),
    ({"xyz": [0, 0, 0], "rpy": [0, 0, 0], "quaternion": [1, 0, 0, 0]}, "rpy or quaternion, not both"),
    ({"translation": [0, 0, 0]}, "unknown key"),
    ([[1, 0, 0], [0, 1, 0]], "4x4 matrix"),
    (np.diag([1.0, 1.0, -1.0, 1.0]).tolist(), "not a rotation"),
])
def test_bad_transforms_are_user_errors(spec, match):
    """A malformed transform names itself and the problem."""
    with pytest.raises(UserInputError, match=match):
        transform_from_spec(spec, "transforms.cam2marker")


@pytest.mark.parametrize("cloud, reason", [
    (Cloud(points=np.zeros((0, 3), np.float32)), "empty cloud"),
    (Cloud(points=np.full((100, 3), np.nan, np.float32)), "no valid points"),
    (Cloud(points=np.random.default_rng(0).uniform(-1, 1, (3000, 3)).astype(np.float32)), "no table plane"),
])
def test_bad_input_gives_an_empty_result_with_a_reason(cloud, reason):
    """Empty, all-NaN and plane-less clouds never raise: no detections and a reason."""
    result = detect(cloud)
    assert result.detections == [] and reason in result.reason
    assert "total" in result.timing_ms


def test_specks_with_few_points_are_not_objects():
    """A cluster with fewer input points than min_cluster_points is dropped."""
    speck = box_surface((0.2, 0.7), (0.02, 0.02, 0.02), step=0.004)
    cloud, _ = scene([box_surface(*BOX_A), speck], seed=9)
    assert len(detect(cloud, params=PipelineParams(min_cluster_points=10)).detections) == 2
    assert len(detect(cloud, params=PipelineParams(min_cluster_points=len(speck) + 1)).detections) == 1


def test_an_empty_table_has_no_clusters_but_a_plane():
    """Only the table: the plane is found, no clusters, and the reason says so."""
    cloud, _ = scene([], seed=3)
    result = detect(cloud)
    assert result.detections == [] and "no clusters" in result.reason
    np.testing.assert_allclose(result.plane, [0, -1, 0, TABLE_Y], atol=2e-3)


class _FakeClassifier:
    """Labels clusters by size: the biggest is 'box', others 'cube'; scores fall with the rank."""

    def predict(self, features):
        assert features.ndim == 2
        heights = features[:, 0]
        order = np.argsort(-heights)
        out = [None] * len(features)
        for rank, i in enumerate(order):
            out[i] = ("box" if rank == 0 else "cube", 0.9 - 0.1 * rank, {"box": 0.5, "cube": 0.5})
        return out


def test_classifier_labels_sort_and_filter_detections():
    """Detections come best score first; a label keeps only that label's detections."""
    cloud, _ = _three_boxes()
    result = detect(cloud, classifier=_FakeClassifier())
    scores = [d.score for d in result.detections]
    assert scores == sorted(scores, reverse=True) and result.detections[0].label == "box"
    assert {"features", "classify"} <= set(result.timing_ms)
    only = detect(cloud, "cube", classifier=_FakeClassifier())
    assert [d.label for d in only.detections] == ["cube", "cube"]
    none = detect(cloud, "lemon", classifier=_FakeClassifier())
    assert none.detections == [] and "lemon" in none.reason


@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 40), st.just(3)), elements=st.floats(0, 1)),
       st.floats(0.05, 0.4), st.integers(1, 5))
def test_euclidean_clusters_are_the_connected_components_of_the_eps_graph(pts, eps, min_points):
    """Same partition as a brute-force flood fill; small clusters are -1; 0 is the largest."""
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2) <= eps
    comp = -np.ones(len(pts), int)
    for s in range(len(pts)):
        if comp[s] < 0:
            stack, comp[s] = [s], s
            while stack:
                i = stack.pop()
                for j in np.flatnonzero(d[i] & (comp < 0)):
                    comp[j] = s
                    stack.append(j)
    labels = euclidean_clusters(pts, eps, min_points)
    sizes = np.bincount(comp, minlength=len(pts))
    for i in range(len(pts)):
        same = labels == labels[i]
        if sizes[comp[i]] < min_points:
            assert labels[i] == -1
        else:
            np.testing.assert_array_equal(same, comp == comp[i])
    if (labels >= 0).any():
        counts = np.bincount(labels[labels >= 0])
        assert np.all(np.diff(counts) <= 0)


@settings(max_examples=30, deadline=None)
@given(st.floats(0, 2 * np.pi), st.floats(0.02, 0.3), st.floats(0.01, 0.3), st.integers(0, 1000))
def test_oriented_extent_of_a_yawed_box_is_its_size(yaw, length, width, seed):
    """Points filling a box rotated about the up axis: extent = (longer, shorter, height)."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-0.5, 0.5, (3000, 3)) * [length, width, 0.1]
    corners = np.array([[x, y, 0] for x in (-0.5, 0.5) for y in (-0.5, 0.5)]) * [length, width, 0]
    pts = np.concatenate([pts, corners])
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    extent, axes = oriented_extent(pts @ R.T, up=[0, 0, 1])
    np.testing.assert_allclose(extent, [max(length, width), min(length, width), 0.1], atol=0.004)
    np.testing.assert_allclose(axes.T @ axes, np.eye(3), atol=1e-9)
    assert np.linalg.det(axes) > 0


@settings(max_examples=30, deadline=None)
@given(arrays(np.float64, (20, 3, 3), elements=st.floats(-3, 3)))
def test_closed_form_normals_match_eigh(a):
    """The closed-form smallest eigenvector equals eigh's, wherever that eigenvalue is simple."""
    cov = a @ a.transpose(0, 2, 1)
    w, v = np.linalg.eigh(cov)
    got = smallest_eigenvectors(cov)
    simple = (w[:, 1] - w[:, 0]) > 1e-6 * np.maximum(w[:, 2], 1e-9)
    simple &= w[:, 2] > 1e-9
    cos = np.abs(np.einsum("ij,ij->i", got[simple], v[simple, :, 0]))
    np.testing.assert_allclose(cos, 1.0, atol=1e-5)


def test_backend_uses_cell_transforms_and_checks_its_parameters():
    """The 'ksyn' backend reads the cell's transforms, takes pipeline params, rejects unknown ones."""
    cell = {"transforms": {"cam2marker": np.eye(4), "marker2base": np.eye(4), "cam2base": np.eye(4) * 2}}
    backend = KsynPerception(model="none", voxel_m=0.004, cell=cell, clock=None)
    np.testing.assert_array_equal(backend.cam2base, np.eye(4))
    assert backend.params.voxel_m == 0.004
    cloud, _ = scene([box_surface(*BOX_A)], seed=5)
    backend.connect()
    result = backend.detect(cloud)
    assert len(result.detections) == 1 and result.detections[0].centroid_base is not None
    backend.disconnect()
    with pytest.raises(UserInputError, match="unknown parameter"):
        KsynPerception(model="none", voxel=0.01)
    with pytest.raises(UserInputError, match="voxel_m must be a positive number"):
        KsynPerception(model="none", pipeline={"voxel_m": -1})


@settings(max_examples=40, deadline=None)
@given(arrays(np.float32, st.tuples(st.integers(0, 300), st.just(3)),
              elements=st.one_of(st.floats(-2, 2, width=32), st.just(np.nan), st.just(np.inf))),
       st.booleans())
def test_detect_never_raises_on_arbitrary_points(pts, with_colors):
    """Random points, NaN and inf included, with or without colours: a result, never an exception."""
    colors = np.zeros((len(pts), 3), np.uint8) if with_colors else None
    result = detect(Cloud(points=pts, colors=colors))
    assert isinstance(result.detections, list) and "total" in result.timing_ms
    if not result.detections:
        assert result.reason


def test_rendered_bench_frame_gives_its_five_objects():
    """On the sim camera's 640x480 bench frame each of the 5 objects is one detection (IoU > 0.8)."""
    camera = pytest.importorskip("ksyn_sim.camera", reason="the sim plugin renders the bench frame")
    cloud, labels = camera.render_labelled("bench_5_objects", seed=0)
    result = detect(cloud)
    assert len(result.detections) == 5
    for det in result.detections:
        ids, counts = np.unique(labels[det.indices], return_counts=True)
        obj = ids[np.argmax(counts)]
        assert obj >= 1
        truth = np.flatnonzero(labels == obj)
        inter = np.intersect1d(truth, det.indices).size
        assert inter / (truth.size + det.indices.size - inter) > 0.8


def test_public_api_resolves_every_name():
    """Every name in ksyn_runtime.perception.__all__ imports (the package exports lazily)."""
    import ksyn_runtime.perception as perception

    for name in perception.__all__:
        assert getattr(perception, name) is not None
    with pytest.raises(AttributeError):
        perception.no_such_name  # noqa: B018


def test_min_object_height_follows_table_noise():
    """Six robust sigmas of the table heights, clipped to 4..15 mm; a fixed min_height_m wins."""
    from ksyn_runtime.perception import min_object_height

    rng = np.random.default_rng(0)
    assert min_object_height(rng.normal(0, 0.0015, 20000)) == pytest.approx(0.009, abs=3e-4)
    assert min_object_height(rng.normal(0, 0.0001, 20000)) == 0.004
    assert min_object_height(rng.normal(0, 0.01, 20000)) == 0.015
    assert min_object_height(np.zeros(10), PipelineParams(min_height_m=0.02)) == 0.02


@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 120), st.just(3)), elements=st.floats(0, 0.2)))
def test_neighbour_graph_is_the_symmetric_eps_graph_with_self_loops(pts):
    """Row i of the CSR graph lists, sorted, i itself and every point within ε of it."""
    from ksyn_runtime.perception.clustering import neighbour_graph, neighbour_pairs

    graph = neighbour_graph(len(pts), neighbour_pairs(pts, 0.05))
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    for i in range(len(pts)):
        row = graph.indices[graph.indptr[i]:graph.indptr[i + 1]]
        np.testing.assert_array_equal(row, np.flatnonzero(d[i] <= 0.05))


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, st.integers(1, 200), elements=st.floats(-0.003, 0.003)))
def test_min_object_height_uses_the_median_bit_for_bit(heights):
    """Six robust σ (1.4826 MAD by np.median) of the table heights, clipped to [4, 15] mm."""
    from ksyn_runtime.perception.pipeline import min_object_height

    sigma = 1.4826 * float(np.median(np.abs(heights - np.median(heights))))
    assert min_object_height(heights) == float(np.clip(6.0 * sigma, 0.004, 0.015))
