"""The goal-following state machine every hand backend shares: interpolation, goal end, watchdog, echo.

A hand backend (simulated or real) owns its actuators or its wire; what it does with a `HandGoal` is
the same for all of them and lives here, in `GoalTracker`:

- Start (`start`): the checked goal's joint trajectory is followed from `now`. A multi-sample goal
  that arrives while digits hold the object is applied to those digits as an increment from where
  they hold, r_i(t) = a_i + theta_i(t) - theta_i(0) (the soft-synergy model's dq = E de about the
  established grasp); free digits follow theta(t) as it is. A one-sample goal is a point target and
  always absolute.
- Reference (`reference`): linear interpolation of the trajectory at the goal's time, held at the
  last sample after its end, plus the holding offset, clamped to the joint limits.
- End (`outcome`): a `stop_on_contact` goal ends "contact" once some digit stopped on contact and
  none still closes; any goal ends "done" once its time is over and every digit reached its
  reference or stopped on contact ("contact" then if it was a `stop_on_contact` goal that stopped);
  with `settle_s`, a goal whose digits still have not arrived that long after its end is "aborted".
- Echo (`synergy`): the goal's synergy values at the goal's time (frozen when it ended).
- Watchdog (`feed`, `watchdog`): with a goal active or a joint moving, if nothing fed the watchdog
  (goal, command or heartbeat) for `watchdog_s` of the watchdog clock, the backend holds its
  posture and the goal ends "watchdog". This is a hold, not a latched fault: the next goal or
  command is accepted and clears the watchdog's fault text. Faults a driver reports (a broken
  link, error bits of the hand) are the backend's own and are cleared the backend's way.

Times: the goal's clock (`now`) is whatever the backend runs on (sim time, the cell clock); the
watchdog runs on its own clock, by default `time.monotonic` (wall time: a commander that went
silent is a wall-time fact), injected in tests so they need no sleeps.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from ksyn_runtime.backends import DEFAULT_WATCHDOG_S
from ksyn_runtime.hands.goals import CheckedGoal
from ksyn_runtime.hands.spec import HandSpec

GOAL_STATUSES: tuple[str, ...] = ("none", "active", "done", "contact", "aborted", "watchdog")


class GoalTracker:
    """One hand's goal state and watchdog (see the module docstring); not thread-safe (backends lock).

    Args:
        spec: the hand.
        watchdog_s: silence (watchdog-clock seconds) after which a moving hand holds.
        watchdog_clock: the watchdog's clock, a function returning seconds; default `time.monotonic`.
    """

    def __init__(self, spec: HandSpec, *, watchdog_s: float = DEFAULT_WATCHDOG_S,
                 watchdog_clock: Callable[[], float] = time.monotonic) -> None:
        if not (isinstance(watchdog_s, int | float) and watchdog_s > 0):
            raise ValueError(f"watchdog_s must be a number of seconds > 0, got {watchdog_s!r}")
        self.spec = spec
        self.watchdog_s = float(watchdog_s)
        self.watchdog_clock = watchdog_clock
        self.goal: CheckedGoal | None = None
        self.goal_id = ""
        self.status = "none"
        self.t0 = 0.0
        self.end_t = 0.0
        self.offset = np.zeros(spec.n_joints)
        self.watchdog_fault = ""
        self._last_feed = watchdog_clock()
        self._tripped = False

    # ---- goal -----------------------------------------------------------------------------------
    @property
    def active(self) -> bool:
        return self.goal is not None and self.status == "active"

    @property
    def stop_on_contact(self) -> bool:
        return self.active and self.goal is not None and self.goal.stop_on_contact

    def start(self, goal: CheckedGoal, now: float, position: np.ndarray, holding: np.ndarray) -> None:
        """Follow `goal` from `now`; digits in `holding` (n,) bool follow it relative to `position`."""
        self.goal, self.goal_id, self.status, self.t0 = goal, goal.goal_id, "active", float(now)
        multi = goal.t_s.size > 1
        self.offset = np.where(np.asarray(holding, bool) & multi, position - goal.position_rad[0], 0.0)
        self.accept()

    def tau(self, now: float) -> float:
        """Seconds since the goal started."""
        return float(now) - self.t0

    def reference(self, now: float, extra: np.ndarray | None = None) -> np.ndarray:
        """The goal's reference (n,) rad at `now` (plus `extra` before the offset), clamped to the limits."""
        goal = self.goal
        assert goal is not None, "reference() needs a goal"
        tau = self.tau(now)
        ts, pos = goal.t_s, goal.position_rad
        if tau >= ts[-1] or ts.size == 1:
            ref = pos[-1]
        else:
            i = min(max(int(ts.searchsorted(tau, side="right")), 1), ts.size - 1)
            span = ts[i] - ts[i - 1]
            w = 0.0 if span <= 0 else (tau - ts[i - 1]) / span
            ref = pos[i - 1] + w * (pos[i] - pos[i - 1])
        if extra is not None:
            ref = ref + extra
        return np.minimum(np.maximum(ref + self.offset, self.spec.lower_rad), self.spec.upper_rad)

    def outcome(self, now: float, stopped: np.ndarray, closing: np.ndarray, reached: np.ndarray,
                settle_s: float | None = None) -> str | None:
        """The status the active goal ends with now ("contact", "done", "aborted"), or None to go on.

        `stopped`: digits stopped on contact in this goal; `closing`: digits still closing towards
        their reference; `reached`: digits at their reference (all (n,) bool).
        """
        if not self.active or self.goal is None:
            return None
        if self.goal.stop_on_contact and np.any(stopped) and not np.any(closing):
            return "contact"
        tau = self.tau(now)
        if tau < self.goal.duration_s:
            return None
        if np.all(np.asarray(stopped, bool) | np.asarray(reached, bool)):
            return "contact" if self.goal.stop_on_contact and np.any(stopped) else "done"
        if settle_s is not None and tau > self.goal.duration_s + settle_s:
            return "aborted"
        return None

    def end(self, status: str, now: float) -> bool:
        """End the active goal with `status` at `now`; False when no goal was active."""
        if status not in GOAL_STATUSES[2:]:
            raise ValueError(f"goal status must be one of {GOAL_STATUSES[2:]}, got {status!r}")
        if not self.active:
            return False
        self.status = status
        self.end_t = float(now)
        return True

    def synergy(self, now: float) -> np.ndarray | None:
        """The goal's synergy values at `now` (at its end once it ended), or None without any."""
        goal = self.goal
        if goal is None or goal.synergy is None:
            return None
        ts = goal.t_s
        tau = min((float(now) if self.status == "active" else self.end_t) - self.t0, ts[-1])
        return np.array([np.interp(tau, ts, col) for col in goal.synergy.T])

    # ---- watchdog -------------------------------------------------------------------------------
    def feed(self) -> None:
        """A heartbeat: the commander is alive."""
        self._last_feed = self.watchdog_clock()
        self._tripped = False

    def accept(self) -> None:
        """A new goal or command was accepted: feed the watchdog and clear its hold's fault text."""
        self.feed()
        self.watchdog_fault = ""

    def watchdog(self, moving: bool) -> bool:
        """True once when the hand is active or `moving` and nothing fed the watchdog for `watchdog_s`.

        The caller then holds its posture and ends the goal with `end("watchdog", now)`. Until the
        next feed it does not trip again.
        """
        if self._tripped or not (self.active or moving):
            return False
        if self.watchdog_clock() - self._last_feed <= self.watchdog_s:
            return False
        self._tripped = True
        self.watchdog_fault = f"no goal, command or heartbeat for {self.watchdog_s:g} s: holding"
        return True


class TrackedGoal:
    """The goal id and status a hand backend reports, read from its `tracker` (a `GoalTracker`)."""

    tracker: GoalTracker

    @property
    def goal_status(self) -> str:
        return self.tracker.status

    @property
    def goal_id(self) -> str:
        return self.tracker.goal_id
