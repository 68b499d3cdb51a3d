"""Point-cloud files: PCD (ascii, binary, binary_compressed) and PLY, read into a `Cloud`.

PCD is PCL's format (https://pointclouds.org/documentation/tutorials/pcd_file_format.html): a text
header (FIELDS, SIZE, TYPE, COUNT, WIDTH, HEIGHT, VIEWPOINT, POINTS, DATA) and then the data:

- `ascii`: one point per line, values separated by white space, `nan` for invalid ones;
- `binary`: the points as packed little-endian records, row after row;
- `binary_compressed`: two uint32 (compressed and uncompressed size) and an LZF stream that
  decompresses to the fields in *column* order (all x, then all y, ...). The stream is decoded by
  liblzf (compiled, from the `python-neo-lzf` package, the one pypcd4 uses); a pure-Python decoder
  with the same checks is the fallback when that package is missing (`LZF_DECODER` says which).

Colour is either `rgb` stored as a float whose bits are the uint32 0x00RRGGBB, or `rgba` as a
uint32 (r = v >> 16 & 255, g = v >> 8 & 255, b = v & 255). Organized clouds (HEIGHT > 1) keep their
NaN rows, so indices into the returned points are indices into the file.

We read PCD ourselves (rather than through Open3D) for two reasons: Open3D's legacy reader drops
fields such as mOSD's `label`, and a user's broken file must produce a message naming the file
and the problem (truncated data, corrupt LZF stream, unknown field), which we raise as
`UserInputError`. PLY goes through Open3D's tensor reader, which keeps extra attributes, after
our own check of its header and size.

Every input is bounded: only regular files are read (a FIFO would block forever), at most
`MAX_CLOUD_BYTES` of file and of decoded point data (an LZF stream can expand about 88 times: a
13 MB file may claim 1.2 GB), `MAX_RECORD_BYTES` per point, and the header's counts are checked
before anything is allocated.

Example:

    cloud, fields = read_cloud("scene.pcd")      # fields["label"] for mOSD files
    write_pcd("out.pcd", cloud, fields, data="binary")
"""

from __future__ import annotations

import logging
import struct
from pathlib import Path

import numpy as np

from ksyn_runtime import safeyaml
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.messages import Cloud

try:                                # liblzf, compiled (python-neo-lzf, a dependency of ksyn)
    import lzf as _liblzf
except ImportError:                 # the pure-Python decoder below, slower but as safe
    _liblzf = None

__all__ = [
    "KNOWN_FIELDS",
    "LZF_DECODER",
    "MAX_CLOUD_BYTES",
    "MAX_RECORD_BYTES",
    "lzf_compress_literal",
    "lzf_decompress",
    "lzf_decompress_python",
    "load_cloud",
    "read_cloud",
    "read_pcd",
    "read_ply",
    "write_pcd",
]

#: Field names the reader accepts (`_` is PCL's padding). Any other name is an error in strict
#: mode (the default), or kept in the extra fields with `strict=False`.
KNOWN_FIELDS: frozenset[str] = frozenset({
    "x", "y", "z", "rgb", "rgba", "normal_x", "normal_y", "normal_z", "curvature", "label",
    "intensity", "ring", "time", "timestamp", "range", "reflectivity", "ambient", "noise",
    "t", "object", "_",
})

_TYPES: dict[tuple[str, int], str] = {
    ("F", 4): "<f4", ("F", 8): "<f8",
    ("U", 1): "u1", ("U", 2): "<u2", ("U", 4): "<u4", ("U", 8): "<u8",
    ("I", 1): "i1", ("I", 2): "<i2", ("I", 4): "<i4", ("I", 8): "<i8",
}
_HEADER_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT",
                "POINTS", "DATA")
