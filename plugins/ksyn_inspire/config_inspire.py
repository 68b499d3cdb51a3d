"""Configuration of the INSPIRE RH56 serial driver and hand backend, apart from the drivers."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from ksyn_inspire.registers import BAUD_CODES
from ksyn_inspire.spec import SPEC
from ksyn_runtime.backends import DEFAULT_WATCHDOG_S


def _check_types(config: object) -> None:
    """Each setting of the type its field declares (a `--set hand.watchdog_s=nan` arrives as a string)."""
    for f in fields(config):
        value = getattr(config, f.name)
        if f.type == "str" and not isinstance(value, str):
            raise ValueError(f"{f.name} must be a string, got {value!r}")
        if f.type in ("int", "float"):
            number = isinstance(value, int | float) and not isinstance(value, bool)
            if not number or not math.isfinite(value) or (f.type == "int" and value != int(value)):
                kind = "an integer" if f.type == "int" else "a finite number"
                raise ValueError(f"{f.name} must be {kind}, got {value!r}")


@dataclass(kw_only=True)
class InspireDriverConfig:
    """How to reach one hand on a serial (RS485/RS232) port."""

    port: str                   # e.g. /dev/ttyUSB0, or the PTY path `ksyn hand emulate` prints
    hand_id: int = 1            # bus ID 1..254; several hands may share one port with different IDs
    baudrate: int = 115200      # line rate; the hand's default is 115200 (8N1)
    timeout_s: float = 0.05     # reply deadline per attempt, on top of the frames' own wire time
    retries: int = 2            # extra attempts after a missing or corrupt reply

    def __post_init__(self) -> None:
        _check_types(self)
        if not self.port:
            raise ValueError("port must name a serial device, e.g. /dev/ttyUSB0")
        if not 1 <= int(self.hand_id) <= 254:
            raise ValueError(f"hand_id must be 1..254, got {self.hand_id}")
        if int(self.baudrate) not in BAUD_CODES.values():
            raise ValueError(f"baudrate {self.baudrate} is not one the hand supports: "
                             f"{', '.join(str(b) for b in sorted(BAUD_CODES.values()))}")
        if not 0 < self.timeout_s <= 10:
            raise ValueError(f"timeout_s must be in (0, 10] s, got {self.timeout_s}")
        if int(self.retries) < 0:
            raise ValueError(f"retries must be >= 0, got {self.retries}")


@dataclass(kw_only=True)
class InspireHandConfig(InspireDriverConfig):
    """The hand backend: the link plus the safety settings of its control loop."""

    #: Hold the posture when no command came for this long (wall time): the core's default.
    watchdog_s: float = DEFAULT_WATCHDOG_S
    force_limit_n: float = 8.0          # default per-finger force threshold (FORCE_SET, 816 g)
    current_limit_a: float = 1.0        # default per-finger software current threshold (safety)
    #: Current threshold of a stop_on_contact goal that names none: the grasp stop of the paper (the
    #: hand spec's current of a moving digit pressing with 2.38 N), as the simulated hand uses.
    contact_current_a: float = float(SPEC.grasp_current_threshold_a[0])
    speed: float = 1.0                  # SPEED_SET as a fraction of full speed, written on connect
    idle_period_s: float = 0.02         # state-read period while no goal is active
    fault_retry_s: float = 0.1          # period of reconnection reads after a link fault
    protocol: str = "rh56"              # "rh56" (EB 90 frames) or "modbus" (Modbus RTU, RH56DFTP)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 < self.watchdog_s <= 1:
            raise ValueError(f"watchdog_s must be in (0, 1] s, got {self.watchdog_s}")
        for name in ("idle_period_s", "fault_retry_s"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in (0, 1] s, got {getattr(self, name)}")
        if not 0 < self.force_limit_n <= 9.80665:
            raise ValueError(f"force_limit_n must be in (0, 9.81] N (1000 g), got {self.force_limit_n}")
        for name in ("current_limit_a", "contact_current_a"):
            if not 0 < getattr(self, name) <= 1.5:
                raise ValueError(f"{name} must be in (0, 1.5] A, got {getattr(self, name)}")
        if self.protocol not in ("rh56", "modbus"):
            raise ValueError(f"protocol must be 'rh56' or 'modbus', got {self.protocol!r}")
        if not 0 < self.speed <= 1:
            raise ValueError(f"speed must be in (0, 1], got {self.speed}")
