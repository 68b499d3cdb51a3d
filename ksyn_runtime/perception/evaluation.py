"""Object-level segmentation scores against labelled clouds (mOSD).

A detection *matches* a ground-truth object when the intersection over union of their point sets is
at least 0.5; since two detections cannot both overlap one object by more than half, the matching
is unique without any assignment step. Precision = matches / detections, recall = matches /
objects, F1 their harmonic mean (1.0 for an empty scene with no detections).

mOSD labels (README of the data): 0 invalid, 1..9 table, 20..29 object 1, 30..39 object 2, ...: the
object id is label // 10 for labels >= 20 (parts of one object share it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["SegmentationScore", "evaluate_files", "mosd_objects", "segmentation_score"]


@dataclass(frozen=True)
class SegmentationScore:
    """Scores of one scene; `ious` is the best IoU of each ground-truth object, in id order."""

    f1: float
    precision: float
    recall: float
    n_objects: int
    n_detections: int
    n_matched: int
    ious: tuple[float, ...]

    def to_dict(self) -> dict:
        return {"f1": self.f1, "precision": self.precision, "recall": self.recall,
                "objects": self.n_objects, "detections": self.n_detections, "matched": self.n_matched,
                "ious": list(self.ious)}


def mosd_objects(labels) -> dict[int, np.ndarray]:
    """Ground-truth objects of an mOSD label field: `{object id: point indices}`."""
    lab = np.asarray(labels).astype(np.int64).reshape(-1)
    obj = np.where(lab >= 20, lab // 10, 0)
    order = np.argsort(obj, kind="stable")
    ids, starts = np.unique(obj[order], return_index=True)
    bounds = list(starts) + [len(order)]
    return {int(i): np.sort(order[bounds[k]:bounds[k + 1]]) for k, i in enumerate(ids) if i > 0}


def segmentation_score(objects: dict[int, np.ndarray], detections: Sequence[np.ndarray],
                       n_points: int, iou_threshold: float = 0.5) -> SegmentationScore:
    """Object-level F1 of `detections` (point-index arrays) against `objects` (`mosd_objects`)."""
    owner = np.zeros(n_points, dtype=np.int64)
    for oid, idx in objects.items():
        owner[idx] = oid
    ids = sorted(objects)
    best = {oid: 0.0 for oid in ids}
    matched = 0
    for det in detections:
        det = np.unique(np.asarray(det, dtype=np.int64))
        hits = np.bincount(owner[det], minlength=max(ids, default=0) + 1)
        hit_any = False
        for oid in ids:
            inter = int(hits[oid])
            if inter == 0:
                continue
            iou = inter / (len(det) + len(objects[oid]) - inter)
            best[oid] = max(best[oid], iou)
            if iou >= iou_threshold:
                hit_any = True
        matched += hit_any
    n_obj, n_det = len(ids), len(detections)
    if n_obj == 0 and n_det == 0:
        return SegmentationScore(1.0, 1.0, 1.0, 0, 0, 0, ())
    precision = matched / n_det if n_det else 0.0
    recall = matched / n_obj if n_obj else 0.0
    f1 = 2 * precision * recall / (precision + recall) if matched else 0.0
    return SegmentationScore(f1, precision, recall, n_obj, n_det, matched,
                             tuple(round(best[o], 4) for o in ids))


def evaluate_files(files: list[str]) -> dict:
    """Per-scene object-level F1 of `detect` on labelled mOSD clouds, and their mean (`ksyn eval segmentation`).

    Raises `UserInputError` for a file without a `label` field.
    """
    from ksyn_runtime.errors import UserInputError
    from ksyn_runtime.perception.io import read_cloud
    from ksyn_runtime.perception.pipeline import detect

    scenes = []
    for path in files:
        cloud, fields = read_cloud(path)
        if "label" not in fields:
            raise UserInputError("no 'label' field: not a labelled cloud (mOSD has FIELDS label x y z rgba)", path)
        result = detect(cloud)
        score = segmentation_score(mosd_objects(fields["label"]), [d.indices for d in result.detections],
                                   len(cloud.points))
        scenes.append({"file": str(path), **score.to_dict(),
                       "total_ms": round(result.timing_ms.get("total", 0.0), 2)})
    mean = sum(s["f1"] for s in scenes) / len(scenes)
    return {"scenes": scenes, "mean_f1": mean}
