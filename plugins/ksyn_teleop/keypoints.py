"""The `teleop` source `keypoints`: a recorded file of 21 hand keypoints per frame, played at a rate.

Files:

- `.npy`: float array of shape (T, 21, 3), metres, MediaPipe's keypoint order (read without pickle).
- `.csv`: one frame per line, 63 numbers x0,y0,z0,...,x20,y20,z20 (metres), or 64 with a first column
  `t` (seconds, strictly increasing; then frames play at their own times, scaled by nothing).
  Lines starting with `#` and one header line (first field not a number) are skipped.

Parameters: `path` (required), `rate_hz` (30; ignored when the CSV has times), `loop` (False),
`frame_id` ("mano" for wrist-frame data such as the shared human file, any name otherwise: the
retargeting estimates the wrist frame in every case), `side` ("right").
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ksyn_runtime.clock import Clock, WallClock
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.messages import HandKeypoints

#: Bounds on a recording.
MAX_FRAMES = 1_000_000
MAX_BYTES = 512 * 1024 * 1024
MAX_RATE_HZ = 1000.0


def load_keypoints(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Frames (T, 21, 3) and their times (T,) or None from a .npy or .csv file; errors name the file."""
    path = Path(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise UserInputError("no such keypoint file", str(path)) from None
    except OSError as exc:
        raise UserInputError(f"cannot read keypoint file: {exc}", str(path)) from None
    if size > MAX_BYTES:
        raise UserInputError(f"keypoint file larger than {MAX_BYTES // 2**20} MiB", str(path))
    if path.suffix.lower() == ".npy":
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise UserInputError(f"not a numpy array file without pickles: {exc}", str(path)) from None
        if arr.ndim != 3 or arr.shape[1:] != (21, 3) or not 1 <= arr.shape[0] <= MAX_FRAMES:
            raise UserInputError(f"expected an array of shape (T, 21, 3) with 1 <= T <= {MAX_FRAMES}, got "
                                 f"{arr.shape}", str(path))
        if not np.issubdtype(arr.dtype, np.number):
            raise UserInputError(f"expected numbers, got dtype {arr.dtype}", str(path))
        arr = arr.astype(float)
        bad = np.argwhere(~np.isfinite(arr))
        if bad.size:
            raise UserInputError(f"frame {int(bad[0][0])}: keypoint {int(bad[0][1])} is not finite", str(path))
        return arr, None
    if path.suffix.lower() == ".csv":
        return _load_csv(path)
    raise UserInputError("keypoint files are .npy (T, 21, 3) or .csv (63 or 64 columns)", str(path))


def _load_csv(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UserInputError(f"cannot read keypoint file: {exc}", str(path)) from None
    rows: list[list[float]] = []
    lines: list[int] = []
    width = None
    header_seen = False
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f.strip() for f in line.split(",")]
        try:
            values = [float(f) for f in fields]
        except ValueError:
            if not rows and not header_seen:
                header_seen = True
                continue
            col = next(i for i, f in enumerate(fields) if not _is_number(f))
            raise UserInputError(f"not a number: {fields[col]!r}", str(path), lineno,
                                 len(",".join(fields[:col])) + 1 + (col > 0)) from None
        if len(values) not in (63, 64) or (width is not None and len(values) != width):
            raise UserInputError(f"expected {width or '63 or 64'} values a line (x,y,z of 21 keypoints, "
                                 f"optionally t first), got {len(values)}", str(path), lineno, 1)
        if not all(math.isfinite(v) for v in values):
            raise UserInputError("values must be finite", str(path), lineno, 1)
        width = len(values)
        rows.append(values)
        lines.append(lineno)
        if len(rows) > MAX_FRAMES:
            raise UserInputError(f"more than {MAX_FRAMES} frames", str(path), lineno, 1)
    if not rows:
        raise UserInputError("no frames in the keypoint file", str(path))
    data = np.asarray(rows, dtype=float)
    t = None
    if width == 64:
        t, data = data[:, 0], data[:, 1:]
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            raise UserInputError("time must increase strictly", str(path), lines[int(bad[0]) + 1], 1)
    return data.reshape(-1, 21, 3), t


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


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
