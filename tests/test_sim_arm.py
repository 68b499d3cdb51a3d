"""The kinematic sim arm: straight lines at the goal's speed, slerp, workspace limits, stop."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ksyn_sim.arm import SimArm, quaternion_slerp, rotation_angle_rad

from ksyn_runtime.backends import ArmBackend
from ksyn_runtime.clock import ManualClock
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.messages import ArmGoal, Pose

DOWN = np.array([0.0, 1.0, 0.0, 0.0])     # tool z pointing down: 180° about x


def goal(xyz, q=(1.0, 0.0, 0.0, 0.0), speed=0.25, goal_id="g") -> ArmGoal:
    return ArmGoal(goal_id=goal_id, pose=Pose(position_m=np.asarray(xyz, float), orientation=np.asarray(q, float)),
                   speed_mps=speed)


def test_protocol_and_registry():
    from ksyn_runtime.registry import default_registry

    arm = default_registry().create("arm", "sim", clock=ManualClock(), cell={})
    assert isinstance(arm, SimArm) and isinstance(arm, ArmBackend)
    np.testing.assert_allclose(arm.state().pose.position_m, [0.30, 0.0, 0.40])


def test_straight_line_at_the_goal_speed():
    clock = ManualClock()
    arm = SimArm(clock=clock)
    arm.move(goal([0.30, 0.30, 0.00], speed=0.25))    # 0.5 m away: 2 s at 0.25 m/s
    clock.t = 1.0
    mid = arm.state()
    assert mid.goal_status == "active"
    np.testing.assert_allclose(mid.pose.position_m, [0.30, 0.15, 0.20])
    clock.t = 2.0
    end = arm.state()
    assert end.goal_status == "done" and end.goal_id == "g"
    np.testing.assert_allclose(end.pose.position_m, [0.30, 0.30, 0.00])


def test_speed_is_capped_and_rotation_is_slerped():
    clock = ManualClock()
    arm = SimArm(clock=clock, max_speed_mps=0.5, max_angular_speed_rad_s=10.0)
    arm.move(goal([0.30, 0.0, -0.0], q=DOWN, speed=5.0))      # 0.4 m: 0.8 s at the cap
    clock.t = 0.4
    half = arm.state().pose
    np.testing.assert_allclose(half.position_m, [0.30, 0.0, 0.20])
    assert rotation_angle_rad(np.array([1.0, 0, 0, 0]), half.orientation) == pytest.approx(np.pi / 2)
    clock.t = 0.8
    assert arm.state().goal_status == "done"
    np.testing.assert_allclose(arm.state().pose.orientation, DOWN)


def test_rotation_alone_takes_angle_over_angular_speed():
    clock = ManualClock()
    arm = SimArm(clock=clock, max_angular_speed_rad_s=1.0)
    arm.move(goal([0.30, 0.0, 0.40], q=DOWN))
    clock.t = np.pi - 0.01
    assert arm.state().goal_status == "active"
    clock.t = np.pi
    assert arm.state().goal_status == "done"


@pytest.mark.parametrize(("xyz", "words"), [
    ([1.2, 0.0, 0.3], "beyond the reach of 0.850 m"),
    ([0.02, 0.0, 0.05], "inside the minimum reach"),
    ([0.5, 0.0, -0.2], "below the table limit"),
    ([-0.3, 0.0, 0.0], "straight path"),
])
def test_goals_outside_the_workspace_abort_with_where_and_why(xyz, words):
    clock = ManualClock()
    arm = SimArm(clock=clock, home_m=[0.30, 0.0, 0.05])
    arm.move(goal(xyz, goal_id="far"))
    state = arm.state()
    assert state.goal_status == "aborted" and state.goal_id == "far"
    assert words in state.fault and "far" in state.fault
    if words != "straight path":
        assert f"({xyz[0]:.3f}, {xyz[1]:.3f}, {xyz[2]:.3f}) m" in state.fault
    clock.t = 5.0
    np.testing.assert_allclose(arm.state().pose.position_m, [0.30, 0.0, 0.05])   # did not move


@pytest.mark.parametrize(("bad", "words"), [
    (goal([np.nan, 0, 0.3]), "finite"),
    (goal([0.3, 0, 0.3], q=(0, 0, 0, 0)), "quaternion"),
    (goal([0.3, 0, 0.3], speed=0.0), "speed_mps"),
    (ArmGoal(goal_id="g", pose=Pose(position_m=np.array([0.3, 0, 0.3]), frame_id="camera")), "base frame"),
])
def test_malformed_goals_abort(bad, words):
    arm = SimArm(clock=ManualClock())
    arm.move(bad)
    assert arm.state().goal_status == "aborted" and words in arm.state().fault


def test_stop_holds_where_the_arm_is_and_a_new_goal_replaces_the_old():
    clock = ManualClock()
    arm = SimArm(clock=clock)
    arm.move(goal([0.30, 0.30, 0.00]))
    clock.t = 1.0
    arm.stop()
    clock.t = 3.0
    state = arm.state()
    assert state.goal_status == "aborted" and state.fault == "stopped"
    np.testing.assert_allclose(state.pose.position_m, [0.30, 0.15, 0.20])
    arm.move(goal([0.30, 0.15, 0.45], goal_id="up"))        # 0.25 m from where it stopped: 1 s
    clock.t = 4.0
    assert arm.state().goal_status == "done" and arm.state().goal_id == "up"


def test_bad_parameters_are_user_errors():
    with pytest.raises(UserInputError, match="home_m .* beyond the reach"):
        SimArm(clock=ManualClock(), home_m=[2.0, 0.0, 0.0])
    with pytest.raises(UserInputError, match="min_reach_m"):
        SimArm(clock=ManualClock(), min_reach_m=1.0)
    with pytest.raises(UserInputError, match="max_speed_mps"):
        SimArm(clock=ManualClock(), max_speed_mps=-1)


def test_thread_starts_and_stops():
    from ksyn_runtime.clock import SimClock

    arm = SimArm(clock=SimClock(rate=50.0))
    arm.connect()
    arm.connect()                                  # idempotent
    assert arm._loop.started and arm._loop._thread.is_alive()
    arm.disconnect()
    arm.disconnect()
    assert not arm._loop.started


unit_quaternions = st.lists(st.floats(-1, 1), min_size=4, max_size=4).map(np.array).filter(
    lambda q: np.linalg.norm(q) > 0.1).map(lambda q: q / np.linalg.norm(q))


@settings(max_examples=80)
@given(unit_quaternions, unit_quaternions, st.floats(0, 1))
def test_slerp_is_unit_and_splits_the_angle(q0, q1, s):
    q = quaternion_slerp(q0, q1, s)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    total = rotation_angle_rad(q0, q1)
    assert rotation_angle_rad(q0, q) == pytest.approx(s * total, abs=2e-3)
    assert rotation_angle_rad(q, q1) == pytest.approx((1 - s) * total, abs=2e-3)


inside = st.tuples(st.floats(0.2, 0.6), st.floats(-0.4, 0.4), st.floats(0.0, 0.5))


@settings(max_examples=60)
@given(inside, st.floats(0.05, 2.0), st.floats(0.0, 1.0))
def test_the_tool_stays_on_the_segment_and_never_exceeds_the_speed(xyz, speed, share):
    clock = ManualClock()
    arm = SimArm(clock=clock, max_speed_mps=1.0)
    start = arm.state().pose.position_m
    arm.move(goal(xyz, speed=speed))
    length = float(np.linalg.norm(np.subtract(xyz, start)))
    duration = length / min(speed, 1.0)
    clock.t = share * duration
    p = arm.state().pose.position_m
    travelled = float(np.linalg.norm(p - start))
    assert travelled <= min(speed, 1.0) * clock.t + 1e-9
    assert travelled + float(np.linalg.norm(np.subtract(xyz, p))) == pytest.approx(length, abs=1e-9)
    clock.t = duration + 1e-9
    assert arm.state().goal_status == "done"
