"""The physics cell's hand during manipulation: which digits the grip averages over, a digit that stops
as a whole (the thumb with its rotation), and a manipulation increment applied to the whole pressing
digit. Short simulations on a manual clock; the end-to-end grip bands are in test_mujoco_bulb.py and
test_mujoco_lemon.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from ksyn_mujoco.handspec import hand_facts  # noqa: E402

from ksyn_runtime.cellconfig import load_cell  # noqa: E402
from ksyn_runtime.clock import ManualClock  # noqa: E402
from ksyn_runtime.messages import HandGoal  # noqa: E402

CELL = Path(__file__).resolve().parents[1] / "tasks" / "cells" / "mujoco.yaml"

if not Path(hand_facts().urdf).is_file():
    pytest.skip(f"the INSPIRE URDF is absent ({hand_facts().urdf})", allow_module_level=True)

_count = iter(range(10**6))


@pytest.fixture
def hand():
    from ksyn_mujoco.hand import MujocoHand

    cell = load_cell(CELL).to_dict()
    cell["name"] = f"test-mujoco-bands-{next(_count)}"
    h = MujocoHand(clock=ManualClock(), cell=cell, watchdog_s=1e9)
    h.connect()
    yield h
    h.disconnect()


def closing_goal(facts, goal_id: str, label: str, *, stop: bool = True, seconds: float = 1.0) -> HandGoal:
    """Open to half closed over `seconds`, the thumb's rotation swinging towards opposition."""
    start = facts.open_posture_rad
    end = facts.lower_rad + 0.5 * (facts.upper_rad - facts.lower_rad)
    return HandGoal(goal_id=goal_id, joint_names=facts.joint_names, t_s=np.array([0.0, seconds]),
                    position_rad=np.stack([start, end]), stop_on_contact=stop, object_label=label)


def set_forces(hand, force: np.ndarray) -> None:
    with hand.world.lock:
        hand.force = np.asarray(force, float)


def test_the_grip_averages_over_the_catalogue_grasp_digits_and_a_digit_that_lost_the_object_counts_zero(hand):
    facts = hand.facts
    names = facts.joint_names
    index, middle, thumb = (names.index(j) for j in ("index", "middle", "thumb_bend"))
    hand.follow(closing_goal(facts, "g1", "lemon"))           # the catalogue's lemon: a tripod
    assert np.array_equal(hand.grip_digits(), facts.engaged_mask("tripod"))
    pinch = np.zeros(facts.n_joints)
    pinch[[index, thumb]] = 3.0                                # the middle let go: a real loss
    set_forces(hand, pinch)
    assert hand.state().grip_force_n == pytest.approx(2.0)
    pinch[middle] = 1.5
    set_forces(hand, pinch)
    assert hand.state().grip_force_n == pytest.approx(2.5)


def test_for_an_object_the_catalogue_lacks_the_grip_averages_over_the_digits_that_touched(hand):
    facts = hand.facts
    names = facts.joint_names
    index, thumb = names.index("index"), names.index("thumb_bend")
    hand.follow(closing_goal(facts, "g1", "no_such_object"))
    assert not hand.grip_digits().any()
    with hand.world.lock:
        hand.engaged[[index, thumb]] = True
    force = np.zeros(facts.n_joints)
    force[[index, thumb]] = [2.0, 4.0]
    set_forces(hand, force)
    assert hand.state().grip_force_n == pytest.approx(3.0)


def test_a_stopped_thumb_holds_its_rotation_where_it_stopped(hand):
    facts = hand.facts
    names = facts.joint_names
    bend, rot = names.index("thumb_bend"), names.index("thumb_rotation")
    hand.follow(closing_goal(facts, "g1", "lemon"))
    hand.world.step(100)                                       # 0.2 s: every drive on its way
    with hand.world.lock:
        hand.stopped[bend] = True                              # the thumb stops on contact
    hand.world.step(1)
    held = hand.reference[rot]
    hand.world.step(150)
    assert hand.stopped[rot]
    assert hand.reference[rot] == held
    # without the stop the rotation goes on with the plan
    hand.follow(closing_goal(facts, "g2", "lemon"))
    hand.world.step(50)
    free = hand.reference[rot]
    hand.world.step(100)
    assert hand.reference[rot] < free - 0.05


def test_a_manipulation_increment_applies_to_the_rotation_of_a_pressing_thumb_from_where_it_holds(hand):
    facts = hand.facts
    names = facts.joint_names
    bend, rot = names.index("thumb_bend"), names.index("thumb_rotation")
    reference = hand.reference.copy()
    plan = np.stack([reference - 0.2, reference - 0.3])        # a plan that starts elsewhere
    goal = HandGoal(goal_id="m1", joint_names=names, t_s=np.array([0.0, 1.0]), position_rad=plan)
    force = np.zeros(facts.n_joints)
    force[bend] = 2.0                                          # the thumb presses on something
    set_forces(hand, force)
    hand.follow(goal)
    assert hand.tracker.offset[rot] == pytest.approx(0.2)     # from where the rotation holds
    assert hand.tracker.offset[bend] == pytest.approx(0.2)
    set_forces(hand, np.zeros(facts.n_joints))                 # nothing pressed: the plan as it is
    hand.follow(HandGoal(goal_id="m2", joint_names=names, t_s=np.array([0.0, 1.0]), position_rad=plan))
    assert hand.tracker.offset[rot] == 0.0
