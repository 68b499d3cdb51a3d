"""The emulated RH56 hand (HandSim) on synthetic time: power-up, motion, contact, errors, system writes."""

from __future__ import annotations

import pytest
from ksyn_inspire import protocol as p
from ksyn_inspire.emulator import EmulatorConfig, HandSim, _StreamParser, contact_angles_for
from ksyn_inspire.registers import ERROR_OVER_CURRENT, ERROR_OVER_TEMPERATURE, REGISTERS


def read(sim: HandSim, name: str, now: float) -> list[int]:
    reg = REGISTERS[name]
    [(reply, _)] = sim.handle(p.parse_frame(p.build_read(sim.hand_id, reg.address, reg.n_bytes)), now)
    return p.unpack_register(reg, p.parse_frame(reply).data)


def write(sim: HandSim, name: str, values: list[int], now: float) -> list[tuple[bytes, float]]:
    reg = REGISTERS[name]
    return sim.handle(p.parse_frame(p.build_write(sim.hand_id, reg.address, p.pack_values(values, reg.width))), now)


def test_power_up_state() -> None:
    """§2.5: STATUS 255, ANGLE_SET all -1, open hand, signed force offsets, speed/force from defaults."""
    sim = HandSim(EmulatorConfig())
    assert read(sim, "STATUS", 0.0) == [255] * 6
    assert read(sim, "ANGLE_SET", 0.0) == [-1] * 6
    assert read(sim, "ANGLE_ACT", 0.0) == [1000] * 6
    assert read(sim, "FORCE_ACT", 0.0) == [15, -15, -6, -6, -23, -28]
    assert read(sim, "SPEED_SET", 0.0) == [1000] * 6
    assert read(sim, "FORCE_SET", 0.0) == [500] * 6
    assert read(sim, "CURRENT", 0.0) == [0] * 6
    assert read(sim, "TEMP", 0.0) == [38] * 6


def test_motion_at_speed_set() -> None:
    """SPEED_SET 1000 covers the full range in 0.8 s; 500 takes twice as long; -1 channels stay."""
    sim = HandSim(EmulatorConfig(free_current_ma=120.0))
    write(sim, "SPEED_SET", [1000, 500, 1000, 1000, 1000, 1000], 0.0)
    write(sim, "ANGLE_SET", [0, 0, -1, -1, -1, -1], 0.0)
    assert read(sim, "STATUS", 0.0)[:3] == [1, 1, 255]
    assert read(sim, "ANGLE_ACT", 0.4)[:3] == [500, 750, 1000]
    assert read(sim, "STATUS", 0.4)[:2] == [1, 1]
    assert read(sim, "CURRENT", 0.4)[:3] == [120, 120, 0]
    assert read(sim, "ANGLE_ACT", 0.9)[:2] == [0, 438]
    assert read(sim, "STATUS", 0.9)[:2] == [2, 1]
    assert read(sim, "POS_ACT", 0.9)[:2] == [2000, 1124]
    write(sim, "ANGLE_SET", [1000, -1, -1, -1, -1, -1], 1.0)
    assert read(sim, "STATUS", 1.0)[0] == 0           # opening
    assert read(sim, "ANGLE_ACT", 1.2)[0] == 250


def test_force_stop_on_virtual_object() -> None:
    """A finger meeting the object at 600 stops where FORCE_ACT reaches FORCE_SET, STATUS 3."""
    sim = HandSim(EmulatorConfig(contact_angle=(None, None, None, 600, None, None), stiffness_g_per_unit=2.0,
                                 force_offset_g=(0,) * 6, ma_per_g=0.6))
    write(sim, "FORCE_SET", [-1, -1, -1, 300, -1, -1], 0.0)
    write(sim, "ANGLE_SET", [-1, -1, -1, 0, -1, -1], 0.0)
    assert read(sim, "ANGLE_ACT", 0.2)[3] == 750        # not there yet: no force
    assert read(sim, "FORCE_ACT", 0.2)[3] == 0
    assert read(sim, "ANGLE_ACT", 2.0)[3] == 450        # 600 - 300 g / 2 g per unit
    assert read(sim, "FORCE_ACT", 2.0)[3] == 300
    assert read(sim, "STATUS", 2.0)[3] == 3
    assert read(sim, "CURRENT", 2.0)[3] == round(0.6 * 300)   # holding current under load
    write(sim, "ANGLE_SET", [-1, -1, -1, 100, -1, -1], 2.0)    # pushing further does not move it
    assert read(sim, "ANGLE_ACT", 3.0)[3] == 450
    assert read(sim, "STATUS", 3.0)[3] == 3


