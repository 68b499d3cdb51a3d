"""The INSPIRE RH56 serial driver over pyserial: one request, one checked reply, under a port lock.

Example:

    with InspireDriver("/dev/ttyUSB0", hand_id=1) as hand:
        fb = hand.read_state()                 # the whole feedback in ONE transaction
        hand.set_angles([-1, -1, -1, 500, -1, -1])

Each transaction (`inspire-protocol.md` §5.2): clear stale input, send the request, then read
against a deadline with exact byte counts, skip an echoed request (`EB 90 ...`) and junk,
resynchronise on the reply header `90 EB` and check length, checksum, ID, command and address.
A missing or corrupt reply is retried; after the last attempt a `HardwareError` says which hand on
which port failed and how. Several hands on one RS485 bus share one `serial.Serial` and one lock
(`shared_port`), so only one request is ever on the wire. Values are checked against the register
ranges before anything is sent; HAND_ID, the baud rate, SAVE and RESET_PARA need `confirm=True`.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from ksyn_inspire import protocol as p
from ksyn_inspire.config_inspire import InspireDriverConfig
from ksyn_inspire.registers import (
    BAUD_CODES,
    FEEDBACK_GROUPS,
    FEEDBACK_N_BYTES,
    FEEDBACK_START,
    REGISTERS,
    Register,
)
from ksyn_runtime.errors import DeviceNotConnectedError, HardwareError, UserInputError


class NoReplyError(HardwareError):
    """The hand sent nothing valid before the deadline (wrong ID, port, baud, or a dead link)."""


class BadReplyError(HardwareError):
    """The hand answered, but the answer was not what was asked for (or it rejected a write)."""


# -- one serial object and one lock per port, shared by every hand on that bus -----------------
@dataclass
class SharedPort:
    """An open port, the lock that serialises its transactions, and how many drivers use it."""

    path: str
    serial: Any
    baudrate: int
    lock: threading.RLock = field(default_factory=threading.RLock)
    users: int = 0
    broken: bool = False        # an I/O error happened: reopen before the next transaction
    opener: Callable[[str, int], Any] | None = None

    def reopen(self) -> None:
        """Close and open the device again (after a USB adapter was unplugged and came back)."""
        try:
            self.serial.close()
        except OSError:
            pass
        self.serial = (self.opener or _open_serial)(self.path, self.baudrate)
        self.broken = False


_PORTS: dict[str, SharedPort] = {}
_PORTS_LOCK = threading.Lock()


def _port_key(port: str) -> str:
    return os.path.realpath(port)


def _open_serial(port: str, baudrate: int) -> Any:
    import stat

    import serial

    from ksyn_runtime.errors import UserInputError

    try:
        mode = os.stat(port).st_mode
    except OSError:
        mode = None                    # missing or unreadable: pyserial names why (a device fault, exit 1)
    if mode is not None and not stat.S_ISCHR(mode):
        kind = "a folder" if stat.S_ISDIR(mode) else "a regular file" if stat.S_ISREG(mode) else "not a device"
        raise UserInputError(f"--port {port}: not a serial device ({kind}); name the hand's adapter, e.g. "
                             "/dev/ttyUSB0, or the PTY 'ksyn hand emulate' prints")
    if mode is not None and os.path.realpath(port) in ("/dev/null", "/dev/zero", "/dev/full", "/dev/random",
                                                       "/dev/urandom"):
        raise UserInputError(f"--port {port}: not a serial device; name the hand's adapter, e.g. /dev/ttyUSB0, "
                             "or the PTY 'ksyn hand emulate' prints")
    try:
        return serial.Serial(port, baudrate=baudrate, bytesize=8, parity="N", stopbits=1, timeout=0,
                             write_timeout=1.0, exclusive=True)
    except (serial.SerialException, OSError) as exc:
        raise HardwareError(f"cannot open serial port {port}: {exc}; check the path (ls /dev/ttyUSB* "
                            f"/dev/ttyACM*) and permissions (group dialout)") from exc


def acquire_port(port: str, baudrate: int, opener: Callable[[str, int], Any] = _open_serial) -> SharedPort:
    """The shared port for `port`, opened on first use; every call needs a `release_port`."""
    key = _port_key(port)
    with _PORTS_LOCK:
        shared = _PORTS.get(key)
        if shared is None:
            shared = _PORTS[key] = SharedPort(port, opener(port, baudrate), baudrate, opener=opener)
        elif shared.baudrate != baudrate:
            raise HardwareError(f"{port} is already open at {shared.baudrate} baud; every hand on one bus "
                                f"must use the same rate (asked for {baudrate})")
        shared.users += 1
        return shared


def release_port(shared: SharedPort) -> None:
    """Drop one user of `shared`; the last one closes the port."""
    with _PORTS_LOCK:
        shared.users -= 1
        if shared.users <= 0:
            _PORTS.pop(_port_key(shared.path), None)
            try:
                shared.serial.close()
            except OSError:
                pass


class _Timeout(Exception):
    pass


class RH56Port:
    """What every RH56 transport shares (framed serial, Modbus RTU): joining a shared port, the
    context manager, checked register writes, the one-request state read and the commands.

    A subclass provides `port`, `hand_id`, `baudrate`, `read(address, n_bytes)` and
    `_write_checked(register, values)`.
    """

    port: str
    hand_id: int
    baudrate: int

    def __init__(self) -> None:
        self._shared: SharedPort | None = None
        self.transactions = 0          # completed request/reply pairs
        self.retried = 0               # attempts that had to be repeated

    # -- connection ---------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._shared is not None

    def connect(self) -> None:
        """Open (or join) the port. Sends nothing: use `ping()` to see whether the hand answers."""
        if self._shared is None:
            self._shared = acquire_port(self.port, self.baudrate)

    def disconnect(self) -> None:
        """Leave the port (closed when its last hand leaves). Idempotent."""
        if self._shared is not None:
            shared, self._shared = self._shared, None
            release_port(shared)

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()

    # -- registers ----------------------------------------------------------------------------
    def read(self, address: int, n_bytes: int) -> bytes:
        """Raw bytes `address .. address + n_bytes` of the hand's register map."""
        raise NotImplementedError

    def _write_checked(self, reg: Register, values: list[int]) -> None:
        raise NotImplementedError

    def write_register(self, name: str, values: Sequence[int], *, confirm: bool = False) -> None:
        """Write register group `name` after checking every value; -1 keeps a channel where allowed."""
        reg = _register(name)
        if not reg.writable:
            raise UserInputError(f"register {name} is read-only")
        if reg.confirm and not confirm:
            raise UserInputError(f"writing {name} changes the hand's identity or stored parameters; "
                                 f"it needs an explicit confirmation (confirm=True, CLI --yes)")
        try:
            checked = p.check_values(reg, values)
        except ValueError as exc:
            raise UserInputError(str(exc)) from None
        self._write_checked(reg, checked)

    def read_state(self) -> p.Feedback:
        """POS_ACT, ANGLE_ACT, FORCE_ACT, CURRENT, ERROR, STATUS and TEMP in ONE transaction (90 bytes)."""
        return p.decode_feedback(self.read(FEEDBACK_START, FEEDBACK_N_BYTES))

    # -- commands -----------------------------------------------------------------------------
    def set_angles(self, angles: Sequence[int]) -> None:
        """ANGLE_SET, 0..1000 (1000 = open) per actuator, -1 keeps a channel."""
        self.write_register("ANGLE_SET", angles)

    def set_speeds(self, speeds: Sequence[int]) -> None:
        """SPEED_SET, 0..1000 (1000 = full range in about 0.8 s), -1 keeps a channel."""
        self.write_register("SPEED_SET", speeds)

    def set_forces(self, forces_g: Sequence[int]) -> None:
        """FORCE_SET, the per-actuator force threshold in grams 0..1000, -1 keeps a channel."""
        self.write_register("FORCE_SET", forces_g)


