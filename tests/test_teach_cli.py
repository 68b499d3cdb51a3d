"""`ksyn teach` end to end on the simulated cell (issue 12): demos written, trained on, hand followed."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_DATA
from test_inspire_task import emulated_hand

from ksyn_runtime.cli import main
from ksyn_runtime.synergy.demos import load_demo

HUMAN = SHARED_DATA / "human-hand" / "human_joint_right.npy"


def _clip(tmp_path: Path, start: int = 200, n: int = 45) -> Path:
    if not HUMAN.is_file():
        pytest.skip(f"test data not available: {HUMAN} is absent (a fresh clone has no ../shared)")
    path = tmp_path / f"clip{start}.npy"
    np.save(path, np.load(HUMAN, allow_pickle=False)[start:start + n])
    return path


def _teach(capsys, tmp_path: Path, clip: Path, *extra: str) -> dict:
    code = main(["teach", "--object", "bulb", "--primitive", "rotation", "--source", f"keypoints:{clip}",
                 "--rate-hz", "60", "--out", str(tmp_path / "demos"), "--json", "--note", "test operator", *extra])
    out = capsys.readouterr().out.strip().splitlines()
    assert code == 0, out
    return json.loads(out[-1])


def test_teach_writes_a_demo_of_measured_joints(tmp_path: Path, capsys) -> None:
    clip = _clip(tmp_path)
    result = _teach(capsys, tmp_path, clip)
    assert {"demos", "frames", "hand_rate_hz", "latency_ms_median"} <= set(result)
    assert result["frames"] == 45
    assert result["hand_rate_hz"] >= 30.0
    assert 0 < result["latency_ms_median"] < 1000
    [path] = result["demos"]
    demo = load_demo(path)
    assert (demo.object, demo.primitive, demo.hand, demo.grasp) == ("bulb", "rotation", "inspire", "tripod")
    assert demo.meta["teleop"] == f"keypoints:{clip.name}" and demo.meta["operator"] == "test operator"
    assert Path(tmp_path / "demos" / demo.meta["session"]).is_file()
    text = Path(path).read_text()
    assert "# source: human teleoperation (ksyn teach)" in text
    capsys.readouterr()
    assert main(["log", "info", result["session"], "--json"]) == 0
    channels = {c["topic"]: c for c in json.loads(capsys.readouterr().out)["channels"]}
    assert channels["/sim/teleop/keypoints"]["schema"] == "foxglove.PointCloud"
    assert channels["/sim/teleop/keypoints"]["count"] == 45
    assert channels["/ksyn/sim/hand/command"]["count"] == 45 and channels["/ksyn/sim/hand/state"]["count"] > 30
    # measured at the hand's state rate (100 Hz in the sim cell) over the 0.75 s clip and the settling
    assert len(demo.t) >= 60 and np.median(np.diff(demo.t)) == pytest.approx(0.01, abs=0.003)


def test_measured_joints_follow_the_targets_within_the_speed_limits(tmp_path: Path) -> None:
    from ksyn_teleop.keypoints import KeypointFile

    from ksyn_runtime.bus.cell import open_cell
    from ksyn_runtime.registry import default_registry
    from ksyn_runtime.teleop.hand import build_teaching
    from ksyn_runtime.teleop.session import TeachSettings, run_session

    clip = _clip(tmp_path, start=240, n=60)
    reg = default_registry()
    teaching = build_teaching("inspire", reg)
    source = KeypointFile(path=str(clip), rate_hz=30.0)
    source.connect()
    settings = TeachSettings(object="bulb", primitive="rotation", out_dir=tmp_path / "d", source_label="test")
    with open_cell(None, registry=reg, kinds=("hand",)) as cell:
        result = run_session(cell, teaching, source, settings)
    spec = teaching.spec
    demo = load_demo(result.demos[0])
    speed = np.abs(np.diff(demo.theta, axis=0)) / np.diff(demo.t)[:, None]
    assert np.all(speed <= spec.max_speed_rad_s * 1.05)
    targets = result.targets
    dt = result.target_dt[1:, None]          # the frame intervals the speed limit used
    assert np.all(np.abs(np.diff(targets, axis=0)) <= spec.max_speed_rad_s * dt + 1e-9)
    assert np.abs(demo.theta[-1] - targets[-1]).max() < 0.05      # reached the last target after settling
    # during the motion the measured posture passes close to each commanded one soon after it was sent
    # (the hand lags by its actuator's few tens of ms; the window leaves room for a loaded machine)
    tw = np.array([s[0] for s in result.states])
    pos = np.array([s[2] for s in result.states])
    err = []
    for t, th in zip(result.target_times, targets, strict=True):
        window = pos[(tw >= t) & (tw <= t + 0.3)]
        if len(window):
            err.append(np.abs(window - th).max(axis=1).min())
    assert np.ptp(targets, axis=0).max() > 0.8 and len(err) > 50
    assert np.median(err) < 0.05


def test_two_sessions_train_a_synergy_model(tmp_path: Path, capsys) -> None:
    clips = [_clip(tmp_path, start=start, n=30) for start in (100, 400)]
    for clip in clips:
        _teach(capsys, tmp_path, clip)
    csvs = sorted(str(p) for p in (tmp_path / "demos").glob("*.csv"))
    assert len(csvs) == 2
    model = tmp_path / "human.ksyn.npz"
    assert main(["train", "synergies", *csvs, "--out", str(model)]) == 0
    assert "cannot be learned from one" not in capsys.readouterr().err
    assert main(["model", "info", str(model), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    counts = info["extra"]["demo_counts"]
    assert counts["primitive"] == {"rotation": 2} and counts["object"] == {"bulb": 2}
    assert counts["source"] == {f"keypoints:{clip.name}": 1 for clip in clips}
    assert info["extra"]["single_demo_primitives"] == []
    assert main(["model", "info", str(model)]) == 0
    text = capsys.readouterr().out
    assert "demos       2" in text and f"keypoints:{clips[0].name} (1)" in text and "one demo of" not in text


def _train_from_one_session(capsys, tmp_path: Path, csvs: list[str]) -> dict:
    """`ksyn train synergies` on one session's CSV, then `ksyn model info --json`: the info."""
    model = tmp_path / "one.ksyn.npz"
    assert main(["train", "synergies", *csvs, "--out", str(model), "--json"]) == 0
    captured = capsys.readouterr()
    trained = json.loads(captured.out)
    assert trained["demos"] == 1 and trained["primitives"] == ["rotation"]
    assert trained["single_demo_primitives"] == ["rotation"]
    assert captured.err.count("variability across demonstrations cannot be learned from one") == 1
    assert main(["model", "info", str(model), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert main(["model", "info", str(model)]) == 0
    text = capsys.readouterr().out
    assert "demos       1" in text and "one demo of   rotation" in text
    return info | {"path": str(model)}


def test_one_session_trains_a_model_that_says_what_it_lacks(tmp_path: Path, capsys) -> None:
    """One demonstration of one primitive trains; the model knows only `rotation`, so a task that needs
    a tripod grasp is refused at validation (file:line:col, exit 2), not after the hand moved."""
    clip = _clip(tmp_path, start=150, n=40)
    result = _teach(capsys, tmp_path, clip)
    info = _train_from_one_session(capsys, tmp_path, result["demos"])
    counts = info["extra"]["demo_counts"]
    assert info["extra"]["n_demos"] == 1 and counts["object"] == {"bulb": 1}
    assert counts["primitive"] == {"rotation": 1} and counts["source"] == {f"keypoints:{clip.name}": 1}
    [prim] = info["primitives"]
    assert prim["name"] == "rotation" and prim["n_points"] == 60
    assert main(["validate", "mount_bulb", "--set", f"synergy.params.model={info['path']}"]) == 2
    err = capsys.readouterr().err
    assert "pick.yaml:21:9: pre_grasp: 'preshape': grasp primitive 'tripod' is not in model" in err
    assert "trained on rotation only" in err and "Traceback" not in err


@pytest.mark.parametrize("args, message", [
    (["--source", "glove:x"], "--source must be keypoints:PATH or mediapipe:VIDEO_OR_CAMERA"),
    (["--source", "keypoints:/nonexistent.npy"], "no such keypoint file"),
    (["--source", "keypoints:x.npy", "--primitive", "twist"], "--primitive must be one of"),
])
def test_teach_user_errors_exit_2(tmp_path: Path, capsys, args: list[str], message: str) -> None:
    base = {"--object": "bulb", "--primitive": "rotation", "--out": str(tmp_path)}
    for k, v in zip(args[::2], args[1::2], strict=True):
        base[k] = v
    argv = ["teach"] + [x for kv in base.items() for x in kv]
    assert main(argv) == 2
    assert message in capsys.readouterr().err


@pytest.mark.slow
def test_done_when_command_on_the_whole_human_file(tmp_path: Path, capsys) -> None:
    """The issue's command, verbatim, on all 621 frames at 30 Hz (about 21 s), then training on its CSV."""
    if not HUMAN.is_file():
        pytest.skip(f"test data not available: {HUMAN} is absent")
    run = subprocess.run([sys.executable, "-m", "ksyn_runtime", "teach", "--object", "bulb", "--primitive", "rotation",
                          "--source", f"keypoints:{HUMAN}", "--out", str(tmp_path / "demos"), "--json"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["frames"] == 621 and result["hand_rate_hz"] >= 30
    assert load_demo(result["demos"][0]).duration_s > 20.0
    # ... and `ksyn train synergies /tmp/demos/*.csv` accepts that one session's demo
    csvs = sorted(str(p) for p in (tmp_path / "demos").glob("*.csv"))
    assert csvs == result["demos"]
    info = _train_from_one_session(capsys, tmp_path, csvs)
    counts = info["extra"]["demo_counts"]
    assert counts == {"object": {"bulb": 1}, "primitive": {"rotation": 1},
                      "source": {"keypoints:human_joint_right.npy": 1}}


@pytest.mark.slow
def test_teach_drives_the_emulated_inspire_hand(tmp_path: Path) -> None:
    clip = _clip(tmp_path, start=240, n=45)
    with emulated_hand() as port:
        run = subprocess.run([sys.executable, "-m", "ksyn_runtime", "teach", "--object", "bulb", "--primitive",
                              "rotation", "--source", f"keypoints:{clip}", "--set", "hand=inspire", "--set",
                              f"hand.port={port}", "--out", str(tmp_path / "demos"), "--json"],
                             capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stderr[-2000:]
        result = json.loads(run.stdout.strip().splitlines()[-1])
        demo = load_demo(result["demos"][0])
        assert result["frames"] == 45 and result["hand_rate_hz"] >= 30
        assert np.ptp(demo.theta, axis=0).max() > 0.1          # the emulated hand moved


def test_teach_drives_the_mujoco_hand(tmp_path: Path, capsys) -> None:
    """The MuJoCo cell's hand is taught like the sim one; its measured start (a hair beyond a limit)
    does not make every first command a clamped one."""
    pytest.importorskip("mujoco")
    cell = Path(__file__).resolve().parents[1] / "tasks" / "cells" / "mujoco.yaml"
    clip = _clip(tmp_path, start=240, n=30)
    code = main(["teach", "--object", "bulb", "--primitive", "rotation", "--source", f"keypoints:{clip}",
                 "--rate-hz", "60", "--cell", str(cell), "--out", str(tmp_path / "demos"), "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    result = json.loads(captured.out.strip().splitlines()[-1])
    assert result["frames"] == 30 and result["hand_rate_hz"] >= 30
    demo = load_demo(result["demos"][0])
    assert demo.hand == "inspire" and np.ptp(demo.theta, axis=0).max() > 0.3      # the MuJoCo hand moved
    assert "clamped" not in captured.err


def test_bench_teleop_reports_against_its_baseline_and_goals(capsys) -> None:
    assert main(["bench", "teleop", "--frames", "20", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["frames"] == 20 and result["goal_fps"] == 200 and result["goal_latency_ms"] == 20
    assert result["ratio"] > 0 and result["fps"] > 0 and result["latency_ms_median"] > 0
    # synthetic keypoints are made by the robot itself: they retarget with a small residual
    assert result["residual_mm_median"] < 10
    assert len(result["pca_explained_variance_ratio"]) == 6
    assert sum(result["pca_explained_variance_ratio"]) == pytest.approx(1.0, abs=1e-3)
    assert result["retargeting"] == "vector" and result["goal_spearman"] == 0.8
    dex = result["methods"]["dexpilot"]
    assert dex["retargeting"] == "dexpilot" and dex["frames"] == 20 and dex["fps"] > 0 and dex["ratio"] > 0
    assert dex["residual_mm_median"] < 15 and -1 <= dex["spearman_thumb_index"] <= 1


def test_bench_teleop_on_the_human_file_reports_both_correlations(capsys) -> None:
    if not HUMAN.is_file():
        pytest.skip(f"test data not available: {HUMAN} is absent")
    assert main(["bench", "teleop", "--keypoints", str(HUMAN), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    dex = result["methods"]["dexpilot"]
    assert result["frames"] == dex["frames"] == 621
    assert result["spearman_thumb_index"] == pytest.approx(0.754, abs=0.002)
    assert dex["spearman_thumb_index"] == pytest.approx(0.773, abs=0.002)
    assert result["spearman_thumb_index_low_passed"] < result["spearman_thumb_index"]


def test_teach_with_dexpilot_retargeting(tmp_path: Path, capsys) -> None:
    """`--retargeting dexpilot` (or teleop.params.retargeting) picks the DexPilot setup; the demo says so."""
    clip = _clip(tmp_path, start=200, n=20)
    result = _teach(capsys, tmp_path, clip, "--retargeting", "dexpilot")
    assert result["retargeting"] == "dexpilot" and result["frames"] == 20
    assert load_demo(result["demos"][0]).meta["retargeting"].startswith("dexpilot retargeting, scaling 1.15")
    result = _teach(capsys, tmp_path, clip, "--set", "teleop.params.retargeting=dexpilot")
    assert result["retargeting"] == "dexpilot"
    assert main(["teach", "--object", "bulb", "--primitive", "rotation", "--source", f"keypoints:{clip}",
                 "--set", "teleop.params.retargeting=position", "--out", str(tmp_path / "x")]) == 2
    assert "teleop.params.retargeting must be one of vector, dexpilot" in capsys.readouterr().err
    from ksyn_runtime.cli.cmd_teach import METHODS as CLI_METHODS
    from ksyn_runtime.errors import UserInputError
    from ksyn_runtime.registry import default_registry
    from ksyn_runtime.teleop.config import METHODS

    assert CLI_METHODS == METHODS
    reg = default_registry()
    assert set(reg.retarget_configs()["inspire"]) == {"vector", "dexpilot"}
    with pytest.raises(UserInputError, match="no 'position' retargeting setup for hand 'inspire'; it has: dexpilot, vector"):
        reg.retarget_config("inspire", "position")


def test_teach_with_mediapipe_names_the_missing_model(tmp_path: Path, capsys) -> None:
    """`--set teleop.params.model_file=...` reaches the source; a missing model is a one-line error."""
    video = tmp_path / "hand.mp4"
    video.write_bytes(b"\0")
    code = main(["teach", "--object", "bulb", "--primitive", "tripod", "--source", f"mediapipe:{video}",
                 "--set", f"teleop.params.model_file={tmp_path / 'none.task'}", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "model file not found" in err and "hand_landmarker.task" in err
    assert main(["teach", "--object", "bulb", "--primitive", "tripod", "--source", f"mediapipe:{video}",
                 "--out", str(tmp_path / "o")]) == 2
    assert "no model file" in capsys.readouterr().err


def test_keys_cut_the_session_into_demonstrations(tmp_path: Path) -> None:
    """Start / stop / discard keys during a session: kept segments become demos, a discarded one not."""
    from ksyn_teleop.keypoints import KeypointFile

    from ksyn_runtime.bus.cell import open_cell
    from ksyn_runtime.registry import default_registry
    from ksyn_runtime.teleop.hand import build_teaching
    from ksyn_runtime.teleop.session import TeachSettings, run_session

    clip = _clip(tmp_path, start=300, n=40)
    reg = default_registry()
    teaching = build_teaching("inspire", reg)
    source = KeypointFile(path=str(clip), rate_hz=40.0)
    source.connect()
    script = {3: "s", 12: "e", 15: "s", 20: "d", 24: "s", 34: "e"}
    sent: set[int] = set()

    def keys() -> str | None:
        n = source.index
        if n in script and n not in sent:
            sent.add(n)
            return script[n]
        return None

    said: list[str] = []
    settings = TeachSettings(object="lemon", primitive="tripod", out_dir=tmp_path / "d", source_label="test",
                             segment="keys")
    with open_cell(None, registry=reg, kinds=("hand",)) as cell:
        result = run_session(cell, teaching, source, settings, keys=keys, say=said.append)
    assert "discarded the demonstration being recorded" in said
    assert len(result.demos) == 2
    durations = [load_demo(p).duration_s for p in result.demos]
    assert all(0.1 < d < 0.4 for d in durations)          # 9 and 10 frames at 40 Hz
    assert all(load_demo(p).grasp is None for p in result.demos)
