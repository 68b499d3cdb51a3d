"""CLI: ksyn sim demos, ksyn train synergies, ksyn model info, ksyn bench synergies."""

from __future__ import annotations

import json

import pytest

from ksyn_runtime.cli import main
from ksyn_runtime.synergy.model import SynergyModel


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    assert main(["sim", "demos", "--out", str(out), "--per-object", "2", "--seed", "3",
                 "--objects", "bulb", "lemon", "cup", "eraser", "coke_can", "tic_tac"]) == 0
    return out


@pytest.fixture(scope="module")
def model_file(demo_dir, tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "m.npz"
    assert main(["train", "synergies", str(demo_dir / "train"), "--out", str(path)]) == 0
    return path


def _no_traceback(captured) -> None:
    assert "Traceback" not in captured.err and "Traceback" not in captured.out


def test_sim_demos_writes_both_splits(demo_dir, capsys):
    """'ksyn sim demos' writes training and test objects to separate folders, marked as simulated."""
    train = sorted(p.name for p in (demo_dir / "train").glob("*.csv"))
    test = sorted(p.name for p in (demo_dir / "test").glob("*.csv"))
    assert "bulb_tripod_00.csv" in train and "lemon_rotation_01.csv" in train
    assert "cup_power_00.csv" in test and "tic_tac_precision_01.csv" in test
    assert "not human data" in (demo_dir / "train" / "bulb_tripod_00.csv").read_text()


def test_train_and_info(model_file, capsys):
    """Training writes a model; 'model info' describes hand, joints, components, primitives and objects."""
    assert main(["model", "info", str(model_file)]) == 0
    out = capsys.readouterr().out
    assert "hand        inspire" in out and "thumb_rotation" in out
    assert "components  2" in out and "primitive   rotation" in out and "lemon" in out
    assert main(["model", "info", str(model_file), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["hand"] == "inspire" and info["n_components"] == 2
    assert {p["name"] for p in info["primitives"]} == {"tripod", "precision", "power", "rotation",
                                                       "translation", "press"}
    assert info["objects"] == ["bulb", "coke_can", "eraser", "lemon"]
    assert len(info["explained_variance_ratio"]) == 6


def test_model_file_round_trip(model_file, tmp_path, capsys):
    """A loaded model saves to the same arrays, and its description is unchanged."""
    a = SynergyModel.load(model_file)
    b = SynergyModel.load(a.save(tmp_path / "copy.npz"))
    assert a.describe() == b.describe()
    (tmp_path / "empty").mkdir()
    assert main(["train", "synergies", str(tmp_path / "empty"), "--out", str(tmp_path / "x.npz")]) == 2
    captured = capsys.readouterr()
    assert "holds no *.csv demonstrations" in captured.err
    _no_traceback(captured)


def test_train_components_option(demo_dir, tmp_path, capsys):
    """--components sets the synergies kept; more than the hand's joints is refused."""
    assert main(["train", "synergies", str(demo_dir / "train"), "--out", str(tmp_path / "m3.npz"),
                 "--components", "3"]) == 0
    assert SynergyModel.load(tmp_path / "m3.npz").subspace.n_components == 3
    assert main(["train", "synergies", str(demo_dir / "train"), "--out", str(tmp_path / "m9.npz"),
                 "--components", "9"]) == 2
    err = capsys.readouterr().err
    assert "n_components must be in 1..6" in err
    _no_traceback(capsys.readouterr())


def test_bad_demo_exits_2_with_file_and_line(demo_dir, tmp_path, capsys):
    """A broken demonstration file: exit 2, the message names file and line, no traceback."""
    src = (demo_dir / "train" / "bulb_tripod_00.csv").read_text().splitlines()
    src[12] = src[12].replace(src[12].split(",")[2], "nan", 1)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(src) + "\n")
    assert main(["train", "synergies", str(bad), str(demo_dir / "train"), "--out", str(tmp_path / "m.npz")]) == 2
    captured = capsys.readouterr()
    assert f"{bad}:13:" in captured.err and "finite" in captured.err
    _no_traceback(captured)
    assert main(["train", "synergies", str(tmp_path / "missing"), "--out", str(tmp_path / "m.npz")]) == 2
    assert "no such file or folder" in capsys.readouterr().err


def test_info_refuses_bad_files(model_file, tmp_path, capsys):
    """Not a model, a pickle, or a model for another hand: exit 2 with the reason."""
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"hello")
    assert main(["model", "info", str(junk)]) == 2
    assert "junk.npz: not a ksyn synergy model file (not an .npz archive)" in capsys.readouterr().err
    assert main(["model", "info", str(model_file), "--hand", "allegro"]) == 2
    captured = capsys.readouterr()
    assert "model is for hand 'inspire', expected 'allegro'" in captured.err
    _no_traceback(captured)
    model = SynergyModel.load(model_file)
    other = SynergyModel(model.subspace, list(model.primitives.values()), hand="allegro")
    other.save(tmp_path / "allegro.npz")
    assert main(["model", "info", str(tmp_path / "allegro.npz"), "--hand", "inspire"]) == 2
    assert "model is for hand 'allegro'" in capsys.readouterr().err


def test_bench_synergies_json_and_plot(tmp_path, capsys):
    """'ksyn bench synergies' prints NSE/PA per method as JSON and writes the Fig. 7 plot."""
    png = tmp_path / "fig7.png"
    assert main(["bench", "synergies", "--json", "--plot", str(png), "--per-object", "2",
                 "--components", "2"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["components"] == [2]
    assert {"kernelized", "manipulation", "complex"} <= set(result["methods"])
    assert "nse_at_2" in result["summary"]["kernelized"]
    assert len(result["train_objects"]) == 24 and len(result["test_objects"]) == 6
    assert all(len(m["nse"]) == 1 for m in result["methods"].values())
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert main(["bench", "synergies", "--plot", str(tmp_path / "fig.pdf")]) == 2
    assert "--plot must name a .png" in capsys.readouterr().err
