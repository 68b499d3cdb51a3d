"""The simulated hand (the INSPIRE spec): actuators, contact stop, the paper's force bands, watchdog, limits."""

from __future__ import annotations

import logging
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ksyn_inspire.spec import SPEC as hm
from ksyn_sim import hand_calibration as hc
from ksyn_sim.hand import HandSim, SimHand

from ksyn_runtime.backends import HandBackend
from ksyn_runtime.clock import SimClock
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.messages import HandCommand, HandGoal
from ksyn_runtime.objects import OBJECTS, get_object

TRIPOD = [2, 3, 4]          # middle, index, thumb bend


def min_jerk(n: int, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, duration_s, n)
    s = t / duration_s
    return t, 10 * s**3 - 15 * s**4 + 6 * s**5


def grasp_goal(label: str, squeeze_rad: float = hm.grasp_squeeze_rad, duration_s: float = 1.5,
               **kw) -> HandGoal:
    """A grasp plan like the synergy model's: open hand → squeezed grasp posture, stop on contact."""
    obj = get_object(label)
    target = hm.grasp_posture(obj.grasp_width_m, obj.grasp, squeeze_rad)
    t, s = min_jerk(31, duration_s)
    theta = hm.open_posture_rad + s[:, None] * (target - hm.open_posture_rad)
    return HandGoal(joint_names=hm.joint_names, goal_id=f"grasp-{label}", t_s=t, position_rad=theta, stop_on_contact=True,
                    object_label=label, object_extent_m=obj.extent_m, **kw)


def test_satisfies_the_backend_protocol_and_is_registered():
    from ksyn_runtime.registry import default_registry

    hand = default_registry().create("hand", "sim", clock=SimClock(), cell={})
    assert isinstance(hand, SimHand) and isinstance(hand, HandBackend)
    assert hand.joint_names == hm.joint_names
    with pytest.raises(UserInputError, match="unknown parameter.*stifness"):
        SimHand(clock=SimClock(), cell={}, stifness=3)
    with pytest.raises(UserInputError, match="watchdog_s"):
        SimHand(clock=SimClock(), cell={}, watchdog_s=0)


def test_free_motion_is_rate_limited_then_first_order():
    sim = HandSim()
    closed = hm.lower_rad.copy()
    sim.command(HandCommand(mode="position", joint_names=hm.joint_names, position_rad=closed, speed=1.0))
    sim.advance(0.2)
    travelled = hm.open_posture_rad - sim.actuator
    assert np.all(travelled <= hm.max_speed_rad_s * 0.2 + 1e-9)
    assert np.all(travelled >= 0.9 * hm.max_speed_rad_s * 0.2)       # at full speed, rate-limited
    state = sim.state()
    assert state.finger_status == ["moving"] * 6
    np.testing.assert_allclose(state.current_a, hm.free_current_a)
    sim.advance(1.0)                                                  # 0.8 s stroke + lag
    state = sim.state()
    np.testing.assert_allclose(state.position_rad, closed, atol=1e-5)
    assert state.finger_status == ["reached"] * 6 and np.all(state.current_a == 0)
    # a small step is not rate-limited: after one time constant e^-1 of it is left
    sim.command(HandCommand(mode="position", joint_names=hm.joint_names, position_rad=closed + 0.01))
    sim.advance(hm.actuator_tau_s)
    np.testing.assert_allclose(closed + 0.01 - sim.actuator, 0.01 * np.exp(-1), rtol=0.02)
    # half speed: half the travel
    sim.command(HandCommand(mode="open", speed=0.5))
    sim.advance(0.2)
    assert np.all(sim.actuator - closed - 0.01 <= 0.5 * hm.max_speed_rad_s * 0.2 + 1e-9)


