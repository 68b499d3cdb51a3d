"""The MuJoCo cell's lemon: a sprung skin that gives under a squeeze and springs back (`ksyn_mujoco.lemon`),
and squeeze_lemon on the physics cell judged from the log's world truth (slow)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("mujoco")

from ksyn_mujoco import lemon as L  # noqa: E402
from ksyn_mujoco.handspec import hand_facts  # noqa: E402
from ksyn_mujoco.worldlog import object_in_tool, slip_m  # noqa: E402

from ksyn_runtime.cellconfig import load_cell  # noqa: E402
from ksyn_runtime.clock import ManualClock  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CELL = ROOT / "tasks" / "cells" / "mujoco.yaml"
TASK = ROOT / "tasks" / "squeeze_lemon.yaml"
LEMON_AXES = (0.036, 0.026, 0.026)

needs_urdf = pytest.mark.skipif(not Path(hand_facts().urdf).is_file(),
                                reason=f"the INSPIRE URDF is absent ({hand_facts().urdf})")


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 0.1))
def test_a_pad_sits_on_the_lemon_surface_with_an_outward_normal(direction):
    p, n = L.surface_point(np.array(LEMON_AXES), np.array(direction))
    assert float(np.sum((p / np.array(LEMON_AXES)) ** 2)) == pytest.approx(1.0, abs=1e-9)
    assert np.linalg.norm(n) == pytest.approx(1.0, abs=1e-9)
    assert float(n @ p) > 0.0                                  # outward
    assert float(np.cross(p, direction) @ np.cross(p, direction)) == pytest.approx(0.0, abs=1e-12)


def test_the_pads_cover_the_surface_evenly():
    u = L.pad_directions(L.PAD_COUNT)
    assert np.allclose(np.linalg.norm(u, axis=1), 1.0)
    nearest = np.sort(np.arccos(np.clip(u @ u.T, -1.0, 1.0)), axis=1)[:, 1]
    assert nearest.max() < 2.0 * nearest.min()                 # no clusters, no holes
    points = np.array([L.surface_point(np.array(LEMON_AXES), d)[0] for d in u])
    gaps = np.sort(np.linalg.norm(points[:, None] - points[None], axis=2), axis=1)[:, 1]
    assert gaps.max() < 2.0 * L.PAD_RADIUS_M                   # neighbouring pads overlap


def lemon_world(*overrides: str):
    from ksyn_mujoco.world import World, WorldSettings

    cell = load_cell(CELL, overrides=["sensor.params.scene=squeeze_lemon", *overrides]).to_dict()
    world = World(WorldSettings.from_cell(cell), ManualClock())
    for _ in range(300):                                       # let it settle on the table
        world.mj.mj_step(world.model, world.data)
    return world


def press(world, pad: int, force_n: float, steps: int = 400) -> None:
    """Push pad `pad` inward with `force_n` and the core back with the same (an internal squeeze, no net load)."""
    m, d = world.model, world.data
    body, joint, core = m.body(f"lemon_pad{pad}").id, m.joint(f"lemon_pad{pad}").id, world.body_of["lemon"]
    for _ in range(steps):
        f = -force_n * d.xaxis[joint]
        d.xfrc_applied[body, :3] = f
        d.xfrc_applied[core, :3] = -f
        d.xfrc_applied[core, 3:] = -np.cross(d.xipos[body] - d.xipos[core], f)
        world.mj.mj_step(m, d)
    if force_n == 0.0:
        d.xfrc_applied[:] = 0.0


@needs_urdf
def test_a_known_force_compresses_the_skin_by_force_over_stiffness_and_it_springs_back():
    world = lemon_world()
    assert world.lemon.state(world.data).compression_m < 1e-4          # resting on its foot: nothing pressed
    pad = int(np.argmax(L.pad_directions(L.PAD_COUNT)[:, 0]))
    for force in (1.0, 2.0, 4.0):
        press(world, pad, force)
        state = world.lemon.state(world.data)
        assert state.compression_m == pytest.approx(force / L.PAD_STIFFNESS_N_PER_M, rel=0.05)
        assert state.pressed == 1
    assert 0.002 < state.compression_m < 0.005                          # 4 N: a few millimetres
    press(world, pad, 0.0, steps=200)
    assert world.lemon.state(world.data).compression_m < 1e-4           # it springs back
    press(world, pad, 15.0)
    assert world.lemon.state(world.data).compression_m == pytest.approx(L.PAD_TRAVEL_M, abs=1e-3)   # then the core


@needs_urdf
def test_the_lemon_keeps_its_catalogue_size_and_mass_and_only_the_hand_presses_its_skin():
    import mujoco

    world = lemon_world("world.objects.lemon.mass_kg=0.2")
    m, d = world.model, world.data
    lemon = world.body_of["lemon"]
    bodies = [b for b in range(m.nbody) if b == lemon or m.body_parentid[b] == lemon]
    assert len(bodies) == L.PAD_COUNT + 1
    assert sum(m.body_mass[b] for b in bodies) == pytest.approx(0.2, rel=1e-3)
    assert d.xpos[lemon][2] == pytest.approx(0.0, abs=1e-3)             # the skin's bottom on the table
    top = max(d.geom_xpos[g][2] + m.geom_size[g][0] for g in range(m.ngeom) if m.geom_bodyid[g] in bodies[1:])
    assert top == pytest.approx(2 * LEMON_AXES[2], abs=0.003)          # 5.2 cm high, as the camera sees it
    for k in range(d.ncon):
        c = d.contact[k]
        names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g]) or "" for g in (c.geom1, c.geom2)}
        assert not any(n.startswith("lemon_pad") for n in names), names   # the table never touches a pad


@needs_urdf
def test_the_world_log_sample_carries_the_lemon_compression():
    from ksyn_mujoco.worldlog import snapshot

    world = lemon_world()
    pad = int(np.argmax(L.pad_directions(L.PAD_COUNT)[:, 2]))
    press(world, pad, 3.0)
    sample = snapshot(world)["lemon"]
    assert sample["compression_m"] == pytest.approx(3.0 / L.PAD_STIFFNESS_N_PER_M, rel=0.05)
    assert sample["pressed"] == 1 and sample["mean_pressed_m"] == pytest.approx(sample["compression_m"])
    assert "lemon" in {t["child_frame_id"] for t in snapshot(world)["transforms"]}


# ---- end to end: squeeze_lemon on the physics cell, judged from the log -------------------------
def running_node(tree_sample: dict) -> str:
    nodes = [n for n in tree_sample["nodes"] if n["status"] == "RUNNING"]
    return nodes[-1]["name"] if nodes else ""


def lemon_centres(samples: list[dict]) -> np.ndarray:
    """The lemon's centre (its ellipsoid's, not its body origin at the skin's bottom) per world sample."""
    from ksyn_mujoco.world import rotate_vector

    out = []
    for s in samples:
        t = next(t for t in s["transforms"] if t["child_frame_id"] == "lemon")
        p = np.array([t["translation"][k] for k in "xyz"])
        q = np.array([t["rotation"][k] for k in "wxyz"])
        out.append(p + rotate_vector(q, np.array([0.0, 0.0, LEMON_AXES[2]])))
    return np.array(out)


