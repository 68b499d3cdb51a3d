"""The simulated hand: any published `HandSpec`, first-order actuators, a compliant contact model, a watchdog.

`HandSim` is the deterministic model, stepped explicitly (`advance`); `SimHand` runs it in its
own thread against a `Clock` (a `SimClock` may run faster than real time) and is the `hand`
backend `sim`. Joint order, limits, speeds, closing directions, grasp fingers, compliance and the
current model are the spec's: the cell names it with `hand: {plugin: sim, params: {spec: NAME}}`
(default `inspire`), looked up among the hands plugins publish (`ksyn_hands`). Goal following
(interpolation, goal end, watchdog, synergy echo) is the core's `GoalTracker`.

Actuators. Each joint's actuator follows its reference r(t) as a first-order lag with time
constant `spec.actuator_tau_s` (INSPIRE: 0.03 s), rate-limited to `spec.max_speed_rad_s` × speed. The lag
is integrated exactly (a ← r + (a − r)·exp(−dt/τ)) in fixed substeps of `step_s` (1 ms of sim
time), so the model is stable and identical at any clock rate.

Contact (the paper's soft synergies, Eq. 4). The goal's `object_label` places a virtual object
centred between the digits, fixed in the hand: the object table (`ksyn_runtime.objects`) is the
simulated world's truth, so it gives the grasp width (`grasp_width_m`), the grasp type (hence the
engaged digits) and the stiffness. Only for a label the table does not know does the perceived
`object_extent_m` give the width (the median side of the box), with all closing digits engaged. A
goal naming no object keeps the one held. An engaged digit touches the object at the contact
closure of `spec.contact_closure`. When the actuator closes a further Δq_ref beyond contact,
the commanded motion splits into joint deflection C_h Δτ and object indentation, and the fingertip
normal force is f = K Δq_ref with K = 1 / (C_h J + 1 / (k J)) (series compliance of joint and
object through the contact lever J, from `ksyn_runtime.synergy.compliance.internal_force_map`).
The digit's joint angle (the reported position) stops at contact plus the indentation's share. Motor current is `spec.current_from_force` (free
current while the actuator moves plus a current per newton). Each digit is an independent spring
against the fixed object: the grasp's equilibrium (the G⁺ω term) is not resolved.

`grip_force_n` in `HandState` is the mean fingertip normal force over the grasp's engaged digits
(a digit that lost contact counts as 0, so the value is continuous; 0 with no contact at all).

Stops. While closing, a digit stops (reference frozen where the threshold is crossed, status
"contact") when its current reaches `current_limit_a` or its force `force_limit_n` (the goal's,
else the defaults below). Defaults: a goal with `stop_on_contact` stops at
`spec.grasp_current_threshold_a` (the current of a moving digit pressing with the paper's
2.38 N); any other goal or command only at the safety force `safety_force_n` (8 N). A
`stop_on_contact` goal ends with status "contact" once some digit stopped on contact and no other
digit is still closing towards its reference. When its trajectory ends before an engaged digit has
touched, that digit keeps closing at `squeeze_speed` (0.2 of full speed) until it stops on contact or
reaches its limit (the INSPIRE's way of grasping: close against a force threshold), so the grasp force
does not depend on how far past contact the plan reaches.

Manipulation about a grasp (Δq = E Δe). A goal that arrives while digits hold the object is applied
to those digits as an increment from where they hold: r_i(t) = a_i + θ_i(t) − θ_i(0). A
manipulation plan (θ = E e + θ0 from the grasp's synergy values on) thus presses each holding digit
by E Δe beyond the posture its current threshold stopped it at, which is the soft-synergy model's
Δq = E Δe about the established grasp; free digits follow θ(t) as it is. A one-sample goal is a point
target and always absolute. `open` and `position` commands are absolute.

Limits. Goal and command positions outside the joint limits are clamped (a warning names the joints
and values); NaN/inf or wrong shapes are rejected with ValueError. Speeds are capped at 1.

Watchdog (wall time, `time.monotonic`, or the `watchdog_clock` given): with a goal active or a
joint moving, if no `follow`, `command` or heartbeat arrived for `watchdog_s` (0.2 s), the hand
holds its posture and the goal ends with status "watchdog"; the next goal or command is accepted.

Calibration (what was tuned to match the paper, Sec. IV): the paper gives neither stiffnesses nor
compliances. The grasp force 2.38 N is the threshold setting (`spec.grasp_force_n`), as in the
paper ("conditioned by the threshold on the robot hand motors' current"). The rises during
manipulation come out of Eq. 4 above, and their size depends on the synergy matrix E (through E Δe),
on C_h (`spec.compliance_rad_per_nm`) and on the contact stiffness of each object. The object
table's generic stiffnesses (lemon softer than the bulb) cannot give the paper's ordering (bulb rises
least, spray most, lemon in between, for nearly equal Δe of bulb and lemon), so the effective contact
stiffness of the three task objects was fitted, on the trained synergy matrix, with
`ksyn_sim.hand_calibration` (`python -m ksyn_sim.hand_calibration` prints the fit) and is stored in
`TASK_CONTACT_STIFFNESS_N_PER_M`: bulb 482, lemon 1194, spray 1143 N/m (table: 2000, 400, 1000),
with C_h = 0.5 rad/(N·m) chosen. Every other object uses its table stiffness. The fit assumes the
synergy matrix oriented so that increasing e closes the hand (`spec.closing_oriented`), as the
paper's via-points press harder as e grows; with an opening-oriented E the same via-points open the
grasp and the force falls.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ksyn_runtime.backends import DEFAULT_WATCHDOG_S
from ksyn_runtime.clock import Clock, WallClock
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hands.goals import check_command, check_goal
from ksyn_runtime.hands.spec import HandSpec
from ksyn_runtime.hands.tracker import GoalTracker, TrackedGoal
from ksyn_runtime.loop import LoopThread
from ksyn_runtime.messages import HandCommand, HandGoal, HandState
from ksyn_runtime.objects import OBJECTS

log = logging.getLogger("ksyn.sim.hand")

#: The hand spec a sim hand simulates when the cell names none.
DEFAULT_SPEC = "inspire"
#: Effective contact stiffness of the paper's task objects, N/m, fitted so that Eq. 4 on the trained
#: synergy matrix reproduces the paper's force rises (see the module docstring). Others: the table's.
TASK_CONTACT_STIFFNESS_N_PER_M: dict[str, float] = {"bulb": 482.0, "lemon": 1193.5, "spray": 1142.9}
#: Stiffness of an object whose label is not in the table, N/m.
DEFAULT_STIFFNESS_N_PER_M = 1000.0
#: Tolerance for "reached" and for "still closing", radians.
REACHED_TOL_RAD = 0.01
#: Actuator speed below which a joint counts as still, rad/s.
MOVING_EPS_RAD_S = 1e-3
#: An actuator this close to its reference lands on it (ends the exponential tail), radians.
SNAP_RAD = 1e-6
#: Most substeps integrated while holding the lock once (see `SimHand._catch_up`).
MAX_CATCH_UP_STEPS = 500


def resolve_spec(spec: str | HandSpec) -> HandSpec:
    """A `HandSpec` given by itself or by the name a plugin publishes it under."""
    if isinstance(spec, HandSpec):
        return spec
    if not isinstance(spec, str):
        raise UserInputError(f"hand sim: spec must be the name of a published hand, got {spec!r}")
    from ksyn_runtime.registry import default_registry

    return default_registry().hand_spec(spec)


@dataclass
class ContactObject:
    """The virtual object between the digits: which digits touch it, where, and how stiff it is."""

    label: str
    width_m: float
    stiffness_n_per_m: float
    engaged: np.ndarray             # (n,) bool
    contact_theta: np.ndarray       # (n,) rad, joint angle at which each engaged digit touches

    @classmethod
    def from_goal(cls, label: str, extent_m: np.ndarray | None, spec: HandSpec) -> ContactObject | None:
        """The object of a goal, or None when the goal names none."""
        model = OBJECTS.get(label) if label else None
        width = None
        if extent_m is not None:
            extent = np.asarray(extent_m, dtype=float).ravel()
            if extent.size != 3 or not np.all(np.isfinite(extent)) or np.any(extent < 0):
                raise ValueError(f"object_extent_m must be 3 finite sizes ≥ 0 (m), got {extent_m!r}")
            width = float(np.median(extent))
        if model is not None:
            width = model.grasp_width_m
        if width is None:
            return None
        grasp = model.grasp if model is not None and model.grasp in spec.grasp_fingers else None
        stiffness = TASK_CONTACT_STIFFNESS_N_PER_M.get(
            label, model.stiffness_n_per_m if model is not None else DEFAULT_STIFFNESS_N_PER_M)
        engaged = spec.engaged_mask(grasp) if grasp is not None else spec.closing_mask.copy()
        return cls(label=label, width_m=width, stiffness_n_per_m=float(stiffness), engaged=engaged,
                   contact_theta=spec.from_closure(spec.contact_closure(width)))

    def gain_n_per_rad(self, compliance: np.ndarray, spec: HandSpec) -> np.ndarray:
        """Fingertip force per radian of closure beyond contact, per digit (0 for unengaged ones).

        Eq. 4 through `ksyn_runtime.synergy.compliance.internal_force_map` with Ê = I (so ξ maps a
        joint reference motion to contact forces), the contact Jacobian J = diag(lever) of the
        engaged digits, C_h and the object's contact stiffness, and G = 0: the object is held
        fixed between the digits, so every contact force counts (no G⁺ω balance).
        """
        from ksyn_runtime.synergy.compliance import internal_force_map

        idx = np.flatnonzero(self.engaged)
        out = np.zeros(spec.n_joints)
        if idx.size == 0:
            return out
        lever = spec.lever_m(self.contact_theta)[idx]
        xi = internal_force_map(np.zeros((1, idx.size)), np.diag(lever), np.eye(idx.size),
                                np.asarray(compliance, float)[idx], self.stiffness_n_per_m)
        out[idx] = np.diag(xi)
        return out


class HandSim(TrackedGoal):
    """The deterministic hand model, stepped by `advance`; not thread-safe (`SimHand` locks it).

    Args:
        spec: the hand simulated (a `HandSpec`, or the name of a published one).
        step_s: integration substep, seconds of sim time.
        tau_s: actuator time constant, seconds; default the spec's.
        safety_force_n: force at which any digit stops pressing further, N.
        squeeze_speed: speed (share of the maximum) at which a `stop_on_contact` goal keeps closing
            the engaged digits that have not touched when its trajectory ends.
        compliance_rad_per_nm: joint compliance C_h (n,), rad/(N·m); default the spec's.
        force_noise_n: standard deviation of the force sensor noise, N (0 = none).
        seed: seed of the noise generator.
        watchdog_s, watchdog_clock: the goal tracker's watchdog (`SimHand` checks it).
    """

    def __init__(self, *, spec: str | HandSpec = DEFAULT_SPEC, step_s: float = 0.001, tau_s: float | None = None,
                 safety_force_n: float = 8.0, squeeze_speed: float = 0.2, compliance_rad_per_nm: Any = None,
                 force_noise_n: float = 0.0, seed: int = 0, watchdog_s: float = DEFAULT_WATCHDOG_S,
                 watchdog_clock: Callable[[], float] = time.monotonic) -> None:
        self.spec = spec = resolve_spec(spec)
        tau_s = spec.actuator_tau_s if tau_s is None else tau_s
        for name, value in (("step_s", step_s), ("tau_s", tau_s), ("safety_force_n", safety_force_n),
                            ("squeeze_speed", squeeze_speed)):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"hand sim: {name} must be a number > 0, got {value!r}")
        if not (isinstance(force_noise_n, int | float) and force_noise_n >= 0):
            raise ValueError(f"hand sim: force_noise_n must be ≥ 0, got {force_noise_n!r}")
        n = spec.n_joints
        self.n = n
        self.direction = spec.closure_direction            # +1/-1: the sign of dθ that closes
        self.step_s = float(step_s)
        self.decay = math.exp(-self.step_s / float(tau_s))
        self.safety_force_n = float(safety_force_n)
        self.squeeze_speed = min(float(squeeze_speed), 1.0)
        self.compliance = (np.array(spec.compliance_rad_per_nm) if compliance_rad_per_nm is None
                           else np.asarray(compliance_rad_per_nm, float).reshape(n))
        self.force_noise_n = float(force_noise_n)
        self.rng = np.random.default_rng(seed)
        self.tracker = GoalTracker(spec, watchdog_s=watchdog_s, watchdog_clock=watchdog_clock)
        self.t = 0.0
        self.actuator = spec.open_posture_rad.copy()
        self.reference = spec.open_posture_rad.copy()
        self.velocity = np.zeros(n)
        self.force = np.zeros(n)
        self.stopped = np.zeros(n, bool)      # stopped on contact in this goal/command
        self.commanded = False
        self.object: ContactObject | None = None
        self.gain = np.zeros(n)
        self.force_limit = np.full(n, self.safety_force_n)
        self.current_limit = np.full(n, np.inf)
        self.stop_on_contact = False
        self._set_speed(1.0)

    @property
    def fault(self) -> str:
        return self.tracker.watchdog_fault

    # ---- inputs ---------------------------------------------------------------------------------
    def follow(self, goal: HandGoal) -> None:
        """Start following `goal` now (sim time `self.t`); see the module docstring."""
        g = check_goal(goal, self.spec)
        obj = ContactObject.from_goal(goal.object_label, goal.object_extent_m, self.spec)
        if obj is not None:
            self._set_object(obj)
        holding = self.stopped | (self.force > 0)
        self.tracker.start(g, self.t, self.actuator, holding)
        self.stop_on_contact = g.stop_on_contact
        force_limit = g.force_limit_n if g.force_limit_n is not None else np.full(self.n, self.safety_force_n)
        current_limit = g.current_limit_a
        if current_limit is None:
            current_limit = (self.spec.grasp_current_threshold_a.copy() if g.stop_on_contact
                             else np.full(self.n, np.inf))
        self.force_limit = np.minimum(force_limit, self.safety_force_n)
        self.current_limit = current_limit
        self.stopped[:] = False
        self._set_speed(1.0)
        self.commanded = True

    def command(self, cmd: HandCommand) -> None:
        """Apply a direct command: position, hold, open or heartbeat (a heartbeat changes nothing)."""
        target = check_command(cmd, self.spec)
        if cmd.mode == "heartbeat":
            self.tracker.feed()
            return
        speed = float(cmd.speed)
        if cmd.mode == "open":
            target = self.spec.open_posture_rad.copy()
            self.object, self.gain = None, np.zeros(self.n)     # released: nothing between the digits
            self.force = np.zeros(self.n)
        elif cmd.mode == "hold":
            target = self.actuator.copy()
        self.tracker.end("aborted", self.t)
        self.tracker.accept()
        self.reference = target
        self.force_limit = np.full(self.n, self.safety_force_n)
        self.current_limit = np.full(self.n, np.inf)
        self._set_speed(min(speed, 1.0))
        self.stop_on_contact = False
        self.stopped[:] = False
        self.commanded = True

    def hold(self, status: str = "aborted") -> None:
        """Freeze the reference at the actuators' positions and end the goal with `status`."""
        self.reference = self.actuator.copy()
        self.tracker.end(status, self.t)

    def check_watchdog(self) -> bool:
        """Hold (goal status "watchdog") when the watchdog expired; True when it did."""
        if self.tracker.watchdog(self.moving()):
            self.hold("watchdog")
            return True
        return False

    # ---- simulation -----------------------------------------------------------------------------
    def advance(self, duration_s: float) -> None:
        """Integrate `duration_s` of sim time in whole substeps (a remainder waits for the next call)."""
        n = int((duration_s + 1e-12) / self.step_s)
        for k in range(n):
            if self.idle():
                # Nothing changes until the next input: skip the remaining substeps at once.
                self.t += (n - k) * self.step_s
                self.velocity[:] = 0.0
                return
            self._step()

    def idle(self) -> bool:
        """True when no goal is active and every actuator sits on its reference."""
        return not self.tracker.active and bool(np.all(self.actuator == self.reference))

    def advance_to(self, t_s: float) -> None:
        """Integrate up to sim time `t_s` (in whole substeps)."""
        if t_s > self.t:
            self.advance(t_s - self.t)

    def _step(self) -> None:
        dt = self.step_s
        self.t += dt
        active = self.tracker.active
        if active:
            ref = self._goal_reference()
            self.reference = np.where(self.stopped, self.reference, ref) if self.stopped.any() else ref
        prev = self.actuator
        ref = self.reference
        nxt = ref + (prev - ref) * self.decay
        max_step = self.max_step
        nxt = prev + np.minimum(np.maximum(nxt - prev, -max_step), max_step)
        snap = np.abs(nxt - ref) < SNAP_RAD
        if snap.any():
            nxt = np.where(snap, ref, nxt)
        self.actuator, self.velocity = nxt, (nxt - prev) / dt
        if self.object is not None:
            self._contact(prev)
        if active:
            self._update_goal()

    def _goal_reference(self) -> np.ndarray:
        tracker = self.tracker
        goal = tracker.goal
        assert goal is not None
        extra = None
        past = tracker.tau(self.t) - goal.duration_s
        if self.stop_on_contact and self.object is not None and (past >= 0 or goal.t_s.size == 1):
            # Close until contact: engaged digits that have not stopped go on closing.
            more = self.object.engaged & ~self.stopped
            extra = np.where(more, self.direction * self.squeeze_speed * self.spec.max_speed_rad_s * past, 0.0)
        return tracker.reference(self.t, extra)

    def _contact(self, prev: np.ndarray) -> None:
        """Forces from the actuators' closure beyond contact; stop digits that cross their limits.

        `gain` is zero for unengaged digits, so they never press. A closing digit is moving, so
        its current limit means a force of (limit − free current) / current per newton: `f_stop`.
        """
        obj = self.object
        assert obj is not None
        d = self.direction
        force = self.gain * np.maximum(d * (self.actuator - obj.contact_theta), 0.0)
        over = (d * (self.actuator - prev) > 0) & (force >= self.f_stop) & (self.gain > 0)
        if over.any():
            # Place the stopped actuator exactly where its limit is crossed, so the stop force does
            # not depend on the step size.
            at = obj.contact_theta + d * self.f_stop / np.where(self.gain > 0, self.gain, 1.0)
            stop_at = np.clip(at, np.minimum(self.actuator, prev), np.maximum(self.actuator, prev))
            self.actuator = np.where(over, stop_at, self.actuator)
            self.reference = np.where(over, self.actuator, self.reference)
            self.velocity = np.where(over, 0.0, self.velocity)
            self.stopped |= over
            force = self.gain * np.maximum(d * (self.actuator - obj.contact_theta), 0.0)
        self.force = force

    def _update_goal(self) -> None:
        stopped = self.stopped
        d = self.direction
        closing = ~stopped & (d * (self.reference - self.actuator) > REACHED_TOL_RAD)
        if self.stop_on_contact and self.object is not None:
            # engaged digits that have not touched yet will keep closing (close until contact)
            closing |= self.object.engaged & ~stopped & (d * (self.spec.closed_limit_rad - self.actuator)
                                                         > REACHED_TOL_RAD)
        reached = ~closing & (np.abs(self.reference - self.actuator) <= REACHED_TOL_RAD)
        status = self.tracker.outcome(self.t, stopped, closing, reached)
        if status is not None:
            self.tracker.end(status, self.t)

    # ---- output ---------------------------------------------------------------------------------
    def moving(self) -> bool:
        return bool(np.any(np.abs(self.velocity) > MOVING_EPS_RAD_S))

    def state(self, stamp_s: float | None = None) -> HandState:
        """The feedback at the current sim time (or stamped `stamp_s`)."""
        force = self.force.copy()
        if self.force_noise_n > 0:
            force = np.where(force > 0, np.maximum(force + self.rng.normal(0, self.force_noise_n, force.shape), 0), 0.0)
        moving = np.abs(self.velocity) > MOVING_EPS_RAD_S
        current = self.spec.current_from_force(force, moving)
        position = self.actuator.copy()
        if self.object is not None:
            # The joint stops at contact plus the object's share of the indentation: δ = f / k, Δq = δ / J.
            lever = self.spec.lever_m(self.object.contact_theta)
            share = np.where(lever > 0, force / (self.object.stiffness_n_per_m * np.maximum(lever, 1e-9)), 0.0)
            blocked = force > 0
            position = np.where(blocked, self.object.contact_theta + self.direction * share, position)
        status = []
        for i in range(self.n):
            if not self.commanded:
                status.append("idle")
            elif self.stopped[i] or (force[i] > 0 and not moving[i]):
                status.append("contact")
            elif moving[i]:
                status.append("moving")
            else:
                status.append("reached")
        grip = 0.0
        if self.object is not None and self.object.engaged.any() and (force > 0).any():
            grip = float(force[self.object.engaged].mean())
        return HandState(stamp_s=self.t if stamp_s is None else stamp_s, joint_names=self.spec.joint_names,
                         position_rad=position, target_rad=self.reference.copy(), force_n=force, current_a=current,
                         finger_status=status, goal_id=self.tracker.goal_id, goal_status=self.tracker.status,
                         grip_force_n=grip, synergy=self.tracker.synergy(self.t), fault=self.fault)

    # ---- helpers --------------------------------------------------------------------------------
    def _set_speed(self, speed: float) -> None:
        """Set the speed share and the limits derived per step (max travel, stop force)."""
        self.speed = speed
        self.max_step = self.spec.max_speed_rad_s * speed * self.step_s
        self.f_stop = np.minimum(self.force_limit, self.spec.force_from_current(self.current_limit, True))

    def _set_object(self, obj: ContactObject) -> None:
        self.object = obj
        self.gain = obj.gain_n_per_rad(self.compliance, self.spec)


