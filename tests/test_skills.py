"""Each skill against the fake cell's clients, as py_trees' own tests do: tick, advance the clock, assert."""

from __future__ import annotations

from typing import Any

import numpy as np
import py_trees
import pytest
from ksyn_inspire.spec import SPEC as hm
from py_trees.common import Status

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.skills import SKILLS
from ksyn_runtime.skills.base import HEARTBEAT_PERIOD_S
from ksyn_runtime.skills.params import published_joint_names
from ksyn_runtime.testing import E_FAKE, FakeCell, fake_detection

R, S, F, INV = Status.RUNNING, Status.SUCCESS, Status.FAILURE, Status.INVALID


class Rig:
    """One or more skills in a memory sequence on a FakeCell, ticked step by step."""

    def __init__(self, *skills: py_trees.behaviour.Behaviour, cell: FakeCell | None = None,
                 blackboard: dict[str, Any] | None = None) -> None:
        self.cell = cell or FakeCell(scene=("bulb",))
        self.root = py_trees.composites.Sequence(name="rig", memory=True, children=list(skills))
        self.namespace = f"/rig_{id(self)}"
        writer = py_trees.blackboard.Client(name="rig", namespace=self.namespace)
        for k, v in (blackboard or {}).items():
            writer.register_key(k, access=py_trees.common.Access.WRITE)
            writer.set(k, v)
        for b in self.root.iterate():
            b.setup(cell=self.cell, clock=self.cell.clock, blackboard_namespace=self.namespace)

    def tick(self, dt: float = 0.02) -> Status:
        self.root.tick_once()
        self.cell.clock.advance(dt)
        return self.root.status

    def run(self, max_ticks: int = 2000, dt: float = 0.02) -> tuple[Status, int]:
        for n in range(1, max_ticks + 1):
            if self.tick(dt) != R:
                return self.root.status, n
        return self.root.status, max_ticks

    def read(self, key: str) -> Any:
        return py_trees.blackboard.Blackboard.get(f"{self.namespace}/{key}")


def skill(name: str, **params: Any) -> py_trees.behaviour.Behaviour:
    return SKILLS[name](**params)


def grasp_result(synergy=(-0.18, 0.21)) -> dict[str, Any]:
    return {"plan": None, "synergy": np.array(synergy), "grip_force_n": 2.38, "goal_id": "g"}


# -- detect --------------------------------------------------------------------------------------------
def test_detect_writes_the_best_detection():
    cell = FakeCell(scene=("cube", "bulb"), latency_s=0.05)
    cell.perception.detections.append(fake_detection("bulb", score=0.95))
    rig = Rig(skill("detect", label="bulb"), cell=cell)
    # Expect: tick 1 (t=0.00) query sent -> RUNNING; tick 2 (0.02) waiting; 3 (0.04) waiting; 4 (0.06) SUCCESS
    assert [rig.tick() for _ in range(4)] == [R, R, R, S]
    det = rig.read("detection")
    assert det.label == "bulb" and det.score == 0.95
    assert cell.perception.names() == ["detect"]
    assert "found 'bulb' (score 0.95)" in rig.root.children[0].feedback_message


def test_detect_fails_after_its_retries_and_says_what_it_saw():
    cell = FakeCell(scene=("cube", "mouse"))
    rig = Rig(skill("detect", label="bulb", retries=3), cell=cell)
    # Expect: attempts 1..3 fail -> RUNNING (retrying); the 4th fails -> FAILURE
    assert [rig.tick() for _ in range(4)] == [R, R, R, F]
    assert cell.perception.names() == ["detect"] * 4
    msg = rig.root.children[0].feedback_message
    assert msg == "no 'bulb' with score >= 0.5 after 4 attempt(s): saw cube 0.90, mouse 0.90"


def test_detect_min_score_and_remote_errors_count_as_misses():
    cell = FakeCell(scene=())
    cell.perception.detections.append(fake_detection("bulb", score=0.4))
    rig = Rig(skill("detect", label="bulb", retries=0, min_score=0.5), cell=cell)
    assert rig.run() == (F, 1)
    assert "saw bulb 0.40" in rig.root.children[0].feedback_message
    cell = FakeCell(scene=("bulb",))
    cell.perception.error = TimeoutError("no reply from ksyn/fake/perception/detect within 5.0 s")
    rig = Rig(skill("detect", label="bulb", retries=1), cell=cell)
    assert rig.run() == (F, 2)
    assert "perception error: no reply from ksyn/fake/perception/detect" in rig.root.children[0].feedback_message


