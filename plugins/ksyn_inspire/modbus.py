"""Modbus RTU for the RH56DFTP / Modbus-only RH56 units (`inspire-protocol.md` §4), without pymodbus.

Frames are standard RTU: `unit, function, data, CRC16` (poly 0xA001, init 0xFFFF, low byte first),
words big-endian. Function codes: 0x03 read holding registers, 0x06 write one register, 0x10 write
several. The register model public code implies (§4.2, marked [C][?] there): a Modbus address is
the byte address of the serial map and N registers cover 2N bytes, so `read(1546, 6)` is
ANGLE_ACT and `read(1534, 45)` the whole feedback block. A 16-bit field's register holds its
value; a pair of byte fields (ERROR, STATUS, TEMP) is packed high byte first. A one-byte system
register (CLEAR_ERROR 1004, ...) is written with function 0x06, value in the low byte.

`ModbusRtuDriver` offers the `InspireDriver` calls the backend and the CLI use (`read_state`,
`set_angles`/`speeds`/`forces`, `clear_error`, `ping`) over the same shared-port lock, so
`--modbus` is one switch. The emulator answers these frames when run with `protocol="modbus"`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from ksyn_inspire import protocol as p
from ksyn_inspire.driver import (
    BadReplyError,
    NoReplyError,
    RH56Port,
    _set_read_timeout,
)
from ksyn_inspire.registers import REGISTERS, Register
from ksyn_runtime.errors import DeviceNotConnectedError, HardwareError

READ_HOLDING = 0x03
WRITE_SINGLE = 0x06
WRITE_MULTIPLE = 0x10
FUNCTIONS = (READ_HOLDING, WRITE_SINGLE, WRITE_MULTIPLE)
EXCEPTIONS = {1: "illegal function", 2: "illegal data address", 3: "illegal data value", 4: "device failure"}


class ModbusError(p.FrameError):
    """Bytes that are not a valid Modbus RTU frame."""


def crc16(data: bytes) -> int:
    """Modbus CRC16 (poly 0xA001 reflected, init 0xFFFF)."""
    crc = 0xFFFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def with_crc(body: bytes) -> bytes:
    """`body` followed by its CRC, low byte first."""
    return body + crc16(body).to_bytes(2, "little")


def check_crc(frame: bytes) -> bytes:
    """The frame without its CRC, or ModbusError if the CRC is wrong."""
    if len(frame) < 4:
        raise ModbusError(f"Modbus frame too short: {len(frame)} bytes")
    if crc16(frame[:-2]) != int.from_bytes(frame[-2:], "little"):
        raise ModbusError(f"bad Modbus CRC {frame[-2:].hex(' ')}, expected {crc16(frame[:-2]).to_bytes(2, 'little').hex(' ')}")
    return frame[:-2]


def build_read(unit: int, address: int, count: int) -> bytes:
    """Read `count` holding registers from `address` (8 bytes)."""
    return with_crc(bytes((unit, READ_HOLDING)) + address.to_bytes(2, "big") + count.to_bytes(2, "big"))


def build_write_single(unit: int, address: int, value: int) -> bytes:
    """Write one register (8 bytes); the reply echoes the request."""
    return with_crc(bytes((unit, WRITE_SINGLE)) + address.to_bytes(2, "big") + (value & 0xFFFF).to_bytes(2, "big"))


def build_write_multiple(unit: int, address: int, words: Sequence[int]) -> bytes:
    """Write `len(words)` registers from `address`."""
    data = b"".join((w & 0xFFFF).to_bytes(2, "big") for w in words)
    return with_crc(bytes((unit, WRITE_MULTIPLE)) + address.to_bytes(2, "big") + len(words).to_bytes(2, "big")
                    + bytes((len(data),)) + data)


def request_length(buf: bytes) -> int | None:
    """Total length of the request starting `buf`, None while unknown, 0 for an unknown function."""
    if len(buf) < 2:
        return None
    if buf[1] in (READ_HOLDING, WRITE_SINGLE):
        return 8
    if buf[1] == WRITE_MULTIPLE:
        return None if len(buf) < 7 else 9 + buf[6]
    return 0


def reply_length(request: bytes) -> int:
    """Bytes of the normal reply to `request` (an exception reply has 5)."""
    if request[1] == READ_HOLDING:
        return 5 + 2 * int.from_bytes(request[4:6], "big")
    return 8


# -- the byte-address register model ----------------------------------------------------------
def _byte_wide(address: int) -> bool:
    return any(r.width == 1 and r.address <= address < r.end for r in REGISTERS.values())


def words_from_memory(mem: bytes, address: int) -> list[int]:
    """Registers for the bytes `mem` that start at byte `address` (len(mem) even)."""
    return [(mem[i] << 8 | mem[i + 1]) if _byte_wide(address + i) else (mem[i] | mem[i + 1] << 8)
            for i in range(0, len(mem), 2)]


def memory_from_words(words: Sequence[int], address: int) -> bytes:
    """The bytes registers `words` stand for, from byte `address`: the inverse of the above."""
    out = bytearray()
    for k, w in enumerate(words):
        w &= 0xFFFF
        out += bytes((w >> 8, w & 0xFF)) if _byte_wide(address + 2 * k) else bytes((w & 0xFF, w >> 8))
    return bytes(out)


class ModbusRtuDriver(RH56Port):
    """One RH56 on a Modbus RTU link (unit ID = hand ID), sharing the port lock with other hands."""

    name = "inspire-modbus"

    def __init__(self, port: str, hand_id: int = 1, baudrate: int = 115200, timeout_s: float = 0.05,
                 retries: int = 2) -> None:
        if not 1 <= hand_id <= 247:
            raise ValueError(f"Modbus unit ID must be 1..247, got {hand_id}")
        super().__init__()
        self.port, self.hand_id, self.baudrate = port, hand_id, baudrate
        self.timeout_s, self.retries = timeout_s, retries

    def transact(self, request: bytes, *, retries: int | None = None, timeout_s: float | None = None) -> bytes:
        """Send `request`; the checked reply without its CRC. Exceptions from the hand raise."""
        if self._shared is None:
            raise DeviceNotConnectedError(f"INSPIRE hand {self.hand_id} (Modbus) on {self.port} is not connected; "
                                          f"call connect() first")
        retries = self.retries if retries is None else retries
        expected = reply_length(request)
        wire_s = p.wire_time_s(len(request) + expected, self.baudrate)
        budget = (self.timeout_s if timeout_s is None else timeout_s) + wire_s
        problems: list[str] = []
        for attempt in range(retries + 1):
            if attempt:
                self.retried += 1
            with self._shared.lock:
                if self._shared.broken:
                    self._shared.reopen()
                try:
                    buf = self._exchange(self._shared.serial, request, expected, wire_s, budget)
                except OSError as exc:
                    self._shared.broken = True
                    raise HardwareError(f"serial I/O on {self.port} failed for hand {self.hand_id}: {exc}; "
                                        f"the port is reopened on the next request") from exc
            if len(buf) >= 5 and buf[0] == request[0] and buf[1] == request[1] | 0x80:
                try:
                    body = check_crc(bytes(buf[:5]))
                except ModbusError as exc:
                    problems.append(str(exc))
                    continue
                raise BadReplyError(f"hand {self.hand_id} on {self.port} refused Modbus function {request[1]:02x}: "
                                    f"{EXCEPTIONS.get(body[2], f'exception {body[2]}')}")
            if len(buf) < expected:
                problems.append("nothing received" if not buf else f"incomplete reply ({len(buf)} of {expected} bytes)")
                continue
            try:
                body = check_crc(bytes(buf[:expected]))
            except ModbusError as exc:
                problems.append(str(exc))
                continue
            if body[0] != request[0] or body[1] != request[1]:
                problems.append(f"reply from unit {body[0]} function {body[1]:02x}")
                continue
            self.transactions += 1
            return body
        raise NoReplyError(f"no valid Modbus reply from hand {self.hand_id} on {self.port} within "
                           f"{budget * 1e3:.0f} ms ({retries + 1} attempts): {'; '.join(dict.fromkeys(problems))}")

    @staticmethod
    def _exchange(ser: Any, request: bytes, expected: int, wire_s: float, budget: float) -> bytearray:
        """Send `request`; read until `expected` bytes, a 5-byte exception reply, or the deadline."""
        ser.reset_input_buffer()
        ser.write(request)
        deadline = time.monotonic() + budget
        time.sleep(wire_s)
        buf = bytearray()
        while len(buf) < expected:
            if len(buf) >= 5 and buf[1] == request[1] | 0x80:
                break                                   # exception reply: 5 bytes
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            _set_read_timeout(ser, remaining)
            buf += ser.read((5 if len(buf) < 5 else expected) - len(buf))
        return buf

    # -- registers ----------------------------------------------------------------------------
    def read(self, address: int, n_bytes: int) -> bytes:
        """Raw bytes of the serial map from `address` (n_bytes even), via the register model."""
        body = self.transact(build_read(self.hand_id, address, n_bytes // 2))
        words = [int.from_bytes(body[3 + 2 * i:5 + 2 * i], "big") for i in range(body[2] // 2)]
        return memory_from_words(words, address)

    def _write_checked(self, reg: Register, values: list[int]) -> None:
        if reg.width == 1:
            request = build_write_single(self.hand_id, reg.address, values[0])
        else:
            request = build_write_multiple(self.hand_id, reg.address, values)
        self.transact(request)

    def clear_error(self) -> None:
        self.write_register("CLEAR_ERROR", [1])

    def ping(self, timeout_s: float = 0.02, retries: int = 0) -> bool:
        try:
            self.transact(build_read(self.hand_id, REGISTERS["ANGLE_ACT"].address, 6), retries=retries,
                          timeout_s=timeout_s)
        except NoReplyError:
            return False
        return True


def serve_modbus(sim: Any, frame: bytes) -> bytes | None:
    """The emulated hand's answer to one Modbus RTU request (None = silence: bad CRC, other unit).

    `sim` is an `emulator.HandSim` already advanced to the request's time.
    """
    try:
        body = check_crc(frame)
    except ModbusError:
        return None
    unit, fn = body[0], body[1]
    if unit != sim.hand_id:
        return None
    address = int.from_bytes(body[2:4], "big")
    if fn == READ_HOLDING:
        count = int.from_bytes(body[4:6], "big")
        if not 1 <= count <= 125 or address + 2 * count > len(sim.mem):
            return with_crc(bytes((unit, fn | 0x80, 2)))
        words = words_from_memory(bytes(sim.mem[address:address + 2 * count]), address)
        return with_crc(bytes((unit, fn, 2 * count)) + b"".join(w.to_bytes(2, "big") for w in words))
    if fn == WRITE_SINGLE:
        value = int.from_bytes(body[4:6], "big")
        data = bytes((value & 0xFF,)) if _byte_wide(address) else value.to_bytes(2, "little")
    elif fn == WRITE_MULTIPLE:
        count = int.from_bytes(body[4:6], "big")
        words = [int.from_bytes(body[7 + 2 * i:9 + 2 * i], "big") for i in range(count)]
        data = memory_from_words(words, address)
    else:
        return with_crc(bytes((unit, fn | 0x80, 1)))
    ok = sim.write_bytes(address, data)
    if not ok:
        return with_crc(bytes((unit, fn | 0x80, 2)))
    return with_crc(body[:6])