class InspireDriver(RH56Port):
    """One RH56 hand on a serial port (vendor units: angle 0..1000, grams, mA)."""

    config_class = InspireDriverConfig
    name = "inspire"

    def __init__(self, port: str, hand_id: int = 1, baudrate: int = 115200, timeout_s: float = 0.05,
                 retries: int = 2) -> None:
        super().__init__()
        self.config = InspireDriverConfig(port=port, hand_id=hand_id, baudrate=baudrate, timeout_s=timeout_s,
                                          retries=retries)

    @classmethod
    def from_config(cls, config: InspireDriverConfig) -> InspireDriver:
        return cls(config.port, config.hand_id, config.baudrate, config.timeout_s, config.retries)

    @property
    def port(self) -> str:
        return self.config.port

    @property
    def hand_id(self) -> int:
        return self.config.hand_id

    @property
    def baudrate(self) -> int:
        return self.config.baudrate

    # -- transactions -------------------------------------------------------------------------
    def transact(self, request: bytes, *, retries: int | None = None, timeout_s: float | None = None) -> p.Frame:
        """Send `request` and return its checked reply, retrying up to `retries` times."""
        if self._shared is None:
            raise DeviceNotConnectedError(f"INSPIRE hand {self.hand_id} on {self.port} is not connected; "
                                          f"call connect() first")
        retries = self.config.retries if retries is None else retries
        timeout_s = self.config.timeout_s if timeout_s is None else timeout_s
        wire_s = p.wire_time_s(len(request) + p.reply_length(request), self.config.baudrate)
        budget = timeout_s + wire_s
        problems: list[str] = []
        for attempt in range(retries + 1):
            if attempt:
                self.retried += 1
            with self._shared.lock:
                if self._shared.broken:
                    self._shared.reopen()                   # raises HardwareError while it is gone
                ser = self._shared.serial
                try:
                    ser.reset_input_buffer()
                    ser.write(request)
                    sent = time.monotonic()
                    # The reply cannot be complete before both frames crossed the wire: sleep that long
                    # instead of waking for every chunk of bytes (fewer wake-ups, fewer GIL hand-overs
                    # when another thread of the process computes).
                    time.sleep(wire_s)
                    frame = self._read_reply(ser, request, sent + budget, problems)
                except _Timeout as exc:
                    problems.append(str(exc))
                    continue
                except OSError as exc:
                    self._shared.broken = True
                    raise HardwareError(f"serial I/O on {self.port} failed for hand {self.hand_id}: {exc}; "
                                        f"the port is reopened on the next request") from exc
            self.transactions += 1
            return frame
        what = f"{'read' if request[4] == p.CMD_READ else 'write'} at {request[5] | request[6] << 8}"
        detail = "; ".join(dict.fromkeys(problems))
        if all(pr.startswith("nothing") for pr in problems):
            raise NoReplyError(f"no reply from hand {self.hand_id} on {self.port} within {budget * 1e3:.0f} ms "
                               f"({retries + 1} attempts, {what}); check the ID (ksyn hand scan), wiring and baud")
        raise NoReplyError(f"no valid reply from hand {self.hand_id} on {self.port} within {budget * 1e3:.0f} ms "
                           f"({retries + 1} attempts, {what}): {detail}")

    def _read_reply(self, ser: Any, request: bytes, deadline: float, problems: list[str]) -> p.Frame:
        """Read until the reply to `request` is complete and valid, or raise _Timeout at `deadline`."""
        expected_len = p.reply_length(request)
        want = (request[2], request[4], request[5] | request[6] << 8)
        buf = bytearray()
        seen = 0
        while True:
            start = _find_header(buf)
            del buf[:start]
            if len(buf) >= 4:
                n = p.frame_length(buf[3])
                if len(buf) >= n:
                    raw = bytes(buf[:n])
                    if raw[:2] == p.REQUEST_HEADER:          # our own echo (or another host's request)
                        del buf[:n]
                        continue
                    try:
                        frame = p.parse_frame(raw, reply=True)
                    except p.FrameError as exc:
                        problems.append(f"corrupt reply ({exc})")
                        del buf[:2]
                        continue
                    got = (frame.hand_id, frame.cmd, frame.address)
                    if got != want:
                        problems.append(f"reply for ID {got[0]} cmd {got[1]:02x} address {got[2]}, "
                                        f"expected ID {want[0]} cmd {want[1]:02x} address {want[2]}")
                        del buf[:n]
                        continue
                    if n != expected_len:
                        problems.append(f"reply of {n} bytes, expected {expected_len}")
                        del buf[:n]
                        continue
                    return frame
                need = n - len(buf)
            elif not buf or buf[0] == p.REPLY_HEADER[0]:
                need = expected_len - len(buf)              # optimistic: the whole reply at once
            else:
                need = 4 - len(buf)                          # an echo: learn its LEN first
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise _Timeout("nothing received" if not seen else
                               f"incomplete reply ({len(buf)} of {expected_len} bytes)" if buf else
                               "no reply header in the bytes received")
            _set_read_timeout(ser, remaining)
            chunk = ser.read(max(1, need))
            seen += len(chunk)
            buf += chunk

    def read(self, address: int, n_bytes: int) -> bytes:
        """Raw bytes `address .. address + n_bytes` (one transaction)."""
        return self.transact(p.build_read(self.hand_id, address, n_bytes)).data

    def write(self, address: int, data: bytes) -> None:
        """Write raw bytes at `address` (one transaction); a rejection (RR != 01) raises."""
        frame = self.transact(p.build_write(self.hand_id, address, data))
        if frame.data != bytes((p.ACK_OK,)):
            raise BadReplyError(f"hand {self.hand_id} on {self.port} rejected the write at {address} "
                                f"(result byte {frame.data.hex()})")

    # -- registers ----------------------------------------------------------------------------
    def read_register(self, name: str) -> list[int]:
        """The decoded values of register group `name` (see `registers.REGISTERS`)."""
        reg = _register(name)
        return p.unpack_register(reg, self.read(reg.address, reg.n_bytes))

    def _write_checked(self, reg: Register, values: list[int]) -> None:
        self.write(reg.address, p.pack_values(values, reg.width))

    def read_state_legacy(self) -> p.Feedback:
        """The same feedback read one group at a time (7 requests), as common drivers do; a baseline."""
        return p.decode_groups({name: self.read(REGISTERS[name].address, REGISTERS[name].n_bytes)
                                for name in FEEDBACK_GROUPS})

    # -- commands -----------------------------------------------------------------------------
    def clear_error(self) -> None:
        """CLEAR_ERROR: clears stall, over-current, motor and comm faults (not over-temperature)."""
        self.write(REGISTERS["CLEAR_ERROR"].address, b"\x01")

    def set_hand_id(self, new_id: int, *, confirm: bool = False) -> None:
        """Give the hand a new bus ID (stored in flash only after `save`); needs `confirm`."""
        self.write_register("HAND_ID", [new_id], confirm=confirm)

    def set_baud(self, baudrate: int, *, confirm: bool = False) -> None:
        """Store a new line rate code in BAUD_RATE (1002) and REDU_RATIO (1001), as the sources disagree.

        It applies after `save` and a power cycle; needs `confirm`.
        """
        codes = {b: c for c, b in BAUD_CODES.items()}
        if baudrate not in codes:
            raise UserInputError(f"baud rate {baudrate} is not one the hand supports: "
                                 f"{', '.join(str(b) for b in sorted(codes))}")
        self.write_register("BAUD_RATE", [codes[baudrate]], confirm=confirm)
        if codes[baudrate] <= REGISTERS["REDU_RATIO"].hi:
            self.write_register("REDU_RATIO", [codes[baudrate]], confirm=confirm)

    def save(self, *, confirm: bool = False, result_timeout_s: float = 2.0) -> bool:
        """SAVE the parameters to flash; True when the hand's result frame says success."""
        self.write_register("SAVE", [1], confirm=confirm)
        assert self._shared is not None
        with self._shared.lock:
            try:
                buf = bytearray()
                deadline = time.monotonic() + result_timeout_s
                while len(buf) < 9 and time.monotonic() < deadline:
                    _set_read_timeout(self._shared.serial, max(0.0, deadline - time.monotonic()))
                    buf += self._shared.serial.read(9 - len(buf))
                frame = p.parse_frame(bytes(buf[:9]), reply=True)
            except p.FrameError as exc:
                raise BadReplyError(f"hand {self.hand_id} on {self.port}: no valid SAVE result frame "
                                    f"within {result_timeout_s:.1f} s ({exc})") from exc
        return frame.data == b"\x00"

    def reset_parameters(self, *, confirm: bool = False) -> None:
        """RESET_PARA: restore the factory parameters; needs `confirm`."""
        self.write_register("RESET_PARA", [1], confirm=confirm)

    def calibrate_force(self, *, confirm: bool = False) -> None:
        """GESTURE_FORCE_CLB: zero the force sensors (hand open and unloaded; it moves by itself for
        about 6 s, during which nothing else should be sent); needs `confirm`."""
        self.write_register("GESTURE_FORCE_CLB", [1], confirm=confirm)

    def ping(self, timeout_s: float = 0.02, retries: int = 0) -> bool:
        """Whether the hand answers a HAND_ID read within `timeout_s` (1 + `retries` attempts)."""
        try:
            self.transact(p.build_read(self.hand_id, REGISTERS["HAND_ID"].address, 1), retries=retries,
                          timeout_s=timeout_s)
        except NoReplyError:
            return False
        return True


def _register(name: str) -> Register:
    try:
        return REGISTERS[name]
    except KeyError:
        raise UserInputError(f"unknown register {name!r}; known: {', '.join(REGISTERS)}") from None


def _find_header(buf: bytearray) -> int:
    """Index of the first `90 EB` or `EB 90` in `buf`; a lone trailing half-header is kept."""
    for i in range(len(buf) - 1):
        if (buf[i], buf[i + 1]) in ((0x90, 0xEB), (0xEB, 0x90)):
            return i
    if buf and buf[-1] in (0x90, 0xEB):
        return len(buf) - 1
    return len(buf)


def _set_read_timeout(ser: Any, timeout_s: float) -> None:
    """Set the timeout of the next `ser.read`.

    pyserial's public `timeout` setter re-applies the whole termios configuration on every change
    (tcgetattr + tcsetattr, slow on some USB adapters), yet its POSIX `read` only consults
    `_timeout`; the deadline shrinks on every read, so set that directly where it exists.
    """
    if hasattr(ser, "_timeout") and hasattr(ser, "fd"):
        ser._timeout = timeout_s
    else:
        ser.timeout = timeout_s
