"""The synergy backend ``kernelized``: a ``SynergyModel`` served to the runtime (protocol ``SynergyBackend``).

Cell config example::

    synergy:
      backend: kernelized
      model: models/inspire.ksyn.npz     # optional; default: the cached default model

Without ``model`` the backend uses ``training.default_model()`` (built from simulated demonstrations
on first use and cached, < 20 s). Requests are the dicts documented in ``ksyn_runtime.backends``.
Planning runs with BLAS limited to one thread (``training.single_blas_thread``): the matrices are
small and a multi-threaded OpenBLAS on a busy machine is many times slower on them.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from ksyn_runtime.errors import DeviceNotConnectedError, UserInputError
from ksyn_runtime.hookspecs import BackendSpec
from ksyn_runtime.messages import SynergyTrajectory
from ksyn_runtime.synergy.training import single_blas_thread

log = logging.getLogger("ksyn.synergy")


def width_from_extent(extent_m: Any) -> float:
    """The grasp width (m): the smaller horizontal side of an object's extent (3,)."""
    ext = np.asarray(extent_m, float)
    if ext.shape != (3,) or not np.all(np.isfinite(ext)) or np.any(ext <= 0):
        raise UserInputError(f"extent_m must be 3 positive side lengths in metres, got {extent_m!r}")
    return float(min(ext[0], ext[1]))


class KernelizedSynergyBackend:
    """Plans grasps and manipulations with a kernelized synergy model (KMP over a synergy subspace).

    Args:
        model: path of a model file (``ksyn train synergies``); None = the default model.
        hand: the hand the cell uses; a model for another hand is refused.
        clock, cell: passed by the runtime to every backend; not needed here.
    """

    def __init__(self, model: str | None = None, hand: str = "inspire", dt_s: float = 0.01,
                 clock: Any = None, cell: Any = None, **_ignored: Any) -> None:
        self.model_path = model
        self.hand = hand
        self.dt_s = float(dt_s)
        self.model = None

    def connect(self) -> None:
        """Load the model file (or the default model)."""
        if self.model is not None:
            return
        if self.model_path:
            from ksyn_runtime.synergy.model import SynergyModel

            self.model = SynergyModel.load(self.model_path, hand=self.hand)
        else:
            from ksyn_runtime.synergy.training import default_model

            self.model = default_model(progress=log.info)

    def disconnect(self) -> None:
        self.model = None

    def _loaded(self):
        if self.model is None:
            raise DeviceNotConnectedError("synergy backend: call connect() first")
        return self.model

    def plan_grasp(self, request: dict[str, Any]) -> SynergyTrajectory:
        """A grasp plan: ``primitive``, ``label``, ``extent_m``, optional ``end_point``, ``duration_s``."""
        model = self._loaded()
        obj = {k: request.get(k) for k in ("label", "extent_m", "end_point", "offset_m")}
        try:
            with single_blas_thread():
                    return model.plan_grasp(obj, primitive=request.get("primitive"),
                                        duration_s=request.get("duration_s"), dt_s=self.dt_s)
        except ValueError as exc:
            raise UserInputError(f"grasp request: {exc}") from exc

    def plan_manipulation(self, request: dict[str, Any]) -> SynergyTrajectory:
        """A manipulation plan: ``primitive``, ``via_points``, ``priorities``, ``start``, ``duration_s``."""
        model = self._loaded()
        try:
            with single_blas_thread():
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
