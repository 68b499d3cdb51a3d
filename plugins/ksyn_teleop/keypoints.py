"""The `teleop` source `keypoints`: a recorded file of 21 hand keypoints per frame, played at a rate.

Files (`ksyn_runtime.teleop.keyfile`): `.npy` of shape (T, 21, 3) or CSV of 63 numbers a line (64 with a
first column `t`: then frames play at their own times).

Parameters: `path` (required), `rate_hz` (30; ignored when the CSV has times), `loop` (False),
`frame_id` ("mano" for wrist-frame data such as the shared human file, any name otherwise: the
retargeting estimates the wrist frame in every case), `side` ("right").
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ksyn_runtime.clock import Clock, WallClock
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.messages import HandKeypoints
from ksyn_runtime.teleop.keyfile import load_keypoints

MAX_RATE_HZ = 1000.0


class KeypointFile:
    """Play a keypoint recording at `rate_hz` (or at its own times); see the module docstring."""

    def __init__(self, *, path: str | None = None, rate_hz: float = 30.0, loop: bool = False,
                 frame_id: str = "camera", side: str = "right", clock: Clock | None = None,
                 cell: dict | None = None, **unknown: Any) -> None:
        if unknown:
            raise UserInputError(f"teleop keypoints: unknown parameter(s) {', '.join(sorted(unknown))}; known: "
                                 f"path, rate_hz, loop, frame_id, side")
        if not path or not isinstance(path, str):
            raise UserInputError("teleop keypoints: parameter 'path' is required (--source keypoints:PATH)")
        if isinstance(rate_hz, bool) or not isinstance(rate_hz, int | float) or not 0 < rate_hz <= MAX_RATE_HZ:
            raise UserInputError(f"teleop keypoints: rate_hz must be a number in (0, {MAX_RATE_HZ:g}], got {rate_hz!r}")
        if side not in ("right", "left"):
            raise UserInputError(f"teleop keypoints: side must be 'right' or 'left', got {side!r}")
        self.path = path
        self.rate_hz = float(rate_hz)
        self.loop = bool(loop)
        self.frame_id = str(frame_id)
        self.side = side
        self.clock = clock or WallClock()
        self.frames: np.ndarray | None = None
        self.times: np.ndarray | None = None
        self.index = 0
        self.finished = False
        self._t0: float | None = None

    @property
    def n_frames(self) -> int:
        return 0 if self.frames is None else len(self.frames)

    def connect(self) -> None:
        self.frames, self.times = load_keypoints(self.path)
        self.index, self.finished, self._t0 = 0, False, None

    def disconnect(self) -> None:
        self.finished = True

    def _due(self, i: int) -> float:
        if self.times is not None:
            return float(self.times[i] - self.times[0])
        return i / self.rate_hz

    def read(self, timeout_s: float = 1.0) -> HandKeypoints | None:
        """The next frame once it is due (the first at once); None when finished or not due in time."""
        if self.frames is None:
            raise RuntimeError("teleop keypoints: read() before connect()")
        if self.finished:
            return None
        if self.index >= len(self.frames):
            if not self.loop:
                self.finished = True
                return None
            self.index, self._t0 = 0, None
        now = self.clock.now()
        if self._t0 is None:
            self._t0 = now
        wait = self._t0 + self._due(self.index) - now
        if wait > timeout_s:
            self.clock.sleep(max(timeout_s, 0.0))
            return None
        if wait > 0:
            self.clock.sleep(wait)
        i = self.index
        self.index += 1
        return HandKeypoints(stamp_s=self.clock.now(), points=self.frames[i].copy(), frame_id=self.frame_id,
                             seq=i, side=self.side)