@needs_urdf
@pytest.mark.slow
def test_squeeze_lemon_lifts_carries_and_squeezes_the_sprung_lemon(tmp_path):
    from ksyn_runtime.recording.reader import iter_samples
    from ksyn_runtime.tasks.runner import run_task

    log = tmp_path / "lemon.mcap"
    result = run_task(TASK, cell_path=CELL, log_path=log, progress=None)
    assert result.status == "SUCCESS", result.reason
    tree = list(iter_samples(str(log), "ksyn/mujoco/tree"))
    world = list(iter_samples(str(log), "ksyn/mujoco/world/objects"))
    hand = list(iter_samples(str(log), "ksyn/mujoco/hand/state"))

    def during(node: str, samples: list) -> list:
        stamps = [t for t, s in tree if running_node(s) == node]
        assert stamps, f"{node!r} never ran"
        return [s for t, s in samples if min(stamps) <= t <= max(stamps)]

    # the carry: the lemon >= 3 cm above where it lay, moving with the palm (< 1 cm slip)
    carried = during("lift", world) + during("carry", world)
    centre = lemon_centres(carried)
    rest = lemon_centres([world[0][1]])[0]
    assert (centre[:, 2] - rest[2]).max() >= 0.03
    lifted = centre[:, 2] - rest[2] >= 0.03
    assert lifted.sum() >= 10
    in_hand = object_in_tool([s for s, up in zip(carried, lifted, strict=True) if up], "lemon", (0.0, 0.0, LEMON_AXES[2]))
    assert slip_m(in_hand) < 0.01                           # its centre, in the tool frame
    # the squeeze: the skin is compressed throughout, and more at the end than at the start
    squeeze = during("squeeze", world)
    compression = np.array([s["lemon"]["compression_m"] for s in squeeze])
    assert len(compression) >= 20
    assert compression.min() > 0.0005
    assert compression[-5:].mean() > compression[:5].mean()
    # the grip (the kinematic cell's: the mean over the tripod's thumb, index and middle): a tripod at
    # the squeeze's start, the grip within the paper's 2.38 +- 0.5 N (2.18-2.25 N measured). The
    # primitive presses index and thumb harder, and the grip rises, but not into the paper's
    # 4.16 +- 0.5 N (2.88-2.95 N measured): the lemon is free, so the thumb balances index and middle
    # and the increments translate it as much as they squeeze it; the middle, which the primitive
    # closes about half as far as the index, loses half its force (1.24-1.31 -> 0.48-0.56 N) but,
    # the tripod centred on the lemon, keeps pressing throughout.
    states = during("squeeze", hand)
    first, last = states[0], states[-1]
    names = list(first.joint_names)
    tripod = [names.index(d) for d in ("middle", "index", "thumb_bend")]
    middle, index, thumb = tripod
    assert np.all(first.force_n[tripod] > 1.0), first.force_n            # thumb, index and middle press
    assert min(s.force_n[middle] for s in states) > 0.25                   # and the middle keeps pressing
    assert abs(first.grip_force_n - 2.38) < 0.5, (first.grip_force_n, first.force_n)
    for state in (first, last):
        assert state.grip_force_n == pytest.approx(float(np.mean(state.force_n[tripod])), abs=1e-6)
    assert last.grip_force_n >= first.grip_force_n + 0.5
    assert last.force_n[index] > first.force_n[index] + 1.5
    assert last.force_n[thumb] > first.force_n[thumb] + 0.8


