"""`ksyn hand ...` and `ksyn bench hand`: exit codes, JSON contract, nothing written on bad input."""

from __future__ import annotations

import json
import os
import re
import select
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from ksyn_inspire.bench import cycle_bytes, limit_hz
from ksyn_inspire.emulator import EmulatorConfig, RH56Emulator
from ksyn_inspire.registers import ERROR_OVER_CURRENT, ERROR_OVER_TEMPERATURE

from ksyn_runtime.cli import main

KEYS = ["angle", "force", "current", "status", "error", "temperature"]


@pytest.fixture
def emu() -> Iterator[RH56Emulator]:
    with RH56Emulator(EmulatorConfig(latency_s=0.001), extra_hand_ids=(3,)) as e:
        yield e


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    """`ksyn *argv` in process; a generous reply deadline unless the test gives one."""
    argv_list = list(argv)
    if argv_list[0] == "hand" and argv_list[1] != "scan" and "--timeout-ms" not in argv_list:
        argv_list += ["--timeout-ms", "300"]
    code = main(argv_list)
    out, err = capsys.readouterr()
    return code, out, err


def test_status_json_contract(emu: RH56Emulator, capsys: pytest.CaptureFixture[str]) -> None:
    """--json prints exactly the six keys, each 6 vendor-unit integers, from one request."""
    code, out, _ = run(capsys, "hand", "status", "--port", emu.port, "--json")
    assert code == 0
    data = json.loads(out)
    assert list(data) == KEYS
    assert all(len(v) == 6 and all(isinstance(x, int) for x in v) for v in data.values())
    assert data["angle"] == [1000] * 6
    assert data["force"] == [15, -15, -6, -6, -23, -28]
    assert data["status"] == [255] * 6
    assert data["temperature"] == [38] * 6
    assert emu.requests == 1


def test_status_text_decodes(emu: RH56Emulator, capsys: pytest.CaptureFixture[str]) -> None:
    """The text form names each actuator with decoded status and errors."""
    with emu.lock:
        emu.sims[1].set_error(3, ERROR_OVER_CURRENT)      # hand ID 3, index finger
    code, out, _ = run(capsys, "hand", "status", "--port", emu.port, "--id", "3")
    assert code == 0
    lines = out.splitlines()
    assert lines[0] == f"INSPIRE hand 3 on {emu.port}"
    assert "idle (not commanded since power-up) / no errors" in lines[2]
    assert lines[2].startswith("little")
    assert lines[5].startswith("index") and "fault stop / over-current" in lines[5]


def test_set_writes_and_keeps_channels(emu: RH56Emulator, capsys: pytest.CaptureFixture[str]) -> None:
    """--speed (one value for all), --force and --angle with -1: written in that order, channels kept."""
    code, out, _ = run(capsys, "hand", "set", "--port", emu.port, "--speed", "600", "--force", "-1,-1,-1,300,-1,-1",
                       "--angle", "-1,-1,-1,500,-1,-1")
    assert code == 0, out
    assert "angle -1,-1,-1,500,-1,-1" in out
    snap = emu.snapshot()
    assert snap["SPEED_SET"] == [600] * 6
    assert snap["FORCE_SET"] == [500, 500, 500, 300, 500, 500]
    assert snap["ANGLE_SET"] == [-1, -1, -1, 500, -1, -1]
    assert [a for a, _ in emu.writes] == [1522, 1498, 1486]


@pytest.mark.parametrize(("argv", "message"), [
    (["--angle", "0,0,0,0,0,1001"], r"--angle: ANGLE_SET\[5\] = 1001 is out of range 0..1000 or -1"),
    (["--angle", "500", "--speed", "0,0,0,0,0,-5"], r"--speed: SPEED_SET\[5\] = -5 is out of range"),
    (["--force", "1,2,3"], "expected 6 values"),
    (["--angle", "a,b"], "not a list of integers"),
    (["--new-id", "2"], "add --yes"),
    (["--save"], "add --yes"),
    (["--new-id", "300", "--yes"], "IDs are 1..254"),
    (["--new-baud", "9600", "--yes"], "not a rate the hand supports"),
    ([], "nothing to set"),
])
def test_set_bad_input_exits_2_and_writes_nothing(emu: RH56Emulator, capsys: pytest.CaptureFixture[str],
                                                   argv: list[str], message: str) -> None:
    """Every bad value is refused before the port opens: exit 2, a message, no frame on the wire."""
    code, _, err = run(capsys, "hand", "set", "--port", emu.port, *argv)
    assert code == 2
    assert err.startswith("ksyn: error: ")
    assert re.search(message, err), err
    assert emu.write_count() == 0 and emu.requests == 0


def test_set_new_id_with_yes(emu: RH56Emulator, capsys: pytest.CaptureFixture[str]) -> None:
    """--new-id with --yes re-addresses the hand; --save then confirms with the new ID."""
    emu.sim.config.save_delay_s = 0.05
    code, out, _ = run(capsys, "hand", "set", "--port", emu.port, "--new-id", "7", "--save", "--yes")
    assert code == 0, out
    assert "ID 1 -> 7" in out and "saved to flash" in out
    assert emu.sim.hand_id == 7 and emu.sim.flash["HAND_ID"] == b"\x07"


