"""What each backend kind must provide (`typing.Protocol`s), the contract behind the bus.

A plugin's factory returns an object satisfying one of these. The runtime serves it on the bus
(`ksyn_runtime.bus`); skills never call it directly but talk to a client of the same shape.
Construction never touches hardware; `connect()` does, `disconnect()` makes it safe again.
Every factory is called with the cell's parameters for its kind plus two keyword arguments:
`clock` (a `ksyn_runtime.clock.Clock`) and `cell` (the loaded cell config, a dict).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from ksyn_runtime.messages import (
    ArmGoal,
    ArmState,
    Cloud,
    DetectResult,
    HandCommand,
    HandGoal,
    HandKeypoints,
    HandState,
    SynergyTrajectory,
)


@runtime_checkable
class Backend(Protocol):
    def connect(self) -> None:
        """Open the device or start the simulation (threads start here)."""

    def disconnect(self) -> None:
        """Stop motion safely, stop threads, release the device. Idempotent."""


@runtime_checkable
class SensorBackend(Backend, Protocol):
    def read(self, timeout_s: float = 1.0) -> Cloud | None:
        """The next frame (blocking up to `timeout_s`), or None if none came in time."""


@runtime_checkable
class PerceptionBackend(Backend, Protocol):
    def detect(self, cloud: Cloud, label: str | None = None) -> DetectResult:
        """Run Algorithm 1 on `cloud`; detections best first, filtered by `label` if given."""


@runtime_checkable
class SynergyBackend(Backend, Protocol):
    def plan_grasp(self, request: dict[str, Any]) -> SynergyTrajectory:
        """A grasp plan. `request` keys: `primitive` (e.g. "tripod"), `label`,
        `extent_m` (3,), `centroid_base` (3,), optional `end_point` (synergy values) and
        `duration_s`."""

    def plan_manipulation(self, request: dict[str, Any]) -> SynergyTrajectory:
        """A manipulation plan. `request` keys: `primitive` (e.g. "rotation"),
        `via_points` (list of {"t": s, "e": [..]} in synergy space), `priorities`
        (list of {"joints": [...], "weight": Υ}), `start` (synergy values), `duration_s`."""


#: Default watchdog of every hand, wall seconds: a commander alive but silent this long makes the hand
#: hold. A commander that dies is seen sooner: served hand nodes stop the moment its liveliness token
#: goes (`bus.cell.declare_commander`; `ksyn bench watchdog` times it). Shorter watchdogs (0.12 s,
#: 0.15 s) held live runs on a loaded machine; with a heartbeat on every 20 ms tick
#: (`skills.base.HEARTBEAT_PERIOD_S`) a runner may stall 180 ms.
DEFAULT_WATCHDOG_S = 0.2


@runtime_checkable
class HandBackend(Backend, Protocol):
    """A hand that follows trajectories in its own loop, with a watchdog.

    The watchdog (wall time) holds the current posture when neither `follow`, `command` nor a
    heartbeat arrived for `watchdog_s` (default `DEFAULT_WATCHDOG_S`) while a goal is active or
    the hand moves. Optional: `clear_error() -> str`, clear a driver fault (served on `hand/clear_error`).
    """

    joint_names: tuple[str, ...]

    def follow(self, goal: HandGoal) -> None:
        """Start following `goal` (replaces any active goal); returns at once."""

    def command(self, cmd: HandCommand) -> None:
        """Apply a direct command (position, hold, open, heartbeat); feeds the watchdog."""

    def stop(self) -> None:
        """Hold the current posture now (abort the active goal)."""

    def state(self) -> HandState:
        """The latest feedback."""


@runtime_checkable
class ArmBackend(Backend, Protocol):
    def move(self, goal: ArmGoal) -> None:
        """Start moving to `goal` (replaces any active goal); returns at once."""

    def stop(self) -> None:
        """Stop where the arm is."""

    def state(self) -> ArmState:
        """The latest feedback."""


@runtime_checkable
class TeleopSource(Backend, Protocol):
    """A source of tracked human hand keypoints (`ksyn teach`): a recording, a camera, a glove.

    `finished` is True once a finite source (a file, a video) has nothing more to give.
    """

    finished: bool

    def read(self, timeout_s: float = 1.0) -> HandKeypoints | None:
        """The next frame (blocking up to `timeout_s`, paced at the source's rate), or None if
        none came in time or the hand was not detected in it."""


PROTOCOLS: dict[str, type] = {
    "sensor": SensorBackend,
    "perception": PerceptionBackend,
    "synergy": SynergyBackend,
    "hand": HandBackend,
    "arm": ArmBackend,
    "teleop": TeleopSource,
}
