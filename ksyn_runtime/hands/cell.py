"""Which hand spec a cell uses (the cell's `hand` section, the hand backend's declared spec)."""

from __future__ import annotations

from typing import Any


def cell_hand_name(cell: Any, registry: Any = None) -> str:
    """The name of the hand spec a cell uses.

    `hand.params.spec` when the cell gives it (`hand: {plugin: sim, params: {spec: NAME}}`), else
    the `hand_spec` the hand backend declares (`BackendSpec.hand_spec`: the simulated hand's
    default, a vendor driver's own hand), else the hand plugin's own name. `cell` is a
    `CellConfig` or the dict every backend factory receives; `registry` defaults to the
    process-wide one.
    """
    if hasattr(cell, "backends"):
        b = cell.backends.get("hand")
        plugin, params = (b.plugin, b.params) if b is not None else ("", {})
    else:
        section = (cell or {}).get("hand") or {}
        plugin, params = section.get("plugin", ""), section.get("params") or {}
    name = params.get("spec")
    if name is None and isinstance(plugin, str) and plugin:
        if registry is None:
            from ksyn_runtime.registry import default_registry

            registry = default_registry()
        found = registry.backends().get(("hand", plugin))
        name = (found[0].hand_spec if found is not None else "") or plugin
    if not isinstance(name, str) or not name:
        raise ValueError(f"the cell names no hand (hand.plugin / hand.params.spec), got {name!r}")
    return name
