"""Training and evaluating the recognition model on data a plugin provides.

The core does not make recognition data: it asks the registry (`ksyn_training_data`, kind
"perception") for a `Dataset` of feature vectors, one per object instance, and fits or scores the
`Classifier` on it. The built-in `sim` plugin renders each object alone on the simulated table
(the paper's Sec. III-B: 24 objects in 10 orientations); another plugin may serve recorded data.
Without a plugin that answers, `request_dataset` fails with a message saying so.

Evaluation uses fresh instances: another seed (`EVAL_SEED_OFFSET` past the training seed), so other
positions, orientations and noise.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.perception.classifier import UNKNOWN, Classifier

#: How training instances may be segmented, and where the camera may stand (see the sim plugin).
SEGMENTATIONS = ("pipeline", "ground-truth")
VIEWPOINTS = ("random", "fixed")
#: Seed offset of evaluation data, so that it never repeats a training instance.
EVAL_SEED_OFFSET = 1000
#: The SVM's C of `ksyn train perception` (and of the default model).
DEFAULT_C = 10.0

Progress = Callable[[str], None]


@dataclass
class Dataset:
    """Feature vectors `X` (n, F), labels `y` and each instance's pose `(x, y, yaw_rad)`.

    `n_points` is each instance's number of segmented points; `missed` names, per instance the
    segmentation did not find, its object (such instances are not in `X` unless a fallback took
    their ground-truth segment).
    """

    X: np.ndarray
    y: list[str]
    poses: list[tuple[float, float, float]]
    n_points: list[int]
    missed: list[str]


def request_dataset(registry: Any = None, *, objects: Sequence[str], n_orientations: int, seed: int,
                    segmentation: str = "pipeline", viewpoints: str = "random", fallback: bool = False,
                    cell: dict[str, Any] | None = None, progress: Progress | None = None) -> Dataset:
    """Recognition data from the first plugin that provides it (`ksyn_training_data`).

    Raises `UserInputError` when no plugin provides recognition data (the `sim` plugin absent or
    disabled with `KSYN_DISABLE_PLUGINS`).
    """
    if segmentation not in SEGMENTATIONS:
        raise ValueError(f"unknown segmentation {segmentation!r}; use one of {', '.join(SEGMENTATIONS)}")
    if viewpoints not in VIEWPOINTS:
        raise ValueError(f"unknown viewpoints {viewpoints!r}; use one of {', '.join(VIEWPOINTS)}")
    if registry is None:
        from ksyn_runtime.registry import default_registry

        registry = default_registry()
    data = registry.training_data("perception", None, cell, objects=list(objects), n_orientations=n_orientations,
                                  seed=seed, segmentation=segmentation, viewpoints=viewpoints, fallback=fallback,
                                  progress=progress)
    if data is None:
        raise UserInputError("no plugin provides recognition training data (the 'sim' plugin renders it: "
                             "is it installed and not blocked by KSYN_DISABLE_PLUGINS?)")
    return data


def fit(data: Dataset, *, C: float = DEFAULT_C, seed: int = 0, meta: dict[str, Any] | None = None,
        progress: Progress | None = None) -> Classifier:
    """Fit the recognition model on `data`; `meta` is stored in the model file."""
    if progress and data.missed:
        progress(f"the pipeline missed {len(data.missed)} instances ({', '.join(sorted(set(data.missed)))}); "
                 "using their ground-truth segments")
    if progress:
        progress(f"fitting the SVM on {len(data.y)} instances of {len(set(data.y))} objects")
    return Classifier.fit(data.X, data.y, C=C, seed=seed, meta=meta)


def train(*, n_orientations: int = 10, seed: int = 0, C: float = DEFAULT_C, objects: Sequence[str] | None = None,
          segmentation: str = "pipeline", viewpoints: str = "random", registry: Any = None,
          cell: dict[str, Any] | None = None, progress: Progress | None = None) -> tuple[Classifier, Dataset]:
    """Ask for the training set and fit the recognition model; returns the model and its data.

    The pipeline may miss a thin object (the 10 mm phone against its table band): such instances
    fall back to their ground-truth segments, so every object keeps its training instances.
    """
    from ksyn_runtime.objects import TRAINING_OBJECTS

    objects = list(TRAINING_OBJECTS if objects is None else objects)
    data = request_dataset(registry, objects=objects, n_orientations=n_orientations, seed=seed,
                           segmentation=segmentation, viewpoints=viewpoints, fallback=True, cell=cell,
                           progress=progress)
    meta = {"training": {"n_orientations": n_orientations, "seed": seed, "objects": objects,
                         "segmentation": segmentation, "viewpoints": viewpoints, "missed": data.missed}}
    return fit(data, C=C, seed=seed, meta=meta, progress=progress), data


def evaluate(model: Classifier, *, n_orientations: int = 10, seed: int = EVAL_SEED_OFFSET,
             objects: Sequence[str] | None = None, segmentation: str = "pipeline", viewpoints: str = "random",
             registry: Any = None, progress: Progress | None = None) -> dict[str, Any]:
    """Accuracy and the confusion matrix of `model` on fresh instances (see `score`)."""
    objects = list(objects) if objects is not None else list(model.classes)
    data = request_dataset(registry, objects=objects, n_orientations=n_orientations, seed=seed,
                           segmentation=segmentation, viewpoints=viewpoints, progress=progress)
    return {**score(model, data, objects), "seed": seed, "segmentation": segmentation, "viewpoints": viewpoints,
            "n_orientations": n_orientations}


def score(model: Classifier, data: Dataset, objects: Sequence[str]) -> dict[str, Any]:
    """Accuracy and the row-normalised confusion matrix of `model` on `data`.

    `accuracy` counts an "unknown" answer as wrong; `top1_accuracy` takes the most probable class
    regardless of the unknown threshold; `end_to_end_accuracy` also counts the instances the
    segmentation missed as wrong. `confusion[i][j]`: the fraction of class i labelled j (columns:
    `classes` then "unknown"). Instances the segmentation missed are counted in `missed` and left
    out of the accuracy.
    """
    if not data.y:
        raise ValueError("evaluation found no instance to classify (segmentation missed every object)")
    results = model.predict(data.X)
    labels = [r[0] for r in results]
    top1 = [model.classes[int(np.argmax([r[2][c] for c in model.classes]))] for r in results]
    columns = list(model.classes) + [UNKNOWN]
    col = {c: j for j, c in enumerate(columns)}
    rows = list(objects)
    counts = np.zeros((len(rows), len(columns)))
    for truth, label in zip(data.y, labels, strict=True):
        counts[rows.index(truth), col[label]] += 1
    confusion = counts / np.maximum(counts.sum(axis=1, keepdims=True), 1)
    correct = np.array([t == p for t, p in zip(data.y, labels, strict=True)])
    correct1 = np.array([t == p for t, p in zip(data.y, top1, strict=True)])
    mistakes = [{"truth": t, "label": p, "score": round(r[1], 3)}
                for t, p, r in zip(data.y, labels, results, strict=True) if t != p]
    return {"accuracy": float(correct.mean()), "top1_accuracy": float(correct1.mean()), "n": len(data.y),
            "unknown_rate": float(np.mean([p == UNKNOWN for p in labels])),
            "missed": len(data.missed), "missed_objects": sorted(set(data.missed)),
            "rows": rows, "columns": columns, "confusion": confusion.round(4).tolist(),
            # classes with no segmented instance (all missed) have no accuracy: None
            "per_class_accuracy": {r: (float(confusion[i, col[r]]) if r in col else 0.0) if counts[i].sum() else None
                                   for i, r in enumerate(rows)},
            "end_to_end_accuracy": float(correct.sum() / (len(data.y) + len(data.missed))),
            "mistakes": mistakes}
