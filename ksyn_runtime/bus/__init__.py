"""The zenoh bus of a cell: session config, key expressions, nodes serving backends, clients.

Typical use (the runner does this):

    from ksyn_runtime.bus import open_cell
    with open_cell(load_cell(), log_path="runs/x.mcap") as cell:
        pending = cell.perception.detect("bulb", timeout_s=5.0)
        ...                                  # tick; pending.done() becomes True
        result = pending.result()            # DetectResult, or raises BusError

`ksyn serve KIND --plugin NAME --listen tcp/127.0.0.1:7447` serves one backend in its own process;
`open_cell(cell, connect="tcp/127.0.0.1:7447")` then uses it (see `ksyn_runtime.bus.cell`).
"""

from ksyn_runtime.bus.cell import Cell, create_backend, live_kinds, make_clock, open_cell
from ksyn_runtime.bus.clients import (
    ArmClient,
    HandClient,
    Pending,
    PerceptionClient,
    RemoteError,
    SensorClient,
    SynergyClient,
)
from ksyn_runtime.bus.keys import alive_key, cell_prefix, key
from ksyn_runtime.bus.nodes import Node, NodeStats, serve
from ksyn_runtime.bus.session import acquire_session, make_config, release_session

__all__ = [
    "ArmClient", "Cell", "HandClient", "Node", "NodeStats", "Pending", "PerceptionClient", "RemoteError",
    "SensorClient", "SynergyClient", "acquire_session", "alive_key", "cell_prefix", "create_backend", "key",
    "live_kinds", "make_clock", "make_config", "open_cell", "release_session", "serve",
]