@pytest.mark.parametrize("label", ["bulb", "lemon", "spray", "cube", "coke_can"])
def test_grasp_stops_on_the_current_threshold(label):
    sim = HandSim()
    sim.follow(grasp_goal(label))
    sim.advance(3.0)
    state = sim.state()
    engaged = hm.engaged_mask(get_object(label).grasp) & hm.closing_mask
    assert state.goal_status == "contact"
    np.testing.assert_allclose(state.force_n[engaged], hm.grasp_force_n, atol=1e-6)
    assert np.all(state.force_n[~engaged] == 0)
    assert state.grip_force_n == pytest.approx(hm.grasp_force_n)
    assert [state.finger_status[i] for i in np.flatnonzero(engaged)] == ["contact"] * engaged.sum()
    # held still: the current is the load's only, below the moving threshold
    np.testing.assert_allclose(state.current_a[engaged], hm.current_per_newton_a[engaged] * hm.grasp_force_n)
    # the digits rest at the object (joint at contact minus the object's indentation share), not at the plan
    obj = get_object(label)
    contact = hm.contact_posture(obj.grasp_width_m, obj.grasp)
    assert np.all(state.position_rad[engaged] < contact[engaged])
    assert np.all(state.position_rad[engaged] > contact[engaged] - 0.3)


def test_plan_that_stops_short_of_contact_still_closes_until_contact():
    sim = HandSim()
    sim.follow(grasp_goal("bulb", squeeze_rad=-0.05))      # the plan ends 0.05 rad before touching
    sim.advance(4.0)
    state = sim.state()
    assert state.goal_status == "contact"
    np.testing.assert_allclose(state.force_n[TRIPOD], hm.grasp_force_n, atol=1e-6)


def test_own_current_limit_sets_the_grasp_force_and_no_object_means_no_force():
    sim = HandSim()
    sim.follow(grasp_goal("bulb", current_limit_a=np.full(6, 0.45)))
    sim.advance(3.0)
    np.testing.assert_allclose(sim.state().force_n[TRIPOD], (0.45 - 0.05) / 0.10, atol=1e-6)
    sim = HandSim()
    goal = grasp_goal("bulb")
    goal.object_label, goal.object_extent_m = "", None
    sim.follow(goal)
    sim.advance(3.0)
    state = sim.state()
    assert state.goal_status == "done" and state.grip_force_n == 0 and np.all(state.force_n == 0)


@pytest.fixture(scope="module")
def synergies():
    return hc.calibration_synergies()


@pytest.mark.parametrize("name", list(hc.PAPER_TASKS))
def test_manipulation_force_rises_into_the_papers_band(name, synergies):
    """Grasp (tripod) then the paper's via-points in synergy space: 2.38 N → 3.57 / 4.16 / 4.76 N."""
    task = hc.PAPER_TASKS[name]
    E = synergies
    sim = HandSim()
    sim.follow(grasp_goal(name))
    sim.advance(3.0)
    grasped = sim.state()
    assert grasped.goal_status == "contact"
    assert abs(grasped.grip_force_n - task.grip_start_n) <= 0.3
    # θ = E e + θ0 (Eq. 8) from the first via-point to the last, θ0 placing the start at the grasp
    theta0 = grasped.target_rad - E @ np.asarray(task.start)
    t, s = min_jerk(41, 2.0)
    e = np.asarray(task.start) + s[:, None] * task.delta_e
    sim.follow(HandGoal(joint_names=hm.joint_names, goal_id="manipulate", t_s=t, position_rad=e @ E.T + theta0, synergy=e))
    forces = []
    for _ in range(25):
        sim.advance(0.1)
        forces.append(sim.state().grip_force_n)
    final = sim.state()
    assert final.goal_status == "done"
    assert abs(forces[-1] - task.grip_end_n) <= 0.4
    assert np.all(np.diff(forces) >= -1e-9)                     # pressing in: the force only rises
    assert forces[0] < task.grip_start_n + 0.1                  # no jump at the start of the plan
    np.testing.assert_allclose(final.synergy, task.end)
    # the static Eq. 4 prediction and the simulated hand agree
    assert forces[-1] - grasped.grip_force_n == pytest.approx(hc.predicted_rise_n(E, task), abs=0.05)


def test_open_releases_the_object():
    sim = HandSim()
    sim.follow(grasp_goal("lemon"))
    sim.advance(3.0)
    sim.command(HandCommand(mode="open"))
    sim.advance(1.5)
    state = sim.state()
    assert state.grip_force_n == 0 and np.all(state.force_n == 0)
    np.testing.assert_allclose(state.position_rad, hm.open_posture_rad, atol=1e-5)
    assert state.goal_status == "contact"       # a finished goal keeps its outcome


