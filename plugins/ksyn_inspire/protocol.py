"""Framing of the INSPIRE RH56 serial protocol, value coding and vendor-unit conversions.

A frame (`inspire-protocol.md` §1.2) is `H0 H1 ID LEN CMD ADDR_L ADDR_H DATA[n] CS` with the
header `EB 90` from the host and `90 EB` from the hand, `LEN = n + 3` and
`CS = sum(frame[2:-1]) & 0xFF`. Reads carry one data byte, the number of bytes to read; their
reply carries those bytes. Writes carry the bytes; their reply (ACK) carries one result byte,
`01` = accepted. All 16-bit values are little-endian two's complement (-1 = `FF FF`).

Pure functions only: no serial port, no clock. This is also the ONE place where vendor units turn
into SI units (angle 0..1000 <-> radians, grams <-> newtons, mA <-> A).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ksyn_inspire import spec as hs
from ksyn_inspire.registers import (
    FEEDBACK_N_BYTES,
    FEEDBACK_START,
    MAX_DATA_BYTES,
    REGISTERS,
    Register,
)

REQUEST_HEADER = b"\xeb\x90"
REPLY_HEADER = b"\x90\xeb"
CMD_READ = 0x11
CMD_WRITE = 0x12
COMMANDS = (CMD_READ, CMD_WRITE)
ACK_OK = 0x01
#: Bytes of a frame around its data: header 2, ID, LEN, CMD, address 2, checksum.
OVERHEAD = 8
#: One byte on an 8N1 line: start bit, 8 data bits, stop bit.
BITS_PER_BYTE = 10
GRAMS_TO_NEWTONS = 9.80665e-3


class FrameError(ValueError):
    """Bytes that are not a valid frame: the reason says which check failed."""


@dataclass(frozen=True)
class Frame:
    """A decoded frame. `reply` is True for `90 EB` frames (hand -> host)."""

    hand_id: int
    cmd: int
    address: int
    data: bytes
    reply: bool = False

    def encode(self) -> bytes:
        """The frame's bytes on the wire."""
        return build_frame(self.hand_id, self.cmd, self.address, self.data, reply=self.reply)


# -- framing ----------------------------------------------------------------------------------
def checksum(frame_without_cs: bytes) -> int:
    """Low 8 bits of the sum of every byte from ID through the last data byte (header excluded)."""
    return sum(frame_without_cs[2:]) & 0xFF


def build_frame(hand_id: int, cmd: int, address: int, data: bytes, *, reply: bool = False) -> bytes:
    """One frame: header, ID, LEN, CMD, little-endian address, data, checksum."""
    if not 0 <= hand_id <= 255:
        raise ValueError(f"hand ID must be 0..255, got {hand_id}")
    if not 0 <= address <= 0xFFFF:
        raise ValueError(f"register address must be 0..65535, got {address}")
    if len(data) > MAX_DATA_BYTES:
        raise ValueError(f"a frame carries at most {MAX_DATA_BYTES} data bytes, got {len(data)}")
    head = (REPLY_HEADER if reply else REQUEST_HEADER) + bytes(
        (hand_id, len(data) + 3, cmd, address & 0xFF, address >> 8)) + bytes(data)
    return head + bytes((checksum(head),))


def build_read(hand_id: int, address: int, n_bytes: int) -> bytes:
    """Request to read `n_bytes` bytes from `address` (always 9 bytes)."""
    if not 1 <= n_bytes <= MAX_DATA_BYTES:
        raise ValueError(f"a read asks for 1..{MAX_DATA_BYTES} bytes, got {n_bytes}")
    return build_frame(hand_id, CMD_READ, address, bytes((n_bytes,)))


def build_write(hand_id: int, address: int, data: bytes) -> bytes:
    """Request to write `data` at `address`."""
    if not data:
        raise ValueError("a write needs at least one data byte")
    return build_frame(hand_id, CMD_WRITE, address, data)


