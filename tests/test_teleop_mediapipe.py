"""The `mediapipe` source with the bundled legacy Hands model on the shared video (issue 12).

../shared/data/human-hand/human_joint_right.npy is what dex-retargeting's MediaPipe detector (the
legacy Hands solution, confidence 0.8, one hand, wrist frame by SVD) extracted from
human_hand_video.mp4 beside it. `model_file=bundled` runs the same solution with the models the
mediapipe 0.10.14 wheel bundles, so on that video it must find the hand in (nearly) every frame and
give the same keypoints and, after retargeting, the same joint angles within a small tolerance (a
different MediaPipe build and CPU kernels, not bit-identical: measured keypoints median 0.3 mm,
p95 1.1 mm; joints median 0.0016 rad, p95 0.007 rad).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ksyn_inspire.retargeting import make_config
from ksyn_inspire.spec import SPEC
from ksyn_teleop.mediapipe_source import MediaPipeHands, bundled_model_available

from ksyn_runtime.clock import ManualClock
from ksyn_runtime.synergy.demos import load_demo
from ksyn_runtime.teleop.kinematics import HandKinematics
from ksyn_runtime.teleop.retarget import VectorRetargeter
from ksyn_runtime.teleop.wrist import to_wrist_frame

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def shared_hand() -> tuple[Path, np.ndarray]:
    """The shared video and the keypoints dex-retargeting's detector extracted from it."""
    from conftest import SHARED_DATA

    video, npy = SHARED_DATA / "human-hand" / "human_hand_video.mp4", SHARED_DATA / "human-hand" / "human_joint_right.npy"
    if not (video.is_file() and npy.is_file()):
        pytest.skip(f"test data not available: {video.parent} lacks the video or its keypoints")
    if not bundled_model_available():
        pytest.skip("mediapipe with the legacy Hands solution (0.10.14, extra [mediapipe]) is not installed")
    return video, np.load(npy, allow_pickle=False)


@pytest.fixture(scope="module")
def detected(shared_hand) -> dict[int, np.ndarray]:
    """Frame number -> world keypoints (21, 3) of every frame where the bundled model found the hand."""
    video, _ = shared_hand
    src = MediaPipeHands(video=str(video), model_file="bundled", clock=ManualClock())
    src.connect()
    found: dict[int, np.ndarray] = {}
    try:
        while not src.finished:
            frame = src.read()
            if frame is not None:
                assert frame.frame_id == "mediapipe_world" and frame.side == "right"
                assert 0.5 <= frame.score <= 1.0          # the handedness score
                found[frame.seq] = frame.points
    finally:
        src.disconnect()
    assert src.frames == 621
    return found


def test_bundled_model_finds_the_hand_in_every_frame(detected) -> None:
    assert len(detected) >= 0.98 * 621                  # measured: 621 of 621


def test_bundled_keypoints_match_dex_retargetings_detector(shared_hand, detected) -> None:
    """After the same wrist-frame estimation, the keypoints are the shared file's within millimetres."""
    _, ref = shared_hand
    seqs = sorted(detected)
    ours = np.array([to_wrist_frame(detected[s], "right") for s in seqs])
    dist_mm = np.linalg.norm(ours - ref[seqs], axis=2) * 1000.0
    assert np.median(dist_mm) < 1.0                     # measured 0.32 mm
    assert np.percentile(dist_mm, 95) < 3.0             # measured 1.09 mm
    assert np.percentile(dist_mm.max(axis=1), 95) < 6.0  # worst keypoint a frame, measured p95 2.2 mm


def test_bundled_keypoints_retarget_to_the_same_joint_angles(shared_hand, detected) -> None:
    """The retargeted (filtered) joint angles of both sequences agree frame by frame."""
    _, ref = shared_hand
    seqs = sorted(detected)
    with open(SPEC.urdf, encoding="utf-8") as f:
        kin = HandKinematics(f.read())

    def joints(keypoints: list[np.ndarray]) -> np.ndarray:
        retargeter = VectorRetargeter(kin, make_config())
        return np.array([retargeter.retarget_keypoints(kp).q for kp in keypoints])

    diff = np.abs(joints([detected[s] for s in seqs]) - joints([ref[s] for s in seqs]))
    assert np.median(diff) < 0.005                      # measured 0.0016 rad
    assert np.percentile(diff, 95) < 0.02               # measured 0.0067 rad
    assert np.percentile(diff.max(axis=1), 95) < 0.05   # worst joint a frame, measured p95 0.0175 rad


def test_teach_from_the_shared_video_with_the_bundled_model(shared_hand, tmp_path: Path) -> None:
    """The issue's teach command with `--source mediapipe:VIDEO` and `model_file=bundled` on the sim cell."""
    video, _ = shared_hand
    out = tmp_path / "demos"
    run = subprocess.run([sys.executable, "-m", "ksyn_runtime", "teach", "--object", "bulb", "--primitive", "rotation",
                          "--source", f"mediapipe:{video}", "--set", "teleop.params.model_file=bundled",
                          "--out", str(out), "--json"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["frames"] >= 0.98 * 621 and result["hand_rate_hz"] >= 30
    demo = load_demo(result["demos"][0])
    assert demo.duration_s > 19.0                        # 621 frames played at the video's 30 frames/s
    assert demo.object == "bulb" and demo.primitive == "rotation"
    assert sorted(str(p) for p in out.glob("*.csv")) == result["demos"]
