"""Proof that a hand is data: a test-only plugin publishes a 9-joint hand through the public hook,
and demonstrations, training, the simulated hand and the grasp skills work for it unchanged."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hand_plugins import ksyn_testhand
from ksyn_sim.demos import generate_demos
from ksyn_sim.hand import HandSim

from ksyn_runtime import registry
from ksyn_runtime.messages import HandGoal
from ksyn_runtime.objects import TRAINING_OBJECTS
from ksyn_runtime.synergy.demos import format_demo, parse_demo
from ksyn_runtime.synergy.training import TrainingSettings, train_model

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def testhand_registry(monkeypatch):
    """The process-wide registry with the test hand's plugin registered (entry points as usual)."""
    reg = registry.get_plugin_manager(extra_plugins=[("testhand", ksyn_testhand)])
    monkeypatch.setattr(registry, "_default", reg)
    return reg


@pytest.fixture(scope="module")
def demos():
    return generate_demos(TRAINING_OBJECTS[:10], per_object=2, seed=3, spec=ksyn_testhand.SPEC)


@pytest.fixture(scope="module")
def model(demos):
    return train_model(demos, TrainingSettings(), ksyn_testhand.SPEC)


def test_the_core_never_names_the_test_hand():
    offenders = [str(p.relative_to(ROOT)) for p in (ROOT / "ksyn_runtime").rglob("*.py")
                 if "testhand" in p.read_text(encoding="utf-8")]
    assert offenders == []


def test_published_through_the_hook(testhand_registry):
    spec = testhand_registry.hand_spec("testhand")
    assert spec is ksyn_testhand.SPEC and spec.n_joints == 9
    assert testhand_registry.hand_plugins()["testhand"] == "testhand"
    assert {"inspire", "testhand"} <= set(testhand_registry.hands())
    from ksyn_runtime.cli.cmd_plugins import collect

    listed = {h["name"]: h for h in collect(testhand_registry)["hands"]}
    assert listed["testhand"]["plugin"] == "testhand" and len(listed["testhand"]["joints"]) == 9


def test_demonstrations_of_the_test_hand_close_upwards_and_round_trip(testhand_registry, demos):
    spec = ksyn_testhand.SPEC
    grasp = next(d for d in demos if d.primitive == "tripod")
    assert grasp.hand == "testhand" and grasp.joint_names == spec.joint_names and grasp.theta.shape[1] == 9
    engaged = spec.engaged_mask("tripod")
    assert np.all(grasp.theta[-1, engaged] > grasp.theta[0, engaged] + 0.2)      # closing raises the angles
    assert np.all(grasp.theta >= spec.lower_rad) and np.all(grasp.theta <= spec.upper_rad)
    back = parse_demo(format_demo(grasp))                  # the loader finds the spec through the registry
    np.testing.assert_allclose(back.theta, grasp.theta, atol=1e-6)


def test_a_model_trained_for_the_test_hand_closes_it_onto_the_bulb(model):
    spec = ksyn_testhand.SPEC
    assert model.hand == "testhand" and model.joint_names == spec.joint_names and model.E.shape == (9, 2)
    assert np.all((model.E * spec.closing_sign[:, None]).sum(axis=0) >= 0)       # increasing e closes
    plan = model.plan_grasp({"label": "bulb", "extent_m": [0.06, 0.06, 0.084]}, primitive="tripod",
                            duration_s=1.5)                                       # Eq. 7, no end point
    sim = HandSim(spec=spec)
    sim.follow(HandGoal(goal_id="g", joint_names=plan.joint_names, t_s=plan.t, position_rad=plan.theta,
                        stop_on_contact=True, object_label="bulb", synergy=plan.mean))
    sim.advance(4.0)
    state = sim.state()
    assert state.goal_status == "contact" and state.joint_names == spec.joint_names
    assert state.grip_force_n == pytest.approx(spec.grasp_force_n, abs=1e-6)
    touching = [j for j, s in zip(spec.joint_names, state.finger_status, strict=True) if s == "contact"]
    assert set(touching) == set(spec.grasp_fingers["tripod"])


PICK = """\
task: testhand_pick
description: Detect the bulb, approach it and grasp it with the test hand.
cell:
  sensor: {scene: mount_bulb}
root:
  sequence:
    memory: true
    children:
      - open_hand: {}
      - detect: {label: bulb, min_score: 0.5, timeout_s: 5.0}
      - pre_grasp: {offset_m: [0.0, 0.0, 0.08], preshape: tripod}
      - synergy_grasp: {primitive: tripod, current_threshold_a: 0.288, duration_s: 1.5}
"""


@pytest.mark.slow
def test_pre_grasp_and_synergy_grasp_run_on_the_simulated_cell_with_the_test_hand(
        testhand_registry, model, tmp_path, capsys):
    from ksyn_runtime.cli import main

    model_path = model.save(tmp_path / "testhand.npz")
    task = tmp_path / "testhand_pick.yaml"
    task.write_text(PICK)
    code = main(["run", str(task), "--rate", "4", "--json", "--quiet", "--log-dir", str(tmp_path),
                 "--set", "hand.spec=testhand", "--set", f"synergy.model={model_path}"])
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0, result["reason"]
    assert result["status"] == "SUCCESS" and result["failed_node"] is None
