"""SynergyModel: grasp and manipulation plans, finger-group priorities, pickle-free files."""

import io
import json
import zipfile

import numpy as np
import pytest
from ksyn_inspire.spec import SPEC as hm

from ksyn_runtime.errors import ModelFileError, UserInputError
from ksyn_runtime.messages import SynergyTrajectory
from ksyn_runtime.synergy import GMR, Primitive, SynergyModel, SynergySubspace


def _model() -> SynergyModel:
    rng = np.random.default_rng(0)
    w = rng.uniform(0, 1, 200)
    closing = np.array([1.2, 1.1, 1.0, 0.9, 0.6, 0.3])
    # postures of the INSPIRE spec: closing lowers the angles from the open posture
    Q = hm.open_posture_rad - np.outer(w, closing) + np.outer(rng.normal(size=200), [0, 0, 0.3, 0.4, -0.3, 0.2]) * 0.3
    sub = SynergySubspace.fit(Q + 0.01 * rng.normal(size=Q.shape), 2, joint_names=hm.joint_names)
    t = np.linspace(0, 2, 80)
    e = np.c_[np.linspace(-0.5, 0.8, 80), 0.1 * np.sin(2 * t)]
    g = GMR.fit(np.tile(t, 4), np.tile(e, (4, 1)) + 0.02 * rng.normal(size=(320, 2)), 5)
    m, c = g.predict(t)
    prims = [Primitive(name="tripod", kind="grasp", t=t, mean=m, cov=c),
             Primitive(name="power", kind="grasp", t=t, mean=m * 1.2, cov=c),
             Primitive(name="rotation", kind="manipulation", t=t, mean=m[::-1].copy(), cov=c)]
    return SynergyModel(sub, prims, hand="inspire", objects=["lemon", "bulb"], geometry=hm.geometry())


@pytest.fixture(scope="module")
def model() -> SynergyModel:
    return _model()


def test_plan_grasp_with_end_point(model):
    """The plan ends at the object's end point; θ = mean Êᵀ + θ0; times run 0..duration."""
    tr = model.plan_grasp({"label": "lemon", "extent_m": [0.07, 0.05, 0.05], "end_point": [0.3, -0.2]},
                          duration_s=1.5)
    assert isinstance(tr, SynergyTrajectory) and tr.primitive == "tripod"     # lemon's grasp type
    assert tr.t[0] == 0.0 and np.isclose(tr.t[-1], 1.5) and tr.mean.shape == (tr.t.shape[0], 2)
    assert tr.cov.shape == (tr.t.shape[0], 2, 2)
    np.testing.assert_allclose(tr.mean[-1], [0.3, -0.2], atol=1e-3)
    np.testing.assert_allclose(tr.theta, tr.mean @ tr.E.T + tr.theta0, atol=1e-12)
    assert tr.joint_names == hm.joint_names


def test_plan_grasp_maps_size_to_end_point(model):
    """Without an end point, Eq. 7 mapping: a smaller object closes the fingers more."""
    small = model.plan_grasp({"extent_m": [0.03, 0.03, 0.05]}, primitive="power")
    big = model.plan_grasp({"extent_m": [0.09, 0.08, 0.05]}, primitive="power")
    assert small.primitive == "power"
    np.testing.assert_allclose(small.mean[-1], model.grasp_end_point({"extent_m": [0.03, 0.03, 0.05]}), atol=1e-3)
    assert np.all(small.theta[-1, :4] < big.theta[-1, :4])     # smaller angle = more closed


def test_plan_manipulation_start_and_via_points(model):
    tr = model.plan_manipulation("rotation", via_points=[{"t": 1.0, "e": [0.2, 0.3]}, (2.0, [0.0, -0.1])],
                                 start=[-0.1, 0.05], duration_s=3.0)
    np.testing.assert_allclose(tr.mean[0], [-0.1, 0.05], atol=1e-3)
    for tv, ev in ((1.0, [0.2, 0.3]), (2.0, [0.0, -0.1])):
        np.testing.assert_allclose(tr.mean[np.argmin(np.abs(tr.t - tv))], ev, atol=2e-3)


def test_priorities_fuse_finger_groups(model):
    """Two groups with conflicting joint targets (2 synergies cannot meet all 5): the group with all
    the priority meets its own targets, and the press error grows as its priority falls (Eq. 3)."""
    press = {"joints": ["index", "middle"], "via_points": [{"t": 1.0, "theta": {"index": 0.9, "middle": 0.7}}]}
    hold = {"joints": ["little", "ring", "thumb_bend"],
            "via_points": [{"t": 1.0, "theta": {"little": 0.1, "ring": 0.1, "thumb_bend": 0.6}}]}
    idx = [hm.joint_names.index("index"), hm.joint_names.index("middle")]
    errors = []
    for w in (1.0, 0.75, 0.5, 0.25):
        tr = model.plan_manipulation("rotation", priorities=[dict(press, weight=w), dict(hold, weight=1 - w)],
                                     start=[0.0, 0.0])
        k = np.argmin(np.abs(tr.t - 1.0))
        errors.append(np.abs(tr.theta[k, idx] - [0.9, 0.7]).max())
        assert np.all(np.linalg.eigvalsh(tr.cov) > 0)
        np.testing.assert_allclose(tr.mean[0], [0.0, 0.0], atol=2e-3)
    assert errors[0] < 2e-3
    assert errors[0] < errors[1] < errors[2] < errors[3]
    assert errors[2] > 0.01                    # a real compromise, not one group winning


