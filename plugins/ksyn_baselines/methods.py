"""The two methods the paper compares kernelized synergies with (Sec. III, Fig. 7).

Both are built from the same demonstrations as the kernelized model (`ksyn_runtime.synergy.demos`)
and answer the same question: the hand's joint trajectory for a primitive on an object of a given
grasp width. Neither has a kernel or a movement primitive, so neither can *adapt* a learned
trajectory to a new object's size; at test time there is no demonstration of the new object either,
so both replay what they learned on the **training object of nearest grasp width** — the most
favourable use of their subspaces without new data — through their own, truncated, subspaces.

* `ManipulationSynergies` — *manipulation synergies*, the paper's reference [16]: the synergy
  subspace is **recomputed per task**: one PCA over the demonstrations of each primitive, with
  `n_components` kept (at most the hand's joints: with 6 joints, 7 and 8 components are 6). The
  grasping properties of a shared subspace are not kept; each task has its own.
* `ComplexSynergies` — *complex synergies*, the paper's reference [17]: **grasp synergies plus
  corrective manipulation components**. One PCA over all grasp demonstrations gives the grasp
  synergies; the manipulation is the held grasp posture (in grasp synergies) plus a correction
  θ(t) − θ(t₀) expressed in a second PCA over the manipulation demonstrations' corrections. The
  `n_components` are split as n_grasp = ⌈n/2⌉, n_corrective = n − n_grasp (each at most the number of
  joints), so with 6 joints this method is the only one for which 7 and 8 components are real.

The seed text of the paper omits its bibliography; [16] and [17] are its reference numbers. Both
classes produce `SynergyTrajectory` plans like the kernelized model, so they also serve as synergy
backends (`ksyn_baselines.backend`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ksyn_runtime.messages import SynergyTrajectory
from ksyn_runtime.synergy.demos import GRASPS, Demonstration
from ksyn_runtime.synergy.subspace import SynergySubspace
from ksyn_runtime.synergy.training import (
    COV_FLOOR,
    by_primitive,
    check_demos,
    nominal_duration,
    object_width,
    phase_resample,
)


@dataclass(frozen=True)
class _Entry:
    """One training object's demonstrations of one primitive, on a common phase grid."""

    object: str
    width_m: float
    theta: np.ndarray          # (n_demos, n_phase, n_joints) radians


def _library(demos: Sequence[Demonstration], n_phase: int) -> dict[str, list[_Entry]]:
    """Per primitive, the phase-resampled demonstrations grouped by object."""
    out: dict[str, list[_Entry]] = {}
    for primitive, group in by_primitive(demos).items():
        per_object: dict[str, list[Demonstration]] = {}
        for d in group:
            per_object.setdefault(d.object, []).append(d)
        entries = []
        for name, ds in per_object.items():
            w = object_width(ds[0])
            entries.append(_Entry(name, math.nan if w is None else w,
                                  np.stack([phase_resample(d, n_phase) for d in ds])))
        out[primitive] = entries
    return out


def _nearest(entries: list[_Entry], width_m: float | None) -> _Entry:
    widths = np.array([e.width_m for e in entries])
    if width_m is None or not np.isfinite(widths).any():
        return entries[0]
    return entries[int(np.nanargmin(np.abs(widths - width_m)))]


def split_components(n: int, n_joints: int) -> tuple[int, int]:
    """Complex synergies' split of `n` components: (grasp, corrective) = (⌈n/2⌉, n − ⌈n/2⌉), capped."""
    n_grasp = min(math.ceil(n / 2), n_joints)
    return n_grasp, min(n - n_grasp, n_joints)


def _trajectory(t: np.ndarray, e: np.ndarray, cov: np.ndarray, E: np.ndarray, theta0: np.ndarray,
                primitive: str, joint_names: tuple[str, ...]) -> SynergyTrajectory:
    return SynergyTrajectory(t=t, mean=e, cov=cov, E=E, theta0=theta0, theta=e @ E.T + theta0,
                             primitive=primitive, joint_names=joint_names)