_MAX_HEADER_LINES = 64
_MAX_HEADER_LINE_BYTES = 64 << 10
#: Largest point-cloud file, and largest decoded point data, read by default (128 MiB: a 640x480
#: frame of x, y, z, rgb is 4.9 MB; an LZF bomb at this size decodes in about 1 s, worst case).
#: `read_cloud(..., max_bytes=...)` raises it.
MAX_CLOUD_BYTES = 128 << 20
#: Largest point record (all fields of one point); PCL's largest descriptor (VFH, 308 floats) is 1.2 KB.
MAX_RECORD_BYTES = 64 << 10
#: Largest ascii data section (PCD or PLY): text is parsed in Python, about 2 million points.
_MAX_ASCII_BYTES = 64 << 20
#: Largest PLY header (the text up to `end_header`).
_MAX_PLY_HEADER_BYTES = 64 << 10
#: Which LZF decoder `lzf_decompress` uses: "liblzf" (compiled) or "python" (fallback).
LZF_DECODER = "liblzf" if _liblzf is not None else "python"

_log = logging.getLogger("ksyn.perception")


# ---- LZF (the codec of binary_compressed PCD) ---------------------------------------------------

def lzf_decompress(data: bytes, out_len: int, decoder: str = "auto") -> bytes:
    """Decompress an LZF stream (liblzf's format) that must expand to exactly `out_len` bytes.

    `decoder` "auto" uses liblzf (compiled) when `python-neo-lzf` is installed, else
    `lzf_decompress_python`; "liblzf" or "python" picks one (the bench and the tests compare them).
    Both write at most `out_len` bytes, so a stream that would expand further costs no more than
    that. Raises `ValueError` on a corrupt, short or long stream.
    """
    if decoder not in ("auto", "liblzf", "python"):
        raise ValueError(f"unknown LZF decoder {decoder!r} (auto, liblzf or python)")
    if decoder == "liblzf" and _liblzf is None:
        raise ImportError("the liblzf decoder needs the python-neo-lzf package (pip install python-neo-lzf)")
    if decoder == "python" or _liblzf is None:
        return lzf_decompress_python(data, out_len)
    if out_len == 0:
        if data:
            raise ValueError("decompresses to more than 0 bytes, the header says 0")
        return b""
    try:
        out = _liblzf.decompress(data, out_len)
    except ValueError:
        raise ValueError("the stream is corrupt (liblzf: bad back reference or run past the end)") from None
    if out is None:
        raise ValueError(f"decompresses to more than {out_len} bytes, the header says {out_len}")
    if len(out) != out_len:
        raise ValueError(f"decompresses to {len(out)} bytes, the header says {out_len}")
    return out


