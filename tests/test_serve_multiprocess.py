"""Backends served by other processes (`ksyn serve`) on 127.0.0.1, scouting off, used through open_cell.

Two tests: one with the fake backends (always runs; the subprocesses run `ksyn serve` through
`ksyn_runtime.cli.main` with the fake plugin registered), and the mount_bulb flow with the real
sim hand and `ksyn` perception served by two `ksyn serve` processes (skipped when those backends
are not installed).
"""

from __future__ import annotations

import os
import selectors
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import bus_fakes
import numpy as np
import pytest

from ksyn_runtime.bus import open_cell
from ksyn_runtime.cellconfig import load_cell, parse_cell
from ksyn_runtime.messages import HandCommand, HandGoal
from ksyn_runtime.procs import stop_process
from ksyn_runtime.registry import get_plugin_manager

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
KSYN = [sys.executable, "-m", "ksyn_runtime"]
#: `ksyn` with the fake plugin registered (a test double for an installed third-party plugin).
KSYN_WITH_FAKES = [sys.executable, "-c", (
    f"import sys; sys.path.insert(0, {str(TESTS)!r}); import bus_fakes, ksyn_runtime.registry as r; "
    "r._default = r.get_plugin_manager(extra_plugins=[('fake', bus_fakes.make_plugin())]); "
    "from ksyn_runtime.cli import main; sys.exit(main(sys.argv[1:]))")]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Served:
    """A `ksyn serve` subprocess: started, waited for READY, stopped with SIGTERM."""

    def __init__(self, argv: list[str], timeout_s: float = 300.0) -> None:   # a fresh clone trains models first
        self.proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.ready = self._wait_ready(timeout_s)

    def _wait_ready(self, timeout_s: float) -> str:
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if sel.select(timeout=0.5):
                line = self.proc.stdout.readline()
                if line.startswith("READY "):
                    return line.strip()
                if not line and self.proc.poll() is not None:
                    break
        self.stop()
        raise AssertionError(f"no READY line from {self.proc.args[-8:]}; stderr:\n{self.stderr[-3000:]}")

    def stop(self) -> int:
        stop_process(self.proc, timeout_s=15.0)
        self.stderr = self.proc.stderr.read() if self.proc.stderr else ""
        return self.proc.returncode

    stderr = ""


@pytest.fixture
def fake_cell_file(tmp_path) -> Path:
    path = tmp_path / "fake_cell.yaml"
    path.write_text(bus_fakes.fake_cell_yaml("mp"))
    return path


def test_two_served_fake_backends_answer_through_a_router(fake_cell_file):
    """perception listens (router), hand connects to it; the cell connects, detects, follows, stops."""
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    common = ["--cell", str(fake_cell_file)]
    perception = Served(KSYN_WITH_FAKES + ["serve", "perception", "--plugin", "fake", "--listen", ep, *common])
    hand = None
    try:
        assert perception.ready == "READY ksyn/mp/perception"
        hand = Served(KSYN_WITH_FAKES + ["serve", "hand", "--plugin", "fake", "--connect", ep, *common])
        assert hand.ready == "READY ksyn/mp/hand"
        registry = get_plugin_manager(extra_plugins=[("fake", bus_fakes.make_plugin())], autoload=False)
        cfg = parse_cell(fake_cell_file.read_text(), ["perception.remote=true", "hand.remote=true"])
        bus_fakes.CREATED.clear()
        with open_cell(cfg, registry=registry, connect=ep) as cell:
            assert cell.remote == ["perception", "hand"]
            assert set(cell.local) == {"sensor", "synergy", "arm"} and set(bus_fakes.CREATED) == set(cell.local)
            result = cell.perception.detect("bulb", timeout_s=10.0).result()   # our clouds, their perception
            assert result.detections[0].label == "bulb" and result.detections[0].n_points == 4
            plan = cell.synergy.plan_grasp({"end_point": [-0.18, 0.21]}).result()
            assert cell.hand.follow(HandGoal(joint_names=plan.joint_names, goal_id="mp1", t_s=plan.t, position_rad=plan.theta)).result()["ok"]
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                state = cell.hand.state()
                if state is not None and state.goal_id == "mp1":
                    break
                time.sleep(0.02)
            np.testing.assert_allclose(state.position_rad, plan.theta[-1])
            cell.hand.command(HandCommand(mode="open"))
    finally:
        codes = [s.stop() for s in (hand, perception) if s is not None]
    assert codes == [0, 0]
    assert "hand stopped: received" in hand.stderr and "malformed 0" in hand.stderr


def _have(*backends: tuple[str, str]) -> bool:
    from ksyn_runtime.registry import default_registry

    try:
        names = default_registry().backends()
    except Exception:
        return False
    return all(b in names for b in backends)


