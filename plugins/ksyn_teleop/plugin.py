"""The `teleop` sources: `keypoints` (a recorded .npy or CSV file) and `mediapipe` (webcam or video).

Registered under the entry point `teleop` of group `ksyn`, like any third-party plugin. `mediapipe`
needs the optional extra `ksyn[mediapipe]` and a model: `model_file=bundled` (the legacy Hands
model inside the mediapipe 0.10.14 wheel) or a hand landmarker .task file given by the user.
"""

from __future__ import annotations

from ksyn_runtime import hookimpl
from ksyn_runtime.hookspecs import BackendSpec, lazy


@hookimpl
def ksyn_backends():
    return [
        BackendSpec(kind="teleop", name="keypoints", factory=lazy("ksyn_teleop.keypoints:KeypointFile"),
                    description="recorded hand keypoints (.npy (T, 21, 3) or CSV), played at a rate"),
        BackendSpec(kind="teleop", name="mediapipe", factory=lazy("ksyn_teleop.mediapipe_source:MediaPipeHands"),
                    description="webcam or video through MediaPipe hand tracking (model_file=bundled or a .task file)"),
    ]
