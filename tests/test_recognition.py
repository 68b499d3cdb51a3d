"""Recognition: yaw-invariant features, the pickle-free SVM file, accuracy on fresh renders."""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ksyn_sim.recognition import (
    default_model_path,
    ensure_default_model,
    make_dataset,
    render_instance,
    render_segments,
    table_plane_camera,
)
from ksyn_sim.scene import DEFAULT_CAM2BASE

from ksyn_runtime.errors import ModelFileError
from ksyn_runtime.perception.classifier import UNKNOWN, Classifier
from ksyn_runtime.perception.features import FEATURE_BLOCKS, N_FEATURES, compute_features, rgb_to_hsv
from ksyn_runtime.perception.recognition import evaluate, train


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


@pytest.fixture(scope="module")
def small_model():
    """A model on 24 objects x 4 orientations, ground-truth segments (fast), and its training data."""
    return train(n_orientations=4, seed=5, segmentation="ground-truth")


def test_feature_vector_layout():
    pts, cols, plane = render_instance("coke_can", 0.45, 0.0, 0.3, seed=1)
    f = compute_features(pts, cols, plane)
    assert f.shape == (N_FEATURES,) == (sum(n for _, n in FEATURE_BLOCKS),)
    assert np.isfinite(f).all()
    extent = f[:3]
    assert extent[0] >= extent[1] >= extent[2]
    assert 0.10 < extent[0] < 0.13          # the can is 122 mm tall
    height = f[3 + 12 + 12]                  # the height after the radial and height histograms
    assert height == pytest.approx(0.122 - 0.004, abs=0.01)


@settings(max_examples=40, deadline=None)
@given(yaw=st.floats(0.0, 2 * np.pi), seed=st.integers(0, 10_000))
def test_features_invariant_to_yaw_about_the_table_normal(yaw, seed):
    rng = np.random.default_rng(seed)
    plane = table_plane_camera(DEFAULT_CAM2BASE, 0.0)
    n = plane[:3]
    # an irregular blob above the table, camera frame
    base = rng.normal(size=(300, 3)) * [0.03, 0.01, 0.02] + [0.0, 0.05, 0.75]
    cols = rng.integers(0, 256, size=(300, 3)).astype(np.uint8)
    centroid = base.mean(axis=0)
    turned = (base - centroid) @ _rotation(n, yaw).T + centroid
    np.testing.assert_allclose(compute_features(turned, cols, plane), compute_features(base, cols, plane),
                               atol=1e-9)


def test_rendered_features_close_across_yaws_of_a_round_object():
    plane_feats = [compute_features(*render_instance("coke_can", 0.45, 0.0, yaw, seed=s))
                   for s, yaw in enumerate((0.0, 1.3, 2.9))]
    other = compute_features(*render_instance("cream", 0.45, 0.0, 0.0, seed=9))
    same = max(np.linalg.norm(a - b) for a in plane_feats for b in plane_feats)
    assert same < 0.5 * np.linalg.norm(plane_feats[0] - other)


def test_features_ignore_nan_and_missing_colour():
    pts, cols, plane = render_instance("lemon", 0.4, 0.1, 0.0, seed=2)
    f = compute_features(pts, cols, plane)
    with_nan = np.vstack([pts, np.full((5, 3), np.nan)])
    np.testing.assert_allclose(compute_features(with_nan, np.vstack([cols, np.zeros((5, 3), np.uint8)]), plane), f)
    g = compute_features(pts, None, plane)
    np.testing.assert_allclose(g[:27 + 10], f[:27 + 10])
    assert not g[27 + 10:].any()
    assert not compute_features(np.zeros((0, 3)), None).any()


def test_hsv_of_primaries():
    h, s, v = rgb_to_hsv(np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 0.5], [0.5, 0.5, 0.5]]))
    np.testing.assert_allclose(h[:3], [0.0, 1 / 3, 2 / 3])
    np.testing.assert_allclose(s, [1, 1, 1, 0])
    np.testing.assert_allclose(v, [1, 1, 0.5, 0.5])


