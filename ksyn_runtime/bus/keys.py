"""Key expressions of the bus: `ksyn/<cell>/<kind>/<topic>` (DESIGN.md §4), built with `KeyExpr.join`.

=====================================  ===========  ============================================
key                                    how          payload (codec bytes)
=====================================  ===========  ============================================
ksyn/<cell>/sensor/cloud               put          Cloud
ksyn/<cell>/perception/detect          queryable    {"label", "timeout_s"} -> DetectResult
ksyn/<cell>/perception/detections      put          DetectResult (every answer, for the log)
ksyn/<cell>/synergy/plan               queryable    {"op": grasp|manipulation, "request"} -> SynergyTrajectory
ksyn/<cell>/synergy/trajectory         put          SynergyTrajectory (every answer, for the log)
ksyn/<cell>/hand/goal                  queryable    HandGoal -> {"ok", "goal_id"} (the ack)
ksyn/<cell>/hand/goal/accepted         put          HandGoal (every accepted goal, for the log)
ksyn/<cell>/hand/command               put          HandCommand
ksyn/<cell>/hand/stop                  put          {} (hold the posture now)
ksyn/<cell>/hand/state                 put          HandState at the hand node's rate (>= 50 Hz)
ksyn/<cell>/hand/clear_error           queryable    {} -> {"ok", "fault"} (clear a driver fault)
ksyn/<cell>/arm/goal                   queryable    ArmGoal -> {"ok", "goal_id"}
ksyn/<cell>/arm/goal/accepted          put          ArmGoal
ksyn/<cell>/arm/stop                   put          {}
ksyn/<cell>/arm/state                  put          ArmState at the arm node's rate
ksyn/<cell>/tree                       put          tree snapshot dict, each tick
ksyn/<cell>/log                        put          {"stamp_s", "level", "node", "message"}
ksyn/<cell>/world/objects              put          a simulated world's truth (the MuJoCo plugin's, for the log)
ksyn/<cell>/<kind>/alive               liveliness   a served backend's presence (`--connect`)
ksyn/<cell>/runner/alive               liveliness   the commanding process (a run, teach): hand and arm stop when it goes
=====================================  ===========  ============================================

Who may use which key under `--security` is the table `ACCESS` of `ksyn_runtime.bus.security`: a
new key must be added there, or an authenticated cell denies it.
"""

from __future__ import annotations

import zenoh

ROOT = "ksyn"


def key(cell: str, *parts: str) -> str:
    """`ksyn/<cell>/<parts...>` as a canonical key expression string."""
    ke = zenoh.KeyExpr(ROOT).join(cell)
    for part in parts:
        ke = ke.join(part)
    return str(ke)


def cell_prefix(cell: str) -> str:
    """Everything under one cell: `ksyn/<cell>/**` (what the recorder subscribes to)."""
    return key(cell, "**")


def commander_key(cell: str) -> str:
    """The liveliness token of the process commanding the cell's hand and arm (a run, `ksyn teach`)."""
    return key(cell, "runner", "alive")


def alive_key(cell: str, kind: str) -> str:
    """The liveliness token a served backend of `kind` declares."""
    return key(cell, kind, "alive")