def test_detect_halted_cancels_its_query():
    cell = FakeCell(scene=("bulb",), latency_s=10.0)
    d = skill("detect", label="bulb")
    rig = Rig(d, cell=cell)
    assert rig.tick() == R
    pending = d.pending
    rig.root.stop(INV)
    assert pending.cancelled


# -- pre_grasp -----------------------------------------------------------------------------------------
def test_pre_grasp_moves_to_offset_and_preshapes():
    det = fake_detection("bulb")
    rig = Rig(skill("pre_grasp", offset_m=[0.0, 0.01, 0.08], preshape="tripod"), blackboard={"detection": det})
    status, ticks = rig.run()
    assert status == S
    goal = rig.cell.arm.calls[0][1]
    np.testing.assert_allclose(goal.pose.position_m, det.centroid_base + [0.0, 0.01, 0.08])
    follow = [c[1] for c in rig.cell.hand.calls if c[0] == "follow"]
    assert len(follow) == 1 and follow[0].position_rad.shape == (2, 6)
    assert rig.cell.synergy.calls[0][1]["primitive"] == "tripod"
    # the arm needs |Δp| / v = 0.3146 m / 0.25 m/s = 1.258 s: done at the tick of t = 1.26 s, the 64th
    assert ticks == 64


def test_pre_grasp_approaches_with_the_given_orientation_or_keeps_the_current_one():
    tilted = [0.9212, -0.2905, -0.2468, -0.0778]
    rig = Rig(skill("pre_grasp", orientation=tilted), blackboard={"detection": fake_detection("bulb")})
    assert rig.run()[0] == S
    np.testing.assert_allclose(rig.cell.arm.calls[0][1].pose.orientation, tilted)
    rig = Rig(skill("pre_grasp"), blackboard={"detection": fake_detection("bulb")})
    assert rig.run()[0] == S
    np.testing.assert_allclose(rig.cell.arm.calls[0][1].pose.orientation, [1.0, 0.0, 0.0, 0.0])


def test_pre_grasp_goes_through_the_via_point_first_then_straight_to_the_offset():
    det = fake_detection("bulb")
    rig = Rig(skill("pre_grasp", offset_m=[-0.10, 0.0, 0.0], via_m=[-0.10, 0.06, 0.0]), blackboard={"detection": det})
    status, ticks = rig.run()
    assert status == S
    goals = [c[1] for c in rig.cell.arm.calls if c[0] == "move"]
    assert len(goals) == 2
    np.testing.assert_allclose(goals[0].pose.position_m, det.centroid_base + [-0.10, 0.06, 0.0])
    np.testing.assert_allclose(goals[1].pose.position_m, det.centroid_base + [-0.10, 0.0, 0.0])
    np.testing.assert_allclose(goals[1].pose.orientation, goals[0].pose.orientation)
    rig = Rig(skill("pre_grasp", offset_m=[-0.10, 0.0, 0.0]), blackboard={"detection": det})
    assert rig.run()[0] == S
    assert len([c for c in rig.cell.arm.calls if c[0] == "move"]) == 1


def test_pre_grasp_synergy_values_map_through_eq8():
    rig = Rig(skill("pre_grasp", preshape=[0.1, -0.2], preshape_s=0.3),
              blackboard={"detection": fake_detection("bulb")})
    assert rig.run()[0] == S
    goal = next(c[1] for c in rig.cell.hand.calls if c[0] == "follow")
    np.testing.assert_allclose(goal.position_rad[-1], E_FAKE @ [0.1, -0.2] + 0.2)   # θ = E e + θ0
    np.testing.assert_allclose(goal.t_s, [0.0, 0.3])


