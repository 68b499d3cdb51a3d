"""The `hand` backend `inspire`: a real (or emulated) RH56 following goals in its own loop.

Each cycle of the loop thread is one full state read (one 90-byte request) and, while a goal or
command is active, one 6-angle ANGLE_SET write, back to back, so the loop runs at the rate the wire
allows (about 60 Hz at 115200 baud). Goal following is the core's `GoalTracker` (the simulated
hand uses the same), so the same task runs on either:

- `follow(goal)`: the goal's joint trajectory is interpolated at the cell clock's current time.
  A multi-sample goal that arrives while digits hold the object is applied to those digits as an
  increment from where they hold (Δq = E Δe about the grasp).
- Stops: each finger stops closing at its force threshold (written to FORCE_SET, so the hand stops
  itself, STATUS 3) or at its current threshold (checked here on CURRENT every cycle; the finger's
  target is frozen where it is). Either latches "contact" for the rest of the goal. A
  `stop_on_contact` goal ends "contact" once some finger stopped on contact and none still closes.
- Watchdog (wall time, or the `watchdog_clock` given): with a goal active or a finger moving, no
  `follow`/`command`/heartbeat for `watchdog_s` makes the hand hold (ANGLE_ACT written as the
  target), goal status "watchdog". A hold, not a latched fault: the next goal or command is accepted.
- Faults: a link error (no reply, bad replies) ends the goal "aborted", tries to write a hold, and
  reports `fault`; the loop then keeps probing the link every `fault_retry_s`. ERROR bits the
  hand reports mark those fingers "fault" and abort an active goal with a hold until they are
  cleared on the hand (`ksyn hand clear`).

Joint positions outside the limits are clamped (logged); forces above 1000 g (9.81 N), the
FORCE_SET maximum, are clamped too.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import fields
from typing import Any

import numpy as np

from ksyn_inspire import protocol as p
from ksyn_inspire.config_inspire import InspireHandConfig
from ksyn_inspire.driver import InspireDriver
from ksyn_inspire.registers import REGISTERS, decode_error
from ksyn_inspire.spec import SPEC
from ksyn_runtime.clock import Clock, WallClock
from ksyn_runtime.errors import HardwareError, UserInputError
from ksyn_runtime.hands.goals import check_command, check_goal
from ksyn_runtime.hands.tracker import GoalTracker, TrackedGoal
from ksyn_runtime.loop import LoopThread
from ksyn_runtime.messages import HandCommand, HandGoal, HandState

log = logging.getLogger("ksyn.inspire.hand")

#: Tolerance for "reached" and "still closing", radians (a vendor unit is 1.2..2.7 mrad).
REACHED_TOL_RAD = 0.02
#: A finger pressing with more than this (N) touches the object (unloaded sensors read up to ~0.3 N).
TOUCH_FORCE_N = 0.5
#: A goal whose fingers still move this long after its last sample is aborted.
SETTLE_TIMEOUT_S = 2.0
_MOVING = (0, 1)
_CONTACT = (3, 5)
_FAULT = (6, 7, 8)
_MAX_FORCE_G = REGISTERS["FORCE_SET"].hi


class InspireHand(TrackedGoal):
    """INSPIRE RH56 hand backend (kind `hand`, name `inspire`).

    Parameters (cell `hand.params`, see `InspireHandConfig`): `port` (required), `hand_id` (1),
    `baudrate` (115200), `timeout_s` (0.05), `retries` (2), `watchdog_s` (0.2),
    `force_limit_n` (default per-finger force threshold, 8 N), `current_limit_a` (default software
    current threshold, 1 A), `contact_current_a` (that of a stop_on_contact goal, 0.288 A),
    `speed` (1.0), `idle_period_s` (0.02), `fault_retry_s` (0.1), `protocol` ("rh56", or
    "modbus" for Modbus RTU). `clock` and `cell` come from the runtime; `watchdog_clock` (a
    function returning seconds, default `time.monotonic`) is for tests.
    """

    spec = SPEC
    joint_names = SPEC.joint_names
    config_class = InspireHandConfig

    def __init__(self, *, clock: Clock | None = None, cell: dict | None = None, driver: Any = None,
                 watchdog_clock: Callable[[], float] = time.monotonic, **params: Any) -> None:
        known = {f.name for f in fields(InspireHandConfig)}
        unknown = sorted(set(params) - known)
        if unknown:
            raise UserInputError(f"hand inspire: unknown parameter(s) {', '.join(unknown)}; known: "
                                 f"{', '.join(sorted(known))}")
        if "port" not in params:
            raise UserInputError("hand inspire: parameter 'port' is required, e.g. --set hand.port=/dev/ttyUSB0 "
                                 "(or the PTY path printed by 'ksyn hand emulate')")
        try:
            self.config = InspireHandConfig(**params)
        except (TypeError, ValueError) as exc:
            raise UserInputError(f"hand inspire: {exc}") from None
        self.clock: Clock = clock or WallClock()
        if driver is None and self.config.protocol == "modbus":
            from ksyn_inspire.modbus import ModbusRtuDriver

            c = self.config
            driver = ModbusRtuDriver(c.port, c.hand_id, c.baudrate, c.timeout_s, c.retries)
        self.driver = driver or InspireDriver.from_config(self.config)
        self._lock = threading.Lock()
        self._loop = LoopThread(self._run, f"ksyn-inspire-hand {self.config.port}")
        n = SPEC.n_joints
        self.tracker = GoalTracker(SPEC, watchdog_s=self.config.watchdog_s, watchdog_clock=watchdog_clock)
        self._fb: p.Feedback | None = None
        self._stamp = 0.0
        self.position = SPEC.open_posture_rad.copy()
        self.previous = self.position.copy()
        self.reference = SPEC.open_posture_rad.copy()
        self.force = np.zeros(n)
        self.current = np.zeros(n)
        self.status = [255] * n
        self.error = [0] * n
        self.stopped = np.zeros(n, bool)
        self.commanded = False
        #: What the loop writes: "goal" / "command" (ANGLE_SET every cycle), "hold" (once), None.
        self.drive: str | None = None
        self.writes_since_command = 0   # ANGLE_SET writes since the current goal/command began
        self.force_limit = np.full(n, self.config.force_limit_n)
        self.current_limit = np.full(n, self.config.current_limit_a)
        self.fault = ""                 # the driver's own fault (link, hand errors), not the watchdog's
        self.link_down = False          # the last cycle failed on the link (every finger "fault")
        self._pending: dict[str, list[int]] = {}
        self._written: dict[str, list[int]] = {}
        self.cycles = 0

    # -- life cycle ---------------------------------------------------------------------------
    def connect(self) -> None:
        """Open the port, check the hand answers, set speed and force threshold, start the loop."""
        if self._loop.started:
            return
        self.driver.connect()
        try:
            fb = self.driver.read_state()
            self._set_register("SPEED_SET", [round(self.config.speed * 1000)] * SPEC.n_joints)
            self._set_register("FORCE_SET", self._force_grams(self.force_limit))
            self._flush_registers()
        except HardwareError:
            self.driver.disconnect()
            raise
        with self._lock:
            self._absorb(fb, self.clock.now())
            self.reference = self.position.copy()
            self.tracker.feed()
        self._loop.start()

    def disconnect(self) -> None:
        """Hold the posture, stop the loop and release the port. Idempotent."""
        if self._loop.stop():
            with self._lock:
                self._hold("aborted")
                hold = p.angle_from_rad(self.reference).tolist()
            try:
                self.driver.set_angles(hold)
            except HardwareError as exc:
                log.warning("hand inspire: could not write the hold posture on disconnect: %s", exc)
        self.driver.disconnect()

    # -- HandBackend --------------------------------------------------------------------------
    def follow(self, goal: HandGoal) -> None:
        """Start following `goal` now (replaces any active goal)."""
        g = check_goal(goal, SPEC)
        n = SPEC.n_joints
        with self._lock:
            holding = self.stopped | np.isin(self.status, _CONTACT) | (self.force > TOUCH_FORCE_N)
            self.tracker.start(g, self.clock.now(), self.position, holding)
            self.force_limit = np.full(n, self.config.force_limit_n) if g.force_limit_n is None else g.force_limit_n
            current_limit = g.current_limit_a
            if current_limit is None:
                current_limit = np.full(n, self.config.contact_current_a if g.stop_on_contact
                                        else self.config.current_limit_a)
            self.current_limit = current_limit
            self._set_register("FORCE_SET", self._force_grams(self.force_limit))
            self._set_register("SPEED_SET", [round(self.config.speed * 1000)] * n)
            self._start_motion("goal")

    def command(self, cmd: HandCommand) -> None:
        """Position, hold, open or heartbeat; every command feeds the watchdog."""
        if cmd.mode == "heartbeat":
            with self._lock:
                self.tracker.feed()
            return
        target = check_command(cmd, SPEC)
        speed = float(cmd.speed)
        n = SPEC.n_joints
        with self._lock:
            self._end_goal("aborted")
            if cmd.mode == "hold":
                target = self.position.copy()
            elif cmd.mode == "open":
                target = SPEC.open_posture_rad.copy()
            self.reference = target
            self.force_limit = np.full(n, self.config.force_limit_n)
            self.current_limit = np.full(n, self.config.current_limit_a)
            self._set_register("FORCE_SET", self._force_grams(self.force_limit))
            self._set_register("SPEED_SET", [round(min(speed, 1.0) * 1000)] * n)
            if cmd.mode == "hold":
                self.drive = "hold"
                self.tracker.accept()
            else:
                self._start_motion("command")

    def stop(self) -> None:
        """Hold the current posture now (abort the active goal)."""
        with self._lock:
            self._hold("aborted")

    def clear_error(self) -> str:
        """CLEAR_ERROR on the hand, then the fault the next reads still report ("" when none).

        Over-temperature stays until the hand has cooled (the hand's own rule).
        """
        self.driver.clear_error()          # the port lock serialises it with the control loop
        with self._lock:
            self.fault = ""
            cycles = self.cycles
        deadline = time.monotonic() + 0.5
        while self.cycles < cycles + 2 and time.monotonic() < deadline:    # two fresh reads
            time.sleep(0.005)
        with self._lock:
            return self.fault

    def state(self) -> HandState:
        """The latest feedback (stamped with the cell clock at its read)."""
        with self._lock:
            return HandState(stamp_s=self._stamp, joint_names=SPEC.joint_names, position_rad=self.position.copy(),
                             target_rad=self.reference.copy(), force_n=self.force.copy(),
                             current_a=self.current.copy(), finger_status=self._finger_status(),
                             goal_id=self.tracker.goal_id, goal_status=self.tracker.status,
                             grip_force_n=self._grip_force(), synergy=self.tracker.synergy(self.clock.now()),
                             fault=self.fault or self.tracker.watchdog_fault)

    # -- the loop -----------------------------------------------------------------------------
    def _run(self) -> None:
        while self._loop.running.is_set():
            try:
                idle = self._cycle()
            except HardwareError as exc:
                self._link_fault(exc)
                time.sleep(self.config.fault_retry_s)
                continue
            except Exception as exc:  # a bug must not leave the hand moving unsupervised
                log.exception("hand inspire: control loop error")
                self._link_fault(exc, what="internal error")
                time.sleep(self.config.fault_retry_s)
                continue
            self.cycles += 1
            if idle:
                time.sleep(self.config.idle_period_s)

    def _cycle(self) -> bool:
        """One state read and, while driving, one ANGLE_SET write; True when nothing was written."""
        fb = self.driver.read_state()
        with self._lock:
            self.link_down = False
            self._absorb(fb, self.clock.now())
            self._control()
            angles = p.angle_from_rad(self.reference).tolist() if self.drive else None
            if angles is not None:
                self.writes_since_command += 1
            if self.drive == "hold":
                self.drive = None
        self._flush_registers()
        if angles is not None:
            self.driver.set_angles(angles)
        return angles is None

    def _absorb(self, fb: p.Feedback, now: float) -> None:
        """Take one feedback block into SI units."""
        self._fb = fb
        self._stamp = now
        self.previous = self.position
        self.position = p.rad_from_angle(fb.angle)
        self.force = np.maximum(p.newtons_from_grams(fb.force), 0.0)   # unloaded sensors read slightly < 0
        self.current = p.amperes_from_ma(fb.current)
        self.status = list(fb.status)
        self.error = list(fb.error)

    def _control(self) -> None:
        """One control step: contact stops, goal reference, goal end, hand faults, watchdog."""
        fresh = self.writes_since_command >= 1          # this read already reflects our command
        if any(self.error):
            text = "; ".join(f"{SPEC.joint_names[i]}: {', '.join(decode_error(e))}"
                             for i, e in enumerate(self.error) if e)
            if self.fault != f"hand reports {text}":
                log.warning("hand inspire: hand reports %s", text)
            self.fault = f"hand reports {text}"
            if self.drive in ("goal", "command"):
                self._hold("aborted")
            return
        if self.drive in ("goal", "command") and fresh:
            # closing: still short of a closer target, or closed further since the last read (a finger
            # tracking a slowly moving reference sits at it whenever it is read)
            closing = (self.reference < self.position - REACHED_TOL_RAD) | (self.position < self.previous)
            by_hand = np.isin(self.status, _CONTACT)
            by_current = (self.current >= self.current_limit) & closing & SPEC.closing_mask
            newly = (by_hand | by_current) & ~self.stopped
            if np.any(newly):
                self.stopped |= newly
                self.reference = np.where(newly, self.position, self.reference)
        now = self.clock.now()
        if self.tracker.active:
            self.reference = np.where(self.stopped, self.reference, self.tracker.reference(now))
            if fresh:
                self._update_goal(now)
        elif self.drive == "command" and fresh and not any(s in _MOVING for s in self.status):
            self.drive = None                                # the command has arrived: stop writing
        moving = self.drive in ("goal", "command") or any(s in _MOVING for s in self.status)
        if self.tracker.watchdog(moving):
            self._hold("watchdog")

    def _update_goal(self, now: float) -> None:
        closing = (~self.stopped) & (self.reference < self.position - REACHED_TOL_RAD)
        arrived = np.isin(self.status, (2,) + _CONTACT)     # the hand's own "done" (may stop short)
        still = ~np.isin(self.status, _MOVING)
        reached = arrived | (still & (np.abs(self.reference - self.position) <= REACHED_TOL_RAD))
        status = self.tracker.outcome(now, self.stopped, closing, reached, settle_s=SETTLE_TIMEOUT_S)
        if status == "aborted":
            late = [SPEC.joint_names[i] for i in np.nonzero(~(reached | self.stopped))[0]]
            self._hold("aborted", fault=f"{', '.join(late)} still moving {SETTLE_TIMEOUT_S:g} s after the goal's end")
        elif status is not None:
            self._finish(status)

    # -- helpers ------------------------------------------------------------------------------
    def _start_motion(self, drive: str) -> None:
        self.stopped[:] = False
        self.commanded = True
        self.drive = drive
        self.writes_since_command = 0
        self.fault = ""
        self.tracker.accept()

    def _finish(self, status: str) -> None:
        """End the goal where it is: the last reference (contact stops included) is written once more."""
        self._end_goal(status)
        self.drive = "hold"

    def _hold(self, status: str, fault: str = "") -> None:
        """Freeze the target at the measured posture (written once, next cycle) and end the goal."""
        self.reference = self.position.copy()
        self._end_goal(status)
        self.drive = "hold"
        if fault:
            self.fault = fault

    def _end_goal(self, status: str) -> None:
        self.tracker.end(status, self.clock.now())

    def _link_fault(self, exc: Exception, what: str = "link") -> None:
        """Abort, report `fault` (kept until the next goal or command) and try to write a hold."""
        with self._lock:
            first = not self.link_down
            self.link_down = True
            self.fault = f"link: {exc}" if what == "link" else f"{what}: {type(exc).__name__}: {exc}"
            self._end_goal("aborted")
            self.reference = self.position.copy()
            self.drive = None
            hold = p.angle_from_rad(self.reference).tolist()
        if first:
            log.error("hand inspire: %s; holding", exc)
            try:
                self.driver.set_angles(hold)
            except HardwareError:
                pass

    def _set_register(self, name: str, values: list[int]) -> None:
        """Queue a register write for the loop (skipped when the hand already holds these values)."""
        if self._written.get(name) != values:
            self._pending[name] = values

    def _flush_registers(self) -> None:
        with self._lock:
            pending, self._pending = self._pending, {}
        for name, values in pending.items():
            self.driver.write_register(name, values)
            self._written[name] = values

    @staticmethod
    def _force_grams(force_n: np.ndarray) -> list[int]:
        return np.clip(p.grams_from_newtons(force_n), 1, _MAX_FORCE_G).astype(int).tolist()

    def _finger_status(self) -> list[str]:
        out = []
        for i in range(SPEC.n_joints):
            s = self.status[i]
            if self.error[i] or s in _FAULT or self.link_down:
                out.append("fault")
            elif self.stopped[i] or (self.commanded and s in _CONTACT) or (
                    self.force[i] > TOUCH_FORCE_N and s not in _MOVING):
                out.append("contact")
            elif s in _MOVING:
                out.append("moving")
            elif s == 2:
                out.append("reached")
            else:
                out.append("idle")
        return out

    def _grip_force(self) -> float:
        """Mean normal force of the closing digits touching the object (0 with no contact)."""
        contact = (self.force > TOUCH_FORCE_N) & SPEC.closing_mask
        return float(self.force[contact].mean()) if np.any(contact) else 0.0
