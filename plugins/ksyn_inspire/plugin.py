"""The INSPIRE RH56 plugin: the `hand` backend `inspire` and the `ksyn hand ...` tools.

Registered under the entry point `inspire` of group `ksyn`, like any third-party plugin. The
backend is imported only when a cell selects it (`--set hand=inspire --set hand.port=...`).
"""

from __future__ import annotations

from ksyn_runtime import hookimpl
from ksyn_runtime.hookspecs import BackendSpec, lazy


@hookimpl
def ksyn_backends():
    return [BackendSpec(kind="hand", name="inspire", factory=lazy("ksyn_inspire.backend:InspireHand"), hand_spec="inspire",
                        description="INSPIRE RH56 over RS485/pyserial: one-request state reads, force and "
                                    "current stops, watchdog")]


@hookimpl
def ksyn_hands():
    from ksyn_inspire.spec import SPEC

    return [SPEC]


@hookimpl
def ksyn_commands():
    from ksyn_inspire.cli import COMMANDS

    return COMMANDS


@hookimpl
def ksyn_retargeting():
    from ksyn_inspire.retargeting import make_config, make_dexpilot_config

    return [make_config(), make_dexpilot_config()]
