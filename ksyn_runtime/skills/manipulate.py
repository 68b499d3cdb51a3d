"""`manipulate`: in-hand manipulation through via-points in synergy space, with priorities (Eq. 3).

The skill asks the synergy backend for a plan through the task's via-points (KMP via-points, Eq. 2);
a plan whose first via-point is not at t = 0 starts at the grasp's synergy values. Finger groups may carry priorities Υ: the backend fuses
the groups' sub-plans as a product of Gaussians whose covariances are divided by Υ (Eq. 3). The hand
follows the plan; the skill watches the grip force stay inside the task's band and stops the hand
(FAILURE) if it leaves the band for longer than `band_grace_s`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from py_trees.common import Status

from ksyn_runtime.skills.base import NO_STATE
from ksyn_runtime.skills.grasp import HandGoalWatcher
from ksyn_runtime.skills.params import Float, JointName, ListOf, Param, Record, Str, Vector

#: Most via-points of one plan (or one priority group): a plan is computed while the hand waits.
MAX_VIA_POINTS = 200

VIA_POINT = Record((("t", Float(0.0, 600.0, "s"), True), ("e", Vector(None, Float(-5.0, 5.0)), True)),
                   what="a via-point {t: seconds, e: [e1, e2, ...]}")
#: Finger names are joints of a published hand; the synergy model checks them against its hand.
PRIORITY = Record((("fingers", ListOf(JointName(), min_len=1), True),
                   ("weight", Float(0.0, 1.0, exclusive_lo=True), True),
                   ("via_points", ListOf(VIA_POINT, min_len=1, max_len=MAX_VIA_POINTS), False)),
                  what="a priority {fingers: [...], weight: Υ}")


class ManipulateInSynergySpace(HandGoalWatcher):
    """Follow a manipulation plan through via-points while the grip force stays in its band."""

    SKILL_NAME = "manipulate"
    SUMMARY = "in-hand manipulation through synergy via-points with finger-group priorities (Eq. 3)"
    TITLE_PARAM = "primitive"
    READS = ("input",)
    WRITES = ("output",)
    PARAMETERS = {
        "primitive": Param(Str(), help="manipulation primitive, e.g. rotation or translation"),
        "via_points": Param(ListOf(VIA_POINT, min_len=1, max_len=MAX_VIA_POINTS),
                            help="[{t: s, e: [e1, e2]}] in synergy space"),
        "priorities": Param(ListOf(PRIORITY), [], "[{fingers: [index, thumb_bend], weight: 0.5}] (Eq. 3)"),
        "force_band": Param(Vector(2, Float(0.0, 100.0, "N")), [0.0, 20.0],
                            "[lo, hi] grip force (N) that must hold during the motion"),
        "band_grace_s": Param(Float(0.0, 10.0, "s"), 0.1, "how long the force may leave the band"),
        "duration_s": Param(Float(0.0, 600.0, "s", exclusive_lo=True), None,
                            "plan duration; default: the last via-point's time"),
        "timeout_s": Param(Float(0.0, 600.0, "s", exclusive_lo=True), 30.0, "time allowed"),
        "input": Param(Str(), "grasp", "blackboard key of the grasp result (start of the plan)"),
        "output": Param(Str(), "manipulation", "blackboard key the result is written to"),
    }

    @classmethod
    def check_combination(cls, values: dict[str, Any]) -> list[tuple[str, str]]:
        out: list[tuple[str, str]] = []
        band = values.get("force_band")
        if band is not None and not band[0] < band[1]:
            out.append(("force_band", f"force_band must be [lo, hi] with lo < hi, got {band}"))
        times = [v["t"] for v in values.get("via_points") or ()]
        if any(b <= a for a, b in zip(times, times[1:], strict=False)):
            out.append(("via_points", f"via-point times must increase, got {times}"))
        sizes = {len(v["e"]) for v in values.get("via_points") or ()}
        if len(sizes) > 1:
            out.append(("via_points", f"via-points must all have the same number of synergy values, got {sorted(sizes)}"))
        groups = [f for p in values.get("priorities") or () for f in p["fingers"]]
        dup = sorted({f for f in groups if groups.count(f) > 1})
        if dup:
            out.append(("priorities", f"finger(s) {', '.join(dup)} in more than one priority group"))
        return out

    @classmethod
    def check_cell(cls, values: dict[str, Any], limits: Any) -> list[tuple[str, str]]:
        """The primitive must be one of the cell's model; via-points as many values as it has synergies,
        inside its range."""
        out: list[tuple[str, str]] = []
        problem = limits.primitive_problem(values.get("primitive"), "manipulation primitive")
        if problem:
            out.append(("primitive", problem))
        for i, v in enumerate(values.get("via_points") or ()):
            problem = limits.synergy_problem(v["e"], f"via-point {i + 1}")
            if problem:
                out.append(("via_points", problem))
                break
        for g, group in enumerate(values.get("priorities") or ()):
            for i, v in enumerate(group.get("via_points") or ()):
                problem = limits.synergy_problem(v["e"], f"priority {g + 1} via-point {i + 1}")
                if problem:
                    out.append(("priorities", problem))
                    break
        return out

    def request(self, grasp: dict[str, Any]) -> dict[str, Any]:
        p = self.params
        via = [{"t": v["t"], "e": list(v["e"])} for v in p["via_points"]]
        priorities = []
        for group in p["priorities"]:
            item: dict[str, Any] = {"joints": list(group["fingers"]), "weight": group["weight"]}
            if "via_points" in group:
                item["via_points"] = [{"t": v["t"], "e": list(v["e"])} for v in group["via_points"]]
            priorities.append(item)
        req: dict[str, Any] = {"primitive": p["primitive"], "via_points": via, "priorities": priorities,
                               "duration_s": p["duration_s"] if p["duration_s"] is not None else via[-1]["t"]}
        if via[0]["t"] > 0.0:      # a via-point at t = 0 is the start; else start where the grasp ended
            req["start"] = np.asarray(grasp["synergy"], float).tolist()
        plan = grasp.get("plan")
        if plan is not None and plan.primitive:
            req["grasp_primitive"] = plan.primitive
        return req

    def initialise(self) -> None:
        self.t0 = self.clock.now()
        self.deadline = self.t0 + self.params["timeout_s"]
        self.lo, self.hi = self.params["force_band"]
        self.grace_s = self.params["band_grace_s"]
        self.hand_goal_id = ""
        self.problem = ""
        self.pending: Any = None
        self.plan = None
        self.out_since: float | None = None
        self.f_first: float | None = None
        self.f_last: float | None = None
        self.f_max: float | None = None
        self.f_shown: float | None = -1.0
        grasp = self.read("input")
        if not isinstance(grasp, dict) or "synergy" not in grasp:
            self.problem = f"no grasp under {self.params['input']!r} (run synergy_grasp first)"
            return
        self.grasp = grasp
        self.pending = self.cell.synergy.plan_manipulation(self.request(grasp), self.params["timeout_s"])

    def update(self) -> Status:
        if self.pending is not None or self.problem:
            return self.start()
        state = self.poll_hand()
        now = self.clock.now()
        if state is self._quiet_state and now <= self.deadline:
            return Status.RUNNING              # no news from the hand, force in band: nothing to re-evaluate
        self._quiet_state = NO_STATE
        status, state = self.goal_status_of(state)
        if state is not None and status != "pending":
            force = state.grip_force_n
            if self.f_first is None:
                self.f_first = self.f_max = force
            elif force > self.f_max:
                self.f_max = force
            self.f_last = force
            if self.lo <= force <= self.hi:
                self.out_since = None
            elif self.out_since is None:
                self.out_since = now
            elif now - self.out_since > self.grace_s:
                self.cell.hand.stop()
                return self.fail(f"grip force {force:.2f} N left the band [{self.lo:g}, {self.hi:g}] N for "
                                 f"more than {self.grace_s:g} s")
        if status == "done" or status == "contact":
            first, last = self.f_first or 0.0, self.f_last or 0.0
            self.write("output", {"plan": self.plan, "grip_force_n": last,
                                  "max_grip_force_n": self.f_max or 0.0, "first_grip_force_n": first})
            return self.succeed(f"{self.params['primitive']} done, grip force {first:.2f} -> {last:.2f} N")
        if status == "aborted" or status == "watchdog":
            return self.fail(f"hand goal {status}: {self.hand_fault(state)}")
        if now > self.deadline:
            self.cell.hand.stop()
            return self.fail(f"{self.params['primitive']} not finished within {self.params['timeout_s']:g} s")
        if self.f_last != self.f_shown:       # format the feedback only when it changes
            self.f_shown = self.f_last
            self.feedback_message = f"{self.params['primitive']} (grip force {self.f_last or 0.0:.2f} N)"
        if status == "active" and self.out_since is None:
            self._quiet_state = state
        return Status.RUNNING

    def start(self) -> Status:
        """The planning phase: wait for the plan, then send it to the hand."""
        if self.problem:
            return self.fail(self.problem)
        if not self.pending.done():
            return self.running(f"planning {self.params['primitive']}")
        try:
            self.plan = self.pending.result()
        except Exception as exc:  # the synergy backend's error, said as it said it
            return self.fail(f"manipulation planning failed: {exc}")
        finally:
            self.pending = None
        self.send_plan(self.plan, None)
        return self.running(f"{self.params['primitive']}: plan sent to the hand")

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID:
            self.cancel(getattr(self, "pending", None))
            self.stop_hand_if_moving()
