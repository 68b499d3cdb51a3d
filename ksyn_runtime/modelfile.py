"""Model files: one `.npz` of plain numeric arrays plus one JSON metadata entry, never a pickle.

Every trained model ksyn writes (the synergy model, the perception classifier) uses this layout:

- a zip archive as `np.savez_compressed` writes it, one `<name>.npy` member per array;
- the member `metadata.npy`, a 1-D `uint8` array holding UTF-8 JSON: an object with at least
  `format` (the kind of model, e.g. `ksyn-synergy-model`) and `format_version` (an integer);
- every other member a numeric array (bool, integer or float), never an object array.

Reading never unpickles and is bounded before anything is allocated: the file's size, the number of
members, each array's declared shape and dtype (read from its `.npy` header, so a header claiming
10^12 elements is refused without allocating them), the sum of the arrays' sizes and the metadata's
size are checked first. Anything wrong becomes a `ModelFileError` naming the file and the problem,
which the CLI prints as one line with exit code 2.

Two older layouts are still read (format version 1): the synergy model's `metadata` as a 0-d string
array, and the perception model's `meta_json` entry with `version` instead of `format_version`.

`Meta` reads typed fields from the metadata with the same one-line errors, so a model class never
calls `int()` or `.get()` on a value a hostile file chose.
"""

from __future__ import annotations

import io
import json
import math
import os
import stat
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ksyn_runtime.errors import ModelFileError

#: The member holding the metadata JSON.
METADATA = "metadata"
#: Limits applied before anything is read (override per call for tests or unusual models).
MAX_FILE_BYTES = 256 * 1024 * 1024
MAX_ARRAY_BYTES = 512 * 1024 * 1024
MAX_METADATA_BYTES = 4 * 1024 * 1024
MAX_MEMBERS = 1024
_NUMERIC_KINDS = "biuf"
_LEGACY_METADATA = "meta_json"          # the perception model's entry in format version 1


@dataclass(frozen=True)
class Limits:
    """Bounds on what one model file may hold (bytes; members)."""

    file_bytes: int = MAX_FILE_BYTES
    array_bytes: int = MAX_ARRAY_BYTES
    metadata_bytes: int = MAX_METADATA_BYTES
    members: int = MAX_MEMBERS


@dataclass
class ModelFile:
    """What `read` returns: the metadata (format and version checked) and the arrays."""

    path: str
    meta: Meta
    arrays: dict[str, np.ndarray]

    @property
    def format_version(self) -> int:
        return int(self.meta.data["format_version"])

    def array(self, key: str, *, ndim: int | None = None, kinds: str = "fiu",
              finite: bool = True) -> np.ndarray:
        """The array `key`, checked: present, of a dtype kind in `kinds`, `ndim` dimensions, finite."""
        if key not in self.arrays:
            raise ModelFileError(f"missing array {key!r}", path=self.path)
        a = self.arrays[key]
        if a.dtype.kind not in kinds:
            raise ModelFileError(f"array {key!r} has dtype {a.dtype}, expected "
                                 f"{_kind_names(kinds)}", path=self.path)
        if ndim is not None and a.ndim != ndim:
            raise ModelFileError(f"array {key!r} has {a.ndim} dimensions (shape {a.shape}), expected {ndim}",
                                 path=self.path)
        if finite and a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            raise ModelFileError(f"array {key!r} holds NaN or infinite values", path=self.path)
        return a


