"""The MuJoCo cell: the world built from the INSPIRE URDF, its settings, the wrist carried by physics,
contact forces and currents from the physics, the world log. Short simulations only (a few seconds
of sim time, stepped explicitly on a manual clock)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

pytest.importorskip("mujoco")

from ksyn_mujoco.handspec import hand_facts  # noqa: E402
from ksyn_mujoco.worldlog import object_in_tool, slip_m  # noqa: E402

from ksyn_runtime.cellconfig import load_cell  # noqa: E402
from ksyn_runtime.clock import ManualClock  # noqa: E402
from ksyn_runtime.errors import UserInputError  # noqa: E402
from ksyn_runtime.messages import ArmGoal, HandCommand, Pose  # noqa: E402

CELL = Path(__file__).resolve().parents[1] / "tasks" / "cells" / "mujoco.yaml"
TASK = Path(__file__).resolve().parents[1] / "tasks" / "mount_bulb.yaml"

if not Path(hand_facts().urdf).is_file():
    pytest.skip(f"the INSPIRE URDF is absent ({hand_facts().urdf})", allow_module_level=True)

_count = iter(range(10**6))


def cell_dict(*overrides: str) -> dict:
    d = load_cell(CELL, overrides=list(overrides)).to_dict()
    d["name"] = f"test-mujoco-{next(_count)}"          # a world of its own per test
    return d


@pytest.fixture
def backends():
    from ksyn_mujoco.arm import MujocoArm
    from ksyn_mujoco.hand import MujocoHand

    made = []

    def make(*overrides: str, **hand_params):
        cell, clock = cell_dict(*overrides), ManualClock()
        arm = MujocoArm(clock=clock, cell=cell)
        hand = MujocoHand(clock=clock, cell=cell, watchdog_s=1e9, **hand_params)
        made.extend([hand, arm])
        arm.connect()                            # the manual clock never moves: the world steps only here
        hand.connect()
        return hand, arm, hand.world

    yield make
    for b in made:
        b.disconnect()


def test_world_from_urdf_has_mimic_equalities_actuators_and_objects(backends):
    import mujoco

    hand, arm, world = backends()
    m = world.model
    assert arm.world is world                                  # one world shared by the backends
    assert m.nu == 6
    joint_eq = [i for i in range(m.neq) if m.eq_type[i] == mujoco.mjtEq.mjEQ_JOINT]
    assert len(joint_eq) == 6                                  # the URDF's six mimic joints
    welds = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_EQUALITY, i) for i in range(m.neq)
             if m.eq_type[i] == mujoco.mjtEq.mjEQ_WELD]
    assert len(welds) == 2 and "socket_catch" in welds         # the wrist's weld and the socket's thread catch
    assert world.data.eq_active[m.equality("socket_catch").id] == 0   # off until a bulb enters the socket
    assert world.object_labels == ["bulb", "socket", "cube", "coke_can"]
    bulb = m.body("bulb").id
    assert m.body_subtreemass[bulb] == pytest.approx(0.03, rel=1e-6)
    facts = hand.facts
    s = (world.urdf_upper - world.urdf_lower) / (facts.upper_rad - facts.lower_rad)   # URDF rad per spec rad
    torque = m.actuator_forcerange[:, 1]
    assert np.allclose(torque * s, 12.0 * 0.05)               # 12 N rated fingertip force at 5 cm, in spec units
    assert np.allclose(m.actuator_gainprm[:, 0] * s * s, 1.0 / 0.5)   # the spec's stiffness 1 / C_h per spec radian
    assert world.build_s < 5.0


def test_mass_and_friction_overrides_from_the_command_line(backends):
    _, _, world = backends("world.objects.bulb.mass_kg=5", "world.objects.bulb.friction=0.05")
    m = world.model
    bulb = m.body("bulb").id
    assert m.body_subtreemass[bulb] == pytest.approx(5.0)
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == bulb]
    assert np.allclose(m.geom_friction[geoms, 0], 0.05)


@pytest.mark.parametrize("override, message", [
    ("world.objects.bulb.mass_kg=-1", "mass_kg must be a number"),
    ("world.objects.unicorn.mass_kg=1", "unknown object 'unicorn'"),
    ("world.timestep_s=1", "timestep_s"),
    ("world.gravity=0", "unknown key 'gravity'"),
])
def test_bad_world_settings_are_clear_errors(override, message):
    from ksyn_mujoco.world import WorldSettings

    with pytest.raises(UserInputError, match=message):
        WorldSettings.from_cell(cell_dict(override))


def test_a_bad_world_setting_is_said_once_though_hand_arm_and_sensor_all_read_it(capsys):
    from ksyn_runtime.cli import main as ksyn_main

    assert ksyn_main(["validate", str(TASK), "--cell", str(CELL), "--set", "world.log_hz=1e9"]) == 2
    err = capsys.readouterr().err
    assert err.count("world.log_hz must be a number in [1, 200]") == 1, err


def test_the_wrist_is_carried_by_physics_within_the_speed_limit(backends):
    _, arm, world = backends()
    start = arm.state().pose.position_m.copy()
    goal = start + np.array([0.10, 0.0, -0.05])
    arm.move(ArmGoal(goal_id="g", pose=Pose(position_m=goal), speed_mps=0.2))
    path = []
    for _ in range(60):                                       # 1.2 s of sim time in 20 ms slices
        world.step(10)
        path.append(arm.state().pose.position_m.copy())
    path = np.array(path)
    speed = np.linalg.norm(np.diff(path, axis=0), axis=1) / 0.02
    assert speed.max() < 0.2 * 1.1                            # the goal's speed, within the weld's lag
    assert np.linalg.norm(path[-1] - goal) < 0.005
    assert arm.state().goal_status == "done"


def test_the_tool_frame_moves_onto_a_sensed_held_object_and_the_wrist_stays(backends):
    """After a grasp the tool frame's axis goes through the held object; goals and states are in that frame."""
    hand, arm, world = backends()
    world.step(500)                                               # the weld settles under the hand's weight
    wrist = world.data.xpos[world.wrist_id].copy()
    tool = arm.state().pose.position_m.copy()
    np.testing.assert_allclose(tool, wrist, atol=1e-9)            # nothing held: the grasp-centre frame
    with world.lock:
        world.held_offset = np.array([-0.03, 0.01, 0.0])          # what the hand sensed after a grasp
    world.step(100)
    np.testing.assert_allclose(world.data.xpos[world.wrist_id], wrist, atol=2e-4)   # the hand does not jump
    np.testing.assert_allclose(arm.state().pose.position_m, wrist + [-0.03, 0.01, 0.0], atol=1e-3)  # wrist tilt
    goal = np.array([0.40, -0.12, 0.30])
    arm.move(ArmGoal(goal_id="over", pose=Pose(position_m=goal), speed_mps=0.3))
    world.step(1000)
    assert arm.state().goal_status == "done"
    np.testing.assert_allclose(arm.state().pose.position_m, goal, atol=0.005)       # the held point goes there
    np.testing.assert_allclose(world.data.xpos[world.wrist_id], goal + [0.03, -0.01, 0.0], atol=0.005)
    hand.command(HandCommand(mode="open"))
    assert not world.held_offset.any()                             # released: the grasp-centre frame again


