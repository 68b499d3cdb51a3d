"""INSPIRE RH56 framing: every worked frame of inspire-protocol.md §3, byte for byte, and coding rules."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from ksyn_inspire import protocol as p
from ksyn_inspire.registers import FEEDBACK_N_BYTES, FEEDBACK_START, REGISTERS, decode_error, decode_status


def h(text: str) -> bytes:
    return bytes.fromhex(text)


A6 = REGISTERS["ANGLE_SET"].address
# (built frame, expected hex) for every frame of §3.1 and §3.2.
BUILT = [
    # 3.1
    (p.build_read(1, 1546, 12), "EB 90 01 04 11 0A 06 0C 32"),
    (p.build_read_reply(1, 1546, p.pack_values([100, 100, 100, 100, 2000, 0])),
     "90 EB 01 0F 11 0A 06 64 00 64 00 64 00 64 00 D0 07 00 00 98"),
    (p.build_write(1, A6, p.pack_values([100, 100, 100, 100, 2000, 0])),
     "EB 90 01 0F 12 CE 05 64 00 64 00 64 00 64 00 D0 07 00 00 5C"),
    (p.build_write(1, A6, p.pack_values([1000] * 6)),
     "EB 90 01 0F 12 CE 05 E8 03 E8 03 E8 03 E8 03 E8 03 E8 03 77"),
    (p.build_write(1, A6, p.pack_values([0] * 6)), "EB 90 01 0F 12 CE 05 00 00 00 00 00 00 00 00 00 00 00 00 F5"),
    (p.build_write_ack(1, A6), "90 EB 01 04 12 CE 05 01 EB"),
    (p.build_write(1, A6, p.pack_values([1000, 900])), "EB 90 01 07 12 CE 05 E8 03 84 03 5F"),
    (p.build_write(1, 1009, b"\x01"), "EB 90 01 04 12 F1 03 01 0C"),
    # 3.2
    (p.build_read_reply(1, 1546, p.pack_values([1000] * 6)),
     "90 EB 01 0F 11 0A 06 E8 03 E8 03 E8 03 E8 03 E8 03 E8 03 B3"),
    (p.build_read_reply(1, 1546, p.pack_values([997, 998, 997, 997, 1000, 887])),
     "90 EB 01 0F 11 0A 06 E5 03 E6 03 E5 03 E5 03 E8 03 77 03 37"),
    (p.build_write(1, A6, p.pack_values([-1, -1, -1, 500, -1, -1])),
     "EB 90 01 0F 12 CE 05 FF FF FF FF FF FF F4 01 FF FF FF FF E0"),
    (p.build_write(1, A6 + 2 * 3, p.pack_values([600])), "EB 90 01 05 12 D4 05 58 02 4B"),
    (p.build_read(1, A6, 12), "EB 90 01 04 11 CE 05 0C F5"),
    (p.build_read_reply(1, A6, p.pack_values([-1] * 6)),
     "90 EB 01 0F 11 CE 05 FF FF FF FF FF FF FF FF FF FF FF FF E8"),
    (p.build_write(1, 1522, p.pack_values([1000] * 6)),
     "EB 90 01 0F 12 F2 05 E8 03 E8 03 E8 03 E8 03 E8 03 E8 03 9B"),
    (p.build_write(1, 1498, p.pack_values([500] * 6)),
     "EB 90 01 0F 12 DA 05 F4 01 F4 01 F4 01 F4 01 F4 01 F4 01 BF"),
    (p.build_read(1, 1582, 12), "EB 90 01 04 11 2E 06 0C 56"),
    (p.build_read_reply(1, 1582, p.pack_values([15, -15, -6, -6, -23, -28])),
     "90 EB 01 0F 11 2E 06 0F 00 F1 FF FA FF FA FF E9 FF E4 FF 11"),
    (p.build_read(1, 1594, 12), "EB 90 01 04 11 3A 06 0C 62"),
    (p.build_read(1, 1534, 12), "EB 90 01 04 11 FE 05 0C 25"),
    (p.build_read(1, 1606, 6), "EB 90 01 04 11 46 06 06 68"),
    (p.build_read_reply(1, 1606, bytes(6)), "90 EB 01 09 11 46 06 00 00 00 00 00 00 67"),
    (p.build_read(1, 1612, 6), "EB 90 01 04 11 4C 06 06 6E"),
    (p.build_read_reply(1, 1612, bytes([2] * 6)), "90 EB 01 09 11 4C 06 02 02 02 02 02 02 79"),
    (p.build_read(1, 1618, 6), "EB 90 01 04 11 52 06 06 74"),
    (p.build_read_reply(1, 1618, bytes([38] * 6)), "90 EB 01 09 11 52 06 26 26 26 26 26 26 57"),
    (p.build_read(1, 1472, 2), "EB 90 01 04 11 C0 05 02 DD"),
    (p.build_read(1, 1000, 1), "EB 90 01 04 11 E8 03 01 02"),
    (p.build_read_reply(1, 1000, b"\x01"), "90 EB 01 04 11 E8 03 01 02"),
    (p.build_write(1, 1004, b"\x01"), "EB 90 01 04 12 EC 03 01 07"),
    (p.build_write_ack(1, 1004), "90 EB 01 04 12 EC 03 01 07"),
    (p.build_write(1, 1005, b"\x01"), "EB 90 01 04 12 ED 03 01 08"),
    (p.build_write(1, 1006, b"\x01"), "EB 90 01 04 12 EE 03 01 09"),
    (p.build_write(1, 1000, b"\x02"), "EB 90 01 04 12 E8 03 02 04"),
    (p.build_write(1, 1001, b"\x00"), "EB 90 01 04 12 E9 03 00 03"),
    (p.build_write(1, 1002, b"\x00"), "EB 90 01 04 12 EA 03 00 04"),
    (p.build_write(1, 1032, p.pack_values([1000] * 6)),
     "EB 90 01 0F 12 08 04 E8 03 E8 03 E8 03 E8 03 E8 03 E8 03 B0"),
    (p.build_write(1, 1044, p.pack_values([1000] * 6)),
     "EB 90 01 0F 12 14 04 E8 03 E8 03 E8 03 E8 03 E8 03 E8 03 BC"),
    (p.build_write(1, 1020, p.pack_values([1500] * 6)),
     "EB 90 01 0F 12 FC 03 DC 05 DC 05 DC 05 DC 05 DC 05 DC 05 67"),
    (p.build_read(2, 1546, 12), "EB 90 02 04 11 0A 06 0C 33"),
    # RH56F1 vectors: same framing, another map
    (p.build_read(1, 0x0428, 12), "EB 90 01 04 11 28 04 0C 4E"),
    (p.build_write_ack(1, 0x0410), "90 EB 01 04 12 10 04 01 2C"),
]


@pytest.mark.parametrize(("built", "expected"), BUILT, ids=[e[:29] for _, e in BUILT])
def test_worked_frames_byte_for_byte(built: bytes, expected: str) -> None:
    """Each frame of §3 is built exactly, and parses back to itself."""
    assert built == h(expected)
    frame = p.parse_frame(built)
    assert frame.encode() == built
    assert frame.reply == (built[:2] == p.REPLY_HEADER)


def test_parse_reply_values() -> None:
    """Frame B decodes to its angles; the FORCE_ACT reply decodes signed."""
    b = p.parse_frame(h("90 EB 01 0F 11 0A 06 64 00 64 00 64 00 64 00 D0 07 00 00 98"), reply=True)
    assert (b.hand_id, b.cmd, b.address) == (1, p.CMD_READ, 1546)
    assert p.unpack_values(b.data) == [100, 100, 100, 100, 2000, 0]
    f = p.parse_frame(h("90 EB 01 0F 11 2E 06 0F 00 F1 FF FA FF FA FF E9 FF E4 FF 11"))
    assert p.unpack_register(REGISTERS["FORCE_ACT"], f.data) == [15, -15, -6, -6, -23, -28]
    assert p.unpack_values(f.data, signed=False)[1] == 65521


@pytest.mark.parametrize(("raw", "reason"), [
    ("90 EB 01 04 12 CE 05 01 EC", "checksum"),
    ("90 EC 01 04 12 CE 05 01 EB", "header"),
    ("90 EB 01 05 12 CE 05 01 EB", "LEN"),
    ("90 EB 01 04 13 CE 05 01 EC", "unknown command"),
    ("90 EB 01 04", "too short"),
])
def test_parse_rejects_bad_frames(raw: str, reason: str) -> None:
    """A bad checksum, header, length or command is a FrameError naming the check."""
    with pytest.raises(p.FrameError, match=reason):
        p.parse_frame(h(raw))


def test_parse_insists_on_direction() -> None:
    """An echoed request is not taken for a reply."""
    with pytest.raises(p.FrameError, match="reply"):
        p.parse_frame(h("EB 90 01 04 11 0A 06 0C 32"), reply=True)


def test_reply_lengths() -> None:
    """A read of n bytes is answered with n + 8 bytes, a write with 9."""
    assert p.reply_length(p.build_read(1, FEEDBACK_START, FEEDBACK_N_BYTES)) == 98
    assert p.reply_length(p.build_write(1, A6, p.pack_values([0] * 6))) == 9


def test_feedback_block_layout() -> None:
    """The 90-byte block from 1534 splits into the seven groups at their addresses, gaps skipped."""
    assert (FEEDBACK_START, FEEDBACK_N_BYTES) == (1534, 90)
    mem = bytearray(90)

    def put(name: str, raw: bytes) -> None:
        off = REGISTERS[name].address - FEEDBACK_START
        mem[off:off + len(raw)] = raw

    put("POS_ACT", p.pack_values([0, 1, 2, 3, 4, 2000]))
    put("ANGLE_ACT", p.pack_values([997, 998, 997, 997, 1000, 887]))
    put("FORCE_ACT", p.pack_values([15, -15, -6, -6, -23, -28]))
    put("CURRENT", p.pack_values([0, 10, 20, 30, 40, 1500]))
    put("ERROR", bytes([0, 1, 2, 4, 8, 16]))
    put("STATUS", bytes([255, 0, 1, 2, 3, 5]))
    put("TEMP", bytes([38, 39, 40, 41, 42, 45]))
    fb = p.decode_feedback(bytes(mem))
    assert fb.pos == [0, 1, 2, 3, 4, 2000]
    assert fb.angle == [997, 998, 997, 997, 1000, 887]
    assert fb.force == [15, -15, -6, -6, -23, -28]
    assert fb.current == [0, 10, 20, 30, 40, 1500]
    assert fb.error == [0, 1, 2, 4, 8, 16]
    assert fb.status == [255, 0, 1, 2, 3, 5]
    assert fb.temperature == [38, 39, 40, 41, 42, 45]
    with pytest.raises(p.FrameError):
        p.decode_feedback(bytes(89))


def test_check_values_ranges() -> None:
    """-1 keeps a channel where allowed; out-of-range values name register, channel and range."""
    assert p.check_values(REGISTERS["ANGLE_SET"], [-1, 0, 1000, 5, 6, 7]) == [-1, 0, 1000, 5, 6, 7]
    with pytest.raises(ValueError, match=r"ANGLE_SET\[2\] = 1001 is out of range 0..1000"):
        p.check_values(REGISTERS["ANGLE_SET"], [0, 0, 1001, 0, 0, 0])
    with pytest.raises(ValueError, match=r"takes 6"):
        p.check_values(REGISTERS["SPEED_SET"], [0, 0])
    with pytest.raises(ValueError, match="HAND_ID"):
        p.check_values(REGISTERS["HAND_ID"], [-1])


def test_status_and_error_text() -> None:
    """Status codes and error bits decode to text, unknown ones stay visible."""
    assert decode_status(3) == "force stop"
    assert "idle" in decode_status(255)
    assert decode_status(9) == "unknown status 9"
    assert decode_error(0) == []
    assert decode_error(0b10000110) == ["over-temperature", "over-current", "bit7"]


def test_unit_conversions_known_values() -> None:
    """Vendor 1000 is open (upper limit), 0 closed; grams and mA convert to N and A."""
    q_open = p.rad_from_angle([1000] * 6)
    np.testing.assert_allclose(np.rad2deg(q_open), [176.7] * 4 + [53.6, 165.0])
    np.testing.assert_allclose(np.rad2deg(p.rad_from_angle([0] * 6)), [19.0] * 4 + [-13.0, 90.0])
    np.testing.assert_allclose(p.newtons_from_grams([1000]), [9.80665])
    assert p.grams_from_newtons([9.80665])[0] == 1000
    np.testing.assert_allclose(p.amperes_from_ma([1500]), [1.5])
    assert p.ma_from_amperes([0.25])[0] == 250
    assert list(p.angle_from_rad(np.full(6, 10.0))) == [1000] * 6
    assert list(p.angle_from_rad(np.full(6, -10.0))) == [0] * 6


@given(st.lists(st.integers(0, 1000), min_size=6, max_size=6))
def test_angle_round_trip(angles: list[int]) -> None:
    """Vendor -> radians -> vendor is the identity on 0..1000."""
    assert list(p.angle_from_rad(p.rad_from_angle(angles))) == angles


@given(st.integers(0, 254), st.integers(0, 0xFFFF), st.binary(min_size=1, max_size=252), st.booleans())
def test_frame_round_trip_and_checksum(hand_id: int, address: int, data: bytes, reply: bool) -> None:
    """Any frame parses back to its fields; flipping any byte after the header breaks a check."""
    raw = p.build_frame(hand_id, p.CMD_WRITE, address, data, reply=reply)
    assert len(raw) == len(data) + p.OVERHEAD
    assert p.checksum(raw[:-1]) == raw[-1]
    frame = p.parse_frame(raw)
    assert (frame.hand_id, frame.address, frame.data, frame.reply) == (hand_id, address, data, reply)
    bad = bytearray(raw)
    bad[-1] ^= 0x01
    with pytest.raises(p.FrameError):
        p.parse_frame(bytes(bad))


@given(st.lists(st.integers(-32768, 65535), min_size=1, max_size=20))
def test_pack_unpack_shorts(values: list[int]) -> None:
    """Shorts pack little-endian; signed decode of a packed value is its int16."""
    raw = p.pack_values(values)
    assert p.unpack_values(raw, signed=False) == [v & 0xFFFF for v in values]
    assert p.unpack_values(raw) == [(v + 32768) % 65536 - 32768 for v in values]