def test_a_goal_a_few_microradians_past_a_limit_is_clamped_without_a_warning(caplog):
    """A goal starting from a measured posture a hair past a limit (soft joint limits) is not the plan's mistake."""
    sim = HandSim()
    theta = np.stack([hm.upper_rad + 5e-6, hm.upper_rad - 0.1])
    with caplog.at_level(logging.WARNING, logger="ksyn.hand"):
        sim.follow(HandGoal(joint_names=hm.joint_names, goal_id="g", t_s=np.array([0.0, 0.5]), position_rad=theta))
    assert "clamped" not in caplog.text
    sim.advance(1.0)
    assert np.all(sim.state().position_rad <= hm.upper_rad)


def test_out_of_limit_goals_are_clamped_with_a_warning_and_bad_ones_rejected(caplog):
    sim = HandSim()
    theta = np.tile(hm.lower_rad - 0.3, (2, 1))
    with caplog.at_level(logging.WARNING, logger="ksyn.sim.hand"):
        sim.follow(HandGoal(joint_names=hm.joint_names, goal_id="g", t_s=np.array([0.0, 0.5]), position_rad=theta))
    assert "clamped" in caplog.text and "thumb_rotation" in caplog.text and "0.3000 rad outside" in caplog.text
    sim.advance(2.0)
    np.testing.assert_allclose(sim.state().position_rad, hm.lower_rad, atol=1e-5)
    with pytest.raises(ValueError, match="finite"):
        sim.follow(HandGoal(joint_names=hm.joint_names, goal_id="g", t_s=np.array([0.0, 1.0]), position_rad=np.full((2, 6), np.nan)))
    with pytest.raises(ValueError, match="shape"):
        sim.follow(HandGoal(joint_names=hm.joint_names, goal_id="g", t_s=np.array([0.0, 1.0]), position_rad=np.zeros((2, 5))))
    with pytest.raises(ValueError, match="decrease"):
        sim.follow(HandGoal(joint_names=hm.joint_names, goal_id="g", t_s=np.array([1.0, 0.0]), position_rad=np.zeros((2, 6))))
    with pytest.raises(ValueError, match="unknown mode 'grip'"):
        sim.command(HandCommand(mode="grip"))


def test_deterministic_given_a_seed():
    def run(seed):
        sim = HandSim(force_noise_n=0.05, seed=seed)
        sim.follow(grasp_goal("bulb"))
        out = []
        for _ in range(30):
            sim.advance(0.1)
            out.append(sim.state().force_n)
        return np.array(out)

    a, b, c = run(1), run(1), run(2)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_threaded_hand_on_a_fast_clock_matches_the_model():
    clock = SimClock(rate=20.0)
    hand = SimHand(clock=clock, cell={}, watchdog_s=1.0)
    hand.connect()
    try:
        hand.follow(grasp_goal("bulb"))
        deadline = time.monotonic() + 5.0
        while hand.state().goal_status == "active" and time.monotonic() < deadline:
            time.sleep(0.01)
        state = hand.state()
    finally:
        hand.disconnect()
    assert state.goal_status == "contact"
    assert state.grip_force_n == pytest.approx(hm.grasp_force_n, abs=1e-6)
    assert not hand._loop.started


