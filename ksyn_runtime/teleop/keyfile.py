"""Keypoint recordings: 21 hand keypoints per frame in a .npy or CSV file (the `keypoints` source's format).

- `.npy`: float array of shape (T, 21, 3), metres, MediaPipe's keypoint order (read without pickle).
- `.csv`: one frame per line, 63 numbers x0,y0,z0,...,x20,y20,z20 (metres), or 64 with a first column
  `t` (seconds, strictly increasing). Lines starting with `#` and one header line (first field not a
  number) are skipped.

Errors name the file (and line and column for CSV).
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from ksyn_runtime import safeyaml
from ksyn_runtime.errors import UserInputError

#: Bounds on a recording.
MAX_FRAMES = 1_000_000
MAX_BYTES = 512 * 1024 * 1024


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
    if path.suffix.lower() not in (".npy", ".csv"):
        raise UserInputError("keypoint files are .npy (T, 21, 3) or .csv (63 or 64 columns)", str(path))
    raw = safeyaml.read_bytes(path, "keypoint file", MAX_BYTES)   # a FIFO or a device is refused, not waited on
    if path.suffix.lower() == ".npy":
        try:
            arr = np.load(io.BytesIO(raw), allow_pickle=False)
        except (OSError, ValueError, EOFError) as exc:
            raise UserInputError(f"not a numpy array file without pickles: {exc}", str(path)) from None
        if not isinstance(arr, np.ndarray):
            raise UserInputError("not a .npy array file (an .npz archive?); save one array of shape (T, 21, 3) "
                                 "with numpy.save", str(path))
        if arr.ndim != 3 or arr.shape[1:] != (21, 3) or not 1 <= arr.shape[0] <= MAX_FRAMES:
            raise UserInputError(f"expected an array of shape (T, 21, 3) with 1 <= T <= {MAX_FRAMES}, got "
                                 f"{arr.shape}", str(path))
        if arr.dtype.kind not in "iuf":
            raise UserInputError(f"expected numbers, got dtype {arr.dtype}", str(path))
        arr = arr.astype(float)
        bad = np.argwhere(~np.isfinite(arr))
        if bad.size:
            raise UserInputError(f"frame {int(bad[0][0])}: keypoint {int(bad[0][1])} is not finite", str(path))
        return arr, None
    return _load_csv(path, raw)


def _load_csv(path: Path, raw: bytes) -> tuple[np.ndarray, np.ndarray | None]:
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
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
