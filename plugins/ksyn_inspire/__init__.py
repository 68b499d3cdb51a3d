"""INSPIRE RH56 dexterous hand for ksyn: serial protocol, pyserial driver, emulator, hand backend.

Modules (`inspire-protocol.md` is the spec):

- `registers`: the register map as pure data; `protocol`: framing, checksum, value coding, and
  the one vendor-unit <-> SI conversion; `config_inspire`: the driver's and backend's configs.
- `driver`: `InspireDriver`, one checked transaction at a time per port (shared by every hand
  on an RS485 bus); `emulator`: `RH56Emulator`, a byte-exact hand on a pseudo-terminal paced at
  wire speed; `backend`: `InspireHand`, the `hand` backend `inspire`; `cli`/`bench`:
  `ksyn hand ...` and `ksyn bench hand`; `plugin`: the pluggy hooks.

Names are imported on first use, so loading the plugin (`ksyn --help`) stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "BadReplyError",
    "EmulatorConfig",
    "Feedback",
    "InspireDriver",
    "InspireDriverConfig",
    "InspireHand",
    "InspireHandConfig",
    "NoReplyError",
    "REGISTERS",
    "RH56Emulator",
]

_WHERE = {
    "BadReplyError": "driver",
    "EmulatorConfig": "emulator",
    "Feedback": "protocol",
    "InspireDriver": "driver",
    "InspireDriverConfig": "config_inspire",
    "InspireHand": "backend",
    "InspireHandConfig": "config_inspire",
    "NoReplyError": "driver",
    "REGISTERS": "registers",
    "RH56Emulator": "emulator",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