def test_pre_grasp_wrong_number_of_synergies_fails_and_stops_the_arm():
    rig = Rig(skill("pre_grasp", preshape=[0.1, 0.2, 0.3]), blackboard={"detection": fake_detection("bulb")})
    assert rig.run()[0] == F
    assert "preshape has 3 synergy values, the model has 2" in rig.root.children[0].feedback_message
    assert "stop" in rig.cell.arm.names()


def test_pre_grasp_arm_abort_stops_the_hand():
    rig = Rig(skill("pre_grasp"), blackboard={"detection": fake_detection("bulb")})
    rig.cell.arm.outcome = "aborted"
    assert rig.run()[0] == F
    assert rig.root.children[0].feedback_message == "arm aborted the approach: workspace limit"


def test_pre_grasp_without_detection_fails_clearly():
    rig = Rig(skill("pre_grasp"), blackboard={"detection": None})
    assert rig.run() == (F, 1)
    assert "no detection with a base-frame pose under 'detection'" in rig.root.children[0].feedback_message


# -- synergy_grasp -------------------------------------------------------------------------------------
def test_synergy_grasp_streams_the_plan_and_stops_on_contact():
    rig = Rig(skill("synergy_grasp", primitive="tripod", end_point=[-0.18, 0.21], current_threshold_a=0.6,
                    duration_s=1.0), blackboard={"detection": fake_detection("bulb")})
    status, ticks = rig.run()
    assert status == S and ticks == pytest.approx(51, abs=2)   # the plan lasts 1.0 s = 50 periods
    req = rig.cell.synergy.calls[0][1]
    assert req["end_point"] == [-0.18, 0.21] and req["label"] == "bulb" and req["duration_s"] == 1.0
    np.testing.assert_allclose(req["extent_m"], [0.06, 0.06, 0.08])
    goal = next(c[1] for c in rig.cell.hand.calls if c[0] == "follow")
    assert goal.stop_on_contact and goal.force_limit_n is None
    np.testing.assert_allclose(goal.current_limit_a, np.full(6, 0.6))
    np.testing.assert_allclose(goal.position_rad, goal.synergy @ E_FAKE.T + 0.2)
    result = rig.read("grasp")
    np.testing.assert_allclose(result["synergy"], [-0.18, 0.21])
    assert result["grip_force_n"] == 2.38
    assert rig.root.children[0].feedback_message == "grasped, grip force 2.38 N"


def test_synergy_grasp_feeds_the_watchdog_while_closing(monkeypatch):
    """A heartbeat whenever HEARTBEAT_PERIOD_S (15 ms) of wall time passed: on every tick of 20 ms."""
    import ksyn_runtime.skills.base as base

    wall = iter(np.arange(0.0, 100.0, 0.02))
    monkeypatch.setattr(base.time, "monotonic", lambda: next(wall))
    rig = Rig(skill("synergy_grasp", primitive="tripod", duration_s=1.0),
              blackboard={"detection": fake_detection("bulb")})
    _, ticks = rig.run()
    beats = rig.cell.hand.names().count("heartbeat")
    assert HEARTBEAT_PERIOD_S == 0.015 and beats == pytest.approx(ticks, abs=1) and beats > 30


def test_synergy_grasp_without_contact_fails():
    rig = Rig(skill("synergy_grasp", primitive="power"), blackboard={"detection": fake_detection("bulb")})
    rig.cell.hand.outcome = "done"
    assert rig.run()[0] == F
    assert rig.root.children[0].feedback_message == "hand closed along the whole plan without touching the object"


def test_synergy_grasp_that_touched_then_closed_on_nothing_says_the_grip_was_lost():
    """Fingers that pressed while closing, then a plan that ends with nothing held: the object slipped out."""
    import dataclasses

    rig = Rig(skill("synergy_grasp", primitive="tripod"), blackboard={"detection": fake_detection("bulb")})
    hand = rig.cell.hand
    hand.outcome = "done"
    plain = hand.state

    def touching_while_closing():
        s = plain()
        return dataclasses.replace(s, force_n=np.full(6, 0.8)) if s.goal_status == "active" else s

    hand.state = touching_while_closing
    assert rig.run()[0] == F
    message = rig.root.children[0].feedback_message
    assert message.startswith("grip lost while closing: the fingers touched the object (up to 0.80 N)")