def test_the_held_point_is_sensed_from_object_contacts_not_the_table(backends):
    """The open hand pressing on the table senses no held object: the table is not what it holds."""
    hand, arm, world = backends()
    tool = arm.state().pose.position_m
    arm.move(ArmGoal(goal_id="down", pose=Pose(position_m=np.array([tool[0], tool[1], 0.035])), speed_mps=0.3))
    world.step(750)
    assert hand.state().force_n.max() > 0.5                        # the fingers press the table...
    with world.lock:
        assert world.held_point_in_tool() is None                  # ...which is not a held object


def test_an_unreachable_goal_is_aborted_with_a_reason(backends):
    _, arm, _ = backends()
    arm.move(ArmGoal(goal_id="far", pose=Pose(position_m=np.array([2.0, 0.0, 0.3]))))
    state = arm.state()
    assert state.goal_status == "aborted" and "reach" in state.fault


def test_contact_forces_and_currents_come_from_the_physics(backends):
    """The open hand lowered fingers-first onto the table: the fingers that touch it feel its push."""
    hand, arm, world = backends()
    free = hand.state()
    assert np.all(free.force_n == 0.0) and free.grip_force_n == 0.0
    tool = arm.state().pose.position_m
    arm.move(ArmGoal(goal_id="down", pose=Pose(position_m=np.array([tool[0], tool[1], 0.035])), speed_mps=0.3))
    world.step(750)
    state = hand.state()
    assert state.force_n.max() > 0.5                         # the table pushes back on some digit
    touching = state.force_n > 0.05
    loaded = hand.facts.current_from_force(state.force_n, False)
    extra = state.current_a - loaded                          # the free current of a moving digit, or 0
    assert np.all(np.isclose(extra, 0.0) | np.isclose(extra, hand.facts.free_current_a))
    assert np.all(state.current_a[touching] > hand.facts.free_current_a[touching])


