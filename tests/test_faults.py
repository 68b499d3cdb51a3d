"""Faults end runs cleanly: a served backend or the router dies, a runner is killed, a driver fault is cleared.

All on 127.0.0.1 with scouting off. Timing is not asserted here (`ksyn bench watchdog` measures it);
what is asserted is how a run ends: its exit code, the failed node and a reason naming the cause,
rather than a skill's own timeout.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from test_serve_multiprocess import KSYN, ROOT, Served, _have, free_port

from ksyn_runtime.bus.cell import BusWatch

TASK = str(ROOT / "tasks" / "mount_bulb.yaml")


def _run(ep: str, log_dir: Path, *extra: str, rate: str = "4") -> subprocess.Popen:
    return subprocess.Popen(KSYN + ["run", TASK, "--connect", ep, "--json", "--rate", rate, "--log-dir", str(log_dir),
                                    "--set", "hand.remote=true", *extra],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_line(proc: subprocess.Popen, text: str, timeout_s: float = 120.0) -> None:
    """Read `proc`'s stderr until a line contains `text`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if text in line:
            return
        if not line and proc.poll() is not None:
            break
    out = proc.stdout.read() if proc.poll() is not None else ""
    raise AssertionError(f"{text!r} never appeared on the run's stderr; the run ended with {out.strip()[-600:]!r}")


def _result(proc: subprocess.Popen, timeout_s: float = 60.0) -> tuple[int, dict]:
    out, _ = proc.communicate(timeout=timeout_s)
    return proc.returncode, json.loads(out.strip().splitlines()[-1])


def test_bus_watch_names_a_vanished_backend_and_a_lost_router():
    import zenoh

    from ksyn_runtime.bus.session import make_config

    ep = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(make_config({}, listen=ep))
    token = router.liveliness().declare_token("ksyn/w/hand/alive")
    other = router.liveliness().declare_token("ksyn/w/arm/alive")
    client = zenoh.open(make_config({}, connect=ep))
    try:
        watch = BusWatch(client, "w", ["hand"])
        time.sleep(0.3)
        assert watch.fault() is None
        other.undeclare()                                   # not a watched kind
        time.sleep(0.3)
        assert watch.fault() is None
        token.undeclare()
        deadline = time.monotonic() + 5
        while watch.fault() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert watch.fault() == "hand backend ksyn/w/hand vanished"
        lost = BusWatch(client, "w", ["sensor"])
        router.close()
        deadline = time.monotonic() + 5
        while lost.fault() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert lost.fault().startswith("lost the link to the zenoh router")
        watch.close()
        lost.close()
    finally:
        client.close()
        if not router.is_closed():
            router.close()


@pytest.mark.slow
def test_a_served_hand_killed_mid_run_ends_the_run_naming_it(tmp_path):
    if not _have(("hand", "sim")):
        pytest.skip("needs the sim hand backend")
    ep = f"tcp/127.0.0.1:{free_port()}"
    hand = Served(KSYN + ["serve", "hand", "--plugin", "sim", "--listen", ep])
    run = _run(ep, tmp_path, rate="1")
    try:
        _wait_line(run, "[manipulate]")
        os.kill(hand.proc.pid, signal.SIGKILL)
        code, result = _result(run)
    finally:
        if run.poll() is None:
            run.kill()
        hand.stop()
    assert code == 1
    assert result["reason"].startswith("hand backend ksyn/sim/hand vanished")
    assert result["failed_node"] == "screw bulb in"           # the running skill, not a timeout later


@pytest.mark.slow
def test_a_new_run_is_accepted_after_a_runner_was_killed(tmp_path):
    """The served hand holds on its watchdog when the runner dies; the next run's commands are accepted."""
    if not _have(("hand", "sim")):
        pytest.skip("needs the sim hand backend")
    ep = f"tcp/127.0.0.1:{free_port()}"
    hand = Served(KSYN + ["serve", "hand", "--plugin", "sim", "--listen", ep])
    first = _run(ep, tmp_path, rate="1")
    try:
        _wait_line(first, "[synergy_grasp]")
        time.sleep(0.3)
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=10)
        code, result = _result(_run(ep, tmp_path), timeout_s=300)
    finally:
        for p in (first,):
            if p.poll() is None:
                p.kill()
        hand.stop()
    assert (code, result["status"]) == (0, "SUCCESS"), result


