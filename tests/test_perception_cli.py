"""`ksyn detect` / `ksyn eval segmentation`: JSON contract, --indices, exit 2 on bad files."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from _perception_synth import box_surface, scene

from ksyn_runtime.cli import main
from ksyn_runtime.messages import Cloud
from ksyn_runtime.perception.io import write_pcd

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mosd"


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    cloud, truth = scene([box_surface((-0.15, 0.8), (0.08, 0.12, 0.06)), box_surface((0.12, 0.85), (0.1, 0.06, 0.1))],
                         seed=7)
    path = tmp_path_factory.mktemp("cli") / "two_boxes.pcd"
    write_pcd(path, cloud, {"label": np.where(truth >= 0, 20 + 10 * truth, 1).astype(np.uint32)}, data="binary")
    return path, cloud, truth


def _run(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_detect_json_has_exactly_the_contract_keys(capsys, scene_file):
    """detections[label, score, centroid, extent, points], plane[4], timing_ms with read and total; no indices."""
    path, _, _ = scene_file
    code, out, _ = _run(capsys, "detect", path, "--json")
    assert code == 0
    doc = json.loads(out)
    assert set(doc) == {"detections", "plane", "timing_ms"}
    assert len(doc["detections"]) == 2 and len(doc["plane"]) == 4
    for det in doc["detections"]:
        assert set(det) == {"label", "score", "centroid", "extent", "points"}
        assert det["label"] == "unknown" and len(det["centroid"]) == 3 and len(det["extent"]) == 3
    timing = doc["timing_ms"]
    assert {"read", "plane", "cluster", "total"} <= set(timing) and list(timing)[0] == "read"
    assert timing["total"] >= timing["read"] > 0


def test_detect_indices_point_into_the_file_in_file_order(capsys, scene_file):
    """--indices lists each object's points in file order, and they are that object's points."""
    path, cloud, truth = scene_file
    code, out, _ = _run(capsys, "detect", path, "--json", "--indices")
    assert code == 0
    for det in json.loads(out)["detections"]:
        idx = np.array(det["indices"])
        assert len(idx) == det["points"] and np.all(np.diff(idx) > 0)
        owners = truth[idx]
        assert np.mean(owners == np.bincount(owners[owners >= 0]).argmax()) > 0.95
        np.testing.assert_allclose(np.nanmean(cloud.points[idx], axis=0), det["centroid"], atol=1e-4)


def test_detect_text_output(capsys, scene_file):
    """Without --json one line per object."""
    code, out, _ = _run(capsys, "detect", scene_file[0])
    assert code == 0 and "2 object(s)" in out and out.count("unknown") == 2


def _pcd_bytes(n: int, data: str, fields: str = "x y z", body: bytes = b"") -> bytes:
    k = len(fields.split())
    head = (f"VERSION 0.7\nFIELDS {fields}\nSIZE {' '.join(['4'] * k)}\nTYPE {' '.join(['F'] * k)}\n"
            f"COUNT {' '.join(['1'] * k)}\nWIDTH {n}\nHEIGHT 1\nPOINTS {n}\nDATA {data}\n")
    return head.encode() + body


@pytest.mark.parametrize("content, problem", [
    (_pcd_bytes(100, "binary", body=b"\0" * 40), "truncated"),
    (_pcd_bytes(4, "binary_compressed", body=struct.pack("<II", 3, 48) + bytes([40, 9, 9])), "corrupt LZF"),
    (_pcd_bytes(1, "binary", "x y z weird", b"\0" * 16), "unknown field(s) weird"),
    (_pcd_bytes(0, "binary"), "empty cloud"),
    (_pcd_bytes(3, "ascii", body=b"nan nan nan\nnan nan nan\nnan nan nan\n"), "every point is NaN"),
    (b"\x89PNG\r\n\x1a\n", "not a PCD"),
])
def test_detect_exits_2_naming_the_file_and_the_problem(capsys, tmp_path, content, problem):
    """Truncated, corrupt, unknown fields, empty, all NaN, not a PCD: exit 2, one line, no traceback."""
    path = tmp_path / "broken.pcd"
    path.write_bytes(content)
    code, out, err = _run(capsys, "detect", path, "--json")
    errors = [line for line in err.splitlines() if line.startswith("ksyn: error: ")]
    assert len(errors) == 1 and str(path) in errors[0] and problem in errors[0]
    assert code == 2 and json.loads(out) == {"status": "ERROR", "error": errors[0][len("ksyn: error: "):], "exit": 2}
    assert "Traceback" not in err


def test_detect_exits_2_when_there_is_no_table(capsys, tmp_path):
    """A cloud with no plane in it: exit 2 with the reason."""
    path = tmp_path / "blob.pcd"
    write_pcd(path, Cloud(points=np.random.default_rng(0).uniform(-1, 1, (2000, 3)).astype(np.float32)))
    code, _, err = _run(capsys, "detect", path)
    assert code == 2 and "no table plane" in err and str(path) in err


def test_detect_label_needs_a_model_and_missing_model_is_an_error(capsys, scene_file):
    """--label without --model, or a model file that is not there: exit 2."""
    code, _, err = _run(capsys, "detect", scene_file[0], "--label", "lemon")
    assert code == 2 and "--label needs a recognition model" in err
    code, _, err = _run(capsys, "detect", scene_file[0], "--model", "/nonexistent/model.npz")
    assert code == 2 and "model file not found" in err


def test_eval_segmentation_on_our_labelled_file(capsys, scene_file):
    """A labelled file in mOSD's scheme: both objects matched, F1 1.0, JSON per scene and mean."""
    code, out, _ = _run(capsys, "eval", "segmentation", scene_file[0], "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["mean_f1"] == 1.0 and doc["scenes"][0]["matched"] == 2


def test_eval_segmentation_needs_a_label_field(capsys, tmp_path):
    """A cloud without labels: exit 2 naming the file."""
    path = tmp_path / "nolabel.pcd"
    write_pcd(path, Cloud(points=np.zeros((5, 3), np.float32)))
    code, _, err = _run(capsys, "eval", "segmentation", path)
    assert code == 2 and "no 'label' field" in err and str(path) in err


def test_eval_segmentation_prints_the_mosd_table(capsys):
    """On the real mOSD scenes the printed mean F1 is at least 0.95."""
    files = sorted(DATA.glob("*.pcd"))
    if len(files) < 4:
        pytest.skip(f"mOSD clouds are absent from {DATA}")
    code, out, _ = _run(capsys, "eval", "segmentation", *files)
    assert code == 0
    mean = float(out.strip().splitlines()[-1].split(":")[1].split()[0])
    assert mean >= 0.95 and "test31.pcd" in out