def test_round_trip_without_pickle_equals_sklearn(small_model, tmp_path):
    clf, data = small_model
    path = clf.save(tmp_path / "m.npz")
    with zipfile.ZipFile(path) as z:            # only plain numeric arrays and JSON bytes inside
        for name in z.namelist():
            arr = np.load(io.BytesIO(z.read(name)), allow_pickle=False)
            assert arr.dtype.kind in "fiu", name
    loaded = Classifier.load(path)
    assert loaded.classes == clf.classes and loaded.unknown_threshold == clf.unknown_threshold
    fresh = make_dataset(["bulb", "lemon", "spray", "mouse"], 2, seed=77).X
    X = np.vstack([data.X[:20], fresh, fresh + np.random.default_rng(0).normal(scale=0.05, size=fresh.shape)])
    scaler, svc = clf.sklearn_model
    Z = scaler.transform(X)
    np.testing.assert_allclose(loaded.decision_function(X), svc.decision_function(Z), atol=1e-10)
    svc.decision_function_shape = "ovo"
    ovo = svc.decision_function(Z)
    svc.decision_function_shape = "ovr"
    np.testing.assert_allclose(loaded.decision_function_ovo(X), ovo, atol=1e-10)
    np.testing.assert_allclose(loaded.predict_proba(X), clf.predict_proba(X), atol=0)
    # probabilities: softmax of the worst duel per class, by hand from scikit-learn's numbers
    k = len(clf.classes)
    D = np.zeros((len(X), k, k))
    iu = np.triu_indices(k, 1)
    D[:, iu[0], iu[1]], D[:, iu[1], iu[0]] = ovo, -ovo
    D[:, np.arange(k), np.arange(k)] = np.inf
    m = D.min(axis=2) / clf.temperature
    expected = np.exp(m - m.max(axis=1, keepdims=True))
    np.testing.assert_allclose(loaded.predict_proba(X), expected / expected.sum(axis=1, keepdims=True), atol=1e-12)
    assert [p[0] for p in loaded.predict(X)] == [p[0] for p in clf.predict(X)]
    assert list(svc.predict(Z)) == [clf.classes[i] for i in loaded.predict_proba(X).argmax(1)]
    label, score, probs = loaded.predict(X[0])[0]
    assert set(probs) == set(clf.classes) and sum(probs.values()) == pytest.approx(1.0)
    assert score == max(probs.values())


def test_unknown_below_threshold_and_for_novel_objects(small_model):
    clf, data = small_model
    strict = Classifier(clf.arrays, {**clf.meta, "unknown_threshold": 1.01})
    assert {p[0] for p in strict.predict(data.X[:5])} == {UNKNOWN}
    assert clf.novelty(data.X).max() <= 1.0 + 1e-9      # every training instance is within its class
    # far from every class: a feature vector that no object on the table has
    outlier = data.X[0] + 50 * clf.arrays["scale"]
    assert clf.novelty(outlier)[0] > clf.novelty_limit
    assert clf.predict(outlier)[0][0] == UNKNOWN


class _Boom:
    def __reduce__(self):
        import os

        return (os.system, ("touch /tmp/ksyn_pickle_ran",))


