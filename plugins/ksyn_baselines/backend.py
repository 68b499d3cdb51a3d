"""Synergy backends of the two baselines (`manipulation`, `complex`) for running tasks with them.

They train at `connect()` (a second or so: PCA and averages) with `n_components` (default 2),
on the demonstration files `demos` (CSV files or folders, `ksyn_runtime.synergy.demos`) or, without
them, on the demonstrations of the 24 training objects a plugin provides for the cell
(`ksyn_training_data`: the sim plugin's simulated demonstrator, for a simulated cell). A grasp plan replays the
nearest-width training object; a manipulation plan with via-points goes through them in the
baseline's own synergy space by minimum-jerk segments from `start` (the baselines have no
movement primitive to adapt), and without via-points replays the primitive's trajectory of the
first training object.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ksyn_baselines.methods import BASELINES
from ksyn_runtime.errors import DeviceNotConnectedError, UserInputError
from ksyn_runtime.messages import SynergyTrajectory
from ksyn_runtime.synergy.backend import width_from_extent


class BaselineSynergyBackend:
    """A synergy backend around one baseline method (see `ksyn_baselines.methods`)."""

    method = "manipulation"

    def __init__(self, n_components: int = 2, n_steps: int = 200, demos: str | list[str] | None = None,
                 hand: str = "inspire", clock: Any = None, cell: Any = None, **unknown: Any) -> None:
        if unknown:
            raise UserInputError(f"synergy {self.method}: unknown parameter(s) {', '.join(sorted(unknown))}; "
                                 "known: n_components, n_steps, demos, hand")
        self.n_components = int(n_components)
        self.n_steps = int(n_steps)
        self.demos = [demos] if isinstance(demos, str) else list(demos or [])
        self.hand = hand
        self.cell = cell if isinstance(cell, dict) else None
        self.impl = None

    def connect(self) -> None:
        if self.impl is None:
            if self.demos:
                from ksyn_runtime.synergy.demos import load_demos

                demos = load_demos(self.demos)
            else:
                from ksyn_baselines.comparison import request_demos
                from ksyn_runtime.objects import TRAINING_OBJECTS

                demos = request_demos(TRAINING_OBJECTS, hand=self.hand, cell=self.cell,
                                      hint=f"; or give the {self.method} synergy backend recorded "
                                           "demonstrations: demos: [DIR]")
            self.impl = BASELINES[self.method](self.n_components).fit(demos)

    def disconnect(self) -> None:
        self.impl = None

    def _loaded(self):
        if self.impl is None:
            raise DeviceNotConnectedError(f"{self.method} synergy backend: call connect() first")
        return self.impl

    def plan_grasp(self, request: dict[str, Any]) -> SynergyTrajectory:
        impl = self._loaded()
        width = width_from_extent(request["extent_m"]) if request.get("extent_m") is not None else None
        primitive = request.get("primitive") or "precision"
        try:
            return impl.plan(primitive, width, request.get("duration_s"), self.n_steps)
        except ValueError as exc:
            raise UserInputError(f"grasp request: {exc}") from exc

    def plan_manipulation(self, request: dict[str, Any]) -> SynergyTrajectory:
        impl = self._loaded()
        try:
            plan = impl.plan(request["primitive"], None, request.get("duration_s"), self.n_steps)
        except KeyError as exc:
            raise UserInputError(f"manipulation request: missing {exc}") from exc
        except ValueError as exc:
            raise UserInputError(f"manipulation request: {exc}") from exc
        vias = request.get("via_points") or []
        if not vias:
            return plan
        n = plan.mean.shape[1]
        start = plan.mean[0] if request.get("start") is None else np.asarray(request["start"], float)
        knots_t = [0.0] + [float(v["t"]) for v in vias]
        knots_e = [start] + [np.asarray(v["e"], float) for v in vias]
        for e in knots_e:
            if e.shape != (n,):
                raise UserInputError(f"manipulation request: synergy values must have {n} entries, got {e.shape}")
        t = np.linspace(0.0, max(knots_t[-1], plan.t[-1]), self.n_steps)
        mean = np.empty((t.size, n))
        for i, ti in enumerate(t):
            k = int(np.clip(np.searchsorted(knots_t, ti, side="right") - 1, 0, len(knots_t) - 1))
            if k == len(knots_t) - 1:
                mean[i] = knots_e[-1]
                continue
            s = (ti - knots_t[k]) / max(knots_t[k + 1] - knots_t[k], 1e-9)
            s = s ** 3 * (10 - 15 * s + 6 * s ** 2)
            mean[i] = knots_e[k] + s * (knots_e[k + 1] - knots_e[k])
        cov = np.repeat(plan.cov[:1], t.size, axis=0)
        return SynergyTrajectory(t=t, mean=mean, cov=cov, E=plan.E, theta0=plan.theta0,
                                 theta=mean @ plan.E.T + plan.theta0, primitive=plan.primitive,
                                 joint_names=plan.joint_names)


class ManipulationSynergyBackend(BaselineSynergyBackend):
    """Manipulation synergies [16] as a synergy backend."""

    method = "manipulation"


class ComplexSynergyBackend(BaselineSynergyBackend):
    """Complex synergies [17] as a synergy backend."""

    method = "complex"
