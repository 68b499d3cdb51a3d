"""A byte-exact INSPIRE RH56 emulator on a pseudo-terminal, paced at the wire speed of a real link.

Any RH56 client (ours, Inspire's demo, pyrh56, ...) opens the printed `/dev/pts/N` like a USB-RS485
adapter. Two parts:

- `HandSim`: the hand itself, pure state without I/O: a 64 KiB register memory laid out as
  `inspire-protocol.md` §2, power-up values of §2.5 (STATUS 255, ANGLE_SET -1), motion at SPEED_SET
  (1000 = full range in 0.8 s), a virtual object that each finger may meet at some angle (force rises
  with further closing, the finger stops at FORCE_SET with STATUS 3; current rises with load and
  CURRENT_LIMIT stops it with STATUS 5), injected faults (ERROR bits, STATUS 7), CLEAR_ERROR (all but
  over-temperature), SAVE (ACK, then a
  result frame `90 EB ID 04 12 ED 03 00 CS` about 1 s later, the §1.4 suggestion), RESET_PARA,
  force calibration, HAND_ID (takes effect at once; the ACK still carries the old ID).
- `RH56Emulator`: the serial side. It resynchronises on `EB 90`, drops partial frames after an
  inter-byte timeout and stays silent on a bad checksum, a foreign ID or an unknown command (no NAK
  exists). A pty is instant, so it paces everything at `wire_baud` (10 bits per byte): a request
  counts as received one wire time after its first byte appeared, the reply starts `latency_s`
  later and its bytes leave at wire speed. Fault injection (echo, silence, corrupt checksum, partial
  reply, wrong ID, garbage before the reply) serves the driver's tests. With
  `protocol="modbus"` it answers Modbus RTU instead (`ksyn_inspire.modbus`), and EB 90 frames
  get silence, as reported for a Modbus-only RH56DFQ.

Choices where the sources are silent ([?] in the notes), each a field of `EmulatorConfig`:
writes into the read-only feedback block are answered `RR = 00` and not stored; a new baud rate is
only stored (a pty has no baud), so a test never loses the link.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

from ksyn_inspire import protocol as p
from ksyn_inspire import spec as hs
from ksyn_inspire.registers import (
    ERROR_OVER_TEMPERATURE,
    FEEDBACK_END,
    FEEDBACK_START,
    REGISTERS,
)

_R = REGISTERS
_NOT_COMMANDED = 255


@dataclass(kw_only=True)
class EmulatorConfig:
    """How the emulated hand and its link behave."""

    hand_id: int = 1                       # bus ID at power-up (1..254)
    wire_baud: int = 115200                # paced line rate, bit/s (8N1: 10 bits a byte)
    latency_s: float = 0.002               # hand's reply latency after the request's last byte
    echo: bool = False                     # echo each request back first (adapter with RE enabled)
    inter_byte_timeout_s: float = 0.02     # a partial frame older than this is dropped
    save_delay_s: float = 1.0              # SAVE result frame follows the ACK after this
    calibration_s: float = 6.0             # GESTURE_FORCE_CLB keeps the hand busy this long
    #: Vendor angle at which each finger meets the virtual object (None = closes freely).
    contact_angle: tuple[int | None, ...] = (None,) * 6
    stiffness_g_per_unit: float = 3.0      # force rise per vendor angle unit past contact
    #: Actuator current while moving unloaded, and per gram of load: the hand spec's figures.
    free_current_ma: float = float(hs.SPEC.free_current_a[0] * 1e3)
    ma_per_g: float = float(hs.SPEC.current_per_newton_a[0] * 1e3 * p.GRAMS_TO_NEWTONS)
    force_offset_g: tuple[int, ...] = (15, -15, -6, -6, -23, -28)   # unloaded sensor offsets (§2.5)
    temperature_c: int = 38
    voltage_raw: int = 560
    default_speed: int = 1000              # DEFAULT_SPEED_SET at power-up
    default_force_g: int = 500             # DEFAULT_FORCE_SET at power-up
    current_limit_ma: int = 1000           # CURRENT_LIMIT at power-up
    reject_feedback_writes: bool = True    # writes into 1534..1623: RR = 00 (False: ACK, not stored)
    #: "rh56": the EB 90 serial protocol; "modbus": Modbus RTU only (EB 90 frames get no answer, as
    #: reported for some RH56DFQ units), see `ksyn_inspire.modbus`.
    protocol: str = "rh56"

    def __post_init__(self) -> None:
        if not 1 <= self.hand_id <= 254:
            raise ValueError(f"hand_id must be 1..254, got {self.hand_id}")
        if self.wire_baud <= 0:
            raise ValueError(f"wire_baud must be > 0, got {self.wire_baud}")
        if self.latency_s < 0:
            raise ValueError(f"latency_s must be >= 0, got {self.latency_s}")
        if self.protocol not in ("rh56", "modbus"):
            raise ValueError(f"protocol must be 'rh56' or 'modbus', got {self.protocol!r}")
        if len(self.contact_angle) != 6 or len(self.force_offset_g) != 6:
            raise ValueError("contact_angle and force_offset_g need 6 entries (one per actuator)")


def contact_angles_for(label: str) -> tuple[int | None, ...]:
    """Vendor angles at which the digits that grasp object `label` touch it (None for the others).

    From the hand spec: the object's grasp width and grasp type give the contact posture.
    """
    from ksyn_runtime.objects import get_object

    obj = get_object(label)
    raw = hs.raw_from_rad(hs.SPEC.contact_posture(obj.grasp_width_m, obj.grasp))
    engaged = hs.SPEC.engaged_mask(obj.grasp)
    return tuple(int(round(r)) if e else None for r, e in zip(raw, engaged, strict=True))


def _shorts(mem: bytearray, name: str) -> list[int]:
    reg = _R[name]
    return p.unpack_register(reg, bytes(mem[reg.address:reg.end]))


def _put(mem: bytearray, name: str, values: Sequence[int]) -> None:
    reg = _R[name]
    mem[reg.address:reg.end] = p.pack_values(values, reg.width)


class HandSim:
    """The emulated hand: register memory plus actuator and contact physics, no I/O.

    `handle(frame, now)` applies one request at time `now` (seconds, monotonic) and returns the
    replies as `(bytes, delay_s)` pairs (delay after the normal reply time; SAVE's result frame).
    """

    def __init__(self, config: EmulatorConfig | None = None) -> None:
        self.config = config or EmulatorConfig()
        self.mem = bytearray(65536)
        self.flash: dict[str, bytes] = {}
        self._factory_defaults()
        self.flash = self._saveable_bytes()
        self.power_up(0.0)

    # -- power-up, defaults -------------------------------------------------------------------
    def _factory_defaults(self) -> None:
        c = self.config
        self.mem[_R["HAND_ID"].address] = c.hand_id
        self.mem[_R["REDU_RATIO"].address] = 0
        self.mem[_R["BAUD_RATE"].address] = 0
        _put(self.mem, "CURRENT_LIMIT", [c.current_limit_ma] * 6)
        _put(self.mem, "DEFAULT_SPEED_SET", [c.default_speed] * 6)
        _put(self.mem, "DEFAULT_FORCE_SET", [c.default_force_g] * 6)

    def _saveable_bytes(self) -> dict[str, bytes]:
        return {r.name: bytes(self.mem[r.address:r.end]) for r in _R.values() if r.saveable}

    def power_up(self, now: float) -> None:
        """The state after power-on (§2.5): saved parameters, ANGLE_SET -1, STATUS 255, hand open."""
        c = self.config
        for name, raw in self.flash.items():
            self.mem[_R[name].address:_R[name].end] = raw
        self.hand_id = self.mem[_R["HAND_ID"].address]
        _put(self.mem, "ANGLE_SET", [-1] * 6)
        _put(self.mem, "POS_SET", [-1] * 6)
        _put(self.mem, "SPEED_SET", _shorts(self.mem, "DEFAULT_SPEED_SET"))
        _put(self.mem, "FORCE_SET", _shorts(self.mem, "DEFAULT_FORCE_SET"))
        _put(self.mem, "VOLTAGE", [c.voltage_raw])
        self.angle = [1000.0] * 6
        self.target: list[float | None] = [None] * 6
        self.status = [_NOT_COMMANDED] * 6
        self.error = [0] * 6
        self.offset = list(c.force_offset_g)
        self.moving = [False] * 6
        self.busy_until = 0.0
        self.t = now
        self._write_feedback()

    # -- physics ------------------------------------------------------------------------------
    def force_g(self, i: int, angle: float | None = None) -> float:
        """Contact force of actuator `i` (grams) at `angle` (default: where it is)."""
        c = self.config.contact_angle[i]
        a = self.angle[i] if angle is None else angle
        return 0.0 if c is None or a >= c else (c - a) * self.config.stiffness_g_per_unit

    def current_ma(self, i: int) -> float:
        """Actuator current: free-running current while moving plus a share of the load."""
        return (self.config.free_current_ma if self.moving[i] else 0.0) + self.config.ma_per_g * self.force_g(i)

    def advance(self, now: float) -> None:
        """Move the actuators from the last update to `now` (analytic, any step length)."""
        dt = max(0.0, now - self.t)
        self.t = max(self.t, now)
        speed = _shorts(self.mem, "SPEED_SET")
        force_set = _shorts(self.mem, "FORCE_SET")
        limit = _shorts(self.mem, "CURRENT_LIMIT")
        cfg = self.config
        for i in range(6):
            target = self.target[i]
            if target is None or now < self.busy_until:
                self.moving[i] = False
                continue
            rate = max(0, speed[i]) * (1000.0 / hs.FULL_STROKE_S) / 1000.0
            a = self.angle[i]
            if target >= a:                                   # opening (or there)
                a = min(target, a + rate * dt)
                done_status = 2
            else:                                             # closing: may meet the object
                a = max(target, a - rate * dt)
                done_status = 2
                c = cfg.contact_angle[i]
                if c is not None and a < c:
                    k = cfg.stiffness_g_per_unit
                    stop_force = c - max(0, force_set[i]) / k
                    load_at_limit = (limit[i] - cfg.free_current_ma) / cfg.ma_per_g
                    stop_current = c - max(0.0, load_at_limit) / k
                    stop_at, code = max((stop_force, 3), (stop_current, 5))
                    if a <= stop_at:                  # stopped on the object
                        a = target = stop_at
                        done_status = code
            self.angle[i] = a
            if a == target or done_status != 2:
                self.target[i] = None
                self.moving[i] = False
                self.status[i] = done_status
            else:
                self.moving[i] = rate > 0
        self._write_feedback()

    def _write_feedback(self) -> None:
        angle = [round(a) for a in self.angle]
        _put(self.mem, "ANGLE_ACT", angle)
        _put(self.mem, "POS_ACT", [max(0, min(2000, 2000 - 2 * a)) for a in angle])
        _put(self.mem, "FORCE_ACT", [round(self.force_g(i)) + self.offset[i] for i in range(6)])
        _put(self.mem, "CURRENT", [round(self.current_ma(i)) for i in range(6)])
        _put(self.mem, "ERROR", self.error)
        _put(self.mem, "STATUS", self.status)
        _put(self.mem, "TEMP", [self.config.temperature_c] * 6)

    def set_error(self, i: int, bits: int) -> None:
        """Inject a fault on actuator `i` (e.g. over-temperature), stopping it with STATUS 7."""
        self.error[i] |= bits
        self.target[i] = None
        self.moving[i] = False
        self.status[i] = 7
        self._write_feedback()

    # -- requests -----------------------------------------------------------------------------
    def handle(self, frame: p.Frame, now: float) -> list[tuple[bytes, float]]:
        """Apply one request addressed to this hand; the replies with their extra delays."""
        self.advance(now)
        hid = self.hand_id
        if frame.cmd == p.CMD_READ:
            n = frame.data[0] if len(frame.data) == 1 else 0
            if n == 0 or frame.address + n > len(self.mem):
                return []
            return [(p.build_read_reply(hid, frame.address, bytes(self.mem[frame.address:frame.address + n])), 0.0)]
        ok, extra = self._write(frame.address, frame.data, now)
        replies = [(p.build_write_ack(hid, frame.address, p.ACK_OK if ok else 0), 0.0)]
        return replies + extra

    def write_bytes(self, address: int, data: bytes) -> bool:
        """Apply a write of `data` at `address` now (side effects included); False if refused."""
        ok, _ = self._write(address, data, self.t)
        return ok

    def _write(self, address: int, data: bytes, now: float) -> tuple[bool, list[tuple[bytes, float]]]:
        end = address + len(data)
        if end > len(self.mem):
            return False, []
        if address < FEEDBACK_END and end > FEEDBACK_START:
            return not self.config.reject_feedback_writes, []
        one = data[0]
        if address == _R["HAND_ID"].address and len(data) == 1:
            if not 1 <= one <= 254:
                return False, []
            self.mem[address] = one
            self.hand_id = one
            return True, []
        if address == _R["CLEAR_ERROR"].address:
            if one == 1:
                for i in range(6):
                    self.error[i] &= ERROR_OVER_TEMPERATURE
                    if self.status[i] in (5, 6, 7) and not self.error[i]:
                        self.status[i] = 2
                self._write_feedback()
            return True, []
        if address == _R["SAVE"].address:
            if one != 1:
                return True, []
            self.flash = self._saveable_bytes()
            result = p.build_frame(self.hand_id, p.CMD_WRITE, address, b"\x00", reply=True)
            return True, [(result, self.config.save_delay_s)]
        if address == _R["RESET_PARA"].address:
            if one == 1:
                self._factory_defaults()
                self.hand_id = self.mem[_R["HAND_ID"].address]
            return True, []
        if address == _R["GESTURE_FORCE_CLB"].address:
            if one == 1:
                self.busy_until = now + self.config.calibration_s
                self.offset = [0] * 6
            return True, []
        merged = bytearray(data)
        for name in ("FORCE_SET", "SPEED_SET"):             # -1 keeps the channel's value
            reg = _R[name]
            for lo in range(reg.address, reg.end, 2):
                if address <= lo and lo + 2 <= end and data[lo - address:lo - address + 2] == b"\xff\xff":
                    merged[lo - address:lo - address + 2] = self.mem[lo:lo + 2]
        self.mem[address:end] = merged
        self._apply_setpoints(address, end, now)
        return True, []

    def _apply_setpoints(self, address: int, end: int, now: float) -> None:
        """Side effects of ANGLE_SET / POS_SET writes: each value other than -1 becomes a target."""
        if now < self.busy_until:
            return
        for name, to_angle in (("ANGLE_SET", float), ("POS_SET", lambda v: 1000.0 - v / 2.0)):
            reg = _R[name]
            if address >= reg.end or end <= reg.address:
                continue
            values = _shorts(self.mem, name)
            for i in range(6):
                lo = reg.address + 2 * i
                if address <= lo < end and values[i] != -1:
                    target = min(1000.0, max(0.0, to_angle(values[i])))
                    self.target[i] = target
                    self.status[i] = 1 if target < self.angle[i] else 0 if target > self.angle[i] else 2
                    self.moving[i] = target != self.angle[i]
        self._write_feedback()


class _StreamParser:
    """Splits an incoming byte stream into request frames, resynchronising on `EB 90`."""

    def __init__(self, inter_byte_timeout_s: float) -> None:
        self.buf = bytearray()
        self.first_t = 0.0      # arrival time of the buffer's first byte
        self.last_t = 0.0
        self.timeout = inter_byte_timeout_s

    def feed(self, data: bytes, now: float) -> None:
        if not self.buf:
            self.first_t = now
        self.buf += data
        self.last_t = now

    def frames(self, now: float) -> list[tuple[bytes, float]]:
        """Complete candidate frames with the arrival time of their first byte."""
        out: list[tuple[bytes, float]] = []
        while True:
            start = self.buf.find(p.REQUEST_HEADER)
            if start < 0:
                keep = 1 if self.buf.endswith(p.REQUEST_HEADER[:1]) else 0
                del self.buf[:len(self.buf) - keep]        # keep a trailing EB: half a header
                return out
            del self.buf[:start]
            if len(self.buf) < 4 or len(self.buf) < p.frame_length(self.buf[3]):
                if self.buf and now - self.last_t > self.timeout:
                    del self.buf[:2]                        # stale partial frame: resync past it
                    continue
                return out
            n = p.frame_length(self.buf[3])
            out.append((bytes(self.buf[:n]), self.first_t))
            del self.buf[:n]
            self.first_t = now


class _ModbusParser(_StreamParser):
    """Splits a Modbus RTU request stream by function code; an unknown code drops a byte (resync)."""

    def frames(self, now: float) -> list[tuple[bytes, float]]:
        from ksyn_inspire.modbus import request_length

        out: list[tuple[bytes, float]] = []
        while self.buf:
            n = request_length(bytes(self.buf))
            if n == 0:
                del self.buf[:1]
                continue
            if n is None or len(self.buf) < n:
                if now - self.last_t > self.timeout:
                    self.buf.clear()                        # stale partial frame
                return out
            out.append((bytes(self.buf[:n]), self.first_t))
            del self.buf[:n]
            self.first_t = now
        return out


@dataclass
class Faults:
    """Counters of replies to spoil (each decremented as used), for fault tests."""

    silence: int = 0          # answer nothing
    corrupt: int = 0          # flip the checksum
    partial: int = 0          # send only the first half
    wrong_id: int = 0         # answer with another ID
    garbage: int = 0          # send junk bytes before the reply
    log: list[str] = field(default_factory=list)

    def take(self, name: str) -> bool:
        n = getattr(self, name)
        if n > 0:
            setattr(self, name, n - 1)
            self.log.append(name)
            return True
        return False


class RH56Emulator:
    """An emulated RH56 served on a pseudo-terminal; `port` is the path a client opens.

    Use `start()` / `stop()` (a thread, for tests and the in-process benchmark) or
    `serve_forever(stop_event)` (`ksyn hand emulate`). `extra_hand_ids` puts more hands on the
    same emulated RS485 bus. `writes` logs every accepted or
    rejected write request as `(address, data)`; `requests` counts the frames answered.
    """

    def __init__(self, config: EmulatorConfig | None = None, *, extra_hand_ids: Sequence[int] = (),
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.config = config or EmulatorConfig()
        self.clock = clock
        self.sim = HandSim(self.config)
        #: Every hand on this emulated bus (`sim` first); each answers only its own ID.
        self.sims = [self.sim] + [HandSim(replace(self.config, hand_id=i)) for i in extra_hand_ids]
        for sim in self.sims:
            sim.power_up(clock())
        self.faults = Faults()
        self.lock = threading.RLock()
        self.writes: list[tuple[int, bytes]] = []
        self.requests = 0
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._scheduled: list[tuple[float, bytes]] = []
        parser = _ModbusParser if self.config.protocol == "modbus" else _StreamParser
        self._parser = parser(self.config.inter_byte_timeout_s)
        self._byte_s = p.wire_time_s(1, self.config.wire_baud)

    # -- life cycle ---------------------------------------------------------------------------
    def start(self) -> RH56Emulator:
        """Serve in a daemon thread."""
        self._thread = threading.Thread(target=self.serve_forever, name=f"rh56-emulator {self.port}",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the pty. Idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self._master = self._slave = -1

    def __enter__(self) -> RH56Emulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def serve_forever(self, stop: threading.Event | None = None) -> None:
        """Answer requests until `stop` (or `self.stop()`) is set."""
        stop = stop or self._stop
        while not stop.is_set() and not self._stop.is_set():
            now = self.clock()
            wait = 0.05
            if self._scheduled:
                wait = min(wait, max(0.0, self._scheduled[0][0] - now))
            if self._parser.buf:
                wait = min(wait, self.config.inter_byte_timeout_s)
            try:
                ready, _, _ = select.select([self._master], [], [], wait)
                if ready:
                    data = os.read(self._master, 4096)
                    self._parser.feed(data, self.clock())
            except OSError:
                if stop.is_set() or self._stop.is_set():
                    return
                raise
            self._send_scheduled()
            for raw, first_t in self._parser.frames(self.clock()):
                self._serve_frame(raw, first_t)

    # -- serving ------------------------------------------------------------------------------
    def _serve_frame(self, raw: bytes, first_t: float) -> None:
        rx_done = first_t + len(raw) * self._byte_s        # the request's own wire time
        if self.config.protocol == "modbus":
            self._serve_modbus(raw, rx_done)
            return
        try:
            frame = p.parse_frame(raw, reply=False)
        except p.FrameError:
            return                                           # bad checksum / command: silence
        with self.lock:
            sim = next((s for s in self.sims if s.hand_id == frame.hand_id), None)
            if sim is None:
                return                                       # not addressed to any hand here
            if frame.cmd == p.CMD_WRITE:
                self.writes.append((frame.address, frame.data))
            replies = sim.handle(frame, rx_done)
            self.requests += 1
            faults = self.faults
            if self.config.echo:
                self._send_at(raw, first_t)
            reply_t = rx_done + self.config.latency_s
            for n, (reply, delay) in enumerate(replies):
                if delay > 0:
                    self._scheduled.append((reply_t + delay, reply))
                    self._scheduled.sort(key=lambda e: e[0])
                    continue
                if n == 0:
                    if faults.take("silence"):
                        return
                    if faults.take("corrupt"):
                        reply = reply[:-1] + bytes(((reply[-1] + 1) & 0xFF,))
                    elif faults.take("partial"):
                        reply = reply[:len(reply) // 2]
                    elif faults.take("wrong_id"):
                        reply = p.build_frame((reply[2] % 254) + 1, reply[4], reply[5] | reply[6] << 8,
                                              reply[7:-1], reply=True)
                    if faults.take("garbage"):
                        reply = bytes((0x90, 0x00, 0xEB, 0x55)) + reply
                reply_t = self._send_at(reply, reply_t)

    def _serve_modbus(self, raw: bytes, rx_done: float) -> None:
        from ksyn_inspire.modbus import WRITE_MULTIPLE, WRITE_SINGLE, serve_modbus

        with self.lock:
            for sim in self.sims:
                sim.advance(rx_done)
                reply = serve_modbus(sim, raw)
                if reply is not None:
                    break
            else:
                return
            if raw[1] in (WRITE_SINGLE, WRITE_MULTIPLE):
                self.writes.append((int.from_bytes(raw[2:4], "big"), raw))
            self.requests += 1
            if self.faults.take("silence"):
                return
            self._send_at(reply, rx_done + self.config.latency_s)

    def _send_scheduled(self) -> None:
        now = self.clock()
        while self._scheduled and self._scheduled[0][0] <= now:
            _, raw = self._scheduled.pop(0)
            self._send_at(raw, now)

    def _send_at(self, data: bytes, start_t: float, chunk: int = 8) -> float:
        """Write `data` so that byte i is complete at `start_t + (i+1)` byte times; returns the end."""
        sent = 0
        while sent < len(data):
            now = self.clock()
            due = min(len(data), int((now - start_t) / self._byte_s))
            if due > sent:
                os.write(self._master, data[sent:due])
                sent = due
                continue
            nxt = min(len(data), sent + chunk)
            time.sleep(max(0.0, start_t + nxt * self._byte_s - now))
        return start_t + len(data) * self._byte_s

    # -- helpers for tests --------------------------------------------------------------------
    def write_count(self, address: int | None = None) -> int:
        """Number of write requests seen (optionally only those starting at `address`)."""
        with self.lock:
            return sum(1 for a, _ in self.writes if address is None or a == address)

    def snapshot(self) -> dict[str, list[int]]:
        """The current feedback groups, advanced to now, in vendor units."""
        with self.lock:
            self.sim.advance(self.clock())
            return {name: p.unpack_register(_R[name], bytes(self.sim.mem[_R[name].address:_R[name].end]))
                    for name in ("ANGLE_ACT", "FORCE_ACT", "CURRENT", "STATUS", "ERROR", "ANGLE_SET",
                                 "SPEED_SET", "FORCE_SET")}
