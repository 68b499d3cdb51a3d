"""The INSPIRE RH56 register map (RH56DFX/BFX/DFQ/DFTP, the 1486/1546 map) as pure data.

Byte addresses in decimal, as in `inspire-protocol.md` §2. Each 6-element group is in actuator
order little, ring, middle, index, thumb bend, thumb rotation (`ksyn_inspire.spec.JOINT_NAMES`); a 16-bit register
takes two addresses, so actuator *m* of a short group sits at `address + 2*m`. Nothing here does
I/O: the driver, the emulator and the CLI all read this one table.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Register:
    """One register group of the hand.

    `width` is 1 (byte) or 2 (16-bit little-endian); `count` the number of elements (1 or 6);
    `lo`/`hi` the valid range of a written value (`keep` = -1 also accepted, meaning "this
    channel does not change"); `signed` says how to decode it (FORCE_ACT is signed).
    """

    name: str
    address: int
    width: int = 2
    count: int = 6
    writable: bool = True
    signed: bool = True
    lo: int = 0
    hi: int = 1000
    keep: bool = False          # -1 is a valid written value (do not change this channel)
    saveable: bool = False      # survives power-off after SAVE
    confirm: bool = False       # changes the hand's identity or flash: written only when confirmed
    unit: str = ""

    @property
    def n_bytes(self) -> int:
        """Bytes the whole group occupies."""
        return self.width * self.count

    @property
    def end(self) -> int:
        """First address after the group."""
        return self.address + self.n_bytes


def _byte(name: str, address: int, **kw) -> Register:
    return Register(name, address, width=1, count=1, signed=False, **kw)


#: Every register group of the map, by name.
REGISTERS: dict[str, Register] = {r.name: r for r in (
    # -- system / configuration (§2.1) ---------------------------------------------------------
    _byte("HAND_ID", 1000, lo=1, hi=254, saveable=True, confirm=True),
    _byte("REDU_RATIO", 1001, lo=0, hi=2, saveable=True, confirm=True),
    _byte("BAUD_RATE", 1002, lo=0, hi=3, saveable=True, confirm=True),
    _byte("CLEAR_ERROR", 1004, lo=1, hi=1),
    _byte("SAVE", 1005, lo=1, hi=1, confirm=True),
    _byte("RESET_PARA", 1006, lo=1, hi=1, confirm=True),
    _byte("GESTURE_FORCE_CLB", 1009, lo=1, hi=1, confirm=True),
    Register("CURRENT_LIMIT", 1020, hi=1500, saveable=True, confirm=True, unit="mA"),
    Register("DEFAULT_SPEED_SET", 1032, saveable=True, confirm=True),
    Register("DEFAULT_FORCE_SET", 1044, hi=1500, saveable=True, confirm=True, unit="g"),
    # -- run-time commands (§2.2) --------------------------------------------------------------
    Register("VOLTAGE", 1472, count=1, writable=False),
    Register("POS_SET", 1474, hi=2000, keep=True),
    Register("ANGLE_SET", 1486, keep=True),
    Register("FORCE_SET", 1498, keep=True, unit="g"),
    Register("SPEED_SET", 1522, keep=True),
    # -- feedback, read-only (§2.3) ------------------------------------------------------------
    Register("POS_ACT", 1534, writable=False, hi=2000),
    Register("ANGLE_ACT", 1546, writable=False),
    Register("FORCE_ACT", 1582, writable=False, unit="g"),
    Register("CURRENT", 1594, writable=False, unit="mA"),
    Register("ERROR", 1606, width=1, writable=False, signed=False, hi=255),
    Register("STATUS", 1612, width=1, writable=False, signed=False, hi=255),
    Register("TEMP", 1618, width=1, writable=False, signed=False, hi=100, unit="degC"),
)}

#: The contiguous feedback block: POS_ACT .. TEMP, 1534..1623 (90 bytes), read in ONE request.
FEEDBACK_START = REGISTERS["POS_ACT"].address
FEEDBACK_END = REGISTERS["TEMP"].end
FEEDBACK_N_BYTES = FEEDBACK_END - FEEDBACK_START

#: The feedback groups the usual drivers read one request at a time (the benchmark's baseline).
FEEDBACK_GROUPS: tuple[str, ...] = ("POS_ACT", "ANGLE_ACT", "FORCE_ACT", "CURRENT", "ERROR", "STATUS", "TEMP")

#: Largest data block one frame may carry (LEN is one byte and counts CMD + 2 address bytes).
MAX_DATA_BYTES = 252

#: STATUS codes (§2.3); 255 is what a never-commanded actuator reports after power-up.
STATUS_CODES: dict[int, str] = {
    0: "opening",
    1: "closing",
    2: "reached",
    3: "force stop",
    5: "current stop",
    6: "stall stop",
    7: "fault stop",
    8: "e-stop",
    255: "idle (not commanded since power-up)",
}

#: ERROR bits (§2.3), bit number -> meaning. Over-temperature cannot be cleared by CLEAR_ERROR.
ERROR_BITS: dict[int, str] = {
    0: "stall",
    1: "over-temperature",
    2: "over-current",
    3: "motor abnormality",
    4: "communication fault",
}
ERROR_OVER_TEMPERATURE = 1 << 1
ERROR_OVER_CURRENT = 1 << 2

#: RS485 baud codes written to BAUD_RATE (1002) / REDU_RATIO (1001).
BAUD_CODES: dict[int, int] = {0: 115200, 1: 57600, 2: 19200, 3: 921600}

#: Vendor angle of the fully open hand. The physical joint ranges (19..176.7 deg for the fingers,
#: -13..53.6 thumb bend, 90..165 thumb rotation) and the 0.8 s full stroke are the hand spec's
#: (`ksyn_inspire.spec`); `protocol` converts with them.
ANGLE_OPEN = 1000


def decode_status(code: int) -> str:
    """A STATUS byte as text, keeping unknown codes visible."""
    return STATUS_CODES.get(code, f"unknown status {code}")


def decode_error(bits: int) -> list[str]:
    """An ERROR byte as the list of its faults ([] for 0), unknown bits kept as `bitN`."""
    return [ERROR_BITS.get(b, f"bit{b}") for b in range(8) if bits >> b & 1]