def test_planning_bad_input(model):
    with pytest.raises(ValueError, match="unknown joint name 'pinky'; valid: little, ring"):
        model.plan_manipulation("rotation", priorities=[{"joints": ["pinky"], "weight": 1.0}])
    with pytest.raises(ValueError, match=r"priorities\[0\]: 'joints' must be a non-empty list of joint names, got 'index'"):
        model.plan_manipulation("rotation", priorities=[{"joints": "index", "weight": 1.0}])
    with pytest.raises(ValueError, match="unknown primitive 'twist'; this model has: tripod, power, rotation"):
        model.plan_manipulation("twist")
    with pytest.raises(ValueError, match=r"via_points\[0\]\.e: expected shape \(2\)"):
        model.plan_manipulation("rotation", via_points=[{"t": 1.0, "e": [1.0]}])
    with pytest.raises(ValueError, match=r"via_points\[1\]: needs 't'"):
        model.plan_manipulation("rotation", via_points=[{"t": 1.0, "e": [1.0, 0.0]}, {"e": [0.0, 0.0]}])
    with pytest.raises(ValueError, match=r"priorities\[0\]: 'weight' must be a finite number >= 0"):
        model.plan_manipulation("rotation", priorities=[{"joints": ["index"], "weight": -1}])
    with pytest.raises(ValueError, match="needs 'extent_m'"):
        model.plan_grasp({"label": "lemon"})
    with pytest.raises(ValueError, match=r"extent_m: non-finite value nan"):
        model.plan_grasp({"extent_m": [np.nan, 0.1, 0.1]})


def test_save_load_round_trip(model, tmp_path):
    path = model.save(tmp_path / "m.npz")
    again = SynergyModel.load(path, hand="inspire", joint_names=hm.joint_names)
    np.testing.assert_array_equal(again.E, model.E)
    np.testing.assert_array_equal(again.q0, model.q0)
    assert list(again.primitives) == list(model.primitives) and again.objects == ("lemon", "bulb")
    for name, p in model.primitives.items():
        np.testing.assert_array_equal(again.primitives[name].cov, p.cov)
        assert again.primitives[name].kind == p.kind
    obj = {"label": "lemon", "extent_m": [0.07, 0.05, 0.05]}
    np.testing.assert_allclose(again.plan_grasp(obj).theta, model.plan_grasp(obj).theta, atol=1e-12)
    meta = again.describe()
    assert meta["hand"] == "inspire" and meta["units"]["theta"] == "rad" and "numpy" in meta["versions"]
    with np.load(path, allow_pickle=False) as z:        # the file itself holds no object arrays
        assert all(z[k].dtype != object for k in z.files)


def _rewrite(src, dst, **changes):
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays["metadata"].tobytes())
    meta.update(changes.pop("meta", {}))
    arrays["metadata"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    arrays.update(changes)
    np.savez(dst, **arrays)
    return dst


def test_refusals(model, tmp_path):
    """Other hand, other joint order, wrong shapes, pickles, non-npz, missing: ModelFileError."""
    good = model.save(tmp_path / "good.npz")
    with pytest.raises(ModelFileError, match=r"good\.npz: model is for hand 'inspire', expected 'allegro'"):
        SynergyModel.load(good, hand="allegro")
    with pytest.raises(ModelFileError, match="joint order"):
        SynergyModel.load(good, joint_names=hm.joint_names[::-1])
    allegro = _rewrite(good, tmp_path / "allegro.npz", meta={"hand": "allegro"})
    with pytest.raises(ModelFileError, match="model is for hand 'allegro', expected 'inspire'"):
        SynergyModel.load(allegro, hand="inspire")
    wrong = _rewrite(good, tmp_path / "wrong.npz", E=np.zeros((5, 2)))
    with pytest.raises(ModelFileError, match=r"wrong\.npz: E has shape \(5, 2\), expected \(6, 2\)"):
        SynergyModel.load(wrong)
    bad_cov = _rewrite(good, tmp_path / "badcov.npz", p0_cov=np.zeros((80, 2, 3)))
    with pytest.raises(ModelFileError, match=r"primitive 'tripod': arrays of shapes"):
        SynergyModel.load(bad_cov)
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, metadata=np.array([{"format": "ksyn-synergy-model"}], dtype=object))
    with pytest.raises(ModelFileError, match="pickled"):
        SynergyModel.load(pickled)
    text = tmp_path / "text.npz"
    text.write_text("hello")
    with pytest.raises(ModelFileError, match=r"text\.npz: not a ksyn synergy model file \(not an \.npz archive\)"):
        SynergyModel.load(text)
    with pytest.raises(ModelFileError, match="no such synergy model file"):
        SynergyModel.load(tmp_path / "missing.npz")
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w"):
        pass
    (tmp_path / "empty.npz").write_bytes(buf.getvalue())
    with pytest.raises(ModelFileError, match="no 'metadata' entry"):
        SynergyModel.load(tmp_path / "empty.npz")
    assert issubclass(ModelFileError, UserInputError)      # the CLI prints it and exits 2


def test_plan_grasp_accepts_object_model_and_detection(model):
    """An ObjectModel (name, extent_m) and a Detection (label, extent_base) plan like a request dict."""
    from ksyn_runtime.messages import Detection
    from ksyn_runtime.objects import get_object

    lemon = get_object("lemon")
    from_model = model.plan_grasp(lemon)
    det = Detection(label="lemon", score=0.9, centroid_camera=np.zeros(3), extent_camera=np.ones(3),
                    extent_base=lemon.extent_m)
    from_det = model.plan_grasp(det)
    from_dict = model.plan_grasp({"label": "lemon", "extent_m": lemon.extent_m})
    assert from_model.primitive == from_det.primitive == "tripod"
    np.testing.assert_allclose(from_model.theta, from_dict.theta)
    np.testing.assert_allclose(from_det.theta, from_dict.theta)
