"""mount_bulb on the MuJoCo cell, judged from the run's MCAP: the world's truth (`/world/objects`) for
where the bulb went and the socket's thread, the hand's state for the grip force the physics made.

Fast tests: the actuators' stiffness in the spec's units (`actuator_gains`). Slow tests: the task end
to end, and a bulb too heavy and slippery to hold.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

pytest.importorskip("mujoco")

from ksyn_mujoco.handspec import hand_facts  # noqa: E402
from ksyn_mujoco.worldlog import object_in_tool, slip_m  # noqa: E402
from test_mujoco import bulb_track, logged_run, world_samples  # noqa: E402  (the world log's readers)

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "tasks" / "mount_bulb.yaml"
CELL = ROOT / "tasks" / "cells" / "mujoco.yaml"

if not Path(hand_facts().urdf).is_file():
    pytest.skip(f"the INSPIRE URDF is absent ({hand_facts().urdf})", allow_module_level=True)


# ---- the actuators' gains: the spec's stiffness and torque limit on the URDF's joints ----------------
@given(span=st.lists(st.floats(0.05, 5.0), min_size=6, max_size=6), lag=st.floats(-0.5, 0.5))
def test_an_actuator_presses_with_the_spec_stiffness_in_spec_radians(span, lag):
    """A reference `lag` spec radians past the joint gives lag / C_h N m in spec units, whatever the URDF's range."""
    from ksyn_mujoco.world import LEVER_M, actuator_gains

    facts = hand_facts()
    span = np.array(span)
    kp, torque = actuator_gains(facts, span)
    s = span / (facts.upper_rad - facts.lower_rad)               # URDF radians per spec radian
    urdf_torque = kp * (lag * s)                                  # the actuator's torque for that lag on its joint
    spec_torque = urdf_torque * s                                 # the same work in spec coordinates
    assert np.allclose(spec_torque, lag / np.asarray(facts.compliance_rad_per_nm))
    assert np.allclose(torque * s, np.asarray(facts.max_force_n) * LEVER_M)


def test_the_world_gains_follow_the_urdf_ranges():
    """The INSPIRE's fingers span 1.47 URDF rad for 2.75 spec rad: their gain is 1 / (C_h s^2), 7 N m/rad."""
    from ksyn_mujoco.world import World, WorldSettings

    world = World(WorldSettings())
    gain = world.model.actuator_gainprm[:, 0]
    names = list(world.facts.joint_names)
    assert gain[names.index("index")] == pytest.approx(2.0 / (1.47 / np.deg2rad(176.7 - 19.0)) ** 2, rel=1e-3)
    assert gain[names.index("thumb_rotation")] == pytest.approx(2.0, rel=0.01)   # 1.308 URDF rad for 1.309 spec rad


# ---- the socket's catch -------------------------------------------------------------------------------
def test_the_thread_draws_a_tilted_base_onto_its_axis_without_a_jump():
    """Caught 7 mm off the axis and tilted 6 degrees, the base is drawn onto the axis and upright over
    `CATCH_DRAW_S`, at the height it was caught, and held upright against the fingers' push."""
    from ksyn_mujoco.socket import CATCH_DRAW_S
    from ksyn_mujoco.world import World, WorldSettings

    world = World(WorldSettings())
    m, d = world.model, world.data
    top = d.xpos[m.body("socket_thread").id].copy()
    adr = m.jnt_qposadr[m.joint("bulb_free").id]
    tilt = np.deg2rad(6.0)
    d.qpos[adr:adr + 3] = top + [0.007, 0.0, 0.002]
    d.qpos[adr + 3:adr + 7] = [np.cos(tilt / 2), 0.0, np.sin(tilt / 2), 0.0]
    world.mj.mj_forward(m, d)
    world.step(5)                                                  # 10 ms
    assert world.socket.state(d).engaged
    base = world.object_pose("bulb")[0]
    assert np.linalg.norm(base - (top + [0.007, 0.0, 0.002])) < 0.001      # no jump at the catch
    assert world.socket.caught_above_m == pytest.approx(0.002, abs=2e-4)
    world.step(int(1.5 * CATCH_DRAW_S / m.opt.timestep))
    base, q = world.object_pose("bulb")
    assert np.hypot(*(base[:2] - top[:2])) < 0.0005                # on the axis
    assert base[2] - top[2] == pytest.approx(0.002, abs=3e-4)      # at the height it was caught
    up = np.zeros(3)
    world.mj.mju_rotVecQuat(up, np.array([0.0, 0.0, 1.0]), q)
    assert up[2] > np.cos(np.deg2rad(0.5))                         # upright
    d.xfrc_applied[world.body_of["bulb"], 4] = 0.12                # the fingers' 2 N on the bulb, 6 cm above the base
    world.step(100)
    world.mj.mju_rotVecQuat(up, np.array([0.0, 0.0, 1.0]), world.object_pose("bulb")[1])
    assert up[2] > np.cos(np.deg2rad(1.0))                         # a thread holds it upright: < 1 degree


# ---- end to end ------------------------------------------------------------------------------------
def hand_states(log: str) -> list:
    from ksyn_runtime.recording.reader import iter_samples

    return [s for _, s in iter_samples(log, "ksyn/mujoco/hand/state")]


