"""The `teleop` source `mediapipe`: a webcam or a video file through MediaPipe's hand tracking.

Two models, chosen by `model_file`:
- `model_file=bundled`: MediaPipe's legacy Hands solution (`mp.solutions.hands`) with the models
  its wheel bundles (palm detection and hand landmarks, "full"), nothing downloaded; the settings of
  dex-retargeting's MediaPipe detector (video mode, one hand, detection and tracking confidence
  0.8), so its output matches the keypoints that detector extracted. Needs a mediapipe that still
  has that solution: 0.10.14, the version the extra `pip install 'ksyn[mediapipe]'` installs (later
  releases either need numpy < 2 or dropped the legacy solutions).
- `model_file=/path/hand_landmarker.task`: the Tasks API HandLandmarker with a model file the user
  downloads (MediaPipe publishes it on its Hand Landmarker page,
  https://ai.google.dev/edge/mediapipe/solutions/vision/hand_landmarker, "Models" section).

Parameters: `video` (a file path, or a camera index such as "0"; required), `model_file`
(required: "bundled" or a path), `side` ("right"), `selfie` (False: the camera faces the person,
so MediaPipe's handedness label is mirrored), `min_confidence` (0.8 with the bundled model, 0.5
with a .task file), `max_frames` (1,000,000), `rate_hz` (a video file plays at its own frame rate
unless this is given; a camera gives frames as it takes them). Each frame yields the world
landmarks of the chosen hand (metres, MediaPipe's own frame, the wrist near the origin); the
retargeting estimates the wrist frame from them.
"""

from __future__ import annotations

import importlib.util
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ksyn_runtime.clock import Clock, WallClock
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.messages import HandKeypoints

BUNDLED = "bundled"
#: Files of the legacy Hands solution inside the mediapipe package: present means `bundled` works.
BUNDLED_FILES = ("python/solutions/hands.py", "modules/hand_landmark/hand_landmark_full.tflite",
                 "modules/palm_detection/palm_detection_full.tflite")
#: dex-retargeting's SingleHandDetector defaults (min_detection_confidence = min_tracking_confidence).
BUNDLED_MIN_CONFIDENCE = 0.8
TASKS_MIN_CONFIDENCE = 0.5
BUNDLED_HELP = ("give --set teleop.params.model_file=bundled (the installed mediapipe bundles the legacy Hands "
                "model)")
MODEL_HELP = ("download 'hand_landmarker.task' from "
              "https://ai.google.dev/edge/mediapipe/solutions/vision/hand_landmarker (section Models) and "
              "give it with --set teleop.params.model_file=/path/to/hand_landmarker.task")
BUNDLED_MISSING = ("model_file=bundled needs mediapipe 0.10.14 (the last release with the legacy Hands "
                   "solution and its models that installs beside numpy 2): pip install 'ksyn[mediapipe]'")
MAX_FRAMES = 1_000_000
MIN_RATE_HZ = 1.0            # a paced frame then waits at most a second
MAX_RATE_HZ = 1000.0


def bundled_model_available() -> bool:
    """True when the installed mediapipe has the legacy Hands solution and its models (not imported)."""
    try:
        spec = importlib.util.find_spec("mediapipe")
    except (ImportError, ValueError):
        return False
    if spec is None or not spec.submodule_search_locations:
        return False
    roots = [Path(p) for p in spec.submodule_search_locations]
    return any(all((root / rel).is_file() for rel in BUNDLED_FILES) for root in roots)


def landmarks_array(landmarks: Any) -> np.ndarray:
    """(21, 3) float array from a MediaPipe landmark list (objects with `x`, `y`, `z`)."""
    pts = np.array([[lm.x, lm.y, lm.z] for lm in landmarks], dtype=float)
    if pts.shape != (21, 3):
        raise ValueError(f"expected 21 hand landmarks, got {len(pts)}")
    return pts


