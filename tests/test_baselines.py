"""Baselines (manipulation synergies [16], complex synergies [17]) and the NSE/PA comparison."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ksyn_baselines import plugin
from ksyn_baselines.backend import ComplexSynergyBackend, ManipulationSynergyBackend
from ksyn_baselines.comparison import compare, effective_components, format_table, score
from ksyn_baselines.methods import ComplexSynergies, ManipulationSynergies, split_components
from ksyn_sim.demos import generate_demos

from ksyn_runtime.errors import DeviceNotConnectedError
from ksyn_runtime.objects import get_object
from ksyn_runtime.plots import synergy_comparison
from ksyn_runtime.synergy.training import phase_resample

TRAIN = ("bulb", "lemon", "coke_can", "eraser", "mobile", "cube", "bottle", "glue")
TEST = ("cup", "tic_tac")


@pytest.fixture(scope="module")
def train():
    return generate_demos(TRAIN, per_object=2, seed=0)


@pytest.fixture(scope="module")
def test_demos():
    return generate_demos(TEST, per_object=2, seed=1)


def test_manipulation_synergies_recompute_the_subspace_per_task(train):
    """Each primitive gets its own PCA; 7 or 8 components are capped at the 6 joints."""
    m = ManipulationSynergies(2).fit(train)
    assert set(m.subspaces) == {"tripod", "precision", "power", "rotation", "translation", "press"}
    assert not np.allclose(np.abs(m.subspaces["power"].E), np.abs(m.subspaces["rotation"].E))
    assert ManipulationSynergies(8).fit(train).subspaces["rotation"].E.shape == (6, 6)


def test_full_subspace_replays_the_nearest_object(train):
    """With every component kept, a plan is the nearest-width training object's mean trajectory."""
    m = ManipulationSynergies(6).fit(train)
    width = get_object("lemon").grasp_width_m + 0.001
    plan = m.plan("rotation", width, n_steps=50)
    lemon = [d for d in train if d.object == "lemon" and d.primitive == "rotation"]
    expected = np.mean([phase_resample(d, 50) for d in lemon], axis=0)
    np.testing.assert_allclose(plan.theta, expected, atol=1e-9)
    np.testing.assert_allclose(plan.theta, plan.mean @ plan.E.T + plan.theta0)


def test_complex_synergies_split_and_correct(train):
    """Grasp synergies plus corrective components: 8 components are real, grasps have no correction."""
    assert [split_components(n, 6) for n in (1, 2, 3, 8)] == [(1, 0), (1, 1), (2, 1), (4, 4)]
    assert split_components(14, 6) == (6, 6)
    c = ComplexSynergies(8).fit(train)
    assert c.E.shape == (6, 8)
    grasp = c.plan("precision", 0.05)
    np.testing.assert_allclose(grasp.mean[:, 4:], 0.0, atol=1e-12)
    rot = c.plan("rotation", 0.05)
    assert np.ptp(rot.mean[:, 4:], axis=0).max() > 0.05        # the correction moves
    np.testing.assert_allclose(np.ptp(rot.mean[:, :4], axis=0), 0.0, atol=1e-12)   # the held grasp does not
    one = ComplexSynergies(1).fit(train)
    assert one.corrective is None and one.plan("rotation", 0.05).E.shape == (6, 1)


def test_unknown_primitive_is_named(train):
    """Planning a primitive that was not demonstrated names the trained ones."""
    with pytest.raises(ValueError, match="no demonstrations of primitive 'wave'"):
        ManipulationSynergies(2).fit(train).plan("wave")
    with pytest.raises(ValueError, match="no demonstrations of primitive 'wave'"):
        ComplexSynergies(2).fit(train).plan("wave")


def test_plugin_provides_both_backends():
    """The baselines plugin registers the synergy backends 'manipulation' and 'complex'."""
    specs = {(s.kind, s.name) for s in plugin.ksyn_backends()}
    assert specs == {("synergy", "manipulation"), ("synergy", "complex")}


