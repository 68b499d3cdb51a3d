"""Hands as data: `HandSpec` (published by hand plugins through the `ksyn_hands` hook), the goal
and command checks every hand backend applies (`goals`), and the one goal-following state machine
(`tracker`) the simulated and the real hands share."""

from ksyn_runtime.hands.spec import HandSpec

__all__ = ["HandSpec"]