def manipulation_grip(states: list) -> tuple[object, object]:
    """The hand states at the start and at the end of the manipulation goal (the rotation primitive)."""
    ours = [s for s in states if s.goal_id.startswith("manipulate")]
    assert ours, "no manipulation goal in the log"
    active = [s for s in ours if s.goal_status == "active"]
    end = next(s for s in ours if s.goal_status != "active")
    return active[0], end


@pytest.fixture(scope="module")
def bulb_run(tmp_path_factory):
    return logged_run(tmp_path_factory, TASK, "bulb")


@pytest.mark.slow
def test_mount_bulb_succeeds_on_the_physics_cell(bulb_run):
    result, _ = bulb_run
    assert result.status == "SUCCESS", f"{result.failed_node}: {result.reason}"


@pytest.mark.slow
def test_the_bulb_is_carried_above_the_table_with_the_palm(bulb_run):
    """During the carry the bulb is >= 3 cm above the table and moves with the palm (< 1 cm slip)."""
    _, log = bulb_run
    samples = world_samples(log)
    _, bulb, tool = bulb_track(samples)
    table_z = bulb[0, 2]                                           # the bulb stood on the table
    picked = int(np.argmax(bulb[:, 2] > table_z + 0.005))          # the grasp has raised it off the table
    assert picked > 0
    high = np.zeros(len(tool), bool)                               # after the pick, the tool at its carry height
    high[picked:] = tool[picked:, 2] >= tool[picked:, 2].max() - 0.02
    assert high.sum() >= 10
    assert (bulb[high, 2] - table_z).min() >= 0.03                 # every carried sample >= 3 cm above the table
    assert slip_m(object_in_tool([s for s, h in zip(samples, high, strict=True) if h], "bulb")) < 0.01
    assert np.ptp(tool[high][:, 1]) > 0.15                         # while the arm carried it to the socket


@pytest.mark.slow
def test_the_bulb_is_screwed_in_and_seated(bulb_run):
    """The thread caught the base on the axis; the bulb turned >= 90 degrees, advanced at the pitch and seated."""
    from ksyn_mujoco.socket import PITCH_M, SEAT_TURN

    _, log = bulb_run
    samples = world_samples(log)
    sockets = [s["socket"] for s in samples if (s.get("socket") or {}).get("engaged")]
    assert sockets, "the thread never caught the bulb"
    turn = np.array([s["turn_rad"] for s in sockets])
    assert np.degrees(turn.max()) >= 90.0
    assert turn.max() == pytest.approx(2 * np.pi * SEAT_TURN, abs=0.05)        # to the seat, no further
    assert sockets[-1]["seated"]                                                 # and it stays seated
    assert sockets[-1]["advance_m"] == pytest.approx(PITCH_M * SEAT_TURN, abs=2e-4)


@pytest.mark.slow
def test_the_grip_rises_as_the_primitive_closes_about_the_caught_bulb(bulb_run):
    """Eq. 4 in the physics: the primitive drives the references past the contacts, so the grip rises.

    The grip is the kinematic cell's: the mean over the tripod's thumb, index and middle. It starts
    within the paper's 2.38 +- 0.5 N (2.19-2.44 N measured) and ends within its 3.57 +- 0.5 N (3.15-3.17
    N measured, 0.1 N above the band's lower edge). The digits the primitive closes most (index, middle)
    press harder; the thumb, whose rotation the primitive swings 5 degrees open, presses less (about
    4 -> 2.2 N), and that loss is why the end is at the band's lower half.
    """
    _, log = bulb_run
    start, end = manipulation_grip(hand_states(log))
    names = list(start.joint_names)
    tripod = [names.index(d) for d in ("middle", "index", "thumb_bend")]
    assert 2.38 - 0.5 <= start.grip_force_n <= 2.38 + 0.5, start.grip_force_n
    assert 3.57 - 0.5 <= end.grip_force_n <= 3.57 + 0.5, end.grip_force_n
    assert end.grip_force_n >= start.grip_force_n + 0.6
    for state in (start, end):
        assert state.grip_force_n == pytest.approx(float(np.mean(state.force_n[tripod])), abs=1e-6)
        assert np.all(state.force_n[tripod] > 1.0), state.force_n          # all three press
    for digit in ("index", "middle"):
        i = names.index(digit)
        assert end.force_n[i] > start.force_n[i] + 0.8, (digit, start.force_n[i], end.force_n[i])


@pytest.mark.slow
@pytest.mark.parametrize("overrides", [
    ["world.objects.bulb.mass_kg=5", "world.objects.bulb.friction=0.05"],
    ["world.objects.bulb.mass_kg=5"],                  # held, then lost in the lift
    ["world.objects.bulb.friction=0.05"],              # squirts out of the closing fingers
], ids=["heavy-slippery", "heavy", "slippery"])
def test_a_bulb_physics_cannot_hold_fails_with_a_sensed_reason(tmp_path, overrides):
    from ksyn_runtime.tasks.runner import run_task

    log = tmp_path / "heavy.mcap"
    result = run_task(TASK, cell_path=CELL, log_path=log, progress=None, overrides=overrides)
    assert result.status == "FAILURE"
    assert "grip lost" in result.reason or "not lifted" in result.reason, result.reason
    _, bulb, _ = bulb_track(world_samples(str(log)))
    assert bulb[:, 2].max() < bulb[0, 2] + 0.03                     # the world agrees: never carried