class WallStub:
    """An injected watchdog clock: seconds that move only when the test says so."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _slow_close() -> HandGoal:
    t, s = min_jerk(11, 10.0)
    theta = hm.open_posture_rad + s[:, None] * (hm.lower_rad - hm.open_posture_rad)
    return HandGoal(joint_names=hm.joint_names, goal_id="slow", t_s=t, position_rad=theta)


def test_watchdog_holds_the_posture_when_feeding_stops_and_the_next_goal_is_accepted():
    wall = WallStub()
    sim = HandSim(watchdog_s=0.2, watchdog_clock=wall)
    sim.follow(_slow_close())
    sim.advance(0.5)
    wall.t = 0.19
    assert not sim.check_watchdog() and sim.state().goal_status == "active"
    wall.t = 0.21                                      # nobody fed it for more than 0.2 s
    assert sim.check_watchdog() and not sim.check_watchdog()      # trips once
    first = sim.state()
    sim.advance(0.1)
    second = sim.state()
    assert first.goal_status == "watchdog" and "heartbeat" in first.fault
    np.testing.assert_allclose(first.position_rad, second.position_rad, atol=1e-3)
    assert np.all(first.position_rad > hm.lower_rad + 0.5)       # stopped early in the 10 s motion
    # a hold, not a latched fault: the next goal runs, and the fault text is gone
    sim.follow(HandGoal(joint_names=hm.joint_names, goal_id="again", t_s=np.array([0.0, 0.3]),
                        position_rad=np.vstack([second.position_rad, hm.open_posture_rad])))
    assert sim.state().fault == "" and sim.state().goal_status == "active"
    sim.advance(1.0)
    assert sim.state().goal_status == "done"
    np.testing.assert_allclose(sim.state().position_rad, hm.open_posture_rad, atol=1e-5)
    # a command after a watchdog hold is accepted too
    sim.follow(_slow_close())
    wall.t = 1.0
    assert sim.check_watchdog()
    sim.command(HandCommand(mode="open"))
    assert sim.state().fault == ""
    sim.advance(1.0)
    np.testing.assert_allclose(sim.state().position_rad, hm.open_posture_rad, atol=1e-5)


def test_heartbeats_keep_the_goal_alive_and_stop_holds():
    wall = WallStub()
    hand = SimHand(clock=SimClock(rate=1.0), cell={}, watchdog_s=1.0, watchdog_clock=wall)
    sim = hand.sim
    sim.follow(_slow_close())
    for k in range(8):                                 # 0.5 s apart, 4 s in all: more than the 1 s watchdog
        sim.advance(0.5)
        wall.t = 0.5 * (k + 1)
        hand.command(HandCommand(mode="heartbeat"))
        assert not sim.check_watchdog()
    assert hand.state().goal_status == "active"
    hand.stop()
    held = sim.state()
    sim.advance(0.1)
    later = sim.state()
    assert held.goal_status == "aborted"
    np.testing.assert_allclose(later.position_rad, held.position_rad, atol=1e-3)


def test_the_cell_names_the_spec_the_sim_hand_simulates():
    hand = SimHand(clock=SimClock(), cell={}, spec="inspire")
    assert hand.spec is hm and hand.joint_names == hm.joint_names
    with pytest.raises(UserInputError, match="no hand spec named 'allegro'; published: .*inspire"):
        SimHand(clock=SimClock(), cell={}, spec="allegro")
    with pytest.raises(ValueError, match="joint_names .* are not those of hand 'inspire'"):
        HandSim().follow(HandGoal(joint_names=("a", "b"), goal_id="x", t_s=np.array([0.0]),
                                  position_rad=np.zeros((1, 2))))


def test_the_object_table_is_the_truth_and_unknown_objects_use_the_perceived_extent():
    from ksyn_sim.hand import ContactObject

    bulb = ContactObject.from_goal("bulb", np.array([0.02, 0.03, 0.04]), hm)    # a poor perception
    assert bulb.width_m == pytest.approx(get_object("bulb").grasp_width_m)
    assert bulb.engaged.tolist() == [False, False, True, True, True, False]
    thing = ContactObject.from_goal("thing", np.array([0.09, 0.05, 0.07]), hm)
    assert thing.width_m == pytest.approx(0.07)
    assert thing.engaged.tolist() == [True, True, True, True, True, False]
    assert ContactObject.from_goal("", None, hm) is None
    with pytest.raises(ValueError, match="object_extent_m"):
        ContactObject.from_goal("thing", np.array([0.1, np.nan, 0.1]), hm)
    sim = HandSim()
    sim.follow(HandGoal(joint_names=hm.joint_names, goal_id="g", t_s=np.array([0.0, 1.0]), position_rad=np.tile(hm.lower_rad, (2, 1)),
                        stop_on_contact=True, object_label="thing", object_extent_m=np.array([0.09, 0.05, 0.07])))
    sim.advance(3.0)
    state = sim.state()
    assert state.goal_status == "contact"
    np.testing.assert_allclose(state.force_n[:5], hm.grasp_force_n, atol=1e-6)


@settings(max_examples=15, deadline=None)
@given(st.sampled_from(sorted(o for o in OBJECTS if OBJECTS[o].grasp_width_m < hm.max_width_m)),
       st.floats(min_value=0.15, max_value=0.8))
def test_any_object_stops_at_the_force_its_current_limit_allows(label, limit_a):
    sim = HandSim()
    sim.follow(grasp_goal(label, current_limit_a=np.full(6, limit_a)))
    sim.advance(4.0)
    state = sim.state()
    engaged = hm.engaged_mask(OBJECTS[label].grasp) & hm.closing_mask
    expected = min((limit_a - hm.free_current_a[0]) / hm.current_per_newton_a[0], sim.safety_force_n)
    assert state.goal_status == "contact"
    # A digit squeezing a thin object hard can have its commanded reference bottom out at the joint
    # limit first (eraser, 0.75 A: the thumb's reference reaches the limit at 6.3 N while the object
    # still holds the digit off it); it then presses less, never more.
    bottomed = np.isclose(state.target_rad, hm.lower_rad, atol=1e-3)
    np.testing.assert_allclose(state.force_n[engaged & ~bottomed], expected, atol=1e-6)
    assert np.all(state.force_n[engaged & bottomed] <= expected + 1e-6)
    assert np.any(engaged & ~bottomed) or expected > hm.grasp_force_n
    assert np.all(state.current_a <= limit_a + 1e-9)


def test_a_digit_that_lets_go_counts_as_zero_in_the_grip_force():
    sim = HandSim()
    sim.follow(grasp_goal("bulb"))
    sim.advance(3.0)
    held = sim.state().target_rad
    opened = held.copy()
    opened[3] += 0.5                                   # the index lets go, the others keep pressing
    sim.follow(HandGoal(joint_names=hm.joint_names, goal_id="release-index", t_s=np.array([0.0, 0.5]), position_rad=np.vstack([held, opened])))
    sim.advance(1.0)
    state = sim.state()
    assert state.force_n[3] == 0 and state.goal_status == "done"
    np.testing.assert_allclose(state.force_n[[2, 4]], hm.grasp_force_n, atol=1e-6)
    assert state.grip_force_n == pytest.approx(2 * hm.grasp_force_n / 3)


def _wait_for(hand: SimHand, goal_id: str, timeout_s: float = 10.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        state = hand.state()
        if state.goal_id == goal_id and state.goal_status != "active":
            return state
        hand.command(HandCommand(mode="heartbeat"))
        time.sleep(0.005)
    raise AssertionError(f"goal {goal_id} still active after {timeout_s} s")


@pytest.mark.parametrize("name", list(hc.PAPER_TASKS))
def test_the_threaded_backend_on_a_fast_clock_gives_the_same_bands(name, synergies):
    task, E = hc.PAPER_TASKS[name], synergies
    hand = SimHand(clock=SimClock(rate=20.0), cell={}, watchdog_clock=lambda: 0.0)    # no watchdog trips
    hand.connect()
    try:
        hand.follow(grasp_goal(name))
        grasped = _wait_for(hand, f"grasp-{name}")
        theta0 = grasped.target_rad - E @ np.asarray(task.start)
        t, s = min_jerk(41, 2.0)
        e = np.asarray(task.start) + s[:, None] * task.delta_e
        hand.follow(HandGoal(joint_names=hm.joint_names, goal_id="manipulate", t_s=t, position_rad=e @ E.T + theta0, synergy=e))
        final = _wait_for(hand, "manipulate")
    finally:
        hand.disconnect()
    assert grasped.goal_status == "contact" and abs(grasped.grip_force_n - task.grip_start_n) <= 0.3
    assert final.goal_status == "done" and abs(final.grip_force_n - task.grip_end_n) <= 0.4
