"""The `teleop` source `mediapipe`: a webcam or a video file through MediaPipe's hand landmarker.

MediaPipe's wheel ships no model and nothing is downloaded at run time: the user gives the hand
landmarker model file (`--set teleop.params.model_file=/path/hand_landmarker.task`; MediaPipe
publishes it on its Hand Landmarker page, https://ai.google.dev/edge/mediapipe/solutions/vision/hand_landmarker,
"Models" section). Needs the optional extra `pip install 'ksyn[mediapipe]'` (mediapipe, which
brings OpenCV for the camera and video).

Parameters: `video` (a file path, or a camera index such as "0"; required), `model_file`
(required), `side` ("right"), `selfie` (False: the camera faces the person, so MediaPipe's
handedness label is mirrored), `min_confidence` (0.5), `max_frames` (1,000,000). Each frame yields
the world landmarks of the chosen hand (metres, MediaPipe's own frame, the wrist near the origin);
the retargeting estimates the wrist frame from them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ksyn_runtime.clock import Clock, WallClock
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.messages import HandKeypoints

MODEL_HELP = ("MediaPipe's wheel ships no hand landmarker model: download 'hand_landmarker.task' from "
              "https://ai.google.dev/edge/mediapipe/solutions/vision/hand_landmarker (section Models) and "
              "give it with --set teleop.params.model_file=/path/to/hand_landmarker.task")
MAX_FRAMES = 1_000_000


def landmarks_array(landmarks: Any) -> np.ndarray:
    """(21, 3) float array from a MediaPipe landmark list (objects with `x`, `y`, `z`)."""
    pts = np.array([[lm.x, lm.y, lm.z] for lm in landmarks], dtype=float)
    if pts.shape != (21, 3):
        raise ValueError(f"expected 21 hand landmarks, got {len(pts)}")
    return pts


def pick_hand(result: Any, side: str, selfie: bool) -> tuple[np.ndarray, float] | None:
    """The world landmarks (21, 3) and score of the `side` hand in a HandLandmarker result, or None.

    MediaPipe labels handedness as if the image were mirrored; a camera facing the person (not a
    selfie view) therefore reports a right hand as "Left".
    """
    wanted = side.capitalize()
    if not selfie:
        wanted = {"Right": "Left", "Left": "Right"}[wanted]
    for i, categories in enumerate(getattr(result, "handedness", None) or []):
        if categories and categories[0].category_name == wanted and i < len(result.hand_world_landmarks):
            return landmarks_array(result.hand_world_landmarks[i]), float(categories[0].score)
    return None


class MediaPipeHands:
    """Hand keypoints from a video or a camera via MediaPipe (see the module docstring)."""

    def __init__(self, *, video: str | int | None = None, model_file: str | None = None, side: str = "right",
                 selfie: bool = False, min_confidence: float = 0.5, max_frames: int = MAX_FRAMES,
                 rate_hz: float | None = None, clock: Clock | None = None, cell: dict | None = None,
                 **unknown: Any) -> None:
        if unknown:
            raise UserInputError(f"teleop mediapipe: unknown parameter(s) {', '.join(sorted(unknown))}; known: "
                                 f"video, model_file, side, selfie, min_confidence, max_frames, rate_hz")
        if video is None or video == "":
            raise UserInputError("teleop mediapipe: parameter 'video' is required (--source mediapipe:VIDEO_OR_CAMERA)")
        if side not in ("right", "left"):
            raise UserInputError(f"teleop mediapipe: side must be 'right' or 'left', got {side!r}")
        if not isinstance(min_confidence, int | float) or not 0.0 <= min_confidence <= 1.0:
            raise UserInputError(f"teleop mediapipe: min_confidence must be in [0, 1], got {min_confidence!r}")
        if isinstance(max_frames, bool) or not isinstance(max_frames, int) or not 1 <= max_frames <= MAX_FRAMES:
            raise UserInputError(f"teleop mediapipe: max_frames must be an integer in 1..{MAX_FRAMES}")
        self.video = str(video)
        self.model_file = model_file
        self.side = side
        self.selfie = bool(selfie)
        self.min_confidence = float(min_confidence)
        self.max_frames = max_frames
        self.clock = clock or WallClock()
        self.finished = False
        self.frames = 0
        self._capture: Any = None
        self._landmarker: Any = None
        self._mp: Any = None
        self._fps = 30.0

    def _check_model(self) -> str:
        if not self.model_file:
            raise UserInputError(f"teleop mediapipe: no model file. {MODEL_HELP}")
        path = Path(self.model_file)
        if not path.is_file():
            raise UserInputError(f"teleop mediapipe: model file not found. {MODEL_HELP}", str(path))
        return str(path)

    def connect(self) -> None:
        model = self._check_model()
        is_camera = self.video.isdigit()
        if not is_camera and not Path(self.video).is_file():
            raise UserInputError("teleop mediapipe: video file not found", self.video)
        try:
            import cv2
            import mediapipe as mp
        except ImportError as exc:
            raise UserInputError(f"teleop mediapipe needs the optional extra: pip install 'ksyn[mediapipe]' ({exc})") from None
        self._mp = mp
        vision = mp.tasks.vision
        options = vision.HandLandmarkerOptions(
            base_options=mp.tasks.BaseOptions(model_asset_path=model), running_mode=vision.RunningMode.VIDEO,
            num_hands=2, min_hand_detection_confidence=self.min_confidence,
            min_tracking_confidence=self.min_confidence)
        self._landmarker = vision.HandLandmarker.create_from_options(options)
        self._capture = cv2.VideoCapture(int(self.video) if is_camera else self.video)
        if not self._capture.isOpened():
            self.disconnect()
            raise UserInputError("teleop mediapipe: cannot open the camera or video", self.video)
        fps = float(self._capture.get(cv2.CAP_PROP_FPS) or 0.0)
        self._fps = fps if 1.0 <= fps <= 1000.0 else 30.0
        self._cv2 = cv2

    def disconnect(self) -> None:
        self.finished = True
        if self._capture is not None:
            self._capture.release()
            self._capture = None
        if self._landmarker is not None:
            self._landmarker.close()
            self._landmarker = None

    def read(self, timeout_s: float = 1.0) -> HandKeypoints | None:
        """The next frame's keypoints; None if the hand was not found in it or the video ended."""
        if self._capture is None or self.finished:
            return None
        ok, bgr = self._capture.read()
        if not ok or self.frames >= self.max_frames:
            self.finished = True
            return None
        seq = self.frames
        self.frames += 1
        rgb = self._cv2.cvtColor(bgr, self._cv2.COLOR_BGR2RGB)
        image = self._mp.Image(image_format=self._mp.ImageFormat.SRGB, data=np.ascontiguousarray(rgb))
        result = self._landmarker.detect_for_video(image, int(round(seq * 1000.0 / self._fps)))
        found = pick_hand(result, self.side, self.selfie)
        if found is None:
            return None
        points, score = found
        return HandKeypoints(stamp_s=self.clock.now(), points=points, frame_id="mediapipe_world", seq=seq,
                             score=score, side=self.side)