def build_read_reply(hand_id: int, address: int, data: bytes) -> bytes:
    """The hand's answer to a read: the bytes read."""
    return build_frame(hand_id, CMD_READ, address, data, reply=True)


def build_write_ack(hand_id: int, address: int, result: int = ACK_OK) -> bytes:
    """The hand's answer to a write (always 9 bytes); `result` 1 = accepted."""
    return build_frame(hand_id, CMD_WRITE, address, bytes((result,)), reply=True)


def frame_length(len_byte: int) -> int:
    """Total bytes of a frame whose LEN byte is `len_byte`."""
    return len_byte + 5


def reply_length(request: bytes) -> int:
    """Bytes the hand sends back for `request`: `n + 8` for a read of n bytes, 9 for a write."""
    return request[7] + OVERHEAD if request[4] == CMD_READ else 9


def parse_frame(raw: bytes, *, reply: bool | None = None) -> Frame:
    """Decode and check one complete frame; `reply` True/False insists on a direction.

    Raises:
        FrameError: wrong header, length, checksum or command.
    """
    raw = bytes(raw)
    if len(raw) < OVERHEAD:
        raise FrameError(f"frame too short: {len(raw)} bytes, at least {OVERHEAD}")
    header = raw[:2]
    if header == REPLY_HEADER:
        is_reply = True
    elif header == REQUEST_HEADER:
        is_reply = False
    else:
        raise FrameError(f"bad header {header.hex(' ')}, expected eb 90 or 90 eb")
    if reply is not None and reply != is_reply:
        raise FrameError(f"expected a {'reply' if reply else 'request'} header, got {header.hex(' ')}")
    if frame_length(raw[3]) != len(raw):
        raise FrameError(f"LEN byte {raw[3]} says {frame_length(raw[3])} bytes, frame has {len(raw)}")
    if raw[3] < 3:
        raise FrameError(f"LEN byte {raw[3]} is below the minimum 3")
    expected = checksum(raw[:-1])
    if raw[-1] != expected:
        raise FrameError(f"bad checksum {raw[-1]:02x}, expected {expected:02x}")
    if raw[4] not in COMMANDS:
        raise FrameError(f"unknown command {raw[4]:02x}")
    return Frame(hand_id=raw[2], cmd=raw[4], address=raw[5] | raw[6] << 8, data=raw[7:-1], reply=is_reply)


def wire_time_s(n_bytes: int, baudrate: int) -> float:
    """Seconds `n_bytes` take on an 8N1 line at `baudrate`."""
    return n_bytes * BITS_PER_BYTE / baudrate


# -- value coding -----------------------------------------------------------------------------
def pack_values(values: Sequence[int], width: int = 2) -> bytes:
    """Little-endian two's-complement bytes of `values` (-1 -> `FF FF` for shorts)."""
    out = bytearray()
    for v in values:
        v = int(v)
        lo = -(1 << (8 * width - 1))
        if not lo <= v < (1 << (8 * width)):
            raise ValueError(f"value {v} does not fit in {width} byte(s)")
        out += (v & ((1 << (8 * width)) - 1)).to_bytes(width, "little")
    return bytes(out)


def unpack_values(data: bytes, width: int = 2, signed: bool = True) -> list[int]:
    """Integers from little-endian `data` (`signed` decodes two's complement)."""
    if len(data) % width:
        raise FrameError(f"{len(data)} bytes is not a whole number of {width}-byte values")
    return [int.from_bytes(data[i:i + width], "little", signed=signed) for i in range(0, len(data), width)]


def unpack_register(reg: Register, data: bytes) -> list[int]:
    """The values of `reg` from its raw bytes."""
    return unpack_values(data, reg.width, reg.signed)