def test_current_limit_stop_and_clear_error() -> None:
    """CURRENT_LIMIT below the force threshold's current stops with STATUS 5; CLEAR_ERROR clears
    injected faults except over-temperature."""
    sim = HandSim(EmulatorConfig(contact_angle=(500,) + (None,) * 5, stiffness_g_per_unit=2.0,
                                 free_current_ma=120.0, ma_per_g=0.6))
    write(sim, "FORCE_SET", [1000] * 6, 0.0)
    sim.mem[REGISTERS["CURRENT_LIMIT"].address:REGISTERS["CURRENT_LIMIT"].end] = p.pack_values([300] * 6)
    write(sim, "ANGLE_SET", [0, -1, -1, -1, -1, -1], 0.0)
    # 120 mA free + 0.6 mA/g: 300 mA at 300 g, i.e. 150 units past contact
    assert read(sim, "ANGLE_ACT", 2.0)[0] == 350
    assert read(sim, "STATUS", 2.0)[0] == 5
    assert read(sim, "ERROR", 2.0)[0] == 0
    sim.set_error(1, ERROR_OVER_TEMPERATURE)
    sim.set_error(2, ERROR_OVER_CURRENT)
    assert read(sim, "STATUS", 2.0)[:3] == [5, 7, 7]
    write(sim, "CLEAR_ERROR", [1], 2.1)
    assert read(sim, "ERROR", 2.1)[:3] == [0, ERROR_OVER_TEMPERATURE, 0]   # over-temperature stays
    assert read(sim, "STATUS", 2.1)[:3] == [2, 7, 2]


def test_system_writes() -> None:
    """HAND_ID applies at once (ACK with the old ID); SAVE acks then sends the result frame 1 s later;
    feedback writes are rejected with RR = 00; RESET_PARA restores the factory parameters."""
    sim = HandSim(EmulatorConfig())
    [(ack, _)] = write(sim, "HAND_ID", [2], 0.0)
    assert ack == p.build_write_ack(1, 1000)
    assert sim.hand_id == 2
    replies = write(sim, "SAVE", [1], 0.0)
    assert replies[0] == (p.build_write_ack(2, 1005), 0.0)
    assert replies[1] == (bytes.fromhex("90 EB 02 04 12 ED 03 00 08"), 1.0)
    [(rej, _)] = write(sim, "ANGLE_ACT", [0] * 6, 0.0)
    assert p.parse_frame(rej).data == b"\x00"
    write(sim, "DEFAULT_SPEED_SET", [300] * 6, 0.0)
    sim.power_up(1.0)                                   # not saved since: back to the saved value
    assert read(sim, "SPEED_SET", 1.0) == [1000] * 6
    assert sim.hand_id == 2                             # saved
    write(sim, "RESET_PARA", [1], 1.0)
    assert sim.hand_id == 1


def test_calibration_zeroes_offsets_and_blocks_motion() -> None:
    """GESTURE_FORCE_CLB zeroes the force offsets and ignores angle commands while busy."""
    sim = HandSim(EmulatorConfig(calibration_s=6.0))
    write(sim, "GESTURE_FORCE_CLB", [1], 0.0)
    write(sim, "ANGLE_SET", [0] * 6, 1.0)
    assert read(sim, "ANGLE_ACT", 2.0) == [1000] * 6
    assert read(sim, "FORCE_ACT", 2.0) == [0] * 6


def test_stream_parser_resync_and_partial() -> None:
    """Junk before a header is skipped; a stalled partial frame is dropped after the inter-byte timeout."""
    parser = _StreamParser(0.02)
    req = p.build_read(1, 1546, 12)
    parser.feed(b"\x00\x90\xeb" + req[:5], 0.0)
    assert parser.frames(0.001) == []
    parser.feed(req[5:], 0.002)
    assert parser.frames(0.002) == [(req, 0.0)]
    parser.feed(req[:6], 1.0)
    assert parser.frames(1.05) == []                    # timed out: dropped
    parser.feed(req, 1.1)
    assert [f for f, _ in parser.frames(1.1)] == [req]


@pytest.mark.parametrize("bad", [
    p.build_read(1, 1546, 12)[:-1] + b"\x00",                           # checksum
    bytes.fromhex("EB 90 01 04 13 0A 06 0C 33"),                         # unknown command (valid checksum)
])
def test_bad_frames_do_not_parse(bad: bytes) -> None:
    """What the emulator answers with silence fails the frame checks."""
    with pytest.raises(p.FrameError):
        p.parse_frame(bad, reply=False)


def test_contact_angles_from_object_table() -> None:
    """A tripod object (bulb) is touched by middle, index and thumb bend only, where the hand model's
    contact posture puts them; an unknown label names the known ones."""
    angles = contact_angles_for("bulb")
    assert [a is not None for a in angles] == [False, False, True, True, True, False]
    assert angles[2:5] == (730, 730, 667)
    with pytest.raises(ValueError, match="known"):
        contact_angles_for("unicorn")
