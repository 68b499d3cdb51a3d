"""A stranger's review: user journeys fed hostile input, each a one-line error and exit 2.

Every case here was a traceback, a hang, a silent success or a destroyed file before its fix.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer
from test_hostile_input import assert_one_line_exit_2

from ksyn_runtime.cli import main
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.teleop.keyfile import load_keypoints


def _json_log(path: Path) -> Path:
    """A small valid MCAP file with one JSON channel `/a` (what `ksyn log export` reads)."""
    buf = io.BytesIO()
    w = Writer(buf)
    w.start(profile="", library="test")
    sid = w.register_schema("a", "jsonschema", json.dumps({"type": "object"}).encode())
    cid = w.register_channel("/a", "json", sid)
    for i in range(5):
        w.add_message(cid, log_time=i, data=json.dumps({"x": i}).encode(), publish_time=i)
    w.finish()
    path.write_bytes(buf.getvalue())
    return path


def _one_line_exit_2(argv: list[str], capsys, words: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    assert words in err, err
    assert len(err.strip().splitlines()) == 1, err
    return err


# -- outputs never destroy inputs, and a folder is no output file --------------------------------------
def test_log_export_refuses_to_write_its_csv_over_the_log(tmp_path, capsys):
    log = _json_log(tmp_path / "run.mcap")
    before = log.read_bytes()
    _one_line_exit_2(["log", "export", str(log), "--topic", "/a", "--csv", str(log)], capsys, "also an input")
    assert log.read_bytes() == before


def test_log_export_writes_the_csv(tmp_path, capsys):
    log = _json_log(tmp_path / "run.mcap")
    out = tmp_path / "a.csv"
    assert main(["log", "export", str(log), "--topic", "/a", "--csv", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[0] == "log_time_s,x" and len(lines) == 6 and lines[-1].endswith(",4")


@pytest.mark.parametrize("argv", [
    ["log", "export", "LOG", "--topic", "/a", "--csv", "DIR"],
    ["log", "layout", "--cell", "sim", "--out", "DIR"],
])
def test_a_folder_as_the_output_file_is_a_one_line_error(argv, tmp_path, capsys):
    log = _json_log(tmp_path / "run.mcap")
    argv = [str(log) if a == "LOG" else str(tmp_path) if a == "DIR" else a for a in argv]
    _one_line_exit_2(argv, capsys, "is a folder")


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("demos")
    assert main(["sim", "demos", "--out", str(out), "--per-object", "2", "--objects", "bulb", "lemon"]) == 0
    return out / "train"


def test_train_synergies_refuses_to_write_the_model_over_a_demonstration(demos, capsys):
    victim = sorted(demos.glob("*.csv"))[0]
    before = victim.read_bytes()
    _one_line_exit_2(["train", "synergies", str(demos), "--out", str(victim)], capsys, "also an input")
    assert victim.read_bytes() == before


def test_train_synergies_to_a_folder_is_a_one_line_error(demos, tmp_path, capsys):
    _one_line_exit_2(["train", "synergies", str(demos), "--out", str(tmp_path)], capsys, "is a folder")
    assert list(tmp_path.iterdir()) == []


# -- a log folder that cannot be one is a user mistake found before the cell opens -----------------------
def test_run_with_a_file_as_the_log_folder_is_exit_2_before_the_cell_opens(tmp_path, capsys):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("x")
    task = str(Path(__file__).resolve().parents[1] / "tasks" / "mount_bulb.yaml")
    err = _one_line_exit_2(["run", task, "--log-dir", str(blocker), "--quiet"], capsys, "is a file, not a folder")
    assert "opening cell" not in err
    assert blocker.read_text() == "x"


# -- keypoint recordings: read like every other user file ------------------------------------------------
def _npz_named_npy(path: Path) -> Path:
    buf = io.BytesIO()
    np.savez(buf, a=np.zeros((3, 21, 3)))
    path.write_bytes(buf.getvalue())
    return path


@pytest.mark.parametrize("name, make, words", [
    ("empty.npy", lambda p: p.write_bytes(b""), "not a numpy array file"),
    ("archive.npy", _npz_named_npy, "an .npz archive?"),
    ("complex.npy", lambda p: np.save(p, np.zeros((4, 21, 3), complex)), "expected numbers"),
    ("folder.npy", lambda p: p.mkdir(), "is a folder"),
])
def test_a_bad_keypoint_file_is_a_user_error(name, make, words, tmp_path):
    path = tmp_path / name
    make(path)
    with pytest.raises(UserInputError, match=words):
        load_keypoints(path)


@pytest.mark.parametrize("suffix", [".npy", ".csv"])
def test_a_fifo_as_the_keypoint_file_is_refused_not_waited_on(suffix, tmp_path):
    fifo = tmp_path / f"keys{suffix}"
    os.mkfifo(fifo)
    proc = subprocess.run([sys.executable, "-m", "ksyn_runtime", "bench", "teleop", "--keypoints", str(fifo)],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "is a FIFO" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


# -- the MuJoCo world reads scene files only from the folders a cell may use -----------------------------
ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("scene", ["/etc/passwd", "../../../../../../etc/hostname"])
def test_the_mujoco_cell_confines_scene_files_like_the_sim_cell(scene, capsys):
    pytest.importorskip("mujoco")
    task = str(ROOT / "tasks" / "mount_bulb.yaml")
    assert main(["validate", task, "--cell", str(ROOT / "tasks" / "cells" / "mujoco.yaml"),
                 "--set", f"sensor.scene={scene}"]) == 2
    err = capsys.readouterr().err
    assert "outside the folders it may come from" in err and "Traceback" not in err, err
    assert "must be a mapping" not in err           # the file was not read


def test_the_mujoco_cell_reads_a_scene_from_an_allowed_folder(tmp_path, capsys):
    pytest.importorskip("mujoco")
    scene = tmp_path / "scene.yaml"
    scene.write_text("table: {}\n")
    task = str(ROOT / "tasks" / "mount_bulb.yaml")
    assert main(["validate", task, "--cell", str(ROOT / "tasks" / "cells" / "mujoco.yaml"),
                 "--set", f"sensor.scene={scene}", "--allow-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "missing key 'camera'" in err and "outside the folders" not in err, err


# -- YAML 1.2 floats everywhere: `2e-1` is a number on the command line and in cell files too -------------
@pytest.mark.parametrize("argv", [
    ["--set", "hand.watchdog_s=2e-1"],
    ["--param", "socket_m=[4e-1, -0.12, 1.74e-1]"],
])
def test_exponent_floats_without_a_dot_are_numbers_in_set_and_param(argv, capsys):
    assert main(["validate", str(ROOT / "tasks" / "mount_bulb.yaml"), *argv]) == 0, capsys.readouterr().err


def test_exponent_floats_without_a_dot_are_numbers_in_a_cell_file(tmp_path, capsys):
    cell = tmp_path / "cell.yaml"
    text = (ROOT / "tasks" / "cells" / "sim.yaml").read_text()
    assert "params: {spec: inspire}" in text
    cell.write_text(text.replace("params: {spec: inspire}", "params: {spec: inspire, watchdog_s: 2e-1}", 1))
    from ksyn_runtime.cellconfig import load_cell

    assert load_cell(cell).backends["hand"].params["watchdog_s"] == pytest.approx(0.2)


# -- a port in use is the user's choice of port: one line, exit 2 ----------------------------------------
def test_listening_on_a_port_in_use_is_exit_2(tmp_path, capsys):
    import socket

    log = _json_log(tmp_path / "run.mcap")
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        err = _one_line_exit_2(["log", "replay", str(log), "--listen", f"tcp/127.0.0.1:{port}"], capsys,
                               "the port is in use")
    assert f"tcp/127.0.0.1:{port}" in err


# -- flags are bounded like every other flag --------------------------------------------------------------
@pytest.mark.parametrize("argv, words", [
    (["schema", "--indent", "1000000000"], "--indent: must be an integer in [0, 16]"),    # was a MemoryError kill
    (["schema", "--indent", "-5"], "--indent: must be an integer in [0, 16]"),
    (["bench", "mujoco", "--seconds", "nan"], "--seconds: must be a finite number"),       # was a traceback
    (["bench", "mujoco", "--seconds", "1e9"], "--seconds: must be a finite number"),       # was a hang
    (["bench", "mujoco", "--seconds", "-1"], "--seconds: must be a finite number"),        # was exit 0
    (["bench", "mujoco", "--cell", str(ROOT / "tasks" / "cells" / "sim.yaml")], "has no MuJoCo backend"),         # benched a default world
    (["detect", "--from-log", "LOG", "--tolerance-m", "-1"], "--tolerance-m: must be a finite number"),
    (["detect", "--from-log", "LOG", "--tolerance-m", "nan"], "--tolerance-m: must be a finite number"),
])
def test_out_of_range_flags_are_one_line_and_exit_2(argv, words, tmp_path, capsys):
    if argv[:2] == ["bench", "mujoco"]:
        pytest.importorskip("mujoco")
    argv = [str(_json_log(tmp_path / "run.mcap")) if a == "LOG" else a for a in argv]
    assert_one_line_exit_2(argv, words, capsys)


def test_schema_indent_zero_is_one_line(capsys):
    assert main(["schema", "--indent", "0"]) == 0
    out = capsys.readouterr().out.strip()
    assert "\n" not in out and json.loads(out)["type"] == "object"


# -- a file that is no MediaPipe model is a user error ---------------------------------------------------
def test_a_model_file_that_is_no_model_is_a_user_error(tmp_path):
    pytest.importorskip("mediapipe")
    from ksyn_teleop.mediapipe_source import MediaPipeHands

    fake = tmp_path / "hand_landmarker.task"
    fake.write_text("root:x:0:0:root:/root:/bin/bash\n")
    video = tmp_path / "video.mp4"
    video.write_bytes(b"\0" * 64)
    source = MediaPipeHands(video=str(video), model_file=str(fake))
    with pytest.raises(UserInputError, match="not a hand landmarker model"):
        source.connect()


# -- arm targets: a huge position or a zero quaternion is a validate error, not a failed run -------------
@pytest.mark.parametrize("step, words", [
    ("move_arm: {position: [1.0e300, 0, 0.2]}", "value 1e+300 is out of range"),
    ("move_arm: {offset: [0, 0, 0.01], orientation: [0, 0, 0, 0]}", "the quaternion is zero"),
    ("move_arm: {offset: [0, 0, 0.01], orientation: [1.0e300, 0, 0, 0]}", "out of range"),
    ("pre_grasp: {orientation: [0, 0, 0, 0]}", "the quaternion is zero"),
])
def test_bad_arm_targets_are_refused_by_validate(step, words, tmp_path, capsys):
    task = tmp_path / "t.yaml"
    task.write_text(f"task: t\nroot:\n  sequence:\n    memory: true\n    children:\n      - {step}\n")
    assert main(["validate", str(task), "--syntax-only"]) == 2
    out = capsys.readouterr()
    assert words in out.err + out.out and "Traceback" not in out.err, out.err


def test_shipped_orientations_still_validate(capsys):
    assert main(["validate", *(str(p) for p in sorted((ROOT / "tasks").glob("*.yaml"))), "--syntax-only"]) == 0


# -- --help teaches: every command says what it does and shows itself in an example ----------------------
def _leaf_parsers():
    from ksyn_runtime.cli import build_parser
    from ksyn_runtime.registry import default_registry

    parser = build_parser()
    for spec in sorted(default_registry().commands(), key=lambda s: s.path):
        sub = parser
        for word in spec.path:
            action = next(a for a in sub._actions if a.__class__.__name__ == "_SubParsersAction")
            sub = action.choices[word]
        yield spec, sub


def test_every_commands_help_shows_an_example_of_itself():
    import re

    missing = []
    for spec, sub in _leaf_parsers():
        name = "ksyn " + " ".join(spec.path)
        text = sub.format_help()
        if not re.search(r"^\s+" + re.escape(name) + r"(\s|$)", text, re.MULTILINE):
            missing.append(name)
    assert missing == []


# -- the cell's recording settings are checked with the others --------------------------------------------
@pytest.mark.parametrize("setting, words", [
    ("recording.cloud_voxel_m=abc", "'cloud_voxel_m' must be a number"),    # was a ValueError, exit 1
    ("recording.cloud_view_hz=1e-300", "'cloud_view_hz' must be a number"),  # was an OverflowError, exit 1
    ("recording.hand_tf_hz=-5", "'hand_tf_hz' must be a number"),            # was taken
    ("recording.foxglove_cloud_hz=1", "unknown key 'foxglove_cloud_hz'"),     # was taken and read by nothing
])
def test_bad_recording_settings_are_validate_errors(setting, words, capsys):
    assert main(["validate", str(ROOT / "tasks" / "mount_bulb.yaml"), "--set", setting]) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err, err


def test_recording_settings_off_and_in_range_are_fine(capsys):
    assert main(["validate", str(ROOT / "tasks" / "mount_bulb.yaml"), "--set", "recording.hand_tf_hz=0",
                 "--set", "recording.cloud_view_hz=2", "--set", "recording.cloud_voxel_m=0.01"]) == 0


# -- a run's log stays in its log folder whatever the task calls itself ----------------------------------
@pytest.mark.parametrize("name", ["../../escaped", "x" * 5000])
def test_the_run_log_stays_in_the_log_folder(name, tmp_path, capsys):
    task = tmp_path / "tasks" / "t.yaml"
    task.parent.mkdir()
    task.write_text(f"task: {json.dumps(name)}\nroot: {{open_hand: {{}}}}\n")
    logs = tmp_path / "a" / "b" / "logs"
    assert main(["run", str(task), "--log-dir", str(logs), "--quiet", "--json"]) == 0, capsys.readouterr().err
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    log = Path(result["log"])
    assert log.parent == logs and log.is_file() and len(log.name) < 120
    assert sorted(p for p in tmp_path.rglob("*.mcap")) == [log]


# -- certificates that are no certificates are a user error ----------------------------------------------
@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("certs") / "certs"
    assert main(["security", "init", str(out), "--roles", "hand,runner"]) == 0
    return out


@pytest.mark.parametrize("victim, words", [("hand.pem", "not a PEM certificate"), ("hand.key", "not a PEM private key"),
                                           ("ca.pem", "not a PEM certificate")])
def test_a_damaged_certificate_is_a_one_line_error(victim, words, certs, tmp_path, capsys):
    import shutil

    bad = tmp_path / "certs"
    shutil.copytree(certs, bad)
    (bad / victim).write_text("garbage\n")
    from ksyn_runtime.bus.security import Security

    with pytest.raises(UserInputError, match=words):
        Security(dir=str(bad), role="hand").check()


def test_good_certificates_pass_the_check(certs):
    from ksyn_runtime.bus.security import Security

    assert Security(dir=str(certs), role="runner").check().role == "runner"


# -- a demonstration's time is bounded --------------------------------------------------------------------
def test_a_demonstration_with_an_absurd_time_is_a_located_error(demos, tmp_path, capsys):
    src = sorted(demos.glob("*.csv"))[0].read_text().splitlines()
    row = len(src) - 1                  # the last row: time still increases
    fields = src[row].split(",")
    src[row] = ",".join(["1e300", *fields[1:]])
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(src) + "\n")
    err = _one_line_exit_2(["train", "synergies", str(bad), "--out", str(tmp_path / "m.npz")], capsys,
                           "a demonstration may last at most")
    assert f"bad.csv:{row + 1}:1:" in err


# -- a keypoint file with no usable hand says so ----------------------------------------------------------
def test_teach_from_keypoints_with_no_usable_frame_is_a_user_error(tmp_path, capsys):
    keys = tmp_path / "flat.npy"
    np.save(keys, np.zeros((20, 21, 3)))                  # every keypoint at one point: no palm
    argv = ["teach", "--object", "bulb", "--primitive", "rotation", "--source", f"keypoints:{keys}",
            "--out", str(tmp_path / "demos"), "--rate-hz", "200", "--json"]
    assert main(argv) == 2
    out = capsys.readouterr()
    assert "none of its 20 keypoint frames could be retargeted" in out.err and "Traceback" not in out.err, out.err
    assert json.loads(out.out.strip().splitlines()[-1])["exit"] == 2


# -- the INSPIRE hand's settings say what is wrong in words, not a Python comparison error -----------------
@pytest.mark.parametrize("setting, words", [
    ("hand.watchdog_s=nan", "watchdog_s must be a finite number, got 'nan'"),    # was "'<' not supported ..."
    ("hand.timeout_s=[1]", "timeout_s must be a finite number"),
    ("hand.hand_id=1.5", "hand_id must be an integer"),
])
def test_inspire_settings_of_the_wrong_type_are_plain_errors(setting, words, capsys):
    pytest.importorskip("serial")
    argv = ["validate", str(ROOT / "tasks" / "mount_bulb.yaml"), "--set", "hand=inspire",
            "--set", "hand.port=/dev/null", "--set", setting]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert words in err and "not supported between" not in err and "Traceback" not in err, err


# -- a backend factory's refusal of a setting is a validate error ------------------------------------------
@pytest.mark.parametrize("setting, words", [
    ("sensor.width=abc", "width must be an integer"),          # was a ValueError traceback at run, exit 1
    ("sensor.width=100000", "width must be an integer"),       # was a render so large the hand's watchdog tripped
    ("sensor.seed=-1", "seed must be an integer"),             # was a ValueError traceback at run, exit 1
])
def test_sim_camera_settings_are_checked_by_validate(setting, words, capsys):
    assert main(["validate", str(ROOT / "tasks" / "mount_bulb.yaml"), "--set", setting]) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err, err


def test_a_factorys_value_error_is_a_user_error():
    from ksyn_runtime.bus.cell import create_backend
    from ksyn_runtime.cellconfig import load_cell
    from ksyn_runtime.clock import ManualClock

    class Registry:
        def create(self, kind, plugin, **params):
            return int("abc")

    cell = load_cell(ROOT / "tasks" / "cells" / "sim.yaml")
    with pytest.raises(UserInputError, match="sensor sim: bad setting in sensor.params"):
        create_backend(cell, "sensor", Registry(), ManualClock())


# -- a misspelt synergy setting is refused, not ignored in favour of the default model ---------------------
def test_a_misspelt_synergy_parameter_is_refused(tmp_path, capsys):
    assert main(["validate", str(ROOT / "tasks" / "mount_bulb.yaml"), "--set",
                 f"synergy.params.modle={tmp_path / 'mine.ksyn.npz'}"]) == 2
    err = capsys.readouterr().err
    assert "unknown parameter(s) modle" in err and "known: model" in err, err


def test_a_baseline_synergy_backend_refuses_unknown_parameters():
    pytest.importorskip("ksyn_baselines")
    from ksyn_baselines.backend import BaselineSynergyBackend

    with pytest.raises(UserInputError, match="unknown parameter"):
        BaselineSynergyBackend(n_compnents=3)