def test_baseline_backend_goes_through_via_points(train, monkeypatch):
    """A baseline backend passes the task's via-points in its own synergy space."""
    monkeypatch.setattr("ksyn_baselines.comparison.request_demos", lambda *a, **k: train)
    b = ManipulationSynergyBackend(n_components=2, clock=None, cell={})
    with pytest.raises(DeviceNotConnectedError):
        b.plan_grasp({"extent_m": [0.06, 0.06, 0.08]})
    b.connect()
    plan = b.plan_manipulation({"primitive": "rotation", "start": [0.1, 0.2],
                                "via_points": [{"t": 1.0, "e": [0.3, 0.1]}, {"t": 2.0, "e": [0.0, 0.0]}]})
    np.testing.assert_allclose(plan.mean[0], [0.1, 0.2])
    np.testing.assert_allclose(plan.mean[-1], [0.0, 0.0])
    mid = np.argmin(np.abs(plan.t - 1.0))
    np.testing.assert_allclose(plan.mean[mid], [0.3, 0.1], atol=0.01)
    c = ComplexSynergyBackend(n_components=3)
    c.connect()
    assert c.plan_grasp({"primitive": "tripod", "extent_m": [0.06, 0.06, 0.08]}).E.shape == (6, 3)


def test_score_known_values():
    """NSE and PA on hand-made numbers."""
    truth = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    pred = truth + np.array([[0.0, 0.0], [0.05, 0.0], [0.5, 0.0]])
    s = score(pred, truth, joint_range=np.array([2.0, 2.0]))
    assert s.nse == pytest.approx((0.05 ** 2 + 0.5 ** 2) / 2.0)
    assert s.pa == pytest.approx(2 / 3)             # 0.5 > 5 % of 2.0
    assert (s + s).nse == pytest.approx(s.nse) and (s + s).n_configs == 6


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 40), st.integers(1, 6), st.integers(0, 2 ** 31))
def test_predicting_the_mean_has_nse_one(k, d, seed):
    """NSE of the ground truth's own mean is exactly 1; of the truth itself 0 with PA 1."""
    truth = np.random.default_rng(seed).normal(size=(k, d))
    if np.ptp(truth, axis=0).max() < 1e-9:
        return
    mean = np.broadcast_to(truth.mean(axis=0), truth.shape)
    assert score(mean, truth, np.ones(d)).nse == pytest.approx(1.0)
    perfect = score(truth, truth, np.ones(d))
    assert perfect.nse == 0.0 and perfect.pa == 1.0


@pytest.mark.slow
def test_compare_runs_every_method(train, test_demos, tmp_path):
    """The comparison reports NSE and PA per method and component count, and plots them."""
    r = compare(train, test_demos, components=(1, 2, 7))
    assert set(r["methods"]) == {"kernelized", "manipulation", "complex", "kernelized_eq7"}
    assert r["test_objects"] == ["cup", "tic_tac"]
    for out in r["methods"].values():
        assert len(out["nse"]) == len(out["pa"]) == 3
        assert all(0 <= pa <= 1 for pa in out["pa"]) and all(nse >= 0 for nse in out["nse"])
        assert set(out["tasks"]) == {"precision", "rotation"}
    assert r["methods"]["kernelized"]["effective_components"] == [1, 2, 6]
    # the demonstrator's own variation bounds every method
    assert 0 < r["ceiling"]["nse"] < 1 and 0 < r["ceiling"]["pa"] <= 1
    best = min(min(out["nse"]) for out in r["methods"].values())
    assert best > 0.5 * r["ceiling"]["nse"]
    assert r["summary"]["manipulation"]["nse_at_2_vs_manipulation"] == pytest.approx(1.0)
    assert r["methods"]["complex"]["effective_components"] == [1, 2, 7]
    # more components never make the full-rank baselines worse than one
    nse = r["methods"]["manipulation"]["nse"]
    assert nse[2] <= nse[0]
    assert "kernelized" in format_table(r)
    synergy_comparison(r, str(tmp_path / "fig.png"))
    assert (tmp_path / "fig.png").read_bytes()[:4] == b"\x89PNG"
    assert effective_components("manipulation", 8, 6) == 6


def test_baseline_backend_trains_on_demonstration_files(train, tmp_path):
    """With demos=, a baseline backend trains on those files and asks no plugin for data."""
    from ksyn_sim.demos import write_demos

    write_demos(tmp_path, train)
    b = ManipulationSynergyBackend(n_components=2, demos=str(tmp_path), cell={"name": "real"})
    b.connect()
    assert b.impl is not None
    assert b.plan_grasp({"primitive": "precision", "extent_m": [0.06, 0.06, 0.08]}).E.shape == (6, 2)