def to_bytes(fmt: str, version: int, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> bytes:
    """The bytes of a model file of format `fmt`, version `version`, with `meta` and `arrays`."""
    if METADATA in arrays or _LEGACY_METADATA in arrays:
        raise ValueError(f"arrays: {METADATA!r} and {_LEGACY_METADATA!r} are reserved names")
    out: dict[str, np.ndarray] = {}
    for key, value in arrays.items():
        a = np.ascontiguousarray(value)
        if a.dtype.kind not in _NUMERIC_KINDS:
            raise ValueError(f"array {key!r}: a model file holds only numeric arrays, got dtype {a.dtype}")
        out[key] = a
    body = {**dict(meta), "format": fmt, "format_version": int(version)}
    blob = json.dumps(body, sort_keys=True, allow_nan=False).encode("utf-8")
    buf = io.BytesIO()
    np.savez_compressed(buf, **{METADATA: np.frombuffer(blob, dtype=np.uint8)}, **out)
    return buf.getvalue()


def read(path: str | Path, fmt: str, max_version: int, *, what: str = "model",
         retrain: str = "", limits: Limits | None = None) -> ModelFile:
    """Read and check a model file of format `fmt` (versions 1..`max_version`).

    Args:
        path: the file.
        fmt: the expected `format` (a file of another format is refused, naming both).
        max_version: the newest format version this code reads.
        what: how errors name the model ("synergy model", "perception model").
        retrain: the command that makes a fresh file, quoted in version errors.
        limits: bounds on the file (default `Limits()`).

    Raises:
        ModelFileError: for anything wrong with the file, with a one-line message.
    """
    mf = read_any(path, what=what, limits=limits)
    where = mf.path
    hint = f"; retrain with '{retrain}'" if retrain else ""
    got = mf.meta.data.get("format")
    if got != fmt:
        raise ModelFileError(f"not a ksyn {what} (format {_short(got)}, expected {fmt!r})", path=where)
    version = mf.meta.data.get("format_version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ModelFileError(f"metadata 'format_version' must be an integer >= 1, got {_short(version)}{hint}",
                             path=where)
    if version > max_version:
        raise ModelFileError(f"format version {version} is newer than this ksyn reads ({max_version}){hint}",
                             path=where)
    return mf


def read_any(path: str | Path, *, what: str = "model", limits: Limits | None = None) -> ModelFile:
    """Read a model file of any format: bounded, no pickles, metadata a JSON object.

    The metadata's `format` is not checked here (see `read`); a version-1 perception file's
    `version` is returned as `format_version`.
    """
    limits = limits or Limits()
    where = str(path)
    _check_regular_file(Path(path), where, what, limits)
    try:
        with zipfile.ZipFile(path) as zf:
            arrays = _read_members(zf, where, limits)
    except ModelFileError:
        raise
    except Exception as exc:    # noqa: BLE001 - a hostile archive can raise from deep inside zipfile/numpy
        raise ModelFileError(f"not a readable {what} file (damaged .npz: {_one_line(exc)})", path=where) from None
    return ModelFile(path=where, meta=Meta(_metadata(arrays, where, what), where), arrays=arrays)


def _check_regular_file(path: Path, where: str, what: str, limits: Limits) -> None:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise ModelFileError(f"no such {what} file", path=where) from None
    except OSError as exc:
        raise ModelFileError(f"cannot read the {what} file ({exc.strerror})", path=where) from None
    if stat.S_ISDIR(st.st_mode):
        raise ModelFileError(f"is a directory, not a {what} file", path=where)
    if not stat.S_ISREG(st.st_mode):
        raise ModelFileError(f"not a regular file (a {what} file must be one)", path=where)
    if st.st_size > limits.file_bytes:
        raise ModelFileError(f"file of {st.st_size} bytes is larger than a {what} file may be "
                             f"({limits.file_bytes} bytes)", path=where)
    with open(path, "rb") as f:
        magic = f.read(4)
    if magic not in (b"PK\x03\x04", b"PK\x05\x06"):
        raise ModelFileError(f"not a ksyn {what} file (not an .npz archive)", path=where)


def _read_members(zf: zipfile.ZipFile, where: str, limits: Limits) -> dict[str, np.ndarray]:
    infos = zf.infolist()
    if len(infos) > limits.members:
        raise ModelFileError(f"archive has {len(infos)} members, more than a model file may have "
                             f"({limits.members})", path=where)
    keys: list[str] = []
    for info in infos:
        name = info.filename
        if not name.endswith(".npy") or info.is_dir():
            raise ModelFileError(f"archive member {name!r} is not a .npy array", path=where)
        if name[:-4] in keys:
            raise ModelFileError(f"archive holds {name[:-4]!r} twice", path=where)
        keys.append(name[:-4])
    headers: list[tuple[zipfile.ZipInfo, str, tuple[int, ...], np.dtype]] = []
    total = 0
    for info, key in zip(infos, keys, strict=True):
        with zf.open(info) as f:
            shape, dtype = _npy_header(f, key, where)
        nbytes = math.prod(shape) * dtype.itemsize
        cap = limits.metadata_bytes if key in (METADATA, _LEGACY_METADATA) else limits.array_bytes
        if nbytes > cap:
            raise ModelFileError(f"array {key!r} of shape {shape} ({nbytes} bytes) is larger than a model "
                                 f"file may hold ({cap} bytes)", path=where)
        total += nbytes
        if total > limits.array_bytes:
            raise ModelFileError(f"arrays add up to more than a model file may hold ({limits.array_bytes} bytes)",
                                 path=where)
        headers.append((info, key, shape, dtype))
    arrays: dict[str, np.ndarray] = {}
    for info, key, shape, _ in headers:
        with zf.open(info) as f:
            a = np.lib.format.read_array(f, allow_pickle=False)
        if a.shape != shape:       # cannot happen for a consistent file; cheap to be sure
            raise ModelFileError(f"array {key!r} changed shape while reading", path=where)
        arrays[key] = a
    return arrays


def _npy_header(f: Any, key: str, where: str) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype from an `.npy` header, refusing object, structured and text dtypes."""
    fmt = np.lib.format
    version = fmt.read_magic(f)
    if version == (1, 0):
        shape, _, dtype = fmt.read_array_header_1_0(f)
    elif version == (2, 0):
        shape, _, dtype = fmt.read_array_header_2_0(f)
    else:
        raise ModelFileError(f"array {key!r}: .npy version {version} is not supported", path=where)
    if dtype.hasobject:
        raise ModelFileError(f"array {key!r} holds pickled Python objects, which ksyn never loads", path=where)
    allowed = _NUMERIC_KINDS + ("U" if key == METADATA else "")
    if dtype.kind not in allowed or dtype.fields is not None or dtype.subdtype is not None:
        raise ModelFileError(f"array {key!r} has dtype {dtype}, expected numbers", path=where)
    if any(not isinstance(n, int) or n < 0 for n in shape):
        raise ModelFileError(f"array {key!r} has an invalid shape {shape}", path=where)
    return tuple(int(n) for n in shape), dtype


def _metadata(arrays: dict[str, np.ndarray], where: str, what: str) -> dict[str, Any]:
    if METADATA in arrays:
        raw = arrays.pop(METADATA)
        if raw.dtype.kind == "U" and raw.ndim == 0:      # the synergy model's format version 1
            text = str(raw)
        elif raw.dtype == np.uint8 and raw.ndim == 1:
            text = _utf8(raw, where)
        else:
            raise ModelFileError(f"entry {METADATA!r} must be UTF-8 JSON bytes (uint8, 1-D), got dtype "
                                 f"{raw.dtype} shape {raw.shape}", path=where)
        legacy = False
    elif _LEGACY_METADATA in arrays:
        raw = arrays.pop(_LEGACY_METADATA)
        if raw.dtype != np.uint8 or raw.ndim != 1:
            raise ModelFileError(f"entry {_LEGACY_METADATA!r} must be UTF-8 JSON bytes (uint8, 1-D)", path=where)
        text = _utf8(raw, where)
        legacy = True
    else:
        raise ModelFileError(f"not a ksyn {what} file (no {METADATA!r} entry)", path=where)
    try:
        meta = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise ModelFileError(f"metadata is not valid JSON ({_one_line(exc)})", path=where) from None
    if not isinstance(meta, dict):
        raise ModelFileError(f"metadata must be a JSON object, got {type(meta).__name__}", path=where)
    if legacy and "format_version" not in meta:
        meta["format_version"] = meta.pop("version", None)
    return meta


def _utf8(raw: np.ndarray, where: str) -> str:
    try:
        return raw.tobytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ModelFileError(f"metadata is not UTF-8 ({exc.reason} at byte {exc.start})", path=where) from None


# ---- typed metadata fields ----------------------------------------------------------------------
_REQUIRED: Any = object()


class Meta:
    """Typed read access to a metadata object; every mistake is a one-line `ModelFileError`.

    Args:
        data: the JSON object.
        path: the file, for messages.
        prefix: how messages name this object (`metadata`, `metadata.kmp`, ...).
    """

    def __init__(self, data: Mapping[str, Any], path: str, prefix: str = "metadata") -> None:
        self.data = dict(data)
        self.path = path
        self.prefix = prefix

    def _name(self, key: str) -> str:
        return f"{self.prefix} {key!r}" if self.prefix == "metadata" else f"{self.prefix}.{key}"

    def fail(self, key: str, expected: str, value: Any) -> ModelFileError:
        """The error for field `key` holding `value` instead of `expected`."""
        return ModelFileError(f"{self._name(key)} must be {expected}, got {_short(value)}", path=self.path)

    def _get(self, key: str, default: Any) -> tuple[bool, Any]:
        if key in self.data and self.data[key] is not None:
            return True, self.data[key]
        if default is _REQUIRED:
            raise ModelFileError(f"{self._name(key)} is missing", path=self.path)
        return False, default

    def text(self, key: str, default: Any = _REQUIRED) -> Any:
        """A string field."""
        found, v = self._get(key, default)
        if found and not isinstance(v, str):
            raise self.fail(key, "a string", v)
        return v

    def integer(self, key: str, default: Any = _REQUIRED, lo: int | None = None, hi: int | None = None) -> Any:
        """An integer field within [lo, hi]."""
        found, v = self._get(key, default)
        if not found:
            return v
        if isinstance(v, bool) or not isinstance(v, int) or (lo is not None and v < lo) or (hi is not None and v > hi):
            raise self.fail(key, _range("an integer", lo, hi), v)
        return v

    def number(self, key: str, default: Any = _REQUIRED, *, positive: bool = False,
               lo: float | None = None, hi: float | None = None) -> Any:
        """A finite number field (optionally > 0, or within [lo, hi]); returned as float."""
        found, v = self._get(key, default)
        if not found:
            return v
        ok = not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)
        ok = ok and (not positive or v > 0) and (lo is None or v >= lo) and (hi is None or v <= hi)
        if not ok:
            expected = "a positive number" if positive else _range("a finite number", lo, hi)
            raise self.fail(key, expected, v)
        return float(v)

    def texts(self, key: str, default: Any = _REQUIRED, *, min_items: int = 0, unique: bool = False) -> Any:
        """A list of strings (at least `min_items`, optionally unique); returned as a tuple."""
        found, v = self._get(key, default)
        if not found:
            return v
        if not isinstance(v, list) or not all(isinstance(s, str) for s in v) or len(v) < min_items \
                or (unique and len(set(v)) != len(v)):
            expected = "a list of " + ("unique " if unique else "") + "strings"
            raise self.fail(key, expected + (f" (at least {min_items})" if min_items else ""), v)
        return tuple(v)

    def mapping(self, key: str, default: Any = _REQUIRED) -> Any:
        """A JSON-object field, as a `Meta` (or `default` when absent or null)."""
        found, v = self._get(key, default)
        if not found:
            return v
        if not isinstance(v, dict):
            raise self.fail(key, "a JSON object", v)
        return Meta(v, self.path, f"{self.prefix}.{key}")

    def records(self, key: str, default: Any = _REQUIRED) -> Any:
        """A list of JSON objects, as `Meta`s."""
        found, v = self._get(key, default)
        if not found:
            return v
        if not isinstance(v, list) or not all(isinstance(r, dict) for r in v):
            raise self.fail(key, "a list of JSON objects", v)
        return [Meta(r, self.path, f"{self.prefix}.{key}[{i}]") for i, r in enumerate(v)]


def _range(what: str, lo: Any, hi: Any) -> str:
    if lo is not None and hi is not None:
        return f"{what} in [{lo}, {hi}]"
    if lo is not None:
        return f"{what} >= {lo}"
    if hi is not None:
        return f"{what} <= {hi}"
    return what


def _kind_names(kinds: str) -> str:
    names = {"b": "bool", "i": "integer", "u": "unsigned integer", "f": "float"}
    return " or ".join(names[k] for k in kinds) + " numbers"


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 200 else text[:197] + "..."
