"""Teleop sources (issue 12): keypoint files played at a rate, MediaPipe up to the model boundary."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import ksyn_teleop.mediapipe_source as mps
import numpy as np
import pytest
from ksyn_teleop.keypoints import KeypointFile
from ksyn_teleop.mediapipe_source import MediaPipeHands, bundled_model_available, landmarks_array, pick_hand

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.registry import default_registry
from ksyn_runtime.teleop.keyfile import load_keypoints


class ManualClock:
    def __init__(self) -> None:
        self.t = 0.0
        self.sleeps: list[float] = []

    def now(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.t += seconds


def _frames(n: int = 5) -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.normal(0.0, 0.05, (n, 21, 3))


def test_npy_plays_at_the_rate_and_finishes(tmp_path: Path) -> None:
    path = tmp_path / "k.npy"
    frames = _frames(4)
    np.save(path, frames)
    clock = ManualClock()
    src = KeypointFile(path=str(path), rate_hz=20.0, clock=clock)
    src.connect()
    got = [src.read() for _ in range(4)]
    assert [g.seq for g in got] == [0, 1, 2, 3]
    assert np.allclose(got[2].points, frames[2])
    assert [g.stamp_s for g in got] == pytest.approx([0.0, 0.05, 0.1, 0.15])
    assert src.read() is None and src.finished


def test_csv_with_times_header_and_comments(tmp_path: Path) -> None:
    frames = _frames(3)
    lines = ["# recorded by hand", "t," + ",".join(f"p{i}" for i in range(63))]
    lines += [f"{0.1 * k}," + ",".join(f"{v:.6f}" for v in frames[k].ravel()) for k in range(3)]
    path = tmp_path / "k.csv"
    path.write_text("\n".join(lines) + "\n")
    data, t = load_keypoints(path)
    assert data.shape == (3, 21, 3) and np.allclose(data, frames, atol=1e-6)
    assert np.allclose(t, [0.0, 0.1, 0.2])


@pytest.mark.parametrize("content, message", [
    ("1,2,3\n", "expected 63 or 64 values"),
    ("t," + "x," * 62 + "x\n" + "0," * 63 + "zz\n", "not a number: 'zz'"),
    ("1," + "0," * 62 + "0\n0," + "0," * 62 + "0\n", "time must increase strictly"),
])
def test_csv_errors_name_file_and_line(tmp_path: Path, content: str, message: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(UserInputError, match=message) as exc:
        load_keypoints(path)
    assert str(path) in str(exc.value)


def test_npy_shape_and_pickle_refused(tmp_path: Path) -> None:
    path = tmp_path / "bad.npy"
    np.save(path, np.zeros((3, 20, 3)))
    with pytest.raises(UserInputError, match=r"shape \(T, 21, 3\)"):
        load_keypoints(path)
    np.save(path, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(UserInputError, match="without pickles"):
        load_keypoints(path)
    with pytest.raises(UserInputError, match="no such keypoint file"):
        load_keypoints(tmp_path / "missing.npy")


def test_sources_are_plugins_of_kind_teleop() -> None:
    reg = default_registry()
    assert {"keypoints", "mediapipe"} <= set(reg.backend_names("teleop"))
    with pytest.raises(UserInputError, match="unknown parameter"):
        reg.create("teleop", "keypoints", path="x.npy", bogus=1)


def test_mediapipe_without_a_model_says_where_to_get_one(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(mps, "bundled_model_available", lambda: False)
    video = tmp_path / "v.mp4"
    video.write_bytes(b"\0")
    src = MediaPipeHands(video=str(video))
    with pytest.raises(UserInputError, match="hand_landmarker.task") as exc:
        src.connect()
    assert "ai.google.dev" in str(exc.value) and "teleop.params.model_file" in str(exc.value)
    src = MediaPipeHands(video=str(video), model_file=str(tmp_path / "missing.task"))
    with pytest.raises(UserInputError, match="model file not found"):
        src.connect()
    with pytest.raises(UserInputError, match="'video' is required"):
        MediaPipeHands()


def test_mediapipe_result_to_keypoints() -> None:
    """Up to the model boundary: a HandLandmarker result's world landmarks and mirrored handedness."""
    pts = np.arange(63, dtype=float).reshape(21, 3) / 100
    lm = [SimpleNamespace(x=p[0], y=p[1], z=p[2]) for p in pts]
    cat = lambda name, score: [SimpleNamespace(category_name=name, score=score)]  # noqa: E731
    result = SimpleNamespace(handedness=[cat("Right", 0.9), cat("Left", 0.8)], hand_world_landmarks=[lm[::-1], lm])
    got, score = pick_hand(result, "right", selfie=False)          # a camera facing the person mirrors
    assert np.allclose(got, pts) and score == 0.8
    got, _ = pick_hand(result, "right", selfie=True)
    assert np.allclose(got, pts[::-1])
    assert pick_hand(SimpleNamespace(handedness=[], hand_world_landmarks=[]), "right", False) is None
    with pytest.raises(ValueError, match="21 hand landmarks"):
        landmarks_array(lm[:5])