def test_synergy_grasp_planning_error_is_reported():
    rig = Rig(skill("synergy_grasp", primitive="power"), blackboard={"detection": fake_detection("bulb")})
    rig.cell.synergy.error = RuntimeError("ksyn/fake/synergy/plan: ModelFileError: no model for 'power'")
    assert rig.run() == (F, 1)
    assert rig.root.children[0].feedback_message.startswith("grasp planning failed: ksyn/fake/synergy/plan")


def test_synergy_grasp_halted_stops_the_hand():
    g = skill("synergy_grasp", primitive="tripod")
    rig = Rig(g, blackboard={"detection": fake_detection("bulb")})
    for _ in range(5):
        assert rig.tick() == R
    rig.root.stop(INV)
    assert rig.cell.hand.names()[-1] == "stop" and rig.cell.hand.status == "aborted"


def test_synergy_grasp_refused_goal_fails_with_the_hands_reason():
    class Refused:
        def done(self):
            return True

        def result(self):
            raise RuntimeError("ksyn/fake/hand/goal: ValueError: position out of limits")

    rig = Rig(skill("synergy_grasp", primitive="tripod"), blackboard={"detection": fake_detection("bulb")})
    rig.cell.hand.follow = lambda goal: Refused()
    assert rig.run()[0] == F
    assert "hand refused the goal: ksyn/fake/hand/goal: ValueError: position out of limits" in \
        rig.root.children[0].feedback_message


def test_synergy_grasp_one_threshold_only():
    assert SKILLS["synergy_grasp"].check_combination({"force_threshold_n": 2.0, "current_threshold_a": 0.5})
    with pytest.raises(UserInputError, match="out of range"):
        skill("synergy_grasp", primitive="tripod", current_threshold_a=-1.0)


# -- manipulate ----------------------------------------------------------------------------------------
VIA = [{"t": 0.0, "e": [-0.19, 0.21]}, {"t": 2.0, "e": [-0.05, 0.37]}]


def test_manipulate_requests_via_points_and_priorities():
    groups = [{"fingers": ["thumb_bend", "little"], "weight": 0.5}, {"fingers": ["index", "middle"], "weight": 0.5}]
    rig = Rig(skill("manipulate", primitive="rotation", via_points=VIA, priorities=groups, force_band=[1.0, 5.0]),
              blackboard={"grasp": grasp_result()})
    rig.cell.hand.held = True
    status, ticks = rig.run()
    assert status == S and ticks == pytest.approx(101, abs=3)   # 2 s of plan
    req = rig.cell.synergy.calls[0][1]
    assert req["via_points"] == VIA and req["duration_s"] == 2.0 and "start" not in req   # via[0] at t=0
    assert req["priorities"] == [{"joints": ["thumb_bend", "little"], "weight": 0.5},
                                 {"joints": ["index", "middle"], "weight": 0.5}]
    plan_goal = [c[1] for c in rig.cell.hand.calls if c[0] == "follow"][0]
    np.testing.assert_allclose(plan_goal.synergy[0], [-0.19, 0.21])
    np.testing.assert_allclose(plan_goal.synergy[-1], [-0.05, 0.37])
    out = rig.read("manipulation")
    assert out["first_grip_force_n"] == pytest.approx(2.38) and out["grip_force_n"] == pytest.approx(3.57)
    assert rig.root.children[0].feedback_message == "rotation done, grip force 2.38 -> 3.57 N"


def test_manipulate_force_leaving_the_band_stops_the_hand():
    rig = Rig(skill("manipulate", primitive="rotation", via_points=VIA, force_band=[1.0, 3.0], band_grace_s=0.1),
              blackboard={"grasp": grasp_result()})
    rig.cell.hand.held = True
    status, ticks = rig.run()
    assert status == F
    msg = rig.root.children[0].feedback_message
    assert "left the band [1, 3] N for more than 0.1 s" in msg
    assert rig.cell.hand.names()[-1] == "stop"
    # the fake raises 2.38 -> 3.57 N in 8 steps: 3.12 N > 3 N from step 5 (t = 1.25 s, seen at the tick of
    # 1.26 s); failing needs more than the 0.1 s grace: the tick of t = 1.38 s, the 70th (±1 for rounding)
    assert ticks == pytest.approx(70, abs=1)
    assert msg.startswith("grip force 3.12 N")


