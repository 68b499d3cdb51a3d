"""The pyserial driver against the emulator through a real pseudo-terminal, faults included."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest
import serial
from ksyn_inspire import protocol as p
from ksyn_inspire.driver import InspireDriver, NoReplyError, acquire_port, release_port
from ksyn_inspire.emulator import EmulatorConfig, RH56Emulator
from ksyn_inspire.registers import REGISTERS

from ksyn_runtime.errors import DeviceNotConnectedError, HardwareError, UserInputError

#: Reply deadline in these tests: generous, so a loaded machine never causes a retry the test did not ask for.
TIMEOUT_S = 0.25
#: Upper bound for any failing call in these tests: far above the driver's own deadlines, far below a hang.
BOUND_S = 5.0


@pytest.fixture
def emu() -> Iterator[RH56Emulator]:
    with RH56Emulator(EmulatorConfig(latency_s=0.001)) as e:
        yield e


@pytest.fixture
def hand(emu: RH56Emulator) -> Iterator[InspireDriver]:
    with InspireDriver(emu.port, timeout_s=TIMEOUT_S, retries=2) as d:
        yield d


def test_read_state_power_up(hand: InspireDriver) -> None:
    """One 90-byte read decodes the power-up feedback; ANGLE_SET reads back -1."""
    fb = hand.read_state()
    assert fb.status == [255] * 6
    assert fb.angle == [1000] * 6
    assert fb.force == [15, -15, -6, -6, -23, -28]
    assert fb.temperature == [38] * 6
    assert hand.read_register("ANGLE_SET") == [-1] * 6
    assert hand.transactions == 2 and hand.retried == 0


def test_legacy_read_matches_single_read(hand: InspireDriver, emu: RH56Emulator) -> None:
    """The 7-request baseline decodes the same state as the single request, in 7 transactions."""
    before = emu.requests
    assert hand.read_state_legacy() == hand.read_state()
    assert emu.requests - before == 8


def test_commands_reach_registers(hand: InspireDriver, emu: RH56Emulator) -> None:
    """Angle, speed and force writes land in the hand; -1 keeps a channel."""
    hand.set_speeds([1000, 900, 800, 700, 600, 500])
    hand.set_forces([-1, 100, -1, 200, -1, 300])
    hand.set_angles([-1, -1, -1, 500, -1, -1])
    snap = emu.snapshot()
    assert snap["SPEED_SET"] == [1000, 900, 800, 700, 600, 500]
    assert snap["FORCE_SET"] == [500, 100, 500, 200, 500, 300]
    assert snap["ANGLE_SET"] == [-1, -1, -1, 500, -1, -1]
    assert snap["STATUS"][3] == 1 and snap["STATUS"][0] == 255


def test_out_of_range_writes_nothing(hand: InspireDriver, emu: RH56Emulator) -> None:
    """A value out of range is refused before the wire: the emulator sees no write."""
    with pytest.raises(UserInputError, match=r"ANGLE_SET\[5\] = 1001 is out of range 0..1000"):
        hand.set_angles([0, 0, 0, 0, 0, 1001])
    with pytest.raises(UserInputError, match=r"FORCE_SET\[0\] = -2"):
        hand.set_forces([-2, 0, 0, 0, 0, 0])
    with pytest.raises(UserInputError, match="takes 6"):
        hand.set_speeds([0, 0, 0])
    assert emu.write_count() == 0


def test_confirmation_guards_identity_and_flash(hand: InspireDriver, emu: RH56Emulator) -> None:
    """HAND_ID and SAVE need confirm=True; with it the new ID answers and SAVE reports success."""
    with pytest.raises(UserInputError, match="confirmation"):
        hand.set_hand_id(2)
    with pytest.raises(UserInputError, match="confirmation"):
        hand.save()
    assert emu.write_count() == 0
    emu.sim.config.save_delay_s = 0.05
    hand.set_hand_id(2, confirm=True)
    with InspireDriver(emu.port, hand_id=2, timeout_s=TIMEOUT_S) as two:
        assert two.read_register("HAND_ID") == [2]
        assert two.save(confirm=True) is True
    assert not hand.ping()


def test_force_calibration_needs_confirmation(hand: InspireDriver, emu: RH56Emulator) -> None:
    """GESTURE_FORCE_CLB moves the hand by itself: refused without confirm, then zeroes the offsets."""
    with pytest.raises(UserInputError, match="confirmation"):
        hand.calibrate_force()
    assert emu.write_count() == 0
    hand.calibrate_force(confirm=True)
    assert emu.writes == [(1009, b"\x01")]
    assert hand.read_state().force == [0] * 6


def test_echo_is_skipped() -> None:
    """An adapter echoing the request: the driver skips `EB 90 ...` and reads the reply, no retry."""
    with RH56Emulator(EmulatorConfig(echo=True, latency_s=0.001)) as e, InspireDriver(e.port, timeout_s=TIMEOUT_S) as d:
        assert d.read_state().status == [255] * 6
        d.set_angles([500] * 6)
        assert d.retried == 0


@pytest.mark.parametrize("fault", ["corrupt", "partial", "silence", "wrong_id"])
def test_single_fault_is_retried(hand: InspireDriver, emu: RH56Emulator, fault: str) -> None:
    """One spoiled reply (bad checksum, half a frame, nothing, another ID) costs one retry, not an error."""
    setattr(emu.faults, fault, 1)
    t0 = time.monotonic()
    assert hand.read_state().angle == [1000] * 6
    assert time.monotonic() - t0 < BOUND_S
    assert hand.retried == 1
    assert emu.faults.log == [fault]


def test_garbage_before_reply_is_skipped(hand: InspireDriver, emu: RH56Emulator) -> None:
    """Junk bytes (even a lone 90 or EB) before the reply header do not cost a retry."""
    emu.faults.garbage = 1
    assert hand.read_state().angle == [1000] * 6
    assert hand.retried == 0


def test_persistent_silence_gives_clear_error(hand: InspireDriver, emu: RH56Emulator) -> None:
    """No answer at all: after 1 + retries attempts a NoReplyError names hand, port and deadline."""
    emu.faults.silence = 10
    t0 = time.monotonic()
    with pytest.raises(NoReplyError, match=rf"no reply from hand 1 on {emu.port} within \d+ ms \(3 attempts"):
        hand.read_state()
    assert time.monotonic() - t0 < BOUND_S
    assert emu.faults.silence == 7


def test_persistent_corruption_names_the_reason(hand: InspireDriver, emu: RH56Emulator) -> None:
    """Replies that keep failing the checksum: the error says so."""
    emu.faults.corrupt = 10
    with pytest.raises(NoReplyError, match="corrupt reply .*bad checksum"):
        hand.read_state()


def test_wrong_id_times_out(emu: RH56Emulator) -> None:
    """A hand that is not there (ID 7) never answers: bounded, clear error."""
    with InspireDriver(emu.port, hand_id=7, timeout_s=0.02, retries=1) as d:
        t0 = time.monotonic()
        with pytest.raises(NoReplyError, match="no reply from hand 7"):
            d.read_state()
        assert time.monotonic() - t0 < BOUND_S
        assert not d.ping()


def test_not_connected() -> None:
    """Using the driver before connect() says so."""
    with pytest.raises(DeviceNotConnectedError, match="connect"):
        InspireDriver("/dev/null-hand").read_state()


def test_bad_frames_get_silence(emu: RH56Emulator) -> None:
    """Bad checksum, wrong ID, wrong header, unknown command: the emulator answers nothing;
    a good frame right after is answered byte-exactly (frame D -> ACK F of §3)."""
    with serial.Serial(emu.port, 115200, timeout=0.05) as raw:   # a silence check waits 50 ms
        for bad in ("EB 90 01 04 11 0A 06 0C 33", "EB 90 02 04 11 0A 06 0C 32",
                    "EB 91 01 04 11 0A 06 0C 32", "EB 90 01 04 13 0A 06 0C 34"):
            raw.write(bytes.fromhex(bad))
            assert raw.read(20) == b"", bad
        raw.timeout = 2.0                                          # answers return as soon as complete
        raw.write(bytes.fromhex("EB 90 01 0F 12 CE 05 E8 03 E8 03 E8 03 E8 03 E8 03 E8 03 77"))
        assert raw.read(9) == bytes.fromhex("90 EB 01 04 12 CE 05 01 EB")
        raw.write(bytes.fromhex("EB 90 01 04 11 0A 06 0C 32"))
        assert raw.read(20) == bytes.fromhex("90 EB 01 0F 11 0A 06 E8 03 E8 03 E8 03 E8 03 E8 03 E8 03 B3")


def test_partial_request_is_dropped(emu: RH56Emulator) -> None:
    """Half a request, then a pause: the emulator drops it and answers the next whole frame."""
    with serial.Serial(emu.port, 115200, timeout=2.0) as raw:
        req = p.build_read(1, REGISTERS["TEMP"].address, 6)
        raw.write(req[:5])
        time.sleep(0.05)
        raw.write(req)
        assert raw.read(14) == p.build_read_reply(1, 1618, bytes([38] * 6))


def test_two_hands_one_bus_share_port_and_lock() -> None:
    """Hands 1 and 3 on one port: one serial object, one lock; parallel threads never collide."""
    with RH56Emulator(EmulatorConfig(latency_s=0.001), extra_hand_ids=(3,)) as e, \
            InspireDriver(e.port, hand_id=1, timeout_s=TIMEOUT_S) as one, \
            InspireDriver(e.port, hand_id=3, timeout_s=TIMEOUT_S) as three:
        assert one._shared is three._shared
        errors: list[Exception] = []

        def loop(d: InspireDriver) -> None:
            try:
                for _ in range(15):
                    d.read_state()
                    d.set_angles([900] * 6)
            except Exception as exc:   # collected for the assert below
                errors.append(exc)

        threads = [threading.Thread(target=loop, args=(d,)) for d in (one, three)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=10)
        assert errors == []
        assert one.retried == three.retried == 0
        assert e.requests == 60


def test_port_registry_refcount(emu: RH56Emulator) -> None:
    """The port closes only when its last user releases it."""
    a = acquire_port(emu.port, 115200)
    b = acquire_port(emu.port, 115200)
    assert a is b and a.users == 2
    release_port(a)
    assert a.serial.is_open
    release_port(b)
    assert not a.serial.is_open


def test_io_error_reopens_the_port(hand: InspireDriver, monkeypatch: pytest.MonkeyPatch) -> None:
    """An OSError (adapter unplugged) is a HardwareError; the next request reopens the port and works."""
    shared = hand._shared
    assert shared is not None
    first = shared.serial

    def unplugged(*args: object) -> None:
        raise serial.SerialException("device reports readiness to read but returned no data")

    monkeypatch.setattr(first, "reset_input_buffer", unplugged)
    with pytest.raises(HardwareError, match="serial I/O on .* failed for hand 1.*reopened"):
        hand.read_state()
    assert shared.broken
    assert hand.read_state().angle == [1000] * 6
    assert shared.serial is not first and not shared.broken and not first.is_open