def test_shared_video_reaches_the_model_boundary(shared_data: Path) -> None:
    video = shared_data / "human-hand" / "human_hand_video.mp4"
    src = MediaPipeHands(video=str(video), model_file=None)
    with pytest.raises(UserInputError, match="no model file"):
        src.connect()


def test_mediapipe_no_model_names_bundled_when_installed(tmp_path: Path, monkeypatch) -> None:
    """Without model_file the error offers model_file=bundled when the installed mediapipe has it."""
    video = tmp_path / "v.mp4"
    video.write_bytes(b"\0")
    monkeypatch.setattr(mps, "bundled_model_available", lambda: True)
    with pytest.raises(UserInputError, match="no model file") as exc:
        MediaPipeHands(video=str(video)).connect()
    assert "teleop.params.model_file=bundled" in str(exc.value) and "hand_landmarker.task" in str(exc.value)
    monkeypatch.setattr(mps, "bundled_model_available", lambda: False)
    with pytest.raises(UserInputError, match="no model file") as exc:
        MediaPipeHands(video=str(video)).connect()
    assert "needs mediapipe 0.10.14" in str(exc.value)
    with pytest.raises(UserInputError, match=r"model_file=bundled needs mediapipe 0\.10\.14"):
        MediaPipeHands(video=str(video), model_file="bundled").connect()


def test_bundled_model_is_found_in_the_installed_package(tmp_path: Path, monkeypatch) -> None:
    """`bundled` needs the legacy Hands solution and both of its models inside the mediapipe package."""
    pkg = tmp_path / "mediapipe"
    for rel in mps.BUNDLED_FILES:
        (pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / rel).write_bytes(b"")
    (pkg / "__init__.py").write_text("")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(__import__("sys").modules, "mediapipe", raising=False)
    assert bundled_model_available()
    (pkg / mps.BUNDLED_FILES[1]).unlink()
    assert not bundled_model_available()


def test_legacy_hands_result_to_keypoints() -> None:
    """The legacy solution's result (multi_handedness, multi_hand_world_landmarks) reads like the Tasks one."""
    pts = np.arange(63, dtype=float).reshape(21, 3) / 100
    lm = [SimpleNamespace(x=p[0], y=p[1], z=p[2]) for p in pts]
    cls = lambda label, score: SimpleNamespace(classification=[SimpleNamespace(label=label, score=score)])  # noqa: E731
    result = SimpleNamespace(multi_handedness=[cls("Right", 0.7), cls("Left", 0.95)],
                             multi_hand_world_landmarks=[SimpleNamespace(landmark=lm[::-1]),
                                                         SimpleNamespace(landmark=lm)])
    got, score = pick_hand(result, "right", selfie=False)
    assert np.allclose(got, pts) and score == 0.95
    got, score = pick_hand(result, "right", selfie=True)
    assert np.allclose(got, pts[::-1]) and score == 0.7
    none = SimpleNamespace(multi_handedness=None, multi_hand_world_landmarks=None)   # no hand in the frame
    assert pick_hand(none, "right", False) is None


def test_mediapipe_settings_and_pacing() -> None:
    """Bundled: dex-retargeting's confidence 0.8 by default; a paced video waits until each frame is due."""
    assert MediaPipeHands(video="v.mp4", model_file="bundled").min_confidence == 0.8
    assert MediaPipeHands(video="v.mp4", model_file="m.task").min_confidence == 0.5
    assert MediaPipeHands(video="v.mp4", model_file="bundled", min_confidence=0.3).min_confidence == 0.3
    for bad in ({"rate_hz": 0.5}, {"rate_hz": True}, {"min_confidence": 1.5}, {"model_file": 3}):
        with pytest.raises(UserInputError):
            MediaPipeHands(video="v.mp4", **bad)
    clock = ManualClock()
    src = MediaPipeHands(video="v.mp4", model_file="bundled", clock=clock)
    src._pace_hz = 25.0
    src._wait_due(0)
    clock.t += 0.01                                  # detection took 10 ms
    src._wait_due(1)
    clock.t += 0.1                                   # this one took 100 ms: behind, no wait
    src._wait_due(2)
    assert clock.sleeps == [pytest.approx(0.03)] and clock.t == pytest.approx(0.14)
