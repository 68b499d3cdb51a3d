"""Training: demonstrations → SynergyModel, width maps, the cached default model, the kernelized backend."""

from __future__ import annotations

import numpy as np
import pytest
from ksyn_inspire.spec import SPEC as hm
from ksyn_sim.demos import generate_demos

from ksyn_runtime.errors import DeviceNotConnectedError, ModelFileError, UserInputError
from ksyn_runtime.synergy.backend import KernelizedSynergyBackend, width_from_extent
from ksyn_runtime.synergy.demos import Demonstration
from ksyn_runtime.synergy.model import SynergyModel
from ksyn_runtime.synergy.training import (
    TrainingSettings,
    check_demos,
    fit_subspace,
    fit_via_maps,
    phase_resample,
    train_model,
    width_maps,
)

OBJECTS = ("bulb", "lemon", "cup", "coke_can", "eraser", "mobile", "spray", "cube")


@pytest.fixture(scope="module")
def demos():
    return generate_demos(OBJECTS, per_object=2, seed=4)


@pytest.fixture(scope="module")
def model(demos):
    return train_model(demos, TrainingSettings(n_components=2), hm)


def test_model_has_every_primitive_and_object(model):
    """The trained bundle holds the six primitives, the training objects and two synergies."""
    assert set(model.primitives) == {"tripod", "precision", "power", "rotation", "translation", "press"}
    assert model.primitives["rotation"].kind == "manipulation" and model.primitives["tripod"].kind == "grasp"
    assert model.objects == tuple(sorted(OBJECTS))
    assert model.E.shape == (6, 2)
    assert model.metadata["hand_spec"]["name"] == "inspire" and model.geometry is not None
    # oriented so that increasing e closes: the components along the closing directions sum to >= 0
    assert np.all((model.E * hm.closing_sign[:, None]).sum(axis=0) >= 0)
    assert 0.8 < model.subspace.explained_variance_ratio_total <= 1.0
    assert model.metadata["n_demos"] == 2 * sum(5 if n not in ("eraser", "mobile", "cube") else 4 for n in OBJECTS)


def test_reference_follows_the_demonstrations(model, demos):
    """The GMR reference of a grasp starts near the open hand and ends near the demonstrated closure."""
    ref = model.primitives["precision"]
    theta = model.subspace.reconstruct(ref.mean)
    grasps = [d for d in demos if d.primitive == "precision"]
    mean_end = np.mean([phase_resample(d, 50)[-1] for d in grasps], axis=0)
    mean_start = np.mean([d.theta[0] for d in grasps], axis=0)
    closing = list(range(5))
    # two synergies reconstruct the mean posture to a few hundredths of a radian
    assert np.abs(theta[-1] - mean_end)[closing].max() < 0.15
    assert np.abs(theta[0] - mean_start)[closing].max() < 0.15


def test_phase_resample_keeps_end_points():
    """Resampling on the phase keeps the first and last configuration."""
    d = generate_demos(["lemon"], per_object=1, primitives=["tripod"])[0]
    r = phase_resample(d, 17)
    assert r.shape == (17, 6)
    np.testing.assert_allclose(r[0], d.theta[0])
    np.testing.assert_allclose(r[-1], d.theta[-1])


def _synthetic(width: float, k: int) -> Demonstration:
    """A grasp whose end posture is linear in width: θ_end = open − (0.2 − 2 w)·[1, 1, 1, 1, 0.4, 0.2]."""
    t = np.linspace(0, 1, 21)
    direction = np.array([1, 1, 1, 1, 0.4, 0.2])
    end = hm.open_posture_rad - (1.2 - 8 * width) * direction
    s = t[:, None] ** 2
    theta = hm.open_posture_rad * (1 - s) + end * s
    return Demonstration(t=t + 0.01 * k, theta=theta, object=f"o{k}", primitive="power", hand="inspire",
                         joint_names=hm.joint_names, meta={"width_m": f"{width:.4f}"})