@pytest.mark.slow
def test_a_run_against_a_served_hand_with_security_on(tmp_path):
    if not _have(("hand", "sim")):
        pytest.skip("needs the sim hand backend")
    from ksyn_runtime.bus.security import init_dir

    certs = tmp_path / "certs"
    init_dir(certs)
    ep = f"tls/127.0.0.1:{free_port()}"
    hand = Served(KSYN + ["serve", "hand", "--plugin", "sim", "--listen", ep, "--security", str(certs)])
    try:
        code, result = _result(_run(ep, tmp_path, "--security", str(certs)), timeout_s=300)
    finally:
        hand.stop()
    assert (code, result["status"]) == (0, "SUCCESS"), result


def test_clear_error_over_the_bus_clears_a_real_driver_fault(tmp_path):
    """An over-current on the emulated INSPIRE: 'ksyn hand clear-error --connect EP' clears it."""
    import zenoh
    from ksyn_inspire.backend import InspireHand
    from ksyn_inspire.emulator import EmulatorConfig, RH56Emulator
    from ksyn_inspire.registers import ERROR_OVER_CURRENT

    from ksyn_runtime.bus.nodes import serve
    from ksyn_runtime.bus.session import make_config

    ep = f"tcp/127.0.0.1:{free_port()}"
    with RH56Emulator(EmulatorConfig(latency_s=0.001)) as emu:
        hand = InspireHand(port=emu.port, timeout_s=0.3, watchdog_clock=lambda: 0.0)
        hand.connect()
        router = zenoh.open(make_config({}, listen=ep))
        node = serve(hand, "hand", router, "sim")
        try:
            with emu.lock:
                emu.sim.set_error(1, ERROR_OVER_CURRENT)
            deadline = time.monotonic() + 5
            while not hand.state().fault and time.monotonic() < deadline:
                time.sleep(0.02)
            assert hand.state().fault == "hand reports ring: over-current"
            done = subprocess.run(KSYN + ["hand", "clear-error", "--connect", ep], cwd=ROOT, capture_output=True,
                                  text=True, timeout=60)
            assert done.returncode == 0, done.stderr
            assert "errors cleared, none left" in done.stdout
            assert hand.state().fault == "" and emu.snapshot()["ERROR"] == [0] * 6
        finally:
            node.close()
            router.close()
            hand.disconnect()


def test_clear_error_needs_a_port_or_an_endpoint(capsys):
    from ksyn_runtime.cli import main

    assert main(["hand", "clear-error"]) == 2
    assert "exactly one of --port DEV" in capsys.readouterr().err


def test_a_served_hand_stops_when_its_commanders_token_goes():
    """The commander's session closes mid-goal (as when it is killed): the hand node stops the hand at
    once (its watchdog is frozen here, so nothing else could); the next goal is accepted."""
    import numpy as np
    import zenoh
    from ksyn_sim.hand import SimHand

    from ksyn_runtime import codec
    from ksyn_runtime.bus.cell import declare_commander
    from ksyn_runtime.bus.nodes import serve
    from ksyn_runtime.bus.session import make_config
    from ksyn_runtime.messages import HandGoal

    ep = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(make_config({}, listen=ep))
    hand = SimHand(watchdog_clock=lambda: 0.0)      # a frozen watchdog: only the token can stop it
    hand.connect()
    node = serve(hand, "hand", router, "sim")
    spec = hand.spec
    start = hand.state().position_rad

    def goal(goal_id: str) -> bytes:
        end = np.where(spec.closing_mask, spec.closed_limit_rad, start)
        return codec.encode(HandGoal(goal_id=goal_id, t_s=np.array([0.0, 4.0]), position_rad=np.stack([start, end]),
                                     joint_names=spec.joint_names))

    try:
        commander = zenoh.open(make_config({}, connect=ep))
        token = declare_commander(commander, "sim")
        assert [r.ok is not None for r in commander.get("ksyn/sim/hand/goal", payload=goal("a"), timeout=2.0)]
        deadline = time.monotonic() + 3
        while hand.state().goal_status != "active" and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.3)
        assert hand.state().goal_status == "active"
        del token
        commander.close()
        deadline = time.monotonic() + 3
        while hand.state().goal_status == "active" and time.monotonic() < deadline:
            time.sleep(0.01)
        assert hand.state().goal_status == "aborted"          # the node's stop, not the watchdog
        other = zenoh.open(make_config({}, connect=ep))
        try:
            assert [r.ok is not None for r in other.get("ksyn/sim/hand/goal", payload=goal("b"), timeout=2.0)]
            deadline = time.monotonic() + 3
            while hand.state().goal_id != "b" and time.monotonic() < deadline:
                time.sleep(0.01)
            assert hand.state().goal_id == "b" and hand.state().goal_status == "active"
        finally:
            other.close()
    finally:
        node.close()
        hand.disconnect()
        router.close()