@needs_urdf
@pytest.mark.slow
def test_a_lemon_too_heavy_to_hold_fails_the_lift_with_a_sensed_reason(tmp_path):
    from ksyn_runtime.tasks.runner import run_task

    result = run_task(TASK, cell_path=CELL, log_path=tmp_path / "heavy.mcap", progress=None,
                      overrides=["world.objects.lemon.mass_kg=1.0"])
    assert (result.status, result.failed_node) == ("FAILURE", "lift")
    assert "grip lost" in result.reason


def pin_lemon_during_the_squeeze(monkeypatch) -> None:
    """From the manipulation goal's start on, hold the lemon where it is (the kinematic cell's fixed object)."""
    from ksyn_mujoco.hand import MujocoHand
    from ksyn_mujoco.world import World

    held: dict = {}

    def pin(model, data, t) -> None:
        world = pin.world
        if "qpos" not in held:
            hand = next((c.__self__ for c in world.controllers if isinstance(getattr(c, "__self__", None), MujocoHand)),
                        None)
            goal = hand.tracker.goal if hand is not None and hand.tracker.active else None
            if goal is None or goal.stop_on_contact or not hand.engaged.any():
                return
            joint = model.body_jntadr[world.body_of["lemon"]]
            held["adr"] = (model.jnt_qposadr[joint], model.jnt_dofadr[joint])
            held["qpos"] = data.qpos[held["adr"][0]:held["adr"][0] + 7].copy()
        q, v = held["adr"]
        data.qpos[q:q + 7] = held["qpos"]
        data.qvel[v:v + 6] = 0.0

    start = World.start

    def start_with_pin(self) -> None:
        if pin not in self.controllers:
            pin.world = self
            self.controllers.append(pin)
        start(self)

    monkeypatch.setattr(World, "start", start_with_pin)


@needs_urdf
@pytest.mark.slow
def test_held_fixed_the_squeezed_lemon_takes_the_paper_grip(tmp_path, monkeypatch):
    # What separates the physics cell's 2.9 N from the paper's 4.16 N is the lemon's freedom, not the
    # hand: with the lemon held where the squeeze found it (the kinematic cell's fixed object, G = 0),
    # the same primitive on the same compliant digits and sprung skin ends in 4.16 +- 0.5 N (4.11 N
    # measured: middle 4.17, index 4.71, thumb 3.46 N; the kinematic cell: 4.10, 5.52, 2.81 N).
    from ksyn_runtime.recording.reader import iter_samples
    from ksyn_runtime.tasks.runner import run_task

    pin_lemon_during_the_squeeze(monkeypatch)
    log = tmp_path / "pinned.mcap"
    result = run_task(TASK, cell_path=CELL, log_path=log, progress=None)
    assert result.status == "SUCCESS", result.reason
    tree = list(iter_samples(str(log), "ksyn/mujoco/tree"))
    stamps = [t for t, s in tree if running_node(s) == "squeeze"]
    states = [s for t, s in iter_samples(str(log), "ksyn/mujoco/hand/state") if min(stamps) <= t <= max(stamps)]
    first, last = states[0], states[-1]
    names = list(first.joint_names)
    middle, index, thumb = (names.index(d) for d in ("middle", "index", "thumb_bend"))
    assert abs(first.grip_force_n - 2.38) < 0.5, first.force_n
    assert abs(last.grip_force_n - 4.16) < 0.5, (last.grip_force_n, last.force_n)
    assert last.force_n[middle] > first.force_n[middle] + 2.0         # the middle presses in, as on the kinematic cell
    assert last.force_n[index] > first.force_n[index] + 2.0
