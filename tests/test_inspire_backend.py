"""The `inspire` hand backend against the emulator on a pty: goals, contact stops, watchdog, faults."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from ksyn_inspire import protocol as p
from ksyn_inspire.backend import InspireHand
from ksyn_inspire.emulator import EmulatorConfig, RH56Emulator
from ksyn_inspire.registers import ERROR_OVER_TEMPERATURE
from ksyn_inspire.spec import SPEC as hm

from ksyn_runtime.errors import HardwareError, UserInputError
from ksyn_runtime.messages import HandCommand, HandGoal, HandState
from ksyn_runtime.registry import get_plugin_manager

INDEX = 3
#: Reply deadline: generous, so a loaded machine never turns into a link fault the test did not ask for.
TIMEOUT_S = 0.3
#: The index finger meets the virtual object at vendor angle 600; 3 g per unit of further closing.
CONTACT = (None, None, None, 600, None, None)


def FROZEN() -> float:
    """A watchdog clock that never advances: a loaded machine's pauses never trip the watchdog here
    (the watchdog has its own test, on a clock the test moves)."""
    return 0.0


def wait_for(hand: InspireHand, pred: Callable[[HandState], bool], timeout_s: float = 4.0,
             heartbeat: bool = True) -> HandState:
    """Poll the state (feeding the watchdog) until `pred` holds; fail after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while True:
        state = hand.state()
        if pred(state):
            return state
        if time.monotonic() > deadline:
            pytest.fail(f"condition not reached within {timeout_s} s; last state: {state}")
        if heartbeat:
            hand.command(HandCommand(mode="heartbeat"))
        time.sleep(0.02)


def close_goal(goal_id: str, duration_s: float = 0.8, fingers: tuple[int, ...] = (0, 1, 2, 3, 4),
               **kw) -> HandGoal:
    """Open -> closed on `fingers` over `duration_s`; the other joints stay open."""
    end = hm.open_posture_rad.copy()
    end[list(fingers)] = hm.lower_rad[list(fingers)]
    return HandGoal(joint_names=hm.joint_names, goal_id=goal_id, t_s=np.array([0.0, duration_s]),
                    position_rad=np.stack([hm.open_posture_rad, end]), **kw)


@pytest.fixture
def emu() -> Iterator[RH56Emulator]:
    with RH56Emulator(EmulatorConfig(contact_angle=CONTACT, stiffness_g_per_unit=3.0, latency_s=0.001)) as e:
        yield e


@pytest.fixture
def hand(emu: RH56Emulator) -> Iterator[InspireHand]:
    h = InspireHand(port=emu.port, fault_retry_s=0.05, timeout_s=TIMEOUT_S, watchdog_clock=FROZEN)
    h.connect()
    try:
        yield h
    finally:
        h.disconnect()


def test_registered_backend_builds_from_params(emu: RH56Emulator) -> None:
    """The registry's hand 'inspire' is this backend; construction does not touch the port."""
    reg = get_plugin_manager()
    h = reg.create("hand", "inspire", port=emu.port, hand_id=1, watchdog_s=0.3, clock=None, cell={})
    assert isinstance(h, InspireHand)
    assert h.config.watchdog_s == 0.3
    assert emu.requests == 0


@pytest.mark.parametrize(("params", "match"), [
    ({}, "'port' is required"),
    ({"port": "/dev/x", "colour": 1}, "unknown parameter.*colour"),
    ({"port": "/dev/x", "hand_id": 0}, "hand_id must be 1..254"),
    ({"port": "/dev/x", "force_limit_n": 50}, "force_limit_n"),
])
def test_bad_parameters_are_user_errors(params: dict, match: str) -> None:
    """Wrong cell parameters give one clear message, not a traceback."""
    with pytest.raises(UserInputError, match=match):
        InspireHand(**params)


def test_connect_sets_speed_and_force_threshold(hand: InspireHand, emu: RH56Emulator) -> None:
    """connect() writes SPEED_SET and the default FORCE_SET (8 N = 816 g); state is fresh and open."""
    snap = emu.snapshot()
    assert snap["SPEED_SET"] == [1000] * 6
    assert snap["FORCE_SET"] == [816] * 6
    state = hand.state()
    np.testing.assert_allclose(state.position_rad, hm.open_posture_rad)
    assert state.finger_status == ["idle"] * 6


