"""The `file` sensor: frames from a PCD/PLY file, or from every PCD/PLY file of a folder in name order.

Every file is read (with `ksyn_runtime.perception.io.read_cloud`) and checked in `connect()`, so
a truncated or corrupt file fails at start-up with its name rather than in the middle of a run; the
clouds are then kept in memory. `read` returns the next one at `rate_hz` on the cell's clock,
stamped with the clock's time and a running sequence number, and starts over after the last file
(`loop`, default on) or returns None from then on (`loop: false`).
"""

from __future__ import annotations

import threading
from dataclasses import replace
from pathlib import Path
from typing import Any

from ksyn_runtime.errors import DeviceNotConnectedError, UserInputError
from ksyn_runtime.messages import Cloud
from ksyn_runtime.sensors import FramePacer

SUFFIXES = (".pcd", ".ply")


def cloud_files(path: str | Path) -> list[Path]:
    """The cloud files `path` names: itself, or the PCD/PLY files in the folder, sorted by name."""
    p = Path(path)
    if p.is_dir():
        files = sorted(f for f in p.iterdir() if f.suffix.lower() in SUFFIXES and f.is_file())
        if not files:
            raise UserInputError("sensor file: the folder holds no .pcd or .ply file", str(p))
        return files
    if not p.exists():
        raise UserInputError("sensor file: no such file or folder", str(p))
    if p.suffix.lower() not in SUFFIXES:
        raise UserInputError(f"sensor file: unknown point-cloud format {p.suffix or '(no suffix)'!r}; "
                             "use .pcd or .ply", str(p))
    return [p]


class FileSensor:
    """Sensor backend `file`. Parameters: `path` (file or folder), `rate_hz` (default 15),
    `loop` (default True), `frame_id` (default "camera")."""

    def __init__(self, path: str, rate_hz: float = 15.0, loop: bool = True, frame_id: str = "camera", *,
                 clock: Any = None, cell: Any = None) -> None:
        from ksyn_runtime.clock import WallClock

        if not (isinstance(rate_hz, int | float) and not isinstance(rate_hz, bool) and rate_hz > 0):
            raise UserInputError(f"sensor file: rate_hz must be a positive number, got {rate_hz!r}")
        self.files = cloud_files(path)      # checked now: a wrong path fails at construction
        self.rate_hz = float(rate_hz)
        self.loop = bool(loop)
        self.frame_id = frame_id
        self.clock = clock or WallClock()
        self._clouds: list[Cloud] | None = None
        self._pacer = FramePacer(self.rate_hz, self.clock)
        self._index = 0
        self._seq = 0
        self._lock = threading.Lock()

    def connect(self) -> None:
        from ksyn_runtime.perception.io import read_cloud

        if self._clouds is None:
            self._clouds = [read_cloud(f)[0] for f in self.files]
        self._index = 0
        self._pacer.reset()

    def disconnect(self) -> None:
        self._clouds = None

    def read(self, timeout_s: float = 1.0) -> Cloud | None:
        with self._lock:
            if self._clouds is None:
                raise DeviceNotConnectedError("sensor file: call connect() first")
            if self._index >= len(self._clouds):
                if not self.loop:
                    return None
                self._index = 0
            stamp = self._pacer.wait(timeout_s)
            if stamp is None:
                return None
            src = self._clouds[self._index]
            # a copy: a consumer may modify its frame, the next loop must not see that
            cloud = replace(src, points=src.points.copy(), colors=None if src.colors is None else src.colors.copy(),
                            stamp_s=stamp, seq=self._seq, frame_id=self.frame_id)
            self._index += 1
            self._seq += 1
            return cloud
