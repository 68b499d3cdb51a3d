"""The synergy backend `kernelized`: a `SynergyModel` served to the runtime (protocol `SynergyBackend`).

Cell config example:

    synergy:
      backend: kernelized
      params: {model: models/hand.ksyn.npz}   # optional; default: a plugin's default model

The hand is the cell's (`ksyn_runtime.hands.cell.cell_hand_name`: `hand.params.spec` or the hand
plugin's name), or the `hand` parameter. Without `model` the backend asks the plugins for a
default model of its hand on this cell (`ksyn_default_model`, kind "synergy"; the sim plugin
answers for a simulated cell, training it on first use, < 20 s); with no answer `connect()` fails
naming `ksyn train synergies`. Requests are the dicts documented in `ksyn_runtime.backends`.
Planning runs with BLAS limited to one thread (`ksyn_runtime.blas.blas_threads`): the matrices are
small and a multi-threaded OpenBLAS on a busy machine is many times slower on them.
"""

from __future__ import annotations

import logging
import os
from typing import Any

import numpy as np

from ksyn_runtime.blas import blas_threads
from ksyn_runtime.errors import DeviceNotConnectedError, UserInputError
from ksyn_runtime.hookspecs import BackendSpec
from ksyn_runtime.messages import SynergyTrajectory

log = logging.getLogger("ksyn.synergy")


def width_from_extent(extent_m: Any) -> float:
    """The grasp width (m): the smaller horizontal side of an object's extent (3,)."""
    ext = np.asarray(extent_m, float)
    if ext.shape != (3,) or not np.all(np.isfinite(ext)) or np.any(ext <= 0):
        raise UserInputError(f"extent_m must be 3 positive side lengths in metres, got {extent_m!r}")
    return float(min(ext[0], ext[1]))


def default_model(hand: str, cell: dict[str, Any] | None = None, registry: Any = None, progress: Any = None):
    """The default synergy model of `hand` that a plugin provides for `cell` (`ksyn_default_model`).

    Raises `UserInputError` naming `ksyn train synergies` when no plugin provides one, and
    `ModelFileError` when the provided model is for another hand.
    """
    from ksyn_runtime.errors import ModelFileError
    from ksyn_runtime.synergy.model import SynergyModel

    if registry is None:
        from ksyn_runtime.registry import default_registry

        registry = default_registry()
    found = registry.default_model("synergy", hand, cell, progress)
    if found is None:
        raise UserInputError(f"synergy kernelized: no model file given (synergy.params.model) and no plugin "
                             f"provides a default synergy model for hand {hand!r} on this cell; make one with "
                             f"'ksyn train synergies DEMOS --out models/{hand}.ksyn.npz' and set "
                             f"synergy.params.model to it")
    if isinstance(found, str | os.PathLike):
        return SynergyModel.load(found, hand=hand)
    if getattr(found, "hand", hand) != hand:
        raise ModelFileError(f"the default synergy model a plugin provides is for hand {found.hand!r}, "
                             f"not {hand!r}", "<default model>")
    return found


class KernelizedSynergyBackend:
    """Plans grasps and manipulations with a kernelized synergy model (KMP over a synergy subspace).

    Args:
        model: path of a model file (`ksyn train synergies`); None = a plugin's default model.
        hand: the name of the hand's spec; default the cell's hand. A model for another hand is refused.
        clock, cell: passed by the runtime to every backend; `cell` names the hand and is what a
            plugin's default model is asked for.
    """

    def __init__(self, model: str | None = None, hand: str | None = None, dt_s: float = 0.01,
                 clock: Any = None, cell: Any = None, **unknown: Any) -> None:
        from ksyn_runtime.hands.cell import cell_hand_name

        if unknown:              # a typo such as `synergy.params.modle` must not fall back to the default model
            raise UserInputError(f"synergy kernelized: unknown parameter(s) {', '.join(sorted(unknown))}; "
                                 "known: model, hand, dt_s")
        self.model_path = model
        if hand is None and cell:
            try:
                hand = cell_hand_name(cell)
            except ValueError:              # a cell without a hand: only a model file will do
                hand = None
        self.hand = hand
        self.dt_s = float(dt_s)
        self.cell = cell if isinstance(cell, dict) else None
        self.model = None

    def connect(self) -> None:
        """Load the model file, or the default model a plugin provides for this hand and cell."""
        if self.model is not None:
            return
        if self.model_path:
            from ksyn_runtime.safeyaml import regular_file
            from ksyn_runtime.synergy.model import SynergyModel

            self.model = SynergyModel.load(regular_file(self.model_path, "synergy model file"), hand=self.hand)
        else:
            if self.hand is None:
                raise UserInputError("synergy backend: no hand to make the default model for; give hand=NAME "
                                     "(a published hand, see 'ksyn plugins') or a model= file")
            from ksyn_runtime.progress import log_reporter

            self.model = default_model(self.hand, self.cell, progress=log_reporter(log))

    def disconnect(self) -> None:
        self.model = None

    def _loaded(self):
        if self.model is None:
            raise DeviceNotConnectedError("synergy backend: call connect() first")
        return self.model

    def plan_grasp(self, request: dict[str, Any]) -> SynergyTrajectory:
        """A grasp plan: `primitive`, `label`, `extent_m`, optional `end_point`, `duration_s`."""
        model = self._loaded()
        obj = {k: request.get(k) for k in ("label", "extent_m", "end_point", "offset_m")}
        try:
            with blas_threads():
                    return model.plan_grasp(obj, primitive=request.get("primitive"),
                                        duration_s=request.get("duration_s"), dt_s=self.dt_s)
        except ValueError as exc:
            raise UserInputError(f"grasp request: {exc}") from exc

    def plan_manipulation(self, request: dict[str, Any]) -> SynergyTrajectory:
        """A manipulation plan: `primitive`, `via_points`, `priorities`, `start`, `duration_s`."""
        model = self._loaded()
        try:
            with blas_threads():
                return model.plan_manipulation(request["primitive"], via_points=request.get("via_points") or (),
                                               priorities=request.get("priorities"), start=request.get("start"),
                                               duration_s=request.get("duration_s"), dt_s=self.dt_s)
        except KeyError as exc:
            raise UserInputError(f"manipulation request: missing {exc}") from exc
        except ValueError as exc:
            raise UserInputError(f"manipulation request: {exc}") from exc


BACKENDS = [
    BackendSpec(kind="synergy", name="kernelized", factory=KernelizedSynergyBackend,
                description="kernelized synergies: PCA subspace, GMR references, KMP adaptation (Eqs. 1-3, 7, 8)"),
]
