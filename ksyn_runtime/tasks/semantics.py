"""Checks of a task against the cell it will run on: the synergy model's size, range and primitives.

`ksyn validate` and `ksyn run` call `check_against_cell` before anything moves, so a via-point
with 5 synergy values for a 2-synergy model, or values 10 times outside what the model was trained
on, or a primitive the model was not trained on, is a `file:line:col: message` error (exit 2) instead
of a failure after the hand has moved or a run that "succeeds" clamped far from what the task asked.

Skills take part by a classmethod `check_cell(values, limits) -> [(param, message)]`; the limits
come from the model the cell's synergy backend will load (`cell_model`), obtained the same way the
backend obtains it.

    limits = cell_limits(cfg)                     # None when the cell's synergy backend is not ours
    errors = check_against_cell(spec, limits, skills)
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.tasks.spec import TaskSpec

log = logging.getLogger("ksyn.tasks")

#: Synergy values may go this share of the trained span beyond the trained range (per synergy).
RANGE_MARGIN = 0.5
#: ...and at least this much (for a synergy the demonstrations barely moved).
MIN_MARGIN = 0.1


@dataclass(frozen=True)
class CellLimits:
    """What a task's synergy values must fit: the model's synergy count and allowed range."""

    n_synergies: int
    trained_lo: np.ndarray
    trained_hi: np.ndarray
    model: str = "the cell's synergy model"
    #: The primitives the model was trained on (empty: not known, not checked).
    primitives: tuple[str, ...] = ()

    @property
    def lo(self) -> np.ndarray:
        span = self.trained_hi - self.trained_lo
        return self.trained_lo - np.maximum(RANGE_MARGIN * span, MIN_MARGIN)

    @property
    def hi(self) -> np.ndarray:
        span = self.trained_hi - self.trained_lo
        return self.trained_hi + np.maximum(RANGE_MARGIN * span, MIN_MARGIN)

    def primitive_problem(self, name: Any, what: str) -> str | None:
        """Why the model cannot plan primitive `name` (it was not trained on it), or None if it can.

        A model taught from a person's sessions may hold only the primitives demonstrated (e.g.
        `rotation` and no grasp); a task needing another one is then refused before anything moves.
        """
        if not self.primitives or not isinstance(name, str) or name in self.primitives:
            return None
        return (f"{what} {name!r} is not in {self.model}, which was trained on {', '.join(self.primitives)} "
                f"only (train it with demonstrations of {name!r}, or use another model)")

    def synergy_problem(self, values: Sequence[float], what: str) -> str | None:
        """Why `values` cannot be synergy values of this model, or None if they can."""
        e = np.asarray(values, float)
        if e.shape != (self.n_synergies,):
            names = ", ".join(f"e{i + 1}" for i in range(self.n_synergies)) if self.n_synergies <= 4 else \
                f"e1, ..., e{self.n_synergies}"
            return (f"{what} has {e.size} synergy value(s); {self.model} has {self.n_synergies} synergies "
                    f"(write [{names}])")
        out = np.flatnonzero((e < self.lo) | (e > self.hi))
        if out.size:
            i = int(out[0])
            return (f"{what}: e{i + 1} = {e[i]:g} is outside the range {self.model} was trained on "
                    f"[{self.trained_lo[i]:.3g}, {self.trained_hi[i]:.3g}] with its margin "
                    f"([{self.lo[i]:.3g}, {self.hi[i]:.3g}])")
        return None


def cell_model(cfg: Any, registry: Any = None) -> Any:
    """The synergy model the cell's synergy backend will load, or None if it is not the `kernelized` one.

    Obtained exactly as `ksyn run` obtains it: the cell's synergy backend is built and connected
    (it loads `synergy.params.model`, else the default model a plugin provides for the cell's hand,
    `ksyn_default_model`), then disconnected again.
    """
    synergy = cfg.backends.get("synergy")
    if synergy is None or synergy.plugin != "kernelized":
        return None
    path = synergy.params.get("model")
    if path is not None and not isinstance(path, str):
        raise UserInputError(f"synergy: 'model' must be a file path, got {path!r}")
    from ksyn_runtime.bus.cell import create_backend, make_clock

    if registry is None:
        from ksyn_runtime.registry import default_registry

        registry = default_registry()
    backend = create_backend(cfg, "synergy", registry, make_clock(cfg))
    backend.connect()
    try:
        return backend.model
    finally:
        backend.disconnect()


def limits_of(model: Any, name: str = "the cell's synergy model") -> CellLimits:
    """The limits of a loaded `SynergyModel`: its synergy count and the range of its primitives' means."""
    means = np.concatenate([np.asarray(p.mean, float) for p in model.primitives.values()])
    return CellLimits(int(model.subspace.n_components), means.min(axis=0), means.max(axis=0), name,
                      primitives=tuple(model.primitives))


def cell_limits(cfg: Any) -> CellLimits | None:
    """`limits_of(cell_model(cfg))`, or None when the cell's synergy backend is another plugin."""
    model = cell_model(cfg)
    if model is None:
        return None
    synergy = cfg.backends["synergy"]
    name = f"model {synergy.params['model']}" if synergy.params.get("model") else "the default synergy model"
    return limits_of(model, name)


def check_against_cell(spec: TaskSpec, limits: CellLimits | None, skills: dict[str, type]) -> list[UserInputError]:
    """Every problem of `spec`'s skill values against `limits`, located at the skill's node."""
    if limits is None:
        return []
    errors: list[UserInputError] = []
    for node in spec.root.walk():
        if node.kind != "skill":
            continue
        check = getattr(skills.get(node.skill), "check_cell", None)
        if check is None:
            continue
        for param, message in check(node.params, limits):
            errors.append(UserInputError(f"{node.skill}: {param!r}: {message}", node.file, node.line, node.col))
    return errors


#: Kinds whose backends are built (never connected) before a run, so their parameter checks run first.
PRECHECKED_KINDS = ("sensor", "hand", "arm")


def check_backends(cfg: Any, registry: Any, kinds: Sequence[str] = PRECHECKED_KINDS) -> list[UserInputError]:
    """The parameter errors of the cell's local sensor, hand and arm backends (safety settings, scene files).

    Each backend is built with its factory, which the plugin contract forbids to touch hardware, and
    dropped unconnected; kinds served by another process (`remote`) are left to that process. A
    plugin that cannot be loaded, or a factory failing otherwise, is left for opening the cell to report.
    A setting several backends read (the one world of a MuJoCo cell's hand, arm and sensor) is said once.
    """
    from ksyn_runtime.bus.cell import create_backend, make_clock

    errors: list[UserInputError] = []
    clock = make_clock(cfg)
    for kind in kinds:
        b = cfg.backends.get(kind)
        if b is None or b.remote:
            continue
        try:
            create_backend(cfg, kind, registry, clock)
        except UserInputError as exc:
            if str(exc) not in {str(e) for e in errors}:
                errors.append(exc)
        except Exception:  # noqa: BLE001 - a missing plugin or other failure: open_cell reports it in context
            continue
    return errors