def test_width_map_recovers_a_linear_law():
    """The width map interpolates the end point of an unseen width exactly when the law is linear."""
    train = [_synthetic(w, k) for k, w in enumerate((0.02, 0.04, 0.06, 0.08))]
    sub = fit_subspace(train, 1)
    maps = fit_via_maps(sub, train)
    e = maps["power"].predict(0.05)
    np.testing.assert_allclose(sub.reconstruct(e[-1]), _synthetic(0.05, 9).theta[-1], atol=1e-9)
    # clamped, not extrapolated, outside the demonstrated widths
    np.testing.assert_allclose(maps["power"].predict(0.5), maps["power"].predict(0.08))


def test_width_maps_survive_the_model_file(model, tmp_path):
    """Saving and loading keeps the subspace, references and width maps; plans are identical."""
    path = model.save(tmp_path / "m.npz")
    back = SynergyModel.load(path, hand="inspire")
    np.testing.assert_array_equal(back.E, model.E)
    for name in model.primitives:
        np.testing.assert_array_equal(back.primitives[name].mean, model.primitives[name].mean)
    a, b = width_maps(model), width_maps(back)
    np.testing.assert_allclose(a["rotation"].predict(0.03), b["rotation"].predict(0.03))
    obj = {"label": "lemon", "extent_m": [0.072, 0.052, 0.052]}
    np.testing.assert_allclose(back.plan_grasp(obj).theta, model.plan_grasp(obj).theta)


def test_training_refuses_bad_sets(demos):
    """Too few demonstrations of a primitive, or more synergies than joints, are user errors."""
    one = [d for d in demos if d.primitive != "rotation"] + [next(d for d in demos if d.primitive == "rotation")]
    check_demos(one)                            # the synergy model trains from one (see below)
    with pytest.raises(UserInputError, match=r"'rotation' has only 1 demonstration\(s\); need at least 2"):
        check_demos(one, min_per_primitive=2)    # the baselines need a spread over demonstrations
    with pytest.raises(UserInputError, match=r"n_components must be in 1\.\.6"):
        train_model(demos, TrainingSettings(n_components=7))
    with pytest.raises(UserInputError, match="no demonstrations"):
        check_demos([])


def test_one_demonstration_of_a_primitive_trains(model, demos):
    """A single demonstration (one teaching session) trains a model whose reference follows it; the
    model records that no variability across demonstrations was learned. More demos: nothing recorded."""
    one = next(d for d in demos if d.primitive == "rotation")
    single = train_model([one], TrainingSettings(n_components=2), hm)
    assert list(single.primitives) == ["rotation"] and single.objects == (one.object,)
    assert single.metadata["n_demos"] == 1 and single.metadata["single_demo_primitives"] == ["rotation"]
    ref = single.primitives["rotation"]
    assert ref.t[-1] == pytest.approx(one.duration_s)
    theta = single.subspace.reconstruct(ref.mean)
    demo_theta = phase_resample(one, len(ref.t))
    err = np.abs(theta - demo_theta).max()
    # the GMR mean over one demo's samples stays on it, within what two synergies reconstruct
    recon = np.abs(single.subspace.reconstruct(single.subspace.project(demo_theta)) - demo_theta).max()
    assert err < recon + 0.05
    assert np.all(np.linalg.eigvalsh(ref.cov) > 0)
    assert model.metadata["single_demo_primitives"] == []


def test_default_model_is_built_once_and_cached(tmp_path, monkeypatch):
    """The default model is trained on first use, then loaded from the cache; a corrupt cache is rebuilt."""
    monkeypatch.setenv("KSYN_CACHE_DIR", str(tmp_path))
    from ksyn_sim.provide import default_synergy_model

    def default_model(progress):
        return default_synergy_model(progress, per_object=2)

    messages: list[str] = []
    first = default_model(messages.append)
    files = list(tmp_path.glob("synergy-model-inspire-*.npz"))
    assert len(files) == 1 and any("building" in m for m in messages)
    assert len(first.objects) == 24 and "glass" not in first.objects
    messages.clear()
    second = default_model(messages.append)
    assert messages == []
    np.testing.assert_array_equal(second.E, first.E)
    files[0].write_bytes(b"not a zip")
    third = default_model(messages.append)
    assert any("unreadable" in m for m in messages)
    np.testing.assert_allclose(third.E, first.E)