@pytest.mark.slow
def test_mount_bulb_detect_and_grasp_with_hand_and_perception_in_two_ksyn_serve_processes(tmp_path):
    """The real sim hand and ksyn perception served by two `ksyn serve`; detect the bulb and grasp it."""
    if not _have(("hand", "sim"), ("perception", "ksyn"), ("synergy", "kernelized"), ("sensor", "sim")):
        pytest.skip("needs the sim hand/sensor, ksyn perception and kernelized synergy backends")
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    hand = Served(KSYN + ["serve", "hand", "--plugin", "sim", "--listen", ep])
    perception = None
    log = tmp_path / "mp.mcap"
    try:
        perception = Served(KSYN + ["serve", "perception", "--plugin", "ksyn", "--connect", ep])
        cfg = load_cell(None, ["hand.remote=true", "perception.remote=true", "sensor.scene=mount_bulb"])
        with open_cell(cfg, connect=ep, log_path=log) as cell:
            assert cell.remote == ["perception", "hand"]
            result = cell.perception.detect("bulb", timeout_s=30.0).result()
            assert result.detections, result.reason
            det = result.detections[0]
            assert det.label == "bulb" and det.centroid_base is not None
            request = {"primitive": "tripod", "label": det.label, "extent_m": det.extent_base,
                       "centroid_base": det.centroid_base}
            plan = cell.synergy.plan_grasp(request, timeout_s=60.0).result()
            goal = HandGoal(joint_names=plan.joint_names, goal_id="bulb-grasp", t_s=plan.t, position_rad=plan.theta, stop_on_contact=True,
                            object_label=det.label, object_extent_m=det.extent_base)
            assert cell.hand.follow(goal).result()["ok"]
            deadline = time.monotonic() + 60
            state = None
            while time.monotonic() < deadline:              # feed the hand's watchdog while it closes
                cell.hand.command(HandCommand(mode="heartbeat"))
                state = cell.hand.state()
                if state is not None and state.goal_id == "bulb-grasp" and state.goal_status in (
                        "done", "contact", "aborted", "watchdog"):
                    break
                time.sleep(0.05)
            assert state is not None and state.goal_status in ("done", "contact"), state
            assert state.grip_force_n > 0.5
            cell.set_outcome("SUCCESS")
    finally:
        codes = [s.stop() for s in (perception, hand) if s is not None]
    assert codes == [0, 0], (perception.stderr if perception else "", hand.stderr)
    from ksyn_runtime.recording import summarize

    info = summarize(log)
    counts = {c["topic"]: c["count"] for c in info["channels"]}
    assert info["complete"] and info["outcome"] == "SUCCESS"
    assert counts["/ksyn/sim/hand/state"] > 50 and counts["/ksyn/sim/perception/detections"] == 1


RUNNER_THEN_DIE = """
import sys, time
import numpy as np
from ksyn_runtime.bus import acquire_session
from ksyn_runtime.bus.clients import HandClient
from ksyn_runtime.messages import HandCommand, HandGoal
session = acquire_session({}, connect=sys.argv[1])
hand = HandClient(session, "sim")
from ksyn_inspire.spec import SPEC as hm
t = np.linspace(0.0, 8.0, 81)
mid = (hm.lower_rad + hm.upper_rad) / 2                  # a slow 8 s close from open to half way
closing = hm.open_posture_rad + np.outer(t / t[-1], mid - hm.open_posture_rad)
assert hand.follow(HandGoal(joint_names=hm.joint_names, goal_id="long", t_s=t, position_rad=closing)).result()["ok"]
print("FOLLOWING", flush=True)
while True:
    hand.command(HandCommand(mode="heartbeat"))
    time.sleep(0.05)
"""


def _hand_time_passes(watcher, seconds: float, deadline: float):
    """The hand's state once `seconds` of the served hand's own clock (its state stamps) have passed."""
    first = None
    while time.monotonic() < deadline:
        state = watcher.state()
        if state is not None:
            first = state.stamp_s if first is None else first
            if state.stamp_s - first >= seconds:
                return state
        time.sleep(0.02)
    raise AssertionError(f"the served hand's clock did not advance {seconds} s before the deadline")


