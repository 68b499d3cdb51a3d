"""The goal tracker both hands share: interpolation, goal end, watchdog (on an injected clock), echo."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ksyn_inspire.spec import SPEC

from ksyn_runtime.hands.goals import check_command, check_goal
from ksyn_runtime.hands.tracker import GoalTracker
from ksyn_runtime.messages import HandCommand, HandGoal

N = SPEC.n_joints


class Wall:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _goal(t, pos, **kw):
    return check_goal(HandGoal(goal_id="g", joint_names=SPEC.joint_names, t_s=np.asarray(t, float),
                               position_rad=np.asarray(pos, float), **kw), SPEC)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.01, 0.5), min_size=2, max_size=8), st.floats(0.0, 4.0), st.integers(0, 2**31))
def test_reference_is_linear_interpolation_clamped_to_the_limits(steps, tau, seed):
    t = np.cumsum(steps)
    pos = np.random.default_rng(seed).uniform(SPEC.lower_rad - 0.2, SPEC.upper_rad + 0.2, (t.size, N))
    g = _goal(t, pos)
    tracker = GoalTracker(SPEC)
    tracker.start(g, 10.0, SPEC.open_posture_rad, np.zeros(N, bool))
    ref = tracker.reference(10.0 + tau)
    want = np.array([np.interp(min(tau, g.t_s[-1]), g.t_s, g.position_rad[:, j]) for j in range(N)])
    np.testing.assert_allclose(ref, want, atol=1e-12)
    assert np.all(ref >= SPEC.lower_rad) and np.all(ref <= SPEC.upper_rad)


def test_holding_digits_follow_the_goal_relative_to_where_they_hold():
    pos = np.stack([SPEC.open_posture_rad - 0.5, SPEC.open_posture_rad - 0.7])
    g = _goal([0.0, 1.0], pos)
    tracker = GoalTracker(SPEC)
    holding = np.zeros(N, bool)
    holding[3] = True
    here = SPEC.open_posture_rad - 1.0
    tracker.start(g, 0.0, here, holding)
    ref = tracker.reference(1.0)
    assert ref[3] == pytest.approx(here[3] - 0.2)              # increment from where it holds
    assert ref[2] == pytest.approx(pos[1, 2])                  # free digits: absolute
    # a one-sample goal is a point target: always absolute
    tracker.start(_goal([0.0], pos[:1]), 0.0, here, holding)
    assert tracker.reference(0.5)[3] == pytest.approx(pos[0, 3])


def test_outcome_contact_done_and_settle_abort():
    tracker = GoalTracker(SPEC)
    none = np.zeros(N, bool)
    some = none.copy()
    some[3] = True
    tracker.start(_goal([0.0, 1.0], np.tile(SPEC.lower_rad, (2, 1)), stop_on_contact=True), 0.0,
                  SPEC.open_posture_rad, none)
    assert tracker.outcome(0.5, some, ~some, none) is None                   # others still closing
    assert tracker.outcome(0.5, some, none, none) == "contact"               # stopped, none closing
    tracker.start(_goal([0.0, 1.0], np.tile(SPEC.lower_rad, (2, 1))), 0.0, SPEC.open_posture_rad, none)
    assert tracker.outcome(0.9, none, none, ~none) is None                   # its time is not over
    assert tracker.outcome(1.0, none, none, ~none) == "done"
    assert tracker.outcome(1.5, none, none, none) is None
    assert tracker.outcome(3.5, none, none, none, settle_s=2.0) == "aborted"
    assert tracker.end("done", 1.2) and tracker.status == "done" and not tracker.end("aborted", 1.3)
    with pytest.raises(ValueError, match="goal status"):
        tracker.end("finished", 2.0)


def test_synergy_echo_follows_the_goal_and_freezes_at_its_end():
    g = _goal([0.0, 2.0], np.tile(SPEC.open_posture_rad, (2, 1)), synergy=np.array([[0.0, 1.0], [1.0, 3.0]]))
    tracker = GoalTracker(SPEC)
    tracker.start(g, 5.0, SPEC.open_posture_rad, np.zeros(N, bool))
    np.testing.assert_allclose(tracker.synergy(6.0), [0.5, 2.0])
    tracker.end("aborted", 6.5)
    np.testing.assert_allclose(tracker.synergy(9.0), [0.75, 2.5])


def test_watchdog_trips_once_then_a_new_goal_or_command_clears_it():
    wall = Wall()
    tracker = GoalTracker(SPEC, watchdog_s=0.2, watchdog_clock=wall)
    assert not tracker.watchdog(moving=True) and not tracker.watchdog(moving=False)
    wall.t = 1.0
    assert not tracker.watchdog(moving=False)                  # idle: nothing to guard
    tracker.start(_goal([0.0, 5.0], np.tile(SPEC.lower_rad, (2, 1))), 0.0, SPEC.open_posture_rad,
                  np.zeros(N, bool))
    wall.t = 1.15
    tracker.feed()                                             # a heartbeat
    wall.t = 1.3
    assert not tracker.watchdog(moving=True)
    wall.t = 1.36
    assert tracker.watchdog(moving=True) and "0.2 s" in tracker.watchdog_fault
    assert not tracker.watchdog(moving=True)                   # once per silence
    tracker.end("watchdog", 1.36)
    tracker.accept()                                           # the next goal or command
    assert tracker.watchdog_fault == "" and not tracker.watchdog(moving=True)
    with pytest.raises(ValueError, match="watchdog_s"):
        GoalTracker(SPEC, watchdog_s=0)


def test_goals_and_commands_for_another_hand_are_refused():
    with pytest.raises(ValueError, match="joint_names .* are not those of hand 'inspire'"):
        check_goal(HandGoal(goal_id="x", joint_names=SPEC.joint_names[::-1], t_s=np.array([0.0]),
                            position_rad=SPEC.open_posture_rad[None]), SPEC)
    with pytest.raises(ValueError, match="joint_names"):
        check_command(HandCommand(mode="position", position_rad=SPEC.open_posture_rad), SPEC)
    assert check_command(HandCommand(mode="open"), SPEC) is None
    target = check_command(HandCommand(mode="position", joint_names=SPEC.joint_names,
                                       position_rad=SPEC.upper_rad + 0.1), SPEC)
    np.testing.assert_allclose(target, SPEC.upper_rad)


def test_a_goal_past_the_hands_force_or_current_or_a_day_is_clamped_with_a_warning_or_refused(caplog):
    """A hostile `hand/goal`: force_limit_n=1e9 went to the INSPIRE as FORCE_SET 1000 g without a word."""
    pos = np.tile(SPEC.open_posture_rad, (2, 1))

    def goal(**kw):
        args = dict(goal_id="h", joint_names=SPEC.joint_names, t_s=np.array([0.0, 1.0]), position_rad=pos)
        return check_goal(HandGoal(**{**args, **kw}), SPEC)

    with caplog.at_level("WARNING", logger="ksyn.hand"):
        g = goal(force_limit_n=1e9, current_limit_a=np.full(SPEC.n_joints, 50.0))
    np.testing.assert_allclose(g.force_limit_n, SPEC.max_force_n)
    np.testing.assert_allclose(g.current_limit_a, SPEC.stall_current_a)
    text = caplog.text
    assert "force_limit_n" in text and "12" in text and "current_limit_a" in text and "1.2" in text
    caplog.clear()
    with caplog.at_level("WARNING", logger="ksyn.hand"):
        np.testing.assert_allclose(goal(force_limit_n=3.0).force_limit_n, 3.0)
    assert caplog.text == ""
    with pytest.raises(ValueError, match=r"lasts 1e\+09 s.*at most 3600 s"):
        goal(t_s=np.array([0.0, 1e9]))