def test_backend_plans_with_a_model_file(model, tmp_path):
    """The kernelized backend loads model=, plans grasps and manipulations through the paper's via-points."""
    path = model.save(tmp_path / "m.npz")
    backend = KernelizedSynergyBackend(model=str(path), clock=None, cell={"hand": {"plugin": "inspire"}})
    with pytest.raises(DeviceNotConnectedError):
        backend.plan_grasp({"primitive": "tripod", "extent_m": [0.06, 0.06, 0.08]})
    backend.connect()
    plan = backend.plan_grasp({"primitive": "tripod", "label": "bulb", "extent_m": [0.06, 0.06, 0.084],
                               "duration_s": 1.0})
    assert plan.primitive == "tripod" and abs(plan.t[-1] - 1.0) < 1e-9
    np.testing.assert_allclose(plan.theta, plan.mean @ plan.E.T + plan.theta0)
    plan = backend.plan_manipulation({"primitive": "rotation", "start": [-0.19, 0.21],
                                      "via_points": [{"t": 2.0, "e": [-0.05, 0.37]}], "duration_s": 2.0})
    np.testing.assert_allclose(plan.mean[0], [-0.19, 0.21], atol=1e-3)
    np.testing.assert_allclose(plan.mean[-1], [-0.05, 0.37], atol=1e-3)
    with pytest.raises(UserInputError, match="manipulation request"):
        backend.plan_manipulation({"primitive": "wiggle"})
    backend.disconnect()


def test_backend_refuses_a_model_for_another_hand(model, tmp_path):
    """A model file made for another hand is refused at connect()."""
    other = SynergyModel(model.subspace, list(model.primitives.values()), hand="allegro")
    path = other.save(tmp_path / "other.npz")
    with pytest.raises(ModelFileError, match="model is for hand 'allegro'"):
        KernelizedSynergyBackend(model=str(path), cell={"hand": {"plugin": "sim", "params": {"spec": "inspire"}}}).connect()


def test_width_from_extent():
    """The grasp width is the smaller horizontal side; bad extents are user errors."""
    assert width_from_extent([0.07, 0.045, 0.18]) == pytest.approx(0.045)
    with pytest.raises(UserInputError, match="3 positive side lengths"):
        width_from_extent([0.07, -1, 0.1])


def _registry_with(monkeypatch, answer):
    """The process registry replaced by one holding only a test plugin whose default model is `answer`."""
    import types

    from ksyn_runtime import hookimpl, registry

    asked = []
    fake = types.ModuleType("fake_models")

    @hookimpl
    def ksyn_default_model(kind, hand, cell, progress):
        asked.append((kind, hand))
        return answer if kind == "synergy" else None

    fake.ksyn_default_model = ksyn_default_model
    monkeypatch.setattr(registry, "_default", registry.get_plugin_manager([("fake", fake)], autoload=False))
    return asked


def test_backend_takes_the_default_model_a_plugin_provides(model, tmp_path, monkeypatch):
    """Without model=, the backend asks the plugins for its hand's model: a path is loaded, a model
    for another hand refused, no answer names `ksyn train synergies`."""
    path = model.save(tmp_path / "provided.npz")
    asked = _registry_with(monkeypatch, str(path))
    backend = KernelizedSynergyBackend(cell={"name": "c", "hand": {"plugin": "inspire"}})
    backend.connect()
    assert asked == [("synergy", "inspire")]
    np.testing.assert_array_equal(backend.model.E, model.E)
    other = SynergyModel(model.subspace, list(model.primitives.values()), hand="allegro")
    _registry_with(monkeypatch, other)
    with pytest.raises(ModelFileError, match="for hand 'allegro', not 'inspire'"):
        KernelizedSynergyBackend(cell={"name": "c", "hand": {"plugin": "inspire"}}).connect()
    _registry_with(monkeypatch, None)
    with pytest.raises(UserInputError, match=r"ksyn train synergies DEMOS --out models/inspire\.ksyn\.npz"):
        KernelizedSynergyBackend(cell={"name": "c", "hand": {"plugin": "inspire"}}).connect()