class SimHand:
    """The `hand` backend `sim`: a `HandSim` stepped in its own thread on the cell's clock.

    Parameters (cell `hand.params`): `spec` (the published hand to simulate, default
    `inspire`), `watchdog_s` (0.2, wall seconds), `step_s` (0.001, sim seconds per substep),
    `tau_s`, `safety_force_n`, `squeeze_speed`, `force_noise_n` (0), `seed` (0),
    `compliance_rad_per_nm`, `poll_s` (0.002, wall seconds between the thread's wake-ups).
    `watchdog_clock` (a function returning seconds, default `time.monotonic`) is for tests.
    """

    def __init__(self, *, clock: Clock | None = None, cell: dict | None = None, watchdog_s: float = DEFAULT_WATCHDOG_S,
                 poll_s: float = 0.002, watchdog_clock: Callable[[], float] = time.monotonic,
                 **params: Any) -> None:
        known = {"spec", "step_s", "tau_s", "safety_force_n", "squeeze_speed", "force_noise_n", "seed",
                 "compliance_rad_per_nm"}
        unknown = sorted(set(params) - known)
        if unknown:
            raise UserInputError(f"hand sim: unknown parameter(s) {', '.join(unknown)}; known: "
                                 f"{', '.join(sorted(known | {'watchdog_s', 'poll_s'}))}")
        if isinstance(watchdog_s, bool) or not (isinstance(watchdog_s, int | float) and 0 < watchdog_s <= 1):
            raise UserInputError(f"hand sim: watchdog_s must be a number of seconds in (0, 1], got {watchdog_s!r}")
        poll = poll_s
        if isinstance(poll, bool) or not (isinstance(poll, int | float) and 0 < poll <= 0.1):
            raise UserInputError(f"hand sim: poll_s must be a number of seconds in (0, 0.1], got {poll!r}")
        try:
            self.sim = HandSim(watchdog_s=watchdog_s, watchdog_clock=watchdog_clock, **params)
        except (TypeError, ValueError) as exc:
            raise UserInputError(str(exc)) from None
        self.spec = self.sim.spec
        force, most = params.get("safety_force_n", 8.0), float(np.min(self.spec.max_force_n))
        if isinstance(force, bool) or not (isinstance(force, int | float) and 0 < force <= most):
            raise UserInputError(f"hand sim: safety_force_n must be in (0, {most:.3g}] N (the {self.spec.name} "
                                 f"hand's maximum), got {force!r}")
        self.joint_names = self.spec.joint_names
        self.clock: Clock = clock or WallClock()
        self.watchdog_s = float(watchdog_s)
        self.poll_s = float(poll_s)
        self._lock = threading.Lock()
        self._loop = LoopThread(self._run, "ksyn-sim-hand")
        self._t_origin = 0.0

    # ---- lifecycle ------------------------------------------------------------------------------
    def connect(self) -> None:
        """Start the simulation thread (idempotent)."""
        if self._loop.started:
            return
        self._t_origin = self.clock.now() - self.sim.t
        self.sim.tracker.feed()
        self._loop.start()

    def disconnect(self) -> None:
        """Hold the posture and stop the thread (idempotent)."""
        self._loop.stop()
        with self._lock:
            self.sim.hold("aborted")

    # ---- HandBackend ------------------------------------------------------------------------------
    def follow(self, goal: HandGoal) -> None:
        with self._lock:
            self._catch_up()
            self.sim.follow(goal)

    def command(self, cmd: HandCommand) -> None:
        with self._lock:
            self._catch_up()
            self.sim.command(cmd)

    def stop(self) -> None:
        with self._lock:
            self._catch_up()
            self.sim.hold("aborted")

    def clear_error(self) -> str:
        """A simulated hand has no driver errors: forget a watchdog hold's text; returns "" (none left)."""
        with self._lock:
            self.sim.tracker.watchdog_fault = ""
            return self.sim.fault

    def state(self) -> HandState:
        with self._lock:
            return self.sim.state(stamp_s=self._t_origin + self.sim.t)

    # ---- thread ---------------------------------------------------------------------------------
    def _catch_up(self) -> bool:
        """Integrate towards the clock's time, at most `MAX_CATCH_UP_STEPS` substeps per call.

        Returns True when the model has reached the clock. Bounding the work keeps the lock short
        when a very fast clock outruns the integration (the model then lags the clock, it never
        skips time); each substep costs about 20 µs here, so up to about rate 30 keeps up.
        """
        target = self.clock.now() - self._t_origin
        limit = self.sim.t + MAX_CATCH_UP_STEPS * self.sim.step_s
        self.sim.advance_to(min(target, limit))
        self.sim.check_watchdog()
        return target <= limit

    def _run(self) -> None:
        while self._loop.running.is_set():
            with self._lock:
                caught_up = self._catch_up()
            if caught_up:
                time.sleep(self.poll_s)