def check_values(reg: Register, values: Sequence[int]) -> list[int]:
    """`values` as ints if every one is in `reg`'s range (or -1 where allowed), else ValueError.

    The message names the register, the channel and the allowed range, so the CLI can show it as is.
    """
    values = [int(v) for v in values]
    if len(values) != reg.count:
        raise ValueError(f"{reg.name} takes {reg.count} value(s), got {len(values)}")
    for i, v in enumerate(values):
        if reg.keep and v == -1:
            continue
        if not reg.lo <= v <= reg.hi:
            keep = " or -1 (keep)" if reg.keep else ""
            raise ValueError(f"{reg.name}[{i}] = {v} is out of range {reg.lo}..{reg.hi}{keep}")
    return values


# -- the feedback block -----------------------------------------------------------------------
@dataclass(frozen=True)
class Feedback:
    """The hand's whole feedback block (1534..1623) in vendor units, one list of 6 per group."""

    pos: list[int]          # POS_ACT, actuator stroke 0..2000
    angle: list[int]        # ANGLE_ACT, 0..1000 (1000 = open)
    force: list[int]        # FORCE_ACT, grams, signed
    current: list[int]      # CURRENT, mA
    error: list[int]        # ERROR bits
    status: list[int]       # STATUS codes
    temperature: list[int]  # TEMP, degC


_FEEDBACK_FIELDS = {"POS_ACT": "pos", "ANGLE_ACT": "angle", "FORCE_ACT": "force", "CURRENT": "current",
                    "ERROR": "error", "STATUS": "status", "TEMP": "temperature"}


def decode_feedback(data: bytes) -> Feedback:
    """Split the 90 bytes read from 1534 into the seven feedback groups (gaps skipped)."""
    if len(data) != FEEDBACK_N_BYTES:
        raise FrameError(f"feedback block is {FEEDBACK_N_BYTES} bytes, got {len(data)}")
    return decode_groups({name: data[REGISTERS[name].address - FEEDBACK_START:
                                     REGISTERS[name].end - FEEDBACK_START] for name in _FEEDBACK_FIELDS})


def decode_groups(raw: dict[str, bytes]) -> Feedback:
    """A Feedback from the raw bytes of each feedback group, e.g. read one request per group."""
    return Feedback(**{field: unpack_register(REGISTERS[name], raw[name])
                       for name, field in _FEEDBACK_FIELDS.items()})


# -- vendor units <-> SI ----------------------------------------------------------------------
def rad_from_angle(angle: Sequence[float]) -> np.ndarray:
    """Joint angles in radians, shape (6,), from vendor ANGLE values 0..1000.

    Linear on the manual's physical ranges (`ksyn_inspire.spec.LOWER_RAD` .. `UPPER_RAD`), 1000 =
    open = the upper limit.
    """
    return hs.rad_from_raw(np.asarray(angle, dtype=float))


def angle_from_rad(position_rad: Sequence[float]) -> np.ndarray:
    """Vendor ANGLE values (int, shape (6,), 0..1000) for joint angles in radians, clamped to range."""
    q = np.asarray(position_rad, dtype=float)
    if q.shape != (hs.SPEC.n_joints,):
        raise ValueError(f"expected {hs.SPEC.n_joints} joint angles, got shape {q.shape}")
    return np.clip(np.rint(hs.raw_from_rad(q)), 0, hs.RAW_MAX).astype(int)


def newtons_from_grams(grams: Sequence[float]) -> np.ndarray:
    """Force in newtons from the hand's gram-force units."""
    return np.asarray(grams, dtype=float) * GRAMS_TO_NEWTONS


def grams_from_newtons(newtons: Sequence[float]) -> np.ndarray:
    """The hand's gram-force units (int) for forces in newtons."""
    return np.rint(np.asarray(newtons, dtype=float) / GRAMS_TO_NEWTONS).astype(int)


def amperes_from_ma(ma: Sequence[float]) -> np.ndarray:
    """Current in amperes from the hand's mA."""
    return np.asarray(ma, dtype=float) * 1e-3


def ma_from_amperes(amperes: Sequence[float]) -> np.ndarray:
    """The hand's mA (int) for currents in amperes."""
    return np.rint(np.asarray(amperes, dtype=float) * 1e3).astype(int)