@pytest.mark.slow
def test_served_sim_hand_holds_by_its_own_watchdog_when_the_runner_is_killed():
    """SIGKILL the process driving the hand mid-goal: the served hand stops with goal status 'watchdog'."""
    if not _have(("hand", "sim")):
        pytest.skip("needs the sim hand backend")
    from ksyn_runtime.bus import acquire_session, release_session
    from ksyn_runtime.bus.clients import HandClient

    ep = f"tcp/127.0.0.1:{free_port()}"
    hand = Served(KSYN + ["serve", "hand", "--plugin", "sim", "--listen", ep])
    runner = subprocess.Popen([sys.executable, "-c", RUNNER_THEN_DIE, ep], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    session = None
    try:
        assert runner.stdout.readline().strip() == "FOLLOWING"
        session = acquire_session({}, connect=ep)
        watcher = HandClient(session, "sim")
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            state = watcher.state()
            if state is not None and state.goal_id == "long" and state.goal_status == "active":
                break
            time.sleep(0.02)
        assert state.goal_status == "active", state          # alive while the heartbeats come
        # five watchdog periods of the served hand's own clock (its state stamps), not a fixed sleep
        assert _hand_time_passes(watcher, 1.0, time.monotonic() + 20).goal_status == "active"   # heartbeats feed it
        os.kill(runner.pid, signal.SIGKILL)
        runner.wait(timeout=10)
        while time.monotonic() < deadline:
            state = watcher.state()
            if state.goal_status != "active":
                break
            time.sleep(0.02)
        assert state.goal_status == "watchdog", state
        from ksyn_inspire.spec import SPEC as hm

        held = state.position_rad.copy()
        mid = (hm.lower_rad + hm.upper_rad) / 2
        assert np.all(held > mid + 0.05)                    # stopped well before the goal's end ...
        assert np.all(held[:4] < hm.open_posture_rad[:4] - 0.01)   # ... after the fingers had moved
        later = _hand_time_passes(watcher, 0.5, time.monotonic() + 20)
        np.testing.assert_allclose(later.position_rad, held, atol=0.02)   # and stays there
        watcher.close()
    finally:
        if runner.poll() is None:
            runner.kill()
            runner.wait()
        if session is not None:
            release_session()
        code = hand.stop()
    assert code == 0


@pytest.mark.parametrize("argv, message", [
    (["serve", "hand", "--plugin", "sim"], "needs --listen EP or --connect EP"),
    (["serve", "hand", "--plugin", "sim", "--listen", "tcp/10.1.2.3:7447"], "only loopback hosts"),
    (["serve", "hand", "--plugin", "no_such_hand", "--listen", "tcp/127.0.0.1:0"], "no hand backend named 'no_such_hand'"),
    (["serve", "hand", "--set", "hand.rate_hz=5", "--listen", "tcp/127.0.0.1:0"], "must be >= 50"),
    (["serve", "hand", "--cell", "/nonexistent/cell.yaml", "--listen", "tcp/127.0.0.1:0"], "cell file not found"),
])
def test_serve_refuses_bad_input_with_exit_2(argv, message, capsys):
    from ksyn_runtime.cli import main

    assert main(argv) == 2
    assert message in capsys.readouterr().err


@pytest.mark.slow
def test_ksyn_run_mount_bulb_with_hand_and_perception_served_by_two_other_processes(tmp_path):
    """`ksyn run tasks/mount_bulb.yaml --connect EP` succeeds with the hand and perception in two `ksyn serve`."""
    if not _have(("hand", "sim"), ("perception", "ksyn"), ("synergy", "kernelized"), ("sensor", "sim")):
        pytest.skip("needs the sim hand/sensor, ksyn perception and kernelized synergy backends")
    ep = f"tcp/127.0.0.1:{free_port()}"
    hand = Served(KSYN + ["serve", "hand", "--plugin", "sim", "--listen", ep])
    perception = None
    try:
        perception = Served(KSYN + ["serve", "perception", "--plugin", "ksyn", "--connect", ep])
        run = subprocess.run(KSYN + ["run", str(ROOT / "tasks" / "mount_bulb.yaml"), "--connect", ep,
                                     "--set", "hand.remote=true", "--set", "perception.remote=true",
                                     "--json", "--quiet", "--log-dir", str(tmp_path)],
                             cwd=ROOT, capture_output=True, text=True, timeout=600)
    finally:
        codes = [s.stop() for s in (perception, hand) if s is not None]
    assert run.returncode == 0, run.stderr[-3000:]
    import json

    from ksyn_runtime.recording import iter_samples, summarize

    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["status"] == "SUCCESS" and result["task"] == "mount_bulb"
    assert codes == [0, 0]
    info = summarize(result["log"])
    counts = {c["topic"]: c["count"] for c in info["channels"]}
    assert counts["/ksyn/sim/perception/detections"] >= 1 and counts["/ksyn/sim/hand/state"] > 50
    forces = [s.grip_force_n for _, s in iter_samples(result["log"], "ksyn/sim/hand/state")
              if s.goal_id.startswith("manipulate")]
    assert forces and forces[-1] == pytest.approx(3.57, abs=0.3)     # the served hand's compliance model