def test_refuses_corrupt_and_hostile_files(small_model, tmp_path):
    clf, _ = small_model
    good = clf.to_bytes()
    cases = {"garbage.npz": b"not a model at all", "truncated.npz": good[: len(good) // 2], "empty.npz": b""}
    for name, blob in cases.items():
        (tmp_path / name).write_bytes(blob)
    arrays = {k: v for k, v in np.load(io.BytesIO(good)).items()}
    np.savez(tmp_path / "shape.npz", **{**arrays, "dual_coef": arrays["dual_coef"][:, :3]})
    meta = json.loads(arrays["metadata"].tobytes())
    np.savez(tmp_path / "format.npz", **{**arrays, "metadata": np.frombuffer(
        json.dumps({**meta, "format": "other"}).encode(), np.uint8)})
    np.savez(tmp_path / "nan.npz", **{**arrays, "mean": arrays["mean"] * np.nan})
    np.savez(tmp_path / "pickle.npz", **{**arrays, "mean": np.array([_Boom()], dtype=object)})
    import os
    if os.path.exists("/tmp/ksyn_pickle_ran"):
        os.remove("/tmp/ksyn_pickle_ran")
    expected = {"garbage.npz": "not an .npz archive", "truncated.npz": "damaged .npz",
                "empty.npz": "not an .npz archive", "shape.npz": "array 'dual_coef' has shape",
                "format.npz": "format 'other'", "nan.npz": "NaN", "pickle.npz": "pickled Python objects, which ksyn never loads",
                "missing.npz": "no such perception model file"}
    for name, message in expected.items():
        with pytest.raises(ModelFileError, match=message) as info:
            Classifier.load(tmp_path / name)
        assert info.value.path == str(tmp_path / name)
    assert not os.path.exists("/tmp/ksyn_pickle_ran")


def test_accuracy_on_fresh_renders(small_model):
    clf, _ = small_model
    result = evaluate(clf, n_orientations=2, seed=4242, segmentation="ground-truth")
    assert result["n"] == 48
    assert result["accuracy"] >= 0.9, result["mistakes"]
    M = np.asarray(result["confusion"])
    np.testing.assert_allclose(M.sum(axis=1), 1.0)
    assert np.trace(M[:, :-1]) / len(M) == pytest.approx(result["accuracy"])


def test_default_model_is_trained_once_into_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("KSYN_CACHE_DIR", str(tmp_path))
    import ksyn_sim.recognition as recognition

    calls = []
    real = recognition.make_dataset

    def quick(objects, n_orientations, seed, progress, segmentation, **kw):
        calls.append(n_orientations)
        return real(objects, 2, seed, progress, "ground-truth", **kw)
    monkeypatch.setattr(recognition, "make_dataset", quick)
    path = ensure_default_model()
    assert path == default_model_path() and path.parent == tmp_path and path.is_file()
    assert ensure_default_model() == path and len(calls) == 1
    path.write_bytes(b"broken")
    messages = []
    assert ensure_default_model(progress=messages.append) == path and len(calls) == 2
    assert "unreadable" in messages[0]


def test_cli_train_and_eval(tmp_path, capsys):
    from ksyn_runtime.cli import main

    out = tmp_path / "model.npz"
    assert main(["train", "perception", "--out", str(out), "--orientations", "2", "--quiet",
                 "--segmentation", "ground-truth"]) == 0
    assert "trained on 48 instances of 24 objects" in capsys.readouterr().out
    png = tmp_path / "confusion.png"
    assert main(["eval", "perception", str(out), "--orientations", "1", "--json", "--plot", str(png),
                 "--segmentation", "ground-truth"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["n"] == 24 and 0.0 <= result["accuracy"] <= 1.0 and len(result["confusion"]) == 24
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["eval", "perception", str(tmp_path / "nope.npz")]) == 2
    assert "nope.npz: no such perception model file" in capsys.readouterr().err
    assert main(["train", "perception", "--out", str(out), "--orientations", "1"]) == 2      # argparse's check
    assert "expected an integer >= 2, got 1" in capsys.readouterr().err


def test_pipeline_segment_matches_the_object():
    segs = render_segments("coke_can", 0.45, 0.05, 0.0, seed=3, pipeline=True)
    gt_pts, _, gt_plane = segs["ground-truth"]
    pts, cols, plane = segs["pipeline"]
    assert abs(len(pts) - len(gt_pts)) < 0.1 * len(gt_pts)
    np.testing.assert_allclose(pts.mean(axis=0), gt_pts.mean(axis=0), atol=0.005)
    assert np.degrees(np.arccos(min(1.0, abs(plane[:3] @ gt_plane[:3])))) < 1.0
    assert (cols[:, 0] > 2 * cols[:, 1]).mean() > 0.9     # the red can


def test_detect_finds_each_task_target_in_its_scene(small_model):
    from ksyn_sim.camera import render_scene

    from ksyn_runtime.perception.pipeline import detect

    clf, _ = small_model
    for scene, target in (("mount_bulb", "bulb"), ("squeeze_lemon", "lemon"), ("spray_cleanser", "spray")):
        labels = [d.label for d in detect(render_scene(scene, seed=2), classifier=clf).detections]
        assert labels.count(target) == 1, (scene, labels)
    labels = {d.label for d in detect(render_scene("empty_table", seed=2), classifier=clf).detections}
    assert labels == {"cube", "mouse", "eraser"}


@settings(max_examples=30, deadline=None)
@given(n_support=st.lists(st.integers(0, 4), min_size=3, max_size=6), seed=st.integers(0, 1000))
def test_vectorised_decision_equals_libsvm_loop(n_support, seed):
    if sum(n_support) == 0:
        n_support[0] = 1
    rng = np.random.default_rng(seed)
    k, F, n_sv = len(n_support), 4, sum(n_support)
    arrays = {"mean": rng.normal(size=F), "scale": rng.uniform(0.5, 2, F),
              "support_vectors": rng.normal(size=(n_sv, F)), "dual_coef": rng.normal(size=(k - 1, n_sv)),
              "intercept": rng.normal(size=k * (k - 1) // 2), "n_support": np.array(n_support),
              "train_features": rng.normal(size=(k, F)), "train_labels": np.arange(k), "class_radius": np.ones(k)}
    clf = Classifier(arrays, {"classes": [f"c{i}" for i in range(k)], "gamma": 0.3, "temperature": 1.0})
    X = rng.normal(size=(3, F))
    Z = (X - arrays["mean"]) / arrays["scale"]
    K = np.exp(-0.3 * ((Z[:, None, :] - arrays["support_vectors"][None]) ** 2).sum(-1))
    start = np.concatenate([[0], np.cumsum(n_support)])
    expected, p = [], 0
    for i in range(k):
        for j in range(i + 1, k):
            si, sj = slice(start[i], start[i + 1]), slice(start[j], start[j + 1])
            expected.append(K[:, si] @ arrays["dual_coef"][j - 1, si] + K[:, sj] @ arrays["dual_coef"][i, sj]
                            + arrays["intercept"][p])
            p += 1
    np.testing.assert_allclose(clf.decision_function_ovo(X), np.stack(expected, axis=1), atol=1e-12)
    np.testing.assert_allclose(clf.predict_proba(X).sum(axis=1), 1.0)


def test_random_viewpoints_stay_in_their_ranges():
    from ksyn_sim import recognition as training

    rng = np.random.default_rng(1)
    for _ in range(50):
        T = training.random_cam2base(rng)
        R = T[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        view = R[:, 2]                                    # optical axis, base frame
        elevation = np.degrees(np.arcsin(-view[2]))
        assert training.ELEVATION_DEG[0] - 1e-9 <= elevation <= training.ELEVATION_DEG[1] + 1e-9
        t = -T[2, 3] / view[2]                            # where the axis meets the table plane
        hit = T[:3, 3] + t * view
        assert np.all(np.abs(hit[:2] - training.TABLE_CENTRE_M) <= training.LOOK_AT_JITTER_M + 1e-9)
        assert training.DISTANCE_M[0] - 1e-9 <= t <= training.DISTANCE_M[1] + 1e-9
        assert R[2, 0] == pytest.approx(0.0, abs=1e-12)   # no roll: image x stays horizontal