def test_scan_lists_answering_ids(emu: RH56Emulator, capsys: pytest.CaptureFixture[str]) -> None:
    """Hands 1 and 3 share the bus: scan finds exactly those; an empty range exits 1 with a hint."""
    code, out, _ = run(capsys, "hand", "scan", "--port", emu.port, "--ids", "1-4", "--timeout-ms", "100")
    assert code == 0
    assert out.splitlines() == [f"hand 1 answers on {emu.port}", f"hand 3 answers on {emu.port}"]
    code, out, err = run(capsys, "hand", "scan", "--port", emu.port, "--ids", "5,6", "--timeout-ms", "10")
    assert code == 1 and "no hand answered" in err
    code, _, err = run(capsys, "hand", "scan", "--port", emu.port, "--ids", "0-3")
    assert code == 2 and "IDs must be 1..254" in err


def test_clear_error(emu: RH56Emulator, capsys: pytest.CaptureFixture[str]) -> None:
    """Over-current clears (exit 0); over-temperature stays and is reported (exit 1)."""
    with emu.lock:
        emu.sim.set_error(0, ERROR_OVER_CURRENT)
    code, out, _ = run(capsys, "hand", "clear-error", "--port", emu.port)
    assert code == 0 and "none left" in out
    assert emu.writes == [(1004, b"\x01")]
    with emu.lock:
        emu.sim.set_error(4, ERROR_OVER_TEMPERATURE)
    code, out, _ = run(capsys, "hand", "clear-error", "--port", emu.port)
    assert code == 1 and "thumb_bend: over-temperature" in out


def test_device_errors_exit_1(emu: RH56Emulator, capsys: pytest.CaptureFixture[str]) -> None:
    """A missing port or a silent ID: exit 1 with the reason, no traceback."""
    code, _, err = run(capsys, "hand", "status", "--port", "/dev/does-not-exist-hand")
    assert code == 1 and "cannot open serial port /dev/does-not-exist-hand" in err
    code, _, err = run(capsys, "hand", "status", "--port", emu.port, "--id", "9", "--timeout-ms", "10")
    assert code == 1 and f"no reply from hand 9 on {emu.port}" in err


def test_bench_hand_json(capsys: pytest.CaptureFixture[str]) -> None:
    """Without --port the bench runs an in-process emulator and reports the contract keys; the wire
    limit is the issue's figure for 136 bytes at 115200 baud plus two 2 ms latencies."""
    code, out, _ = run(capsys, "bench", "hand", "--seconds", "0.8", "--json")
    assert code == 0
    r = json.loads(out)
    for key in ("state_hz", "cycle_hz", "legacy_cycle_hz", "wire_limit_hz", "ratio_to_limit", "ratio_to_legacy",
                "backend_cycle_hz"):
        assert r[key] > 0, key
    assert r["cycle_bytes"] == 136 and r["cycle_requests"] == 2 and r["legacy_cycle_bytes"] == 214
    assert r["wire_limit_hz"] == pytest.approx(63.27, abs=0.01)
    assert r["ratio_to_limit"] == pytest.approx(r["cycle_hz"] / r["wire_limit_hz"], abs=1e-3)
    assert r["port"] == "in-process emulator"


def test_limit_arithmetic() -> None:
    """Bytes per cycle: 9 + 98 state, 20 + 9 write; legacy 7 reads (4 of 12 bytes, 3 of 6)."""
    assert cycle_bytes() == (136, 2)
    assert cycle_bytes(write=False) == (107, 1)
    assert cycle_bytes(legacy=True) == (4 * 29 + 3 * 23 + 29, 8)
    assert limit_hz(136, 2, 115200, 0.002) == pytest.approx(1 / (1360 / 115200 + 0.004))


def test_emulate_prints_pty_first_and_stops_on_sigterm() -> None:
    """`ksyn hand emulate` prints 'PTY <path>' first, answers a client, and exits 0 on SIGTERM."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "ksyn_runtime", "hand", "emulate", "--latency-ms", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 20.0)
        assert ready, "emulator printed nothing within 20 s"
        first = proc.stdout.readline().strip()
        assert first.startswith("PTY /dev/")
        port = first.split(" ", 1)[1]
        assert main(["hand", "status", "--port", port, "--json", "--timeout-ms", "300"]) == 0
        proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        assert proc.wait(timeout=10) == 0
        assert time.monotonic() - t0 < 10
        assert "served 1 requests" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_a_port_that_is_no_serial_device_is_a_user_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A regular file, a folder or /dev/null named as the port is the user's mistake (exit 2), not a device fault."""
    text = tmp_path / "notes.txt"
    text.write_text("x")
    for port in (str(text), str(tmp_path), "/dev/null"):
        code, _, err = run(capsys, "hand", "status", "--port", port)
        assert code == 2 and f"{port}" in err and "not a serial device" in err and "Traceback" not in err, err
    assert text.read_text() == "x"
