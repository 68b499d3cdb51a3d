"""`detect`: find an object with the perception backend and put the best detection on the blackboard.

Asks `perception/detect` for `label`; of the answer's detections with that label and a score of
at least `min_score` it writes the best-scoring one (a `Detection`) under `output`. A query that
fails, times out or finds nothing is retried up to `retries` more times; then the skill fails and
says what the last attempt saw.
"""

from __future__ import annotations

from typing import Any

from py_trees.common import Status

from ksyn_runtime.messages import Detection, DetectResult
from ksyn_runtime.skills.base import Skill
from ksyn_runtime.skills.params import Float, Int, Param, Str


class DetectObject(Skill):
    """Query perception until an object of `label` is seen (or the retries run out)."""

    SKILL_NAME = "detect"
    SUMMARY = "find an object; write the best detection to the blackboard"
    TITLE_PARAM = "label"
    WRITES = ("output",)
    PARAMETERS = {
        "label": Param(Str(), help="object label to find, e.g. bulb"),
        "retries": Param(Int(0, 100), 2, "queries after the first before failing"),
        "min_score": Param(Float(0.0, 1.0), 0.5, "lowest classifier score accepted"),
        "timeout_s": Param(Float(0.0, 600.0, "s", exclusive_lo=True), 5.0, "time allowed per query"),
        "output": Param(Str(), "detection", "blackboard key the detection is written to"),
    }

    def initialise(self) -> None:
        self.attempt = 0
        self.pending: Any = None
        self.last_problem = ""
        self._query()

    def _query(self) -> None:
        self.attempt += 1
        self.pending = self.cell.perception.detect(self.params["label"], self.params["timeout_s"])

    def update(self) -> Status:
        if not self.pending.done():
            return self.running(f"looking for {self.params['label']!r} (attempt {self.attempt})")
        try:
            result: DetectResult = self.pending.result()
        except Exception as exc:  # a remote error or a timeout is one failed attempt
            self.last_problem = f"perception error: {exc}"
        else:
            best = self.best(result)
            if best is not None:
                self.write("output", best)
                return self.succeed(f"found {best.label!r} (score {best.score:.2f}) "
                                    f"at attempt {self.attempt}")
            self.last_problem = self.describe_miss(result)
        self.pending = None
        if self.attempt <= self.params["retries"]:
            self._query()
            return self.running(f"retrying ({self.last_problem})")
        return self.fail(f"no {self.params['label']!r} with score >= {self.params['min_score']:g} after "
                         f"{self.attempt} attempt(s): {self.last_problem}")

    def best(self, result: DetectResult) -> Detection | None:
        """The highest-scoring detection of our label that passes `min_score`."""
        ok = [d for d in result.detections
              if d.label == self.params["label"] and d.score >= self.params["min_score"]]
        return max(ok, key=lambda d: d.score) if ok else None

    def describe_miss(self, result: DetectResult) -> str:
        seen = ", ".join(f"{d.label} {d.score:.2f}" for d in result.detections)
        if seen:
            return f"saw {seen}"
        return f"saw nothing ({result.reason})" if result.reason else "saw nothing"

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID:
            self.cancel(getattr(self, "pending", None))