def _resample_time(phase_values: np.ndarray, n_steps: int) -> np.ndarray:
    """Values on an even phase grid (P, ...) linearly resampled to `n_steps` (n_steps, ...)."""
    p = phase_values.shape[0]
    src, dst = np.linspace(0, 1, p), np.linspace(0, 1, n_steps)
    flat = phase_values.reshape(p, -1)
    out = np.stack([np.interp(dst, src, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    return out.reshape((n_steps, *phase_values.shape[1:]))


def _coef_stats(e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (P, n) and covariance (P, n, n) over demonstrations of coefficients e (K, P, n)."""
    mean = e.mean(axis=0)
    dev = e - mean
    cov = np.einsum("kpi,kpj->pij", dev, dev) / max(e.shape[0] - 1, 1)
    return mean, cov + COV_FLOOR * np.eye(e.shape[-1])


class ManipulationSynergies:
    """Manipulation synergies [16]: a PCA subspace recomputed for every task (see the module docstring)."""

    name = "manipulation"

    def __init__(self, n_components: int = 2, n_phase: int = 50) -> None:
        self.n_components = int(n_components)
        self.n_phase = int(n_phase)
        self.subspaces: dict[str, SynergySubspace] = {}
        self.library: dict[str, list[_Entry]] = {}
        self.durations: dict[str, float] = {}
        self.joint_names: tuple[str, ...] = ()

    def fit(self, demos: Sequence[Demonstration]) -> ManipulationSynergies:
        check_demos(demos, min_per_primitive=2)
        self.joint_names = demos[0].joint_names
        n = min(self.n_components, len(self.joint_names))
        for primitive, group in by_primitive(demos).items():
            configs = np.concatenate([d.theta for d in group])
            self.subspaces[primitive] = SynergySubspace.fit(configs, n, joint_names=self.joint_names)
            self.durations[primitive] = nominal_duration(group)
        self.library = _library(demos, self.n_phase)
        return self

    @property
    def primitives(self) -> list[str]:
        return list(self.subspaces)

    def plan(self, primitive: str, width_m: float | None = None, duration_s: float | None = None,
             n_steps: int = 100) -> SynergyTrajectory:
        """The task's trajectory of the nearest-width training object, in the task's own subspace."""
        sub = self._subspace(primitive)
        entry = _nearest(self.library[primitive], width_m)
        mean, cov = _coef_stats(sub.project(entry.theta))
        t = np.linspace(0.0, duration_s or self.durations[primitive], n_steps)
        return _trajectory(t, _resample_time(mean, n_steps), _resample_time(cov, n_steps), sub.E, sub.q0,
                           primitive, self.joint_names)

    def _subspace(self, primitive: str) -> SynergySubspace:
        try:
            return self.subspaces[primitive]
        except KeyError:
            raise ValueError(f"no demonstrations of primitive {primitive!r}; trained: "
                             f"{', '.join(self.subspaces)}") from None


class ComplexSynergies:
    """Complex synergies [17]: grasp synergies plus corrective manipulation components (module docstring)."""

    name = "complex"

    def __init__(self, n_components: int = 2, n_phase: int = 50) -> None:
        self.n_components = int(n_components)
        self.n_phase = int(n_phase)
        self.grasp: SynergySubspace | None = None
        self.corrective: SynergySubspace | None = None
        self.library: dict[str, list[_Entry]] = {}
        self.durations: dict[str, float] = {}
        self.joint_names: tuple[str, ...] = ()

    def fit(self, demos: Sequence[Demonstration]) -> ComplexSynergies:
        check_demos(demos, min_per_primitive=2)
        self.joint_names = demos[0].joint_names
        n_grasp, n_corr = split_components(self.n_components, len(self.joint_names))
        grasps = [d for d in demos if d.primitive in GRASPS]
        manips = [d for d in demos if d.primitive not in GRASPS]
        if not grasps:
            raise ValueError("complex synergies need grasp demonstrations for their grasp synergies")
        self.grasp = SynergySubspace.fit(np.concatenate([d.theta for d in grasps]), n_grasp,
                                         joint_names=self.joint_names)
        if manips and n_corr > 0:
            corrections = np.concatenate([d.theta - d.theta[0] for d in manips])
            self.corrective = SynergySubspace.fit(corrections, n_corr, q0=np.zeros(len(self.joint_names)),
                                                  joint_names=self.joint_names)
        self.durations = {p: nominal_duration(g) for p, g in by_primitive(demos).items()}
        self.library = _library(demos, self.n_phase)
        return self

    @property
    def primitives(self) -> list[str]:
        return list(self.durations)

    @property
    def E(self) -> np.ndarray:
        """[E_grasp, E_corrective], shape (n_joints, n_grasp + n_corrective)."""
        assert self.grasp is not None
        return self.grasp.E if self.corrective is None else np.hstack([self.grasp.E, self.corrective.E])

    def plan(self, primitive: str, width_m: float | None = None, duration_s: float | None = None,
             n_steps: int = 100) -> SynergyTrajectory:
        """Nearest-width object's trajectory: held posture in grasp synergies plus corrections."""
        if primitive not in self.library:
            raise ValueError(f"no demonstrations of primitive {primitive!r}; trained: {', '.join(self.library)}")
        assert self.grasp is not None
        entry = _nearest(self.library[primitive], width_m)
        if primitive in GRASPS:
            e = self.grasp.project(entry.theta)                          # (K, P, n_grasp)
            if self.corrective is not None:
                e = np.concatenate([e, np.zeros(e.shape[:2] + (self.corrective.n_components,))], axis=2)
        else:
            held = self.grasp.project(entry.theta[:, :1])                # (K, 1, n_grasp)
            e = np.repeat(held, entry.theta.shape[1], axis=1)
            if self.corrective is not None:
                corr = self.corrective.project(entry.theta - entry.theta[:, :1])
                e = np.concatenate([e, corr], axis=2)
        mean, cov = _coef_stats(e)
        t = np.linspace(0.0, duration_s or self.durations[primitive], n_steps)
        return _trajectory(t, _resample_time(mean, n_steps), _resample_time(cov, n_steps), self.E,
                           self.grasp.q0, primitive, self.joint_names)


BASELINES: dict[str, type] = {"manipulation": ManipulationSynergies, "complex": ComplexSynergies}
