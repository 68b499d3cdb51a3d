"""Modbus RTU variant: the frames of inspire-protocol.md §4.2 byte for byte, driver against the emulator."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator

import numpy as np
import pytest
import serial
from hypothesis import given
from hypothesis import strategies as st
from ksyn_inspire import modbus as m
from ksyn_inspire.backend import InspireHand
from ksyn_inspire.driver import BadReplyError, InspireDriver
from ksyn_inspire.emulator import EmulatorConfig, RH56Emulator
from ksyn_inspire.registers import ERROR_OVER_CURRENT
from ksyn_inspire.spec import SPEC as hm

from ksyn_runtime.cli import main
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.messages import HandCommand, HandGoal


def h(text: str) -> bytes:
    return bytes.fromhex(text)


@pytest.mark.parametrize(("built", "expected"), [
    (m.with_crc(h("01 03 00 00 00 0A")), "01 03 00 00 00 0A C5 CD"),
    (m.build_write_multiple(1, 1486, [1000] * 6),
     "01 10 05 CE 00 06 0C 03 E8 03 E8 03 E8 03 E8 03 E8 03 E8 22 EF"),
    (m.with_crc(h("01 10 05 CE 00 06")), "01 10 05 CE 00 06 21 38"),
    (m.build_read(1, 1546, 6), "01 03 06 0A 00 06 E5 42"),
    (m.with_crc(h("01 03 0C" + " 03 E8" * 6)), "01 03 0C 03 E8 03 E8 03 E8 03 E8 03 E8 03 E8 7C 2D"),
    (m.build_write_single(1, 1004, 1), "01 06 03 EC 00 01 89 BB"),
    (m.build_read(1, 1606, 3), "01 03 06 46 00 03 E4 96"),
])
def test_worked_modbus_frames(built: bytes, expected: str) -> None:
    """CRC16 and framing reproduce every Modbus RTU frame of §4.2."""
    assert built == h(expected)
    assert m.check_crc(built) == built[:-2]


def test_bad_crc_is_rejected() -> None:
    """A flipped CRC byte fails the check."""
    with pytest.raises(m.ModbusError, match="CRC"):
        m.check_crc(h("01 03 06 0A 00 06 E5 43"))


@given(st.integers(1534, 1622).filter(lambda a: a % 2 == 0), st.binary(min_size=2, max_size=40))
def test_register_model_round_trip(address: int, raw: bytes) -> None:
    """Words <-> bytes of the serial map is a bijection (shorts by value, byte pairs high first)."""
    raw = raw[:len(raw) // 2 * 2]
    assert m.memory_from_words(m.words_from_memory(raw, address), address) == raw


def test_register_model_packing() -> None:
    """ANGLE_ACT 1000 is register 0x03E8; STATUS bytes (255, 2) are register 0xFF02."""
    assert m.words_from_memory(h("E8 03"), 1546) == [0x03E8]
    assert m.words_from_memory(h("FF 02"), 1612) == [0xFF02]


@pytest.fixture
def emu() -> Iterator[RH56Emulator]:
    with RH56Emulator(EmulatorConfig(protocol="modbus", latency_s=0.001)) as e:
        yield e


@pytest.fixture
def hand(emu: RH56Emulator) -> Iterator[m.ModbusRtuDriver]:
    with m.ModbusRtuDriver(emu.port, timeout_s=0.25) as d:
        yield d


def test_emulator_answers_worked_read(emu: RH56Emulator) -> None:
    """A raw client reading ANGLE_ACT at power-up gets §4.2's reply byte for byte."""
    with serial.Serial(emu.port, 115200, timeout=2.0) as raw:
        raw.write(h("01 03 06 0A 00 06 E5 42"))
        assert raw.read(17) == h("01 03 0C 03 E8 03 E8 03 E8 03 E8 03 E8 03 E8 7C 2D")
        raw.write(h("01 10 05 CE 00 06 0C 03 E8 03 E8 03 E8 03 E8 03 E8 03 E8 22 EF"))
        assert raw.read(8) == h("01 10 05 CE 00 06 21 38")