def test_follow_stops_index_on_force_threshold(hand: InspireHand, emu: RH56Emulator) -> None:
    """Closing all fingers: the index meets the object and the hand stops it at FORCE_SET (2 N),
    the others close fully; the goal ends 'done' with the index in 'contact'."""
    hand.follow(close_goal("grasp", force_limit_n=np.full(6, 2.0)))
    state = wait_for(hand, lambda s: s.goal_status != "active")
    assert state.goal_status == "done"
    assert state.finger_status[INDEX] == "contact"
    assert [state.finger_status[i] for i in (0, 1, 2, 4)] == ["reached"] * 4
    assert emu.snapshot()["FORCE_SET"] == [204] * 6            # 2 N in grams
    # index stopped past contact where 3 g/unit reach 204 g: 600 - 68 = 532
    assert abs(int(p.angle_from_rad(state.position_rad)[INDEX]) - 532) <= 2
    assert 1.8 < state.force_n[INDEX] < 2.2
    np.testing.assert_allclose(state.position_rad[[0, 1, 2, 4]], hm.lower_rad[[0, 1, 2, 4]], atol=0.01)
    assert state.grip_force_n == pytest.approx(state.force_n[INDEX])
    assert state.fault == ""


def test_software_current_stop_ends_contact_goal(emu: RH56Emulator) -> None:
    """With the hand's force threshold out of the way (9.8 N), the software current threshold stops the
    index: the goal (stop_on_contact) ends 'contact', well below the hand's own threshold."""
    hand = InspireHand(port=emu.port, speed=0.25, timeout_s=TIMEOUT_S, watchdog_clock=FROZEN)
    hand.connect()
    try:
        goal = close_goal("pinch", fingers=(INDEX,), force_limit_n=np.full(6, 9.8),
                          current_limit_a=np.full(6, 0.25), stop_on_contact=True)
        hand.follow(goal)
        state = wait_for(hand, lambda s: s.goal_status != "active", timeout_s=6.0)
    finally:
        hand.disconnect()
    assert state.goal_status == "contact"
    assert state.finger_status[INDEX] == "contact"
    assert emu.snapshot()["SPEED_SET"] == [250] * 6
    # 50 mA free + 0.98 mA/g: 0.25 A at about 204 g = 2 N; each ~17 ms cycle of closing at speed 250
    # adds about 0.15 N before the loop sees the current (more on a loaded machine)
    assert 1.9 < state.force_n[INDEX] < 6.0
    snap = emu.snapshot()
    assert snap["STATUS"][INDEX] != 3                 # not the hand's force stop
    # held where it stopped: the target written is the angle read when the current crossed, the
    # finger having closed a few units more during that cycle
    assert abs(snap["ANGLE_SET"][INDEX] - snap["ANGLE_ACT"][INDEX]) <= 5
    time.sleep(0.1)
    assert emu.snapshot()["ANGLE_ACT"][INDEX] == snap["ANGLE_SET"][INDEX]


def test_current_stop_while_tracking_a_slow_reference(hand: InspireHand, emu: RH56Emulator) -> None:
    """A reference slower than the finger: the finger sits at it at every read, yet the current
    threshold still stops it (regression: the check once required a target still ahead)."""
    goal = close_goal("slow pinch", duration_s=3.0, fingers=(INDEX,), force_limit_n=np.full(6, 9.8),
                      current_limit_a=np.full(6, 0.25), stop_on_contact=True)
    hand.follow(goal)
    state = wait_for(hand, lambda s: s.goal_status != "active", timeout_s=6.0)
    assert state.goal_status == "contact"
    assert 1.9 < state.force_n[INDEX] < 4.0            # far below the hand's own 9.8 N stop
    assert emu.snapshot()["STATUS"][INDEX] != 3


def test_watchdog_holds_posture_and_the_next_goal_is_accepted(emu: RH56Emulator) -> None:
    """A slow goal and a commander gone silent (on the injected watchdog clock): the hand holds where
    it is, goal 'watchdog'; the next goal is accepted, since a watchdog hold is not a latched fault."""
    wall = [0.0]
    hand = InspireHand(port=emu.port, fault_retry_s=0.05, timeout_s=TIMEOUT_S, watchdog_clock=lambda: wall[0])
    hand.connect()
    try:
        hand.follow(close_goal("slow", duration_s=3.0, fingers=(0,)))
        wait_for(hand, lambda s: s.position_rad[0] < hm.open_posture_rad[0] - 0.2, heartbeat=False)
        assert hand.state().goal_status == "active"           # no watchdog time has passed yet
        wall[0] = 0.25                                         # more than watchdog_s (0.2) without a feed
        state = wait_for(hand, lambda s: s.goal_status != "active", heartbeat=False)
        assert state.goal_status == "watchdog"
        assert "no goal, command or heartbeat" in state.fault
        held = wait_for(hand, lambda s: emu.snapshot()["ANGLE_ACT"][0] == emu.snapshot()["ANGLE_SET"][0],
                        heartbeat=False)
        assert 500 < int(p.angle_from_rad(held.position_rad)[0]) < 1000   # stopped part way, not at the end
        hand.follow(close_goal("after", duration_s=0.3, fingers=(1,)))
        again = wait_for(hand, lambda s: s.goal_id == "after" and s.goal_status != "active", heartbeat=False)
    finally:
        hand.disconnect()
    assert again.goal_status == "done" and again.fault == ""
    assert again.position_rad[1] == pytest.approx(hm.lower_rad[1], abs=0.02)