def detected_hands(result: Any) -> list[tuple[str, float, Any]]:
    """(handedness label, score, world landmark list) of each hand in a MediaPipe result.

    Reads both a Tasks API HandLandmarkerResult (`handedness`, `hand_world_landmarks`) and a legacy
    Hands result (`multi_handedness`, `multi_hand_world_landmarks`).
    """
    hands: list[tuple[str, float, Any]] = []
    if hasattr(result, "multi_handedness"):
        world = getattr(result, "multi_hand_world_landmarks", None) or []
        for i, handedness in enumerate(result.multi_handedness or []):
            if handedness.classification and i < len(world):
                best = handedness.classification[0]
                hands.append((best.label, float(best.score), world[i].landmark))
        return hands
    world = getattr(result, "hand_world_landmarks", None) or []
    for i, categories in enumerate(getattr(result, "handedness", None) or []):
        if categories and i < len(world):
            hands.append((categories[0].category_name, float(categories[0].score), world[i]))
    return hands


def pick_hand(result: Any, side: str, selfie: bool) -> tuple[np.ndarray, float] | None:
    """The world landmarks (21, 3) and score of the `side` hand in a MediaPipe result, or None.

    MediaPipe labels handedness as if the image were mirrored; a camera facing the person (not a
    selfie view) therefore reports a right hand as "Left".
    """
    wanted = side.capitalize()
    if not selfie:
        wanted = {"Right": "Left", "Left": "Right"}[wanted]
    for label, score, landmarks in detected_hands(result):
        if label == wanted:
            return landmarks_array(landmarks), score
    return None