def test_driver_state_commands_and_errors(hand: m.ModbusRtuDriver, emu: RH56Emulator) -> None:
    """One 45-register read decodes the feedback (STATUS 255, signed forces); commands and
    CLEAR_ERROR land; out-of-range values never reach the wire."""
    fb = hand.read_state()
    assert fb.status == [255] * 6 and fb.angle == [1000] * 6
    assert fb.force == [15, -15, -6, -6, -23, -28]
    hand.set_speeds([500] * 6)
    hand.set_forces([-1, -1, -1, 200, -1, -1])
    hand.set_angles([-1, -1, -1, 400, -1, -1])
    snap = emu.snapshot()
    assert snap["SPEED_SET"] == [500] * 6
    assert snap["FORCE_SET"] == [500, 500, 500, 200, 500, 500]
    assert snap["ANGLE_SET"] == [-1, -1, -1, 400, -1, -1]
    assert hand.read_state().status[3] == 1
    with emu.lock:
        emu.sim.set_error(0, ERROR_OVER_CURRENT)
    assert hand.read_state().error[0] == ERROR_OVER_CURRENT
    hand.clear_error()
    assert hand.read_state().error[0] == 0
    n = emu.write_count()
    with pytest.raises(UserInputError, match="out of range"):
        hand.set_angles([0, 0, 0, 0, 0, 1001])
    assert emu.write_count() == n


def test_exception_reply_and_silence(hand: m.ModbusRtuDriver, emu: RH56Emulator) -> None:
    """An illegal address gets a Modbus exception (clear error); a silent unit a NoReplyError."""
    with pytest.raises(BadReplyError, match="illegal data address"):
        hand.transact(m.build_read(1, 65534, 10))
    assert hand.ping()
    with m.ModbusRtuDriver(emu.port, hand_id=5, timeout_s=0.02, retries=0) as other:
        assert not other.ping()


def test_modbus_only_hand_ignores_rh56_frames(emu: RH56Emulator) -> None:
    """Like the RH56DFQ report: EB 90 frames get no answer from a Modbus-only hand."""
    with InspireDriver(emu.port, timeout_s=0.02, retries=0) as rh56:
        assert not rh56.ping()


def test_backend_over_modbus_stops_on_contact() -> None:
    """protocol: modbus runs the same backend loop: a goal is followed and the index stops on the object."""
    config = EmulatorConfig(protocol="modbus", latency_s=0.001, contact_angle=(None, None, None, 600, None, None))
    with RH56Emulator(config) as e:
        hand = InspireHand(port=e.port, protocol="modbus", timeout_s=0.3, watchdog_clock=lambda: 0.0)  # no pause trips it
        hand.connect()
        try:
            end = hm.open_posture_rad.copy()
            end[3] = hm.lower_rad[3]
            hand.follow(HandGoal(joint_names=hm.joint_names, goal_id="m", t_s=np.array([0.0, 0.8]), position_rad=np.stack([hm.open_posture_rad, end]),
                                 force_limit_n=np.full(6, 2.0)))
            deadline = time.monotonic() + 5.0
            while hand.state().goal_status == "active" and time.monotonic() < deadline:
                hand.command(HandCommand(mode="heartbeat"))
                time.sleep(0.02)
            state = hand.state()
        finally:
            hand.disconnect()
    assert state.goal_status == "done"
    assert state.finger_status[3] == "contact"
    assert 1.8 < state.force_n[3] < 2.2


def test_cli_status_over_modbus(emu: RH56Emulator, capsys: pytest.CaptureFixture[str]) -> None:
    """`ksyn hand status --modbus` reads the same JSON; guarded writes are refused over Modbus."""
    assert main(["hand", "status", "--port", emu.port, "--modbus", "--json", "--timeout-ms", "300"]) == 0
    assert json.loads(capsys.readouterr().out)["status"] == [255] * 6
    assert main(["hand", "set", "--port", emu.port, "--modbus", "--save", "--yes"]) == 2
    assert "not available over Modbus" in capsys.readouterr().err
    assert emu.write_count() == 0
