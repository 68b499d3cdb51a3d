"""`ksyn serve` keeps a shared world in one process: serving one MuJoCo backend serves the cell's others.

A fast test of which kinds one process serves (`served_kinds`, with the installed plugins), and a
slow one that starts `ksyn serve hand` of the MuJoCo cell on 127.0.0.1 and drives its arm and hand
over the bus from another process.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from test_serve_multiprocess import KSYN, ROOT, Served, free_port

from ksyn_runtime.bus import open_cell
from ksyn_runtime.cellconfig import load_cell
from ksyn_runtime.cli.cmd_serve import served_kinds
from ksyn_runtime.messages import ArmGoal, HandCommand, Pose
from ksyn_runtime.registry import default_registry

MUJOCO_CELL = ROOT / "tasks" / "cells" / "mujoco.yaml"


def _registry_with_mujoco():
    registry = default_registry()
    if ("hand", "mujoco") not in registry.backends():
        pytest.skip("the mujoco plugin is not installed")
    return registry


def test_serving_one_backend_of_a_shared_world_serves_its_siblings_and_nothing_else():
    registry = _registry_with_mujoco()
    cell = load_cell(str(MUJOCO_CELL))
    assert served_kinds(cell, ["hand"], registry) == ["hand", "sensor", "arm"]
    assert served_kinds(cell, ["arm", "hand", "arm"], registry) == ["arm", "hand", "sensor"]
    assert served_kinds(cell, ["perception"], registry) == ["perception"]          # no world: alone
    sim = load_cell(None)
    assert served_kinds(sim, ["hand"], registry) == ["hand"]
    mixed = load_cell(str(MUJOCO_CELL), ["arm=sim"])                           # the arm leaves the world
    assert served_kinds(mixed, ["hand"], registry) == ["hand", "sensor"]


def test_several_kinds_under_security_must_listen(tmp_path, capsys):
    from ksyn_runtime.cli import main

    _registry_with_mujoco()
    assert main(["security", "init", str(tmp_path / "sec")]) == 0
    capsys.readouterr()
    code = main(["serve", "hand", "--cell", str(MUJOCO_CELL), "--security", str(tmp_path / "sec"),
                 "--connect", "tls/127.0.0.1:1"])
    assert code == 2
    assert "needs --listen" in capsys.readouterr().err


@pytest.mark.slow
def test_ksyn_serve_hand_of_the_mujoco_cell_serves_its_arm_and_camera_from_one_process():
    _registry_with_mujoco()
    ep = f"tcp/127.0.0.1:{free_port()}"
    served = Served(KSYN + ["serve", "hand", "--cell", str(MUJOCO_CELL), "--listen", ep])
    try:
        assert served.ready == "READY ksyn/mujoco/hand"
        cfg = load_cell(str(MUJOCO_CELL), ["hand.remote=true", "arm.remote=true", "sensor.remote=true"])
        with open_cell(cfg, connect=ep, kinds=("hand", "arm", "sensor")) as cell:
            assert sorted(cell.remote) == ["arm", "hand", "sensor"]
            deadline = time.monotonic() + 20
            while (cell.arm.state() is None or cell.hand.state() is None) and time.monotonic() < deadline:
                time.sleep(0.05)
            start = cell.arm.state().pose
            aim = start.position_m + np.array([0.0, 0.03, -0.02])
            goal = ArmGoal(goal_id="up", pose=Pose(position_m=aim, orientation=start.orientation), speed_mps=0.1)
            assert cell.arm.move(goal).result()["ok"]
            state = None
            while time.monotonic() < deadline:
                cell.hand.command(HandCommand(mode="heartbeat"))
                state = cell.arm.state()
                if state.goal_id == "up" and state.goal_status in ("done", "aborted"):
                    break
                time.sleep(0.05)
            assert state.goal_status == "done", state.fault
            np.testing.assert_allclose(state.pose.position_m, aim, atol=0.005)
            hand = cell.hand.state()
            assert hand.joint_names[0] == "little" and len(hand.position_rad) == 6
    finally:
        code = served.stop()
    assert code == 0, served.stderr
    for kind in ("hand", "sensor", "arm"):
        assert f"ksyn serve: {kind} stopped" in served.stderr


@pytest.mark.slow
def test_a_connect_run_that_finds_no_server_of_its_cell_says_whose_servers_it_found(caplog):
    """`--connect` to the server of another cell file: the run goes on in this process, and says why."""
    import logging

    ep = f"tcp/127.0.0.1:{free_port()}"
    served = Served(KSYN + ["serve", "perception", "--listen", ep])        # the sim cell's, named 'sim'
    try:
        assert served.ready == "READY ksyn/sim/perception"
        other = load_cell(None, ["name=elsewhere"])
        with caplog.at_level(logging.WARNING, logger="ksyn.bus"):
            with open_cell(other, connect=ep, kinds=("perception",)) as cell:
                assert cell.remote == [] and "perception" in cell.local
        said = [r.getMessage() for r in caplog.records if "no process there serves" in r.getMessage()]
        assert len(said) == 1, caplog.text
        assert f"connected to {ep}" in said[0] and "cell 'elsewhere'" in said[0] and "for cell 'sim'" in said[0]
    finally:
        served.stop()