class MediaPipeHands:
    """Hand keypoints from a video or a camera via MediaPipe (see the module docstring)."""

    def __init__(self, *, video: str | int | None = None, model_file: str | None = None, side: str = "right",
                 selfie: bool = False, min_confidence: float | None = None, max_frames: int = MAX_FRAMES,
                 rate_hz: float | None = None, clock: Clock | None = None, cell: dict | None = None,
                 **unknown: Any) -> None:
        if unknown:
            raise UserInputError(f"teleop mediapipe: unknown parameter(s) {', '.join(sorted(unknown))}; known: "
                                 f"video, model_file, side, selfie, min_confidence, max_frames, rate_hz")
        if video is None or video == "":
            raise UserInputError("teleop mediapipe: parameter 'video' is required (--source mediapipe:VIDEO_OR_CAMERA)")
        if side not in ("right", "left"):
            raise UserInputError(f"teleop mediapipe: side must be 'right' or 'left', got {side!r}")
        if min_confidence is not None and (isinstance(min_confidence, bool)
                                           or not isinstance(min_confidence, int | float)
                                           or not 0.0 <= min_confidence <= 1.0):
            raise UserInputError(f"teleop mediapipe: min_confidence must be in [0, 1], got {min_confidence!r}")
        if isinstance(max_frames, bool) or not isinstance(max_frames, int) or not 1 <= max_frames <= MAX_FRAMES:
            raise UserInputError(f"teleop mediapipe: max_frames must be an integer in 1..{MAX_FRAMES}")
        if rate_hz is not None and (isinstance(rate_hz, bool) or not isinstance(rate_hz, int | float)
                                    or not MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ):
            raise UserInputError(f"teleop mediapipe: rate_hz must be a number in [{MIN_RATE_HZ:g}, {MAX_RATE_HZ:g}], "
                                 f"got {rate_hz!r}")
        if model_file is not None and not isinstance(model_file, str):
            raise UserInputError(f"teleop mediapipe: model_file must be '{BUNDLED}' or a path, got {model_file!r}")
        self.video = str(video)
        self.model_file = model_file
        self.bundled = model_file == BUNDLED
        self.side = side
        self.selfie = bool(selfie)
        default_confidence = BUNDLED_MIN_CONFIDENCE if self.bundled else TASKS_MIN_CONFIDENCE
        self.min_confidence = default_confidence if min_confidence is None else float(min_confidence)
        self.max_frames = max_frames
        self.rate_hz = None if rate_hz is None else float(rate_hz)
        self.clock = clock or WallClock()
        self.finished = False
        self.frames = 0
        self._capture: Any = None
        self._landmarker: Any = None
        self._hands: Any = None
        self._mp: Any = None
        self._fps = 30.0
        self._pace_hz: float | None = None
        self._t0: float | None = None

    def _check_model(self) -> str:
        """The model to load: BUNDLED or the path of the user's .task file; UserInputError if unusable."""
        if self.bundled:
            if not bundled_model_available():
                raise UserInputError(f"teleop mediapipe: {BUNDLED_MISSING}")
            return BUNDLED
        if not self.model_file:
            if bundled_model_available():
                raise UserInputError(f"teleop mediapipe: no model file: {BUNDLED_HELP}, or {MODEL_HELP}")
            raise UserInputError(f"teleop mediapipe: no model file. MediaPipe's current wheels ship no hand "
                                 f"landmarker model: {MODEL_HELP} (or {BUNDLED_MISSING})")
        path = Path(self.model_file)
        if not path.is_file():
            raise UserInputError(f"teleop mediapipe: model file not found ({MODEL_HELP}, or use "
                                 f"model_file={BUNDLED})", str(path))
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
        if model == BUNDLED:
            self._hands = mp.solutions.hands.Hands(
                static_image_mode=False, max_num_hands=1, model_complexity=1,
                min_detection_confidence=self.min_confidence, min_tracking_confidence=self.min_confidence)
        else:
            vision = mp.tasks.vision
            options = vision.HandLandmarkerOptions(
                base_options=mp.tasks.BaseOptions(model_asset_path=model), running_mode=vision.RunningMode.VIDEO,
                num_hands=2, min_hand_detection_confidence=self.min_confidence,
                min_tracking_confidence=self.min_confidence)
            try:
                self._landmarker = vision.HandLandmarker.create_from_options(options)
            except (RuntimeError, ValueError) as exc:   # not a model: MediaPipe cannot open or parse it
                raise UserInputError(f"teleop mediapipe: not a hand landmarker model ({exc}); {MODEL_HELP}",
                                     model) from None
        self._capture = cv2.VideoCapture(int(self.video) if is_camera else self.video)
        if not self._capture.isOpened():
            self.disconnect()
            raise UserInputError("teleop mediapipe: cannot open the camera or video", self.video)
        fps = float(self._capture.get(cv2.CAP_PROP_FPS) or 0.0)
        self._fps = fps if 1.0 <= fps <= 1000.0 else 30.0
        self._pace_hz = self.rate_hz if self.rate_hz is not None else (None if is_camera else self._fps)
        self._t0 = None
        self._cv2 = cv2

    def disconnect(self) -> None:
        self.finished = True
        if self._capture is not None:
            self._capture.release()
            self._capture = None
        if self._landmarker is not None:
            self._landmarker.close()
            self._landmarker = None
        if self._hands is not None:
            self._hands.close()
            self._hands = None

    def _wait_due(self, seq: int) -> None:
        """Hold frame `seq` of a paced source until it is due (the first at once)."""
        if self._pace_hz is None:
            return
        now = self.clock.now()
        if self._t0 is None:
            self._t0 = now
        wait = self._t0 + seq / self._pace_hz - now
        if wait > 0:
            self.clock.sleep(wait)

    def _detect(self, rgb: np.ndarray, seq: int) -> Any:
        if self._hands is not None:
            with warnings.catch_warnings():   # protobuf 4 on every legacy result: "GetPrototype() is deprecated"
                warnings.filterwarnings("ignore", message=".*GetPrototype", category=UserWarning)
                return self._hands.process(rgb)
        image = self._mp.Image(image_format=self._mp.ImageFormat.SRGB, data=rgb)
        return self._landmarker.detect_for_video(image, int(round(seq * 1000.0 / self._fps)))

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
        rgb = np.ascontiguousarray(self._cv2.cvtColor(bgr, self._cv2.COLOR_BGR2RGB))
        result = self._detect(rgb, seq)
        self._wait_due(seq)
        found = pick_hand(result, self.side, self.selfie)
        if found is None:
            return None
        points, score = found
        return HandKeypoints(stamp_s=self.clock.now(), points=points, frame_id="mediapipe_world", seq=seq,
                             score=score, side=self.side)
