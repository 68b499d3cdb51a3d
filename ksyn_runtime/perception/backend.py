"""The core's perception backend `ksyn`: `detect` with the recognition model and Eq. 6.

Cell file (`perception:` section; every key of `params` is optional):

    perception:
      plugin: ksyn
      params:
        model: models/perception.npz     # classifier file (`ksyn train perception`); default:
                                         # the default model a plugin provides for this cell
                                         # (the sim plugin's, for a simulated cell);
                                         # "none": no recognition, every label "unknown"
        pipeline: {voxel_m: 0.005, cluster_eps_m: 0.015}   # any PipelineParams field
    transforms:                          # P_o^b = T_m^b T_c^m P_o^c (Eq. 6)
      cam2marker: {xyz: [0.55, 0.0, 0.55], rpy: [-2.356, 0.0, 1.571]}
      marker2base: [[1, 0, 0, 0.45], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]

Transforms are 4×4 matrices, `{xyz, rpy}` (radians, R = Rz Ry Rx) or `{xyz, quaternion}`
(w, x, y, z); see `ksyn_runtime.perception.pose`. Pipeline parameters may also be given directly in
`params` (`params: {voxel_m: 0.01}`). `transforms` may be passed as a parameter too; the
cell's section is used otherwise.
"""

from __future__ import annotations

import logging
import os
import threading
from dataclasses import fields
from typing import Any

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import BackendSpec
from ksyn_runtime.messages import Cloud, DetectResult

log = logging.getLogger("ksyn.perception")

__all__ = ["BACKENDS", "KsynPerception", "load_classifier"]


#: What to do when no recognition model is configured and no plugin provides one.
NO_MODEL_HINT = ("make one with 'ksyn train perception --out models/perception.npz' and name it "
                 "(perception.params.model in the cell file, --model on the command line; 'none': no "
                 "recognition, every label 'unknown')")


def load_classifier(model: str | None, progress=None, cell: dict[str, Any] | None = None,
                    registry: Any = None) -> Any:
    """The classifier for `model`: a file path, None (the default model) or "none" (no model).

    The default model is the one a plugin provides for `cell` (`ksyn_default_model`, kind
    "perception"); with no plugin providing one, `UserInputError` names `ksyn train perception`.
    """
    from ksyn_runtime.perception.classifier import Classifier

    if model is not None and str(model).lower() == "none":
        return None
    if model is not None:
        return Classifier.load(model)
    if registry is None:
        from ksyn_runtime.registry import default_registry

        registry = default_registry()
    found = registry.default_model("perception", None, cell, progress)
    if found is None:
        where = " for this cell" if cell is not None else ""
        raise UserInputError(f"perception ksyn: no recognition model given and no plugin provides a default "
                             f"one{where}; {NO_MODEL_HINT}")
    return Classifier.load(found) if isinstance(found, str | os.PathLike) else found


class KsynPerception:
    """Perception backend: `detect(cloud, label)` -> `DetectResult` (Algorithm 1 + Eq. 6).

    Construction checks the parameters and transforms (`UserInputError` naming the bad one);
    `connect()` loads the classifier (a plugin may train its default model on first use).
    """

    def __init__(self, model: str | None = None, pipeline: dict[str, Any] | None = None,
                 transforms: Any = None, *, clock: Any = None, cell: Any = None, **params: Any) -> None:
        import numpy as np

        from ksyn_runtime.perception.pipeline import PipelineParams
        from ksyn_runtime.perception.pose import cam2base_from_transforms

        pipeline_keys = frozenset(f.name for f in fields(PipelineParams))
        unknown = set(params) - pipeline_keys
        if unknown:
            raise UserInputError(f"perception ksyn: unknown parameter(s) {', '.join(sorted(unknown))}; "
                                 f"known: model, pipeline, transforms, {', '.join(sorted(pipeline_keys))}")
        try:
            self.params = PipelineParams.from_dict({**(pipeline or {}), **params})
        except (TypeError, ValueError) as exc:
            raise UserInputError(f"perception ksyn: {exc}") from exc
        if transforms is None and isinstance(cell, dict):
            transforms = cell.get("transforms")
        if isinstance(transforms, np.ndarray | list | tuple):
            transforms = {"cam2base": transforms}
        self.cam2base: np.ndarray | None = cam2base_from_transforms(transforms)
        self.model = model
        self.cell = cell if isinstance(cell, dict) else None
        self.clock = clock
        self.classifier: Any = None
        self._connected = False
        self._lock = threading.Lock()

    def connect(self) -> None:
        with self._lock:
            if not self._connected:
                from ksyn_runtime.progress import log_reporter

                self.classifier = load_classifier(self.model, progress=log_reporter(log), cell=self.cell)
                self._connected = True

    def disconnect(self) -> None:
        with self._lock:
            self._connected = False

    def detect(self, cloud: Cloud, label: str | None = None) -> DetectResult:
        """Algorithm 1 on `cloud`: detections best first (only `label`'s if given)."""
        from ksyn_runtime.perception.pipeline import detect

        if not self._connected:
            self.connect()
        return detect(cloud, label, params=self.params, classifier=self.classifier, transforms=self.cam2base)


BACKENDS = [BackendSpec(kind="perception", name="ksyn", factory=KsynPerception,
                        description="RANSAC table + Euclidean clustering + SVM recognition, Eq. 6 pose")]