def test_manipulate_validation_of_band_and_times_and_groups():
    msgs = [m for _, m in SKILLS["manipulate"].check_combination({
        "force_band": [5.0, 1.0], "via_points": [{"t": 1.0, "e": [0, 0]}, {"t": 0.5, "e": [0]}],
        "priorities": [{"fingers": ["index"], "weight": 0.5}, {"fingers": ["index", "ring"], "weight": 0.5}]})]
    assert msgs == ["force_band must be [lo, hi] with lo < hi, got [5.0, 1.0]",
                    "via-point times must increase, got [1.0, 0.5]",
                    "via-points must all have the same number of synergy values, got [1, 2]",
                    "finger(s) index in more than one priority group"]
    # finger names are joints of the published hands (the synergy model checks its own hand's)
    assert set(hm.joint_names) <= set(published_joint_names())


def test_manipulate_without_grasp_fails():
    rig = Rig(skill("manipulate", primitive="rotation", via_points=VIA), blackboard={"grasp": None})
    assert rig.run() == (F, 1)
    assert "no grasp under 'grasp' (run synergy_grasp first)" in rig.root.children[0].feedback_message


# -- move_arm, open_hand, wait --------------------------------------------------------------------------
def test_move_arm_relative_to_a_detection_and_halting():
    det = fake_detection("socket")
    rig = Rig(skill("move_arm", relative_to="target", offset=[0.0, 0.0, 0.15], speed_mps=0.5),
              blackboard={"target": det})
    assert rig.run()[0] == S
    np.testing.assert_allclose(rig.cell.arm.pose.position_m, det.centroid_base + [0.0, 0.0, 0.15])
    m = skill("move_arm", offset=[0.0, 0.0, 0.1])
    rig = Rig(m)
    assert rig.tick() == R
    rig.root.stop(INV)
    assert rig.cell.arm.names() == ["move", "stop"]


def test_move_arm_timeout():
    rig = Rig(skill("move_arm", position=[0.3, 0.0, 2.4], speed_mps=0.1, timeout_s=1.0))
    status, ticks = rig.run()
    assert status == F and ticks == pytest.approx(51, abs=1)    # fails once t > 1 s
    assert rig.root.children[0].feedback_message == "arm did not reach [0.300, 0.000, 2.400] m within 1 s"


def test_open_hand_and_wait_on_the_cell_clock():
    rig = Rig(skill("open_hand", settle_s=0.1), skill("wait", seconds=0.5))
    status, ticks = rig.run()
    # open: settles after 0.1 s (tick 6); wait: 0.5 s more (26 ticks, the first in the same tick)
    assert status == S and ticks == 31
    assert rig.cell.hand.names()[0] == "open"


def test_manipulate_starts_at_the_grasp_when_no_via_point_at_zero():
    rig = Rig(skill("manipulate", primitive="press", via_points=[{"t": 1.0, "e": [0.14, 0.48]}]),
              blackboard={"grasp": grasp_result((-0.11, 0.38))})
    rig.cell.hand.held = True
    assert rig.run()[0] == S
    req = rig.cell.synergy.calls[0][1]
    assert req["start"] == [-0.11, 0.38] and req["duration_s"] == 1.0


def test_refusal_that_arrives_late_is_still_seen():
    """The hand's ack comes after the first polls, while its state does not change: still FAILURE."""
    class LateRefusal:
        def __init__(self):
            self.polls = 0

        def done(self):
            self.polls += 1
            return self.polls > 3

        def result(self):
            raise RuntimeError("ksyn/fake/hand/goal: goal rejected")

    rig = Rig(skill("synergy_grasp", primitive="tripod"), blackboard={"detection": fake_detection("bulb")})
    rig.cell.hand.follow = lambda goal: LateRefusal()
    status, ticks = rig.run()
    assert status == F and ticks == 4
    assert "hand refused the goal: ksyn/fake/hand/goal: goal rejected" in rig.root.children[0].feedback_message