def test_a_position_command_closes_the_hand_at_the_spec_speed(backends):
    hand, _, world = backends()
    facts = hand.facts
    closed = facts.lower_rad + 0.5 * (facts.upper_rad - facts.lower_rad)
    hand.command(HandCommand(mode="position", position_rad=closed, speed=1.0, joint_names=facts.joint_names))
    world.step(50)                                            # 0.1 s
    moved = np.abs(hand.state().position_rad - facts.open_posture_rad)
    assert np.all(moved <= facts.max_speed_rad_s * 0.1 + 0.05)
    world.step(500)
    assert np.allclose(hand.state().position_rad, closed, atol=0.08)


def test_the_world_log_sample_has_frame_transforms_and_finger_forces(backends):
    from ksyn_mujoco.worldlog import snapshot

    _, _, world = backends()
    world.step(5)
    sample = snapshot(world)
    children = [t["child_frame_id"] for t in sample["transforms"]]
    assert children == world.object_labels
    assert {t["parent_frame_id"] for t in sample["transforms"]} == {"base"}
    bulb = sample["transforms"][0]["translation"]
    assert (bulb["x"], bulb["y"]) == pytest.approx((0.45, 0.10), abs=1e-3)
    assert set(sample["finger_force_n"]) == set(world.facts.joint_names)
    tool, tool_q = world.tool_pose()
    assert sample["tool_m"] == pytest.approx(tool.tolist()) and sample["tool_quat"] == pytest.approx(tool_q.tolist())


def _sample(obj_p, obj_q, tool_p, tool_q) -> dict:
    from ksyn_mujoco.worldlog import frame_transform

    return {"transforms": [frame_transform("thing", obj_p, obj_q, 0.0)], "tool_m": list(tool_p), "tool_quat": list(tool_q)}


def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


quaternions = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1).map(_unit)
offsets = st.lists(st.floats(-0.2, 0.2), min_size=3, max_size=3).map(np.array)


@given(st.lists(st.tuples(quaternions, offsets), min_size=2, max_size=6), quaternions, offsets, offsets)
def test_an_object_rigid_in_the_hand_does_not_slip_however_the_wrist_moves(wrists, q_rel, p_rel, point):
    """An object fixed to the tool sits at one place in the tool frame, whatever the wrist does; in the world frame
    its offset from the tool turns with the wrist (the reading the tests used to take for slip)."""
    from ksyn_mujoco.world import rotate_vector

    samples = []
    for q_tool, p_tool in wrists:
        w1, v1 = q_tool[0], q_tool[1:]
        w2, v2 = q_rel[0], q_rel[1:]
        q_obj = np.array([w1 * w2 - v1 @ v2, *(w1 * v2 + w2 * v1 + np.cross(v1, v2))])
        samples.append(_sample(p_tool + rotate_vector(q_tool, p_rel), q_obj, p_tool, q_tool))
    in_hand = object_in_tool(samples, "thing", tuple(point))
    expected = p_rel + rotate_vector(q_rel, point)
    assert np.allclose(in_hand, expected, atol=1e-9)
    assert slip_m(in_hand) == pytest.approx(0.0, abs=1e-9)


def test_an_object_sliding_in_the_hand_slips_by_how_far_it_slid():
    turn = np.array([np.cos(np.pi / 8), 0.0, np.sin(np.pi / 8), 0.0])       # the wrist turned 45 deg about y
    ident = np.array([1.0, 0.0, 0.0, 0.0])
    samples = [_sample([0.3, 0.0, -0.1], ident, [0.3, 0.0, 0.0], ident),
               _sample([0.3, 0.0, -0.1], ident, [0.3, 0.0, 0.0], ident),
               _sample([0.3, 0.007, -0.1], ident, [0.3, 0.0, 0.0], ident)]      # slid 7 mm along y
    assert slip_m(object_in_tool(samples, "thing")) == pytest.approx(0.007)
    base = np.array([0.3, 0.0, 0.0])
    held = object_in_tool([_sample(base + [0.0, 0.0, -0.1], ident, base, ident),
                           _sample(base + [-0.1 * np.sin(np.pi / 4), 0.0, -0.1 * np.cos(np.pi / 4)], turn, base, turn)],
                          "thing")
    assert slip_m(held) == pytest.approx(0.0, abs=1e-12)                     # turned with the wrist: no slip
    with pytest.raises(ValueError, match="not in every"):
        object_in_tool(samples, "other")