def lzf_decompress_python(data: bytes, out_len: int) -> bytes:
    """The pure-Python LZF decoder: the fallback of `lzf_decompress`, and the bench's baseline.

    A control byte < 32 starts a literal run of ctrl + 1 bytes; otherwise its top 3 bits are the
    back-reference length - 2 (7 = one more length byte follows) and its low 5 bits with the next
    byte are the offset - 1. Raises `ValueError` on a corrupt or short stream.
    """
    out = bytearray()
    ip, n = 0, len(data)
    while ip < n:
        ctrl = data[ip]
        ip += 1
        if ctrl < 32:
            length = ctrl + 1
            if ip + length > n:
                raise ValueError(f"literal run of {length} bytes at offset {ip - 1} passes the end")
            out += data[ip:ip + length]
            ip += length
            if len(out) > out_len:
                raise ValueError(f"decompresses to more than {out_len} bytes, the header says {out_len}")
            continue
        length = ctrl >> 5
        if length == 7:
            if ip >= n:
                raise ValueError("stream ends inside a back reference")
            length += data[ip]
            ip += 1
        length += 2
        if ip >= n:
            raise ValueError("stream ends inside a back reference")
        ref = len(out) - ((ctrl & 31) << 8) - data[ip] - 1
        ip += 1
        if ref < 0:
            raise ValueError(f"back reference before the start of the output at offset {ip - 2}")
        distance = len(out) - ref
        if distance >= length:
            out += out[ref:ref + length]
        else:   # overlapping copy: the reference repeats a pattern of `distance` bytes
            out += (out[ref:] * (length // distance + 1))[:length]
        if len(out) > out_len:
            raise ValueError(f"decompresses to more than {out_len} bytes, the header says {out_len}")
    if len(out) != out_len:
        raise ValueError(f"decompresses to {len(out)} bytes, the header says {out_len}")
    return bytes(out)


def lzf_compress_literal(data: bytes) -> bytes:
    """A valid LZF stream holding `data` as literal runs only (no compression, 1/32 larger).

    Enough to write `binary_compressed` files any LZF reader accepts (PCL, Open3D, ours).
    """
    chunks = []
    for i in range(0, len(data), 32):
        piece = data[i:i + 32]
        chunks.append(bytes([len(piece) - 1]) + piece)
    return b"".join(chunks)


# ---- PCD header -------------------------------------------------------------------------------

class _Header:
    """The parsed header of a PCD file (what the data section must match)."""

    def __init__(self) -> None:
        self.fields: list[str] = []
        self.sizes: list[int] = []
        self.types: list[str] = []
        self.counts: list[int] = []
        self.width = 0
        self.height = 1
        self.points: int | None = None
        self.data = ""
        self.data_offset = 0
        self.lines = 0

    def dtypes(self) -> list[np.dtype]:
        return [np.dtype(_TYPES[(t, s)]) for t, s in zip(self.types, self.sizes, strict=True)]

    def record_dtype(self) -> np.dtype:
        """One point as a packed structured dtype (padding fields `_` get unique names)."""
        names, formats = [], []
        for i, (name, dt, count) in enumerate(zip(self.fields, self.dtypes(), self.counts, strict=True)):
            names.append(f"_{i}" if name == "_" else name)
            formats.append((dt, (count,)) if count > 1 else dt)
        return np.dtype({"names": names, "formats": formats})


def _ints(values: list[str], key: str, path: str, line: int) -> list[int]:
    try:
        out = [int(v) for v in values]
    except ValueError:
        raise UserInputError(f"{key} must be integers, got {' '.join(values)!r}", path, line) from None
    if any(v < 0 for v in out):
        raise UserInputError(f"{key} must not be negative, got {' '.join(values)!r}", path, line)
    return out


def _parse_header(raw: bytes, path: str, strict: bool, max_bytes: int = MAX_CLOUD_BYTES) -> _Header:
    h = _Header()
    pos = 0
    seen: set[str] = set()
    for lineno in range(1, _MAX_HEADER_LINES + 1):
        end = raw.find(b"\n", pos, pos + _MAX_HEADER_LINE_BYTES + 1)
        if end < 0:
            if len(raw) - pos > _MAX_HEADER_LINE_BYTES:
                raise UserInputError(f"header line over {_MAX_HEADER_LINE_BYTES} bytes: not a PCD file", path, lineno)
            raise UserInputError("the header ends before its DATA line (truncated or not a PCD file)",
                                 path, lineno)
        try:
            text = raw[pos:end].decode("ascii").strip()
        except UnicodeDecodeError:
            raise UserInputError("not a PCD file: the header is not ASCII text", path, lineno) from None
        pos = end + 1
        if not text or text.startswith("#"):
            continue
        key, *values = text.split()
        key = key.upper()
        if key not in _HEADER_KEYS:
            raise UserInputError(f"not a PCD header line: {text[:60]!r} (expected one of "
                                 f"{', '.join(_HEADER_KEYS)})", path, lineno)
        seen.add(key)
        if key == "FIELDS":
            h.fields = values
        elif key == "SIZE":
            h.sizes = _ints(values, key, path, lineno)
        elif key == "TYPE":
            h.types = [v.upper() for v in values]
        elif key == "COUNT":
            h.counts = _ints(values, key, path, lineno)
        elif key == "WIDTH":
            h.width = _ints(values[:1] or ["x"], key, path, lineno)[0]
        elif key == "HEIGHT":
            h.height = _ints(values[:1] or ["x"], key, path, lineno)[0]
        elif key == "POINTS":
            h.points = _ints(values[:1] or ["x"], key, path, lineno)[0]
        elif key == "DATA":
            h.data = values[0].lower() if values else ""
            h.data_offset = pos
            h.lines = lineno
            break
    else:
        raise UserInputError(f"no DATA line in the first {_MAX_HEADER_LINES} lines: not a PCD file", path)
    _check_header(h, seen, path, strict, max_bytes)
    return h


def _check_header(h: _Header, seen: set[str], path: str, strict: bool, max_bytes: int) -> None:
    line = h.lines
    if "FIELDS" not in seen or not h.fields:
        raise UserInputError("the header has no FIELDS line", path, line)
    if not h.counts:
        h.counts = [1] * len(h.fields)
    for key, values in (("SIZE", h.sizes), ("TYPE", h.types), ("COUNT", h.counts)):
        if len(values) != len(h.fields):
            raise UserInputError(f"{len(h.fields)} FIELDS ({' '.join(h.fields)}) but {len(values)} "
                                 f"{key} values", path, line)
    for name, t, s in zip(h.fields, h.types, h.sizes, strict=True):
        if (t, s) not in _TYPES:
            raise UserInputError(f"field {name!r} has unknown TYPE {t} with SIZE {s} (valid: F 4/8, "
                                 "U and I 1/2/4/8)", path, line)
    for name, count in zip(h.fields, h.counts, strict=True):
        if count < 1:
            raise UserInputError(f"field {name!r} has COUNT {count}; a field holds at least one value", path, line)
        if count > 1 and name in KNOWN_FIELDS and name != "_":
            raise UserInputError(f"field {name!r} has COUNT {count}; {name} holds one value per point "
                                 "(COUNT 1)", path, line)
    record = sum(s * c for s, c in zip(h.sizes, h.counts, strict=True))
    if record > MAX_RECORD_BYTES:
        raise UserInputError(f"one point is {record} bytes (SIZE x COUNT of every field); the limit is "
                             f"{MAX_RECORD_BYTES} bytes", path, line)
    unknown = [f for f in h.fields if f not in KNOWN_FIELDS]
    if unknown and strict:
        raise UserInputError(f"unknown field(s) {', '.join(unknown)}; known: "
                             f"{', '.join(sorted(KNOWN_FIELDS))}", path, line)
    if len(set(f for f in h.fields if f != "_")) != len([f for f in h.fields if f != "_"]):
        raise UserInputError(f"repeated field name in FIELDS {' '.join(h.fields)}", path, line)
    missing = [c for c in "xyz" if c not in h.fields]
    if missing:
        raise UserInputError(f"no {', '.join(missing)} field: a cloud needs x, y and z", path, line)
    if h.points is None:
        h.points = h.width * h.height
    if h.width * h.height != h.points:
        raise UserInputError(f"WIDTH {h.width} x HEIGHT {h.height} != POINTS {h.points}", path, line)
    if h.points * record > max_bytes:
        raise UserInputError(f"POINTS {h.points} of {record} bytes is {h.points * record} bytes of point "
                             f"data; the limit is {max_bytes} bytes", path, line)
    if h.data not in ("ascii", "binary", "binary_compressed"):
        raise UserInputError(f"unknown DATA {h.data!r} (ascii, binary or binary_compressed)", path, line)


# ---- PCD data ---------------------------------------------------------------------------------

def _read_ascii(raw: bytes, h: _Header, path: str) -> np.ndarray:
    if len(raw) - h.data_offset > _MAX_ASCII_BYTES:
        raise UserInputError(f"ascii data is {len(raw) - h.data_offset} bytes; ascii PCD files are read up to "
                             f"{_MAX_ASCII_BYTES} bytes (save large clouds as binary or binary_compressed)", path)
    rec = h.record_dtype()
    n_values = sum(h.counts)
    body = raw[h.data_offset:].decode("ascii", errors="replace").splitlines()
    rows = [(i, ln) for i, ln in enumerate(body) if ln.strip()]
    if len(rows) < h.points:
        raise UserInputError(f"truncated: {len(rows)} data lines, POINTS says {h.points}", path,
                             h.lines + (rows[-1][0] + 2 if rows else 1))
    rows = rows[:h.points]
    out = np.zeros(h.points, dtype=rec)
    if h.points == 0:
        return out
    try:
        table = np.array([ln.split() for _, ln in rows])
    except ValueError:
        table = None
    if table is None or table.ndim != 2 or table.shape[1] != n_values:
        for i, ln in rows:
            if len(ln.split()) != n_values:
                raise UserInputError(f"{len(ln.split())} values on a data line, expected {n_values}",
                                     path, h.lines + i + 1)
    col = 0
    for name, dt, count in zip(rec.names, h.dtypes(), h.counts, strict=True):
        block = table[:, col:col + count]
        try:
            values = block.astype(np.float64) if dt.kind == "f" else block.astype(np.float64).astype(dt)
        except ValueError:
            bad = next(i for i, (_, ln) in enumerate(rows)
                       if not _all_numbers(ln.split()[col:col + count]))
            raise UserInputError(f"not a number in field {name!r}: "
                                 f"{' '.join(rows[bad][1].split()[col:col + count])!r}",
                                 path, h.lines + rows[bad][0] + 1) from None
        out[name] = values.reshape(out[name].shape)
        col += count
    return out


def _all_numbers(values: list[str]) -> bool:
    try:
        [float(v) for v in values]
    except ValueError:
        return False
    return True


def _read_binary(raw: bytes, h: _Header, path: str) -> np.ndarray:
    rec = h.record_dtype()
    need = rec.itemsize * h.points
    have = len(raw) - h.data_offset
    if have < need:
        raise UserInputError(f"truncated: binary data has {have} bytes, {h.points} points of "
                             f"{rec.itemsize} bytes need {need}", path)
    return np.frombuffer(raw, dtype=rec, count=h.points, offset=h.data_offset).copy()


_warned_python_lzf = False


def _read_compressed(raw: bytes, h: _Header, path: str, decoder: str = "auto") -> dict[str, np.ndarray]:
    """The columns of a `binary_compressed` body (views into the decoded bytes, read-only)."""
    rec = h.record_dtype()
    start = h.data_offset
    if len(raw) < start + 8:
        raise UserInputError("truncated: binary_compressed data has no size words", path)
    compressed, uncompressed = struct.unpack_from("<II", raw, start)
    expected = rec.itemsize * h.points
    if uncompressed != expected:
        raise UserInputError(f"corrupt: uncompressed size {uncompressed} != {h.points} points x "
                             f"{rec.itemsize} bytes = {expected}", path)
    body = raw[start + 8:start + 8 + compressed]
    if len(body) < compressed:
        raise UserInputError(f"truncated: {len(body)} of {compressed} compressed bytes present", path)
    if expected == 0:
        return {name: np.zeros(0, dtype=rec[name]) for name in rec.names}
    global _warned_python_lzf
    if LZF_DECODER == "python" and decoder == "auto" and not _warned_python_lzf:
        _warned_python_lzf = True
        _log.warning("python-neo-lzf is not installed: decoding LZF in pure Python (about 50x slower)")
    try:
        plain = lzf_decompress(body, uncompressed, decoder)
    except ValueError as exc:
        raise UserInputError(f"corrupt LZF data: {exc}", path) from None
    columns = {}
    offset = 0
    for name, dt, count in zip(rec.names, h.dtypes(), h.counts, strict=True):
        column = np.frombuffer(plain, dtype=dt, count=count * h.points, offset=offset)
        columns[name] = column.reshape(h.points, count) if count > 1 else column
        offset += dt.itemsize * count * h.points
    return columns


def _colors_from(columns: dict[str, np.ndarray]) -> np.ndarray | None:
    key = "rgb" if "rgb" in columns else "rgba" if "rgba" in columns else None
    if key is None:
        return None
    packed = np.ascontiguousarray(columns[key])
    if packed.ndim > 1:
        packed = np.ascontiguousarray(packed[:, 0])
    if packed.dtype.itemsize != 4:
        packed = packed.astype(np.uint32)
    value = packed.view(np.uint32)
    return np.stack([(value >> 16) & 255, (value >> 8) & 255, value & 255], axis=1).astype(np.uint8)


def read_pcd(path: str | Path, *, strict: bool = True, max_bytes: int = MAX_CLOUD_BYTES,
             lzf_decoder: str = "auto") -> tuple[Cloud, dict[str, np.ndarray]]:
    """Read a PCD file: the cloud (points in file order, NaN rows kept) and its other fields.

    Args:
        path: the `.pcd` file.
        strict: unknown field names (not in `KNOWN_FIELDS`) are an error; with False they are
            returned among the extra fields.
        max_bytes: the largest file, and the largest point data it may declare, in bytes.
        lzf_decoder: the LZF decoder of `binary_compressed` data (see `lzf_decompress`).

    Returns:
        `(cloud, fields)`: `cloud.points` float32 shape (n_points, 3), `cloud.colors` uint8
        shape (n_points, 3) or None, `width`/`height` for organized clouds (HEIGHT > 1), else 0;
        `fields` maps every other field (`label`, `normal_x`, ...) to an array of shape
        (n_points,) or (n_points, count).

    Raises:
        UserInputError: the file is missing, not a regular file, too large, not a PCD, truncated,
            corrupt, or has unknown fields.
    """
    path_s = str(path)
    raw = safeyaml.read_bytes(path, "point-cloud file", max_bytes)
    if not raw:
        raise UserInputError("empty file", path_s)
    h = _parse_header(raw, path_s, strict, max_bytes)
    if h.data == "binary_compressed":
        columns = _read_compressed(raw, h, path_s, lzf_decoder)
    else:
        records = (_read_ascii if h.data == "ascii" else _read_binary)(raw, h, path_s)
        columns = {name: records[name] for name in records.dtype.names}
    points = np.empty((h.points, 3), dtype=np.float32)
    for axis, name in enumerate("xyz"):
        points[:, axis] = columns[name]
    fields = {name: np.array(value, order="C") for name, value in columns.items()
              if name not in ("x", "y", "z", "rgb", "rgba") and not name.startswith("_")}
    organized = h.height > 1
    cloud = Cloud(points=points, colors=_colors_from(columns),
                  width=h.width if organized else 0, height=h.height if organized else 0)
    return cloud, fields


def read_ply(path: str | Path, *, max_bytes: int = MAX_CLOUD_BYTES) -> tuple[Cloud, dict[str, np.ndarray]]:
    """Read a PLY file through Open3D's tensor reader (which keeps NaN points and extra attributes).

    Returns `(cloud, fields)` as `read_pcd` does (`normals` is returned as a field of shape
    (n_points, 3) when present). Colours stored as floats in 0..1 are scaled to uint8. The header
    and the size are checked first (`_check_ply`): Open3D would pad a short file with zeros and
    raise bare errors on a malformed header.
    """
    path_s = str(path)
    raw = safeyaml.read_bytes(path, "point-cloud file", max_bytes)
    if raw[:3] != b"ply":
        raise UserInputError("not a PLY file (it does not start with 'ply')", path_s)
    _check_ply(raw, path_s)
    del raw
    import open3d as o3d

    try:
        with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
            pcd = o3d.t.io.read_point_cloud(path_s)
    except (RuntimeError, ValueError) as exc:
        raise UserInputError(f"Open3D cannot read this PLY file: {str(exc).strip()[:200]}", path_s) from None
    if "positions" not in pcd.point or len(pcd.point.positions) == 0:
        raise UserInputError("no vertices could be read (empty, truncated or unsupported PLY)", path_s)
    points = pcd.point.positions.numpy().astype(np.float32).reshape(-1, 3)
    colors = None
    fields: dict[str, np.ndarray] = {}
    for key in pcd.point:
        if key == "positions":
            continue
        value = pcd.point[key].numpy()
        if key == "colors":
            if value.dtype.kind == "f":
                value = np.clip(np.rint(value * 255.0), 0, 255)
            colors = value.astype(np.uint8).reshape(-1, 3)
        else:
            fields[key] = value[:, 0] if value.ndim == 2 and value.shape[1] == 1 else value
    return Cloud(points=points, colors=colors), fields


_PLY_SIZES = {"char": 1, "int8": 1, "uchar": 1, "uint8": 1, "short": 2, "int16": 2, "ushort": 2,
              "uint16": 2, "int": 4, "int32": 4, "uint": 4, "uint32": 4, "float": 4, "float32": 4,
              "double": 8, "float64": 8}
_PLY_FORMATS = ("ascii", "binary_little_endian", "binary_big_endian")


def _check_ply(raw: bytes, path_s: str) -> None:
    """Check a PLY header line by line, and that the file holds all the vertices it declares.

    Every line must be a known keyword with its words (`format F V`, `element NAME N`, `property
    TYPE NAME`, `property list TYPE TYPE NAME`, `comment`, `obj_info`); the vertex element must
    have x, y and z, come first and have no list property. Open3D returns a cloud of the declared
    size even when the file is cut short or malformed (zeros or uninitialised memory), so the size
    is checked too: for binary files, the header plus N fixed-size vertex records; for ASCII files,
    N rows of numbers.
    """
    end = raw.find(b"end_header", 0, _MAX_PLY_HEADER_BYTES)
    if end < 0:
        raise UserInputError("the PLY header has no end_header line in its first "
                             f"{_MAX_PLY_HEADER_BYTES} bytes (truncated or not a PLY file)", path_s)
    body_start = raw.find(b"\n", end) + 1 or len(raw)
    fmt = ""
    elements: list[dict] = []
    for lineno, line in enumerate(raw[:end].decode("ascii", errors="replace").splitlines(), start=1):
        words = line.split()
        if not words or words[0] in ("ply", "comment", "obj_info"):
            continue
        if words[0] == "format":
            if len(words) != 3 or words[1] not in _PLY_FORMATS:
                raise UserInputError(f"bad PLY format line {line.strip()[:60]!r} (expected 'format "
                                     f"{'|'.join(_PLY_FORMATS)} 1.0')", path_s, lineno)
            fmt = words[1]
        elif words[0] == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise UserInputError(f"bad PLY element line {line.strip()[:60]!r} (expected 'element NAME "
                                     "COUNT')", path_s, lineno)
            elements.append({"name": words[1], "count": int(words[2]), "size": 0, "list": False,
                             "props": []})
        elif words[0] == "property":
            is_list = len(words) == 5 and words[1] == "list"
            types = words[2:4] if is_list else words[1:2]
            if not (is_list or len(words) == 3) or any(t not in _PLY_SIZES for t in types):
                raise UserInputError(f"bad PLY property line {line.strip()[:60]!r} (expected 'property TYPE "
                                     f"NAME' or 'property list TYPE TYPE NAME', TYPE one of "
                                     f"{', '.join(_PLY_SIZES)})", path_s, lineno)
            if not elements:
                raise UserInputError("a PLY property line before any element line", path_s, lineno)
            element = elements[-1]
            element["list"] = element["list"] or is_list
            element["size"] += 0 if is_list else _PLY_SIZES[words[1]]
            element["props"].append(words[-1])
        else:
            raise UserInputError(f"unknown PLY header line {line.strip()[:60]!r}", path_s, lineno)
    if not fmt:
        raise UserInputError("the PLY header has no format line", path_s)
    vertex = next((e for e in elements if e["name"] == "vertex"), None)
    if vertex is None:
        raise UserInputError("the PLY header declares no 'element vertex N'", path_s)
    missing = [c for c in "xyz" if c not in vertex["props"]]
    if missing:
        raise UserInputError(f"the PLY vertex element has no {', '.join(missing)} property: a cloud needs "
                             "x, y and z", path_s)
    if elements[0] is not vertex or vertex["list"]:
        # Open3D reads such files as uninitialised memory when they are short or malformed, and their
        # size cannot be checked without walking every list: point clouds do not need them.
        raise UserInputError("unsupported PLY layout: the vertex element must come first and have no list "
                             "properties (a point cloud; faces may follow)", path_s)
    n = vertex["count"]
    if fmt == "ascii":
        if len(raw) - body_start > _MAX_ASCII_BYTES:
            raise UserInputError(f"ascii data is {len(raw) - body_start} bytes; ascii PLY files are read up to "
                                 f"{_MAX_ASCII_BYTES} bytes (save large clouds as binary)", path_s)
        rows = [ln for ln in raw[body_start:].splitlines() if ln.strip()]
        if len(rows) < n:
            raise UserInputError(f"truncated: {len(rows)} data lines, the header declares {n} vertices", path_s)
        _check_ply_ascii_rows(rows[:n], len(vertex["props"]), raw[:body_start].count(b"\n"), path_s)
    else:
        need = body_start + n * vertex["size"]
        if len(raw) < need:
            raise UserInputError(f"truncated: {len(raw)} bytes, {n} vertices of {vertex['size']} bytes need "
                                 f"{need}", path_s)


def _check_ply_ascii_rows(rows: list[bytes], n_props: int, header_lines: int, path_s: str) -> None:
    """Every vertex row holds `n_props` numbers (Open3D returns garbage, not an error, otherwise)."""
    tokens = b" ".join(rows).split()
    try:
        if len(tokens) == len(rows) * n_props:
            np.array(tokens, dtype=np.float64)
            return
    except ValueError:
        pass
    for i, row in enumerate(rows):
        words = row.split()
        if len(words) != n_props:
            raise UserInputError(f"{len(words)} values on a vertex line, the header declares {n_props}",
                                 path_s, header_lines + i + 1)
        if not _all_numbers([w.decode("ascii", "replace") for w in words]):
            raise UserInputError(f"not a number on a vertex line: {row.decode('ascii', 'replace')[:60]!r}",
                                 path_s, header_lines + i + 1)


def read_cloud(path: str | Path, *, strict: bool = True,
               max_bytes: int = MAX_CLOUD_BYTES) -> tuple[Cloud, dict[str, np.ndarray]]:
    """Read a `.pcd` or `.ply` file: `(cloud, extra fields)` (see `read_pcd`)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".pcd":
        return read_pcd(path, strict=strict, max_bytes=max_bytes)
    if suffix == ".ply":
        return read_ply(path, max_bytes=max_bytes)
    raise UserInputError(f"unknown point-cloud format {suffix or '(no suffix)'!r}; use .pcd or .ply",
                         str(path))


def load_cloud(path: str | Path) -> Cloud:
    """Just the `Cloud` of a PCD or PLY file (for sensors that replay files)."""
    return read_cloud(path)[0]


def write_pcd(path: str | Path, cloud: Cloud, fields: dict[str, np.ndarray] | None = None, *,
              data: str = "binary") -> None:
    """Write `cloud` (and extra `fields`, e.g. `label`) as a PCD file PCL and Open3D read.

    Colour is written as `rgb` (float-packed, as PCL does); `data` is "ascii", "binary" or
    "binary_compressed" (compressed by liblzf when installed, else stored as literal runs: valid
    but not smaller).
    """
    n = len(cloud.points)
    columns: list[tuple[str, np.ndarray]] = [
        ("x", cloud.points[:, 0].astype("<f4")), ("y", cloud.points[:, 1].astype("<f4")),
        ("z", cloud.points[:, 2].astype("<f4"))]
    if cloud.colors is not None:
        c = cloud.colors.astype(np.uint32)
        packed = ((c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]).astype("<u4")
        columns.append(("rgb", packed.view("<f4")))
    for name, value in (fields or {}).items():
        columns.append((name, np.asarray(value).reshape(n, -1)))
    arrays = [np.asarray(v).reshape(n, -1) for _, v in columns]
    kinds = {"f": "F", "u": "U", "i": "I"}
    organized = cloud.height > 1 and cloud.width * cloud.height == n
    header = "\n".join([
        "# .PCD v0.7 - Point Cloud Data file format", "VERSION 0.7",
        "FIELDS " + " ".join(name for name, _ in columns),
        "SIZE " + " ".join(str(a.dtype.itemsize) for a in arrays),
        "TYPE " + " ".join(kinds[a.dtype.kind] for a in arrays),
        "COUNT " + " ".join(str(a.shape[1]) for a in arrays),
        f"WIDTH {cloud.width if organized else n}", f"HEIGHT {cloud.height if organized else 1}",
        "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {n}", f"DATA {data}", ""]).encode("ascii")
    if data == "ascii":
        lines = []
        for i in range(n):
            values = []
            for a in arrays:
                values.extend(repr(float(v)) if a.dtype.kind == "f" else str(int(v)) for v in a[i])
            lines.append(" ".join(values))
        body = ("\n".join(lines) + "\n").encode("ascii")
    elif data == "binary":
        rec = np.zeros(n, dtype=[(f"f{i}", a.dtype.newbyteorder("<"), (a.shape[1],))
                                 for i, a in enumerate(arrays)])
        for i, a in enumerate(arrays):
            rec[f"f{i}"] = a
        body = rec.tobytes()
    elif data == "binary_compressed":
        plain = b"".join(np.ascontiguousarray(a.astype(a.dtype.newbyteorder("<"))).tobytes()
                         for a in arrays)
        stream = _liblzf.compress(plain) if _liblzf is not None and plain else None
        if stream is None:          # no liblzf, or nothing to gain: literal runs
            stream = lzf_compress_literal(plain)
        body = struct.pack("<II", len(stream), len(plain)) + stream
    else:
        raise UserInputError(f"unknown PCD data kind {data!r} (ascii, binary or binary_compressed)")
    Path(path).write_bytes(header + body)
