"""Segmentation on real scenes: object-level F1 on the four mOSD clouds (issue 3)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ksyn_runtime.perception import PipelineParams, detect, mosd_objects, read_cloud, segmentation_score

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mosd"
SCENES = ("learn0", "learn33", "test0", "test31")


@pytest.fixture(scope="module")
def scenes():
    if not all((DATA / f"{s}.pcd").is_file() for s in SCENES):
        pytest.skip(f"mOSD clouds are absent from {DATA} (a fresh clone has no ../shared)")
    return {s: read_cloud(DATA / f"{s}.pcd") for s in SCENES}


def _f1(cloud, fields, params=None) -> float:
    result = detect(cloud, params=params)
    score = segmentation_score(mosd_objects(fields["label"]), [d.indices for d in result.detections],
                               len(cloud.points))
    return score.f1


def test_mean_f1_over_the_four_mosd_scenes_is_at_least_095(scenes):
    """Issue 3: a detection matches an object at IoU >= 0.5 of points; mean F1 >= 0.95."""
    f1 = {name: _f1(*scenes[name]) for name in SCENES}
    assert np.mean(list(f1.values())) >= 0.95, f1
    assert f1["test31"] == 1.0, f1      # the can standing on the tin is found as its own object


def test_plain_euclidean_clustering_misses_the_stacked_objects(scenes):
    """Without the refinement the can on the tin merges with it: test31 loses two objects."""
    assert _f1(*scenes["test31"], params=PipelineParams(refine=False)) <= 0.8


def test_segmentation_score_counts_matches_at_iou_one_half():
    """IoU 0.5 matches, just below does not; extra detections lower precision."""
    labels = np.array([0, 1, 20, 20, 20, 20, 30, 30, 31, 31])
    objects = mosd_objects(labels)
    assert {k: v.tolist() for k, v in objects.items()} == {2: [2, 3, 4, 5], 3: [6, 7, 8, 9]}
    s = segmentation_score(objects, [np.array([2, 3, 4, 5]), np.array([6, 7]), np.array([0])], 10)
    assert (s.n_matched, s.n_detections, s.n_objects) == (2, 3, 2)
    assert s.precision == pytest.approx(2 / 3) and s.recall == 1.0 and s.f1 == pytest.approx(0.8)
    s = segmentation_score(objects, [np.array([2, 3, 4, 5, 6, 7, 8])], 10)   # IoU 4/7 and 3/8
    assert s.n_matched == 1 and s.ious == (pytest.approx(4 / 7, abs=1e-4), pytest.approx(3 / 8, abs=1e-4))