def test_commands_position_open_hold(hand: InspireHand, emu: RH56Emulator) -> None:
    """position moves at the given speed, hold freezes, open returns to the upper limits."""
    target = hm.open_posture_rad.copy()
    target[INDEX] = p.rad_from_angle([0, 0, 0, 800, 0, 0])[INDEX]
    hand.command(HandCommand(mode="position", joint_names=hm.joint_names, position_rad=target, speed=0.5))
    state = wait_for(hand, lambda s: s.finger_status[INDEX] == "reached")
    assert int(p.angle_from_rad(state.position_rad)[INDEX]) == 800
    assert emu.snapshot()["SPEED_SET"] == [500] * 6
    hand.command(HandCommand(mode="hold"))
    assert emu.snapshot()["ANGLE_ACT"][INDEX] == 800
    hand.command(HandCommand(mode="open"))
    state = wait_for(hand, lambda s: s.position_rad[INDEX] == hm.open_posture_rad[INDEX])
    np.testing.assert_allclose(state.position_rad, hm.open_posture_rad, atol=1e-9)
    assert state.target_rad[INDEX] == hm.open_posture_rad[INDEX]
    with pytest.raises(ValueError, match="unknown mode"):
        hand.command(HandCommand(mode="wave"))
    with pytest.raises(ValueError, match="position_rad"):
        hand.follow(HandGoal(joint_names=hm.joint_names, goal_id="bad", t_s=np.array([0.0]), position_rad=np.zeros((1, 5))))


def test_link_fault_aborts_and_reports(hand: InspireHand, emu: RH56Emulator) -> None:
    """The hand stops answering mid-goal: the goal is aborted, fingers 'fault', the fault names the link;
    when the hand answers again the loop resumes reading."""
    hand.follow(close_goal("cut", duration_s=2.0))
    wait_for(hand, lambda s: s.finger_status[0] == "moving")
    emu.faults.silence = 10_000
    state = wait_for(hand, lambda s: s.fault.startswith("link:"))
    assert "no reply from hand 1" in state.fault
    assert state.goal_status == "aborted"
    assert state.finger_status == ["fault"] * 6
    emu.faults.silence = 0
    before = hand.cycles
    wait_for(hand, lambda s: hand.cycles > before + 3)


def test_hand_error_aborts_goal(hand: InspireHand, emu: RH56Emulator) -> None:
    """An over-temperature reported by the hand aborts the goal and names finger and fault."""
    hand.follow(close_goal("hot", duration_s=2.0))
    wait_for(hand, lambda s: s.finger_status[0] == "moving")
    with emu.lock:
        emu.sim.set_error(2, ERROR_OVER_TEMPERATURE)
    state = wait_for(hand, lambda s: s.goal_status != "active")
    assert state.goal_status == "aborted"
    assert state.fault == "hand reports middle: over-temperature"
    assert state.finger_status[2] == "fault"


def test_connect_without_hand_is_a_clear_error(emu: RH56Emulator) -> None:
    """No hand with that ID: connect() raises a HardwareError naming the hand and port, and frees the port."""
    h = InspireHand(port=emu.port, hand_id=9, timeout_s=0.02, retries=0)
    with pytest.raises(HardwareError, match=f"no reply from hand 9 on {emu.port}"):
        h.connect()
    assert not h.driver.is_connected


def test_internal_error_holds_and_keeps_looping(hand: InspireHand, monkeypatch: pytest.MonkeyPatch) -> None:
    """An unexpected exception in the loop aborts the goal with a named fault; the loop survives."""
    real = hand.driver.read_state
    calls = {"n": 0}

    def flaky():
        calls["n"] += 1
        if calls["n"] == 3:
            raise ValueError("decoder bug")
        return real()

    monkeypatch.setattr(hand.driver, "read_state", flaky)
    hand.follow(close_goal("bug", duration_s=2.0))
    state = wait_for(hand, lambda s: s.goal_status != "active")
    assert state.goal_status == "aborted"
    assert state.fault == "internal error: ValueError: decoder bug"
    before = hand.cycles
    wait_for(hand, lambda s: hand.cycles > before + 3)
    assert hand.state().finger_status != ["fault"] * 6
