"""The paper's comparison (Sec. III, Fig. 7): kernelized vs manipulation vs complex synergies.

Protocol (`compare`):

* **Data.** Every method is trained on the demonstrations of the 24 training objects (Fig. 3) and
  tested on demonstrations of the 6 test objects (Fig. 8), recorded in another session (another
  seed). They come from the plugin that provides demonstrations (`ksyn_training_data`, kind
  "synergy"): the sim plugin's simulated demonstrator, simulated, not human data.
* **Tasks.** A precision grasp and a rotation, as in the paper. The ground truth is the
  demonstrator's hand configurations: each test demonstration resampled at `n_phase` evenly spaced
  phases u ∈ [0, 1] (so demonstrations of different durations line up); each row is one test
  configuration θ.
* **Prediction.** A method gets what perception would give it — the primitive and the object's grasp
  width (the smaller horizontal side of its box, metres) — and plans a joint trajectory; θ̂ is that
  plan at the same phases. Kernelized synergies (`KernelizedSynergies`): one shared PCA subspace,
  GMR references and a KMP adapted to the via-points that the learned width → synergy map gives
  (`training.fit_via_maps`). The baselines are in `ksyn_baselines.methods`. A fourth line,
  `kernelized_eq7`, plans as the runtime does when a task gives no end point: the grasp's end point
  from the virtual-object mapping (Eq. 7) alone, manipulations unadapted but for their start.
* **Components** n = 1..8. The hand has 6 joints, so a PCA has at most 6 components: kernelized and
  manipulation synergies use min(n, 6) (their curves are flat from 6 on; `effective_components` in
  the result says so); complex synergies split n into grasp and corrective components (⌈n/2⌉ and
  the rest), so 7 and 8 are real for them.

Metrics, over all test configurations θ_k of a task (K of them) and the predictions θ̂_k:

    NSE = Σ_k ‖θ̂_k − θ_k‖² / Σ_k ‖θ_k − θ̄‖²      (θ̄ the mean test configuration of the task)
    PA  = (1/K) · #{k : |θ̂_kj − θ_kj| ≤ 0.05 · (upper_j − lower_j) for every joint j}

(PA: the share of test configurations with every joint within 5 % of its range.) The overall
figures pool both tasks: NSE sums numerators and denominators (each task centred on its own mean),
PA counts configurations. Both are reported as fractions (0..1). `ceiling` is the score of a
predictor that knows each test object perfectly (the leave-one-out mean of the same object's other
test demonstrations): the demonstrator's own trial-to-trial variation, which bounds every method.

The paper reports manipulation synergies reaching 15 % NSE and 85 % PA with about 8 components and
kernelized synergies doing better with 2; `PAPER` holds those figures for the report.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ksyn_baselines.methods import ComplexSynergies, ManipulationSynergies, split_components
from ksyn_runtime.blas import blas_threads
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.messages import SynergyTrajectory
from ksyn_runtime.objects import TEST_OBJECTS, TRAINING_OBJECTS, get_object
from ksyn_runtime.synergy.demos import Demonstration, joint_limits, published_spec
from ksyn_runtime.synergy.training import (
    DEFAULT_SETTINGS,
    TrainingSettings,
    phase_resample,
    train_model,
    width_maps,
)

TASKS: tuple[str, ...] = ("precision", "rotation")
METHODS: tuple[str, ...] = ("kernelized", "manipulation", "complex", "kernelized_eq7")
COMPONENTS: tuple[int, ...] = tuple(range(1, 9))
PA_TOLERANCE = 0.05
_KERNELIZED = ("kernelized", "kernelized_eq7")
#: What the paper reports (Sec. III): manipulation synergies at 15 % NSE / 85 % PA with about 8
#: components; kernelized synergies better than both with 2.
PAPER = {"manipulation": {"nse": 0.15, "pa": 0.85, "components": 8},
         "kernelized": {"components": 2, "claim": "lowest NSE and highest PA, with 2 components"}}


class KernelizedSynergies:
    """Kernelized synergies for the comparison: the `SynergyModel` of `training.train_model`.

    For an object of width w the plan is the model's KMP of the primitive adapted to the via-points
    of its learned width map (`training.fit_via_maps`: start, end and points between, each with its
    residual covariance; Eq. 2), through `SynergyModel.plan_manipulation`; θ = Ê e + q0 (Eq. 8).
    """

    name = "kernelized"

    def __init__(self, n_components: int = 2, settings: TrainingSettings = DEFAULT_SETTINGS) -> None:
        self.n_components = int(n_components)
        self.settings = settings

    def fit(self, demos: Sequence[Demonstration]) -> KernelizedSynergies:
        n = min(self.n_components, demos[0].theta.shape[1]) if demos else self.n_components
        spec = published_spec(demos[0].hand) if demos else None
        self.model = train_model(demos, replace(self.settings, n_components=n), spec)
        self.via_maps = width_maps(self.model)
        return self

    def plan(self, primitive: str, width_m: float | None = None, duration_s: float | None = None,
             n_steps: int = 100) -> SynergyTrajectory:
        p = self.model.primitive(primitive)
        duration = duration_s or p.duration_s
        via = self.via_maps.get(primitive)
        points = []
        if via is not None and width_m is not None:
            points = [{"t": float(u * duration), "e": e, "cov": cov}
                      for u, e, cov in zip(via.phases, via.predict(width_m), via.cov, strict=True)]
        return self.model.plan_manipulation(primitive, via_points=points, duration_s=duration,
                                            dt_s=duration / (n_steps - 1))


class KernelizedEq7(KernelizedSynergies):
    """Kernelized synergies planning as the runtime does without a given end point: Eq. 7 only.

    A grasp is `SynergyModel.plan_grasp` (end point from the virtual-object mapping, Eq. 7, with
    the hand geometry `training.fit_geometry` calibrated on all grasp demonstrations); a
    manipulation starts from the Eq. 7 end point of the precision grasp and is otherwise the
    unadapted reference. Reported beside `kernelized` to show what the learned width maps add.
    """

    name = "kernelized_eq7"

    def plan(self, primitive: str, width_m: float | None = None, duration_s: float | None = None,
             n_steps: int = 100) -> SynergyTrajectory:
        p = self.model.primitive(primitive)
        duration = duration_s or p.duration_s
        dt = duration / (n_steps - 1)
        obj = {"extent_m": [width_m] * 3} if width_m is not None else None
        if p.kind == "grasp":
            return self.model.plan_grasp(obj or {}, primitive=primitive, duration_s=duration, dt_s=dt)
        start = self.model.grasp_end_point(obj) if obj is not None else None
        return self.model.plan_manipulation(primitive, start=start, duration_s=duration, dt_s=dt)


def method_factories() -> dict[str, Callable[[int], object]]:
    """Name → `factory(n_components)` of each compared method."""
    return {"kernelized": KernelizedSynergies, "manipulation": ManipulationSynergies,
            "complex": ComplexSynergies, "kernelized_eq7": KernelizedEq7}


def effective_components(method: str, n: int, n_joints: int) -> int:
    """Components a method really uses for `n` requested (see the module docstring)."""
    if method == "complex":
        return sum(split_components(n, n_joints))
    return min(n, n_joints)


@dataclass(frozen=True)
class Scores:
    """Sums behind NSE and PA, so that tasks can be pooled."""

    sq_error: float
    sq_spread: float
    n_within: int
    n_configs: int

    @property
    def nse(self) -> float:
        return self.sq_error / self.sq_spread if self.sq_spread > 0 else float("nan")

    @property
    def pa(self) -> float:
        return self.n_within / self.n_configs if self.n_configs else float("nan")

    def __add__(self, other: Scores) -> Scores:
        return Scores(self.sq_error + other.sq_error, self.sq_spread + other.sq_spread,
                      self.n_within + other.n_within, self.n_configs + other.n_configs)


def score(predicted: np.ndarray, truth: np.ndarray, joint_range: np.ndarray,
          tolerance: float = PA_TOLERANCE) -> Scores:
    """NSE and PA sums of predictions vs ground truth, both shape (K, n_joints), radians."""
    predicted, truth = np.asarray(predicted, float), np.asarray(truth, float)
    if predicted.shape != truth.shape or truth.ndim != 2:
        raise ValueError(f"predicted {predicted.shape} and truth {truth.shape} must be equal (K, n_joints)")
    err = predicted - truth
    within = np.all(np.abs(err) <= tolerance * np.asarray(joint_range, float), axis=1)
    return Scores(float(np.sum(err ** 2)), float(np.sum((truth - truth.mean(axis=0)) ** 2)),
                  int(within.sum()), int(truth.shape[0]))


def _predict_at_phases(plan: SynergyTrajectory, n_phase: int) -> np.ndarray:
    u = (plan.t - plan.t[0]) / (plan.t[-1] - plan.t[0])
    grid = np.linspace(0.0, 1.0, n_phase)
    return np.stack([np.interp(grid, u, plan.theta[:, j]) for j in range(plan.theta.shape[1])], axis=1)


def compare(train: Sequence[Demonstration], test: Sequence[Demonstration],
            components: Sequence[int] = COMPONENTS, methods: Sequence[str] = METHODS,
            tasks: Sequence[str] = TASKS, n_phase: int = 50,
            progress: Callable[[str], None] | None = None) -> dict:
    """Run the comparison; returns a JSON-ready dict (see the module docstring and `format_table`)."""
    with blas_threads(openmp=True):
        return _compare(train, test, components, methods, tasks, n_phase, progress)


def _compare(train, test, components, methods, tasks, n_phase, progress) -> dict:
    factories = method_factories()
    unknown = [m for m in methods if m not in factories]
    if unknown:
        raise ValueError(f"unknown method(s) {unknown}; known: {', '.join(factories)}")
    lower, upper = joint_limits(train[0].hand)
    joint_range = upper - lower
    n_joints = len(joint_range)
    truth = {task: [(d, phase_resample(d, n_phase)) for d in test if d.primitive == task] for task in tasks}
    for task, rows in truth.items():
        if not rows:
            raise ValueError(f"no test demonstrations of task {task!r}")
    result: dict = {
        "protocol": {"tasks": list(tasks), "n_phase": n_phase, "pa_tolerance": PA_TOLERANCE,
                     "nse": "sum |theta_hat - theta|^2 / sum |theta - mean(theta)|^2 per task",
                     "pa": "share of test configurations with every joint within 5 % of its range"},
        "train_objects": sorted({d.object for d in train}),
        "test_objects": sorted({d.object for d in test}),
        "n_train_demos": len(train),
        "n_test_configurations": {task: len(rows) * n_phase for task, rows in truth.items()},
        "components": list(components),
        "methods": {},
        "paper": PAPER,
    }
    fitted: dict = {}
    for method in methods:
        out = {"effective_components": [], "nse": [], "pa": [], "tasks": {t: {"nse": [], "pa": []} for t in tasks},
               "fit_s": [], "plan_ms": []}
        for n in components:
            if progress is not None:
                progress(f"{method}: {n} component(s)")
            t0 = time.perf_counter()
            n_eff = effective_components(method, n, n_joints)
            if method in _KERNELIZED and ("kernelized", n_eff) in fitted:
                model = factories[method](n)          # same trained model, another way of planning
                model.model, model.via_maps = fitted[("kernelized", n_eff)]
            elif (method, n_eff) in fitted:
                model = fitted[(method, n_eff)]       # more components than joints: the same fit
            else:
                model = factories[method](n).fit(train)
                fitted[(method, n_eff)] = model
                if method in _KERNELIZED:
                    fitted[("kernelized", n_eff)] = (model.model, model.via_maps)
            t1 = time.perf_counter()
            total: Scores | None = None
            n_plans = 0
            for task in tasks:
                preds, gts = [], []
                planned: dict[str, np.ndarray] = {}      # one plan per object: it sees only the width
                for demo, gt in truth[task]:
                    if demo.object not in planned:
                        plan = model.plan(task, width_m=get_object(demo.object).grasp_width_m)
                        planned[demo.object] = _predict_at_phases(plan, n_phase)
                        n_plans += 1
                    preds.append(planned[demo.object])
                    gts.append(gt)
                s = score(np.concatenate(preds), np.concatenate(gts), joint_range)
                out["tasks"][task]["nse"].append(s.nse)
                out["tasks"][task]["pa"].append(s.pa)
                total = s if total is None else total + s
            t2 = time.perf_counter()
            assert total is not None
            out["effective_components"].append(n_eff)
            out["nse"].append(total.nse)
            out["pa"].append(total.pa)
            out["fit_s"].append(t1 - t0)
            out["plan_ms"].append(1e3 * (t2 - t1) / max(n_plans, 1))
        result["methods"][method] = out
    result["ceiling"] = _ceiling(truth, joint_range)
    result["summary"] = _summary(result)
    return result


def _ceiling(truth: dict[str, list[tuple[Demonstration, np.ndarray]]], joint_range: np.ndarray) -> dict:
    """What a predictor that knows each test object perfectly would score: for every test demonstration,
    the mean of the *other* demonstrations of the same object (leave one out). Only the demonstrator's
    trial-to-trial variation remains, so no method can be expected to do better."""
    out: dict = {"tasks": {}}
    total: Scores | None = None
    for task, rows in truth.items():
        preds, gts = [], []
        for i, (demo, gt) in enumerate(rows):
            others = [g for j, (d, g) in enumerate(rows) if j != i and d.object == demo.object]
            if others:
                preds.append(np.mean(others, axis=0))
                gts.append(gt)
        if not preds:
            continue
        s = score(np.concatenate(preds), np.concatenate(gts), joint_range)
        out["tasks"][task] = {"nse": s.nse, "pa": s.pa}
        total = s if total is None else total + s
    if total is not None:
        out["nse"], out["pa"] = total.nse, total.pa
    return out


def _summary(result: dict) -> dict:
    """Headline numbers: each method at 2 components, its best NSE and PA, ratios to manipulation synergies."""
    comps = result["components"]
    out: dict = {}
    for method, m in result["methods"].items():
        i_nse, i_pa = int(np.argmin(m["nse"])), int(np.argmax(m["pa"]))
        entry = {"best_nse": m["nse"][i_nse], "best_nse_components": comps[i_nse],
                 "best_pa": m["pa"][i_pa], "best_pa_components": comps[i_pa]}
        if 2 in comps:
            entry["nse_at_2"], entry["pa_at_2"] = m["nse"][comps.index(2)], m["pa"][comps.index(2)]
        out[method] = entry
    base = out.get("manipulation")
    if base is not None and "nse_at_2" in base:
        for entry in out.values():
            if "nse_at_2" in entry and base["nse_at_2"] > 0:
                entry["nse_at_2_vs_manipulation"] = entry["nse_at_2"] / base["nse_at_2"]
    return out


def default_comparison_demos(per_object: int = 5, train_seed: int = 0, test_seed: int = 1,
                             progress: Callable[[str], None] | None = None, hand: str = "inspire",
                             registry: Any = None) -> tuple[list[Demonstration], list[Demonstration]]:
    """Demonstrations a plugin provides: the 24 training objects (seed `train_seed`), the 6 test
    objects (seed `test_seed`, a different session)."""
    return (request_demos(TRAINING_OBJECTS, per_object, train_seed, progress, hand, registry=registry),
            request_demos(TEST_OBJECTS, per_object, test_seed, progress, hand, registry=registry))


def request_demos(objects: Sequence[str], per_object: int = 5, seed: int = 0,
                  progress: Callable[[str], None] | None = None, hand: str = "inspire",
                  cell: dict[str, Any] | None = None, registry: Any = None, hint: str = "") -> list[Demonstration]:
    """Demonstrations of `objects` for `hand` from the first plugin that provides them.

    Raises `UserInputError` when none does (the sim plugin absent, or a cell of real hardware);
    `hint` is added to its message.
    """
    if registry is None:
        from ksyn_runtime.registry import default_registry

        registry = default_registry()
    demos = registry.training_data("synergy", hand, cell, objects=list(objects), per_object=per_object,
                                   seed=seed, progress=progress)
    if demos is None:
        where = "on this cell" if cell is not None else "here"
        raise UserInputError(f"no plugin provides demonstrations of hand {hand!r} {where} (the 'sim' plugin's "
                             "simulated demonstrator does, for a simulated cell: is it installed and not blocked "
                             f"by KSYN_DISABLE_PLUGINS?){hint}")
    return list(demos)


def format_table(result: dict) -> str:
    """A plain-text table: NSE and PA (%) per method and number of components, and the paper's figures."""
    comps = result["components"]
    lines = ["NSE (%) / PA (%) on the test objects (" + ", ".join(result["test_objects"]) + "), tasks: "
             + " + ".join(result["protocol"]["tasks"])]
    lines.append(f"{'method':<14}" + "".join(f"{f'n={n}':>14}" for n in comps))
    for method, out in result["methods"].items():
        cells = "".join(f"{100 * nse:>7.1f}/{100 * pa:<6.1f}" for nse, pa in zip(out["nse"], out["pa"], strict=True))
        lines.append(f"{method:<14}{cells}")
    short = {"kernelized": "kern", "manipulation": "manip", "complex": "compl", "kernelized_eq7": "eq7"}
    for method, out in result["methods"].items():
        for task, vals in out["tasks"].items():
            cells = "".join(f"{100 * a:>7.1f}/{100 * b:<6.1f}" for a, b in zip(vals["nse"], vals["pa"], strict=True))
            lines.append(f"{'  ' + short.get(method, method[:5]) + ' ' + task:<14}" + cells)
    ceiling = result.get("ceiling") or {}
    if "nse" in ceiling:
        lines.append(f"noise ceiling (leave-one-out mean of the same object's test demos): "
                     f"{100 * ceiling['nse']:.1f}/{100 * ceiling['pa']:.1f}")
    eff = {m: o["effective_components"] for m, o in result["methods"].items()}
    lines.append("effective components: " + "; ".join(f"{m} {v}" for m, v in eff.items()))
    lines.append("paper: manipulation synergies 15 % NSE / 85 % PA with ~8 components; "
                 "kernelized synergies better with 2")
    return "\n".join(lines)