def test_the_plugin_answers_default_model_hooks_only_for_a_mujoco_cell():
    from ksyn_mujoco.plugin import mujoco_cell

    assert mujoco_cell(cell_dict())
    assert not mujoco_cell(load_cell(None).to_dict())
    assert not mujoco_cell(None)


# ---- end to end: mount_bulb on the physics cell, judged from the log's world truth ----------------


def logged_run(tmp_path_factory, task: Path, name: str) -> tuple:
    """`task` run on the physics cell with its MCAP in a fresh temporary folder: (result, log path)."""
    from ksyn_runtime.tasks.runner import run_task

    log = tmp_path_factory.mktemp(name) / "run.mcap"
    return run_task(task, cell_path=CELL, log_path=log, progress=None), str(log)


def world_samples(log: str, cell: str = "mujoco") -> list[dict]:
    from ksyn_runtime.recording.reader import iter_samples

    return [s for _, s in iter_samples(log, f"ksyn/{cell}/world/objects")]


def bulb_track(samples: list[dict]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    stamps = np.array([s["stamp_s"] for s in samples])
    bulb = np.array([[t["translation"][k] for k in "xyz"] for s in samples for t in s["transforms"]
                     if t["child_frame_id"] == "bulb"])
    tool = np.array([s["tool_m"] for s in samples])
    return stamps, bulb, tool


@pytest.mark.slow
def test_mount_bulb_carries_the_bulb_physically(tmp_path):
    """The grasp holds by physics: during the carry the bulb is well above the table and moves with the palm."""
    from ksyn_runtime.tasks.runner import run_task

    log = tmp_path / "run.mcap"
    result = run_task(TASK, cell_path=CELL, log_path=log, progress=None)
    samples = world_samples(str(log))
    assert len(samples) >= 10 * 5                              # >= 10 Hz of sim time over the run
    _, bulb, tool = bulb_track(samples)
    start_z = bulb[0, 2]
    lifted = bulb[:, 2] > start_z + 0.03                        # >= 3 cm above where it stood
    assert lifted.sum() >= 10, f"the bulb was never lifted (run: {result.status} {result.reason})"
    carried = lifted & (tool[:, 2] >= tool[lifted, 2].max() - 0.02)  # lift and carry, not the lowering at the socket
    assert carried.sum() >= 10, f"the bulb was not carried (run: {result.status} {result.reason})"
    in_hand = object_in_tool([s for s, c in zip(samples, carried, strict=True) if c], "bulb")
    assert slip_m(in_hand) < 0.01                              # moves with the palm: < 1 cm slip in the tool frame
    assert np.ptp(tool[carried][:, 1]) > 0.15                  # while the arm carried it to the socket
    check_grasp_stops(str(log))
    check_bulb_reaches_the_socket(samples)
    check_bulb_screwed_in(samples)


def check_bulb_screwed_in(samples: list[dict]) -> None:
    """The wrist's turn screws the bulb in: >= 90 degrees in the thread, advancing at the pitch, and it seats."""
    from ksyn_mujoco.socket import PITCH_M, SEAT_TURN

    sockets = [s["socket"] for s in samples if (s.get("socket") or {}).get("engaged")]
    turn = np.array([s["turn_rad"] for s in sockets])
    assert turn.max() >= np.pi / 2, f"the bulb turned {np.degrees(turn.max()):.1f} degrees"
    assert turn.max() == pytest.approx(2 * np.pi * SEAT_TURN, abs=0.05)   # up to the seat, no further
    assert any(s["seated"] for s in sockets)
    best = sockets[int(turn.argmax())]
    assert best["advance_m"] == pytest.approx(PITCH_M * SEAT_TURN, abs=2e-4)


def check_bulb_reaches_the_socket(samples: list[dict]) -> None:
    """The carry brings the bulb onto the socket's axis (the tool frame is where the hand senses it) and it is caught."""
    from ksyn_mujoco.socket import CAPTURE_RADIUS_M

    _, bulb, tool = bulb_track(samples)
    socket = next(t["translation"] for t in samples[0]["transforms"] if t["child_frame_id"] == "socket")
    caught = [i for i, s in enumerate(samples) if (s.get("socket") or {}).get("engaged")]
    assert caught, "the socket's thread never caught the bulb"
    i = caught[0]
    assert np.hypot(bulb[i, 0] - socket["x"], bulb[i, 1] - socket["y"]) < CAPTURE_RADIUS_M
    assert np.hypot(tool[i, 0] - socket["x"], tool[i, 1] - socket["y"]) < 0.005    # over it, as the task said


def check_grasp_stops(log: str) -> None:
    """The current threshold means the same force as on the kinematic cell: 0.288 A stops at 2.38 N.

    A driven digit blocked by the object still draws the free current (the drive runs while the force
    builds), so each digit stops within a step of 2.38 N, not at the 2.88 N of a blocked-link reading;
    `grip_force_n` is the mean over the digits the grasp engaged.
    """
    from ksyn_runtime.recording.reader import iter_samples

    facts = hand_facts()
    grasp_force = float(facts.force_from_current(facts.grasp_current_threshold_a, True)[0])
    states = [s for _, s in iter_samples(log, "ksyn/mujoco/hand/state")
              if s.goal_id.startswith("synergy_grasp") and s.goal_status == "active"]
    first: dict[int, float] = {}
    for i in range(len(facts.joint_names)):
        # the stop: the contact that lasts to the grasp's end (a digit blocked for a moment while its
        # drive paused also reads "contact", below the threshold)
        contact = [s.finger_status[i] == "contact" for s in states]
        if contact and contact[-1] and states[-1].force_n[i] > 1.0:    # stopped on the bulb
            k = len(contact) - contact[::-1].index(False) if False in contact else 0
            first[i] = float(states[k].force_n[i])
    assert len(first) >= 2, first                              # a tripod: thumb and fingers stopped on the bulb
    for i, force in first.items():
        assert grasp_force - 0.1 <= force <= grasp_force + 0.4, (facts.joint_names[i], force)


@pytest.mark.slow
def test_a_bulb_too_heavy_to_hold_fails_the_task_with_a_sensed_reason(tmp_path):
    from ksyn_runtime.tasks.runner import run_task

    log = tmp_path / "heavy.mcap"
    result = run_task(TASK, cell_path=CELL, overrides=["world.objects.bulb.mass_kg=5"], log_path=log, progress=None)
    assert result.status == "FAILURE"
    assert "grip lost" in result.reason
    from ksyn_mujoco.world import _worlds

    assert "mujoco" not in _worlds                             # the run's world is gone with its cell
    _, bulb, _ = bulb_track(world_samples(str(log)))
    assert bulb[:, 2].max() < bulb[0, 2] + 0.03                # the world agrees: never lifted


def test_the_recorder_writes_world_objects_as_foxglove_frame_transforms(tmp_path, backends):
    from ksyn_mujoco.worldlog import snapshot

    from ksyn_runtime import codec
    from ksyn_runtime.bus.keys import key
    from ksyn_runtime.recording import Recorder
    from ksyn_runtime.recording.reader import iter_decoded

    _, _, world = backends()
    path = tmp_path / "world.mcap"
    rec = Recorder(path, load_cell(CELL)).start()
    for _ in range(3):
        world.step(25)
        rec.record(key("mujoco", "world", "objects"), codec.encode(snapshot(world)))
    rec.close()
    decoded = list(iter_decoded(path, ["/world/objects"]))
    assert len(decoded) == 3 * len(world.object_labels)
    assert {m.schema_name for m, _ in decoded} == {"foxglove.FrameTransform"}
    first = [v for _, v in decoded[:len(world.object_labels)]]
    assert [v.child_frame_id for v in first] == world.object_labels
    assert {v.parent_frame_id for v in first} == {"base"}
    bulb = first[0].translation
    assert (bulb.x, bulb.y) == pytest.approx((0.45, 0.10), abs=1e-3)


def test_the_watchdog_holds_a_moving_hand_and_a_new_goal_is_accepted_after(backends):
    from ksyn_mujoco.hand import MujocoHand

    from ksyn_runtime.messages import HandGoal

    wall = [0.0]
    hand0, _, world = backends()
    hand = MujocoHand(clock=ManualClock(), cell={"name": world.cell_name, "world": {}},
                      watchdog_s=0.2, watchdog_clock=lambda: wall[0])
    hand.connect()
    try:
        world.controllers.remove(hand0._control)            # one hand drives the world's actuators
        f = hand.facts
        closed = f.lower_rad + 0.5 * (f.upper_rad - f.lower_rad)
        plan = np.array([f.open_posture_rad, closed])
        hand.follow(HandGoal(goal_id="g1", t_s=np.array([0.0, 2.0]), position_rad=plan, joint_names=f.joint_names))
        world.step(100)
        assert hand.state().goal_status == "active"
        wall[0] = 0.3                                        # the commander went silent
        world.step(5)
        held = hand.state()
        assert held.goal_status == "watchdog" and "no goal, command or heartbeat" in held.fault
        before = held.position_rad.copy()
        world.step(100)
        assert np.allclose(hand.state().position_rad, before, atol=0.05)   # holds its posture
        hand.follow(HandGoal(goal_id="g2", t_s=np.array([0.0, 0.5]), position_rad=plan, joint_names=f.joint_names))
        world.step(5)
        again = hand.state()
        assert (again.goal_id, again.goal_status, again.fault) == ("g2", "active", "")
    finally:
        hand.disconnect()



def _bulb_at(world, xyz) -> None:
    m, d = world.model, world.data
    adr = m.jnt_qposadr[m.joint("bulb_free").id]
    d.qpos[adr:adr + 3] = xyz
    d.qpos[adr + 3:adr + 7] = [1.0, 0.0, 0.0, 0.0]
    world.mj.mj_forward(m, d)


def test_the_socket_thread_catches_the_bulb_it_advances_as_it_turns_and_resists_more_as_it_seats():
    from ksyn_mujoco.socket import PITCH_M, SEAT_TURN
    from ksyn_mujoco.world import World, WorldSettings

    world = World(WorldSettings.from_cell(cell_dict()))
    socket = world.socket
    top = world.data.xpos[world.model.body("socket_thread").id].copy()
    _bulb_at(world, top + [0.005, 0.005, 0.001])                # pushed into the bore's mouth, 7 mm off axis
    world.step(200)
    assert socket.state(world.data).engaged
    base = world.object_pose("bulb")[0]
    assert np.hypot(*(base[:2] - top[:2])) < 0.001             # the thread centres the base on its axis
    b = world.body_of["bulb"]
    world.data.xfrc_applied[b, 5] = -0.008                     # a small clockwise twist: part of the way
    world.step(1000)
    part = socket.state(world.data)
    assert 0.3 < part.turn_rad < 2 * np.pi * SEAT_TURN - 0.2 and not part.seated
    assert socket.caught_above_m == pytest.approx(0.001, abs=3e-4)   # caught where it met the thread: 1 mm above
    down = top[2] + socket.caught_above_m - world.object_pose("bulb")[0][2]
    assert down == pytest.approx(PITCH_M * part.turn_rad / (2 * np.pi), abs=3e-4)   # it advances as it turns
    world.data.xfrc_applied[b, 5] = -0.016                     # twice the torque: further, the spring resists more
    world.step(1000)
    more = socket.state(world.data)
    assert more.turn_rad > part.turn_rad + 0.3
    world.data.xfrc_applied[b, 5] = -0.05                      # a hard twist seats it and it turns no further
    world.step(1000)
    seated = socket.state(world.data)
    world.step(1000)
    assert seated.seated and seated.turn_rad >= np.pi / 2      # >= 90 degrees in the socket
    assert socket.state(world.data).turn_rad == pytest.approx(seated.turn_rad, abs=0.02)


def test_a_bulb_off_the_socket_axis_is_not_caught():
    from ksyn_mujoco.world import World, WorldSettings

    world = World(WorldSettings.from_cell(cell_dict()))
    top = world.data.xpos[world.model.body("socket_thread").id].copy()
    _bulb_at(world, top + [0.0, 0.0, 0.02])                    # above the mouth, not in it
    world.step(20)
    assert not world.socket.state(world.data).engaged
    _bulb_at(world, top + [0.0, 0.035, 0.012])                  # beside the socket (the carry's 3.5 cm miss)
    world.step(50)
    assert not world.socket.state(world.data).engaged
