"""One binary codec for every bus message: a small JSON header plus raw little-endian numpy buffers.

Why not pickle: a payload from the network must never execute code. Why not plain JSON: a 640×480
point cloud is 3.7 MB of float32; base64 or lists of numbers would cost hundreds of milliseconds.

Layout of an encoded payload (all integers little-endian):

    b"KSYN" | version u8 | header_len u32 | header (UTF-8 JSON) | padding to 8 | buffer 0 | pad | buffer 1 ...

The header is `{"v": value, "b": [[dtype, shape, offset, nbytes], ...]}` where `value` is the
message as JSON in which every numpy array is replaced by `{"$nd": i}` (index into `b`), every
message dataclass by `{"$msg": "Cloud", "f": {fields}}` and every tuple by `{"$tuple": [...]}`.
Buffers start at 8-byte aligned offsets measured from the start of the buffer section.

`decode` checks every length, offset, dtype and message field and raises `CodecError` (a
`ValueError`) on anything malformed, so a node can drop, count and log a bad sample instead of
crashing.
"""

from __future__ import annotations

import dataclasses
import json
import math
import struct
from typing import Any

import numpy as np

from ksyn_runtime import messages
from ksyn_runtime.errors import KsynError

MAGIC = b"KSYN"
VERSION = 1
_PREFIX = struct.Struct("<4sBI")
_ALIGN = 8

#: The message types the codec knows, by class name (the contract of `ksyn_runtime.messages`).
MESSAGE_TYPES: dict[str, type] = {
    cls.__name__: cls
    for cls in (messages.Cloud, messages.Detection, messages.DetectResult, messages.SynergyTrajectory,
                messages.HandGoal, messages.HandCommand, messages.HandState, messages.Pose,
                messages.ArmGoal, messages.ArmState, messages.HandKeypoints)
}

#: dtypes allowed on the wire (no object, no structured dtypes).
_DTYPES = {np.dtype(t).str.lstrip("<>|="): np.dtype(t).newbyteorder("<")
           for t in ("bool", "int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64",
                     "float16", "float32", "float64")}

_FIELDS: dict[type, tuple[str, ...]] = {
    cls: tuple(f.name for f in dataclasses.fields(cls)) for cls in MESSAGE_TYPES.values()}


#: The media type every bus sample carries as its zenoh `Encoding`: `application/x-ksyn-codec;v1;<type>`.
MEDIA_TYPE = "application/x-ksyn-codec"


def encoding_name(value: Any, kind: str | None = None) -> str:
    """The zenoh encoding string of an encoded `value`: media type, codec version, message type.

    The type is the message class name (`HandState`...), else `kind` when the caller names the
    payload (`TreeSnapshot`, `LogLine`, `Request`...), else `object` / `array` / `value`.
    """
    cls = type(value)
    if cls in _FIELDS:
        name = cls.__name__
    elif kind:
        name = kind
    else:
        name = "object" if isinstance(value, dict) else "array" if isinstance(value, list | tuple) else "value"
    return f"{MEDIA_TYPE};v{VERSION};{name}"


def parse_encoding(text: str) -> tuple[int, str] | None:
    """(codec version, type) of an encoding string made by `encoding_name`; None for anything else."""
    parts = str(text).split(";")
    if len(parts) != 3 or parts[0] != MEDIA_TYPE or not parts[1].startswith("v") or not parts[1][1:].isdigit():
        return None
    return int(parts[1][1:]), parts[2]


class CodecError(KsynError, ValueError):
    """A payload could not be encoded or decoded (malformed, truncated, unknown type)."""


def _dtype_key(dtype: np.dtype) -> str:
    return dtype.str.lstrip("<>|=")


def encode(value: Any) -> bytes:
    """Encode a message (or dict/list/scalar tree containing messages and arrays) to bytes."""
    buffers: list[np.ndarray] = []
    try:
        tree = _to_tree(value, buffers)
    except RecursionError:
        raise CodecError(f"cannot encode {type(value).__name__}: nested too deeply") from None
    specs = []
    offset = 0
    for arr in buffers:
        offset = -(-offset // _ALIGN) * _ALIGN
        specs.append([_dtype_key(arr.dtype), list(arr.shape), offset, arr.nbytes])
        offset += arr.nbytes
    try:
        header = json.dumps({"v": tree, "b": specs}, separators=(",", ":")).encode()
    except (TypeError, ValueError) as exc:
        raise CodecError(f"cannot encode {type(value).__name__}: {exc}") from exc
    start = _PREFIX.size + len(header)
    parts: list[Any] = [_PREFIX.pack(MAGIC, VERSION, len(header)), header, b"\0" * (-start % _ALIGN)]
    pos = 0
    for arr, (_, _, off, nbytes) in zip(buffers, specs, strict=True):
        if off > pos:
            parts.append(b"\0" * (off - pos))
        parts.append(arr.reshape(-1).view(np.uint8))     # one copy of each buffer, in join
        pos = off + nbytes
    return b"".join(parts)


def _to_tree(value: Any, buffers: list[np.ndarray]) -> Any:
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, int | float):
        return value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        key = _dtype_key(value.dtype)
        if key not in _DTYPES:
            raise CodecError(f"cannot encode array of dtype {value.dtype}; allowed: {', '.join(_DTYPES)}")
        buffers.append(np.asarray(value, dtype=_DTYPES[key], order="C"))   # keeps 0-d arrays 0-d
        return {"$nd": len(buffers) - 1}
    cls = type(value)
    if cls in _FIELDS:
        return {"$msg": cls.__name__,
                "f": {name: _to_tree(getattr(value, name), buffers) for name in _FIELDS[cls]}}
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise CodecError(f"cannot encode dict key {k!r}: keys must be str")
            out[k] = _to_tree(v, buffers)
        if any(k.startswith("$") for k in out):
            return {"$dict": out}
        return out
    if isinstance(value, tuple):
        return {"$tuple": [_to_tree(v, buffers) for v in value]}
    if isinstance(value, list):
        return [_to_tree(v, buffers) for v in value]
    raise CodecError(f"cannot encode value of type {cls.__name__}")


def decode(data: bytes | bytearray | memoryview) -> Any:
    """Decode bytes made by `encode`; raises `CodecError` on anything malformed.

    Arrays are returned as writable copies, so a backend may modify them in place.
    """
    view = memoryview(data).cast("B") if not isinstance(data, bytes) else memoryview(data)
    if len(view) < _PREFIX.size:
        raise CodecError(f"payload too short ({len(view)} bytes)")
    magic, version, hlen = _PREFIX.unpack_from(view, 0)
    if magic != MAGIC:
        raise CodecError(f"not a ksyn payload (magic {bytes(magic)!r})")
    if version != VERSION:
        raise CodecError(f"unsupported codec version {version} (this is {VERSION})")
    start = _PREFIX.size + hlen
    if start > len(view):
        raise CodecError(f"header length {hlen} runs past the payload ({len(view)} bytes)")
    try:
        header = json.loads(bytes(view[_PREFIX.size:start]))
        tree, specs = header["v"], header["b"]
    except (ValueError, KeyError, TypeError, RecursionError) as exc:
        raise CodecError(f"malformed header: {type(exc).__name__}: {exc}") from None
    if not isinstance(specs, list):
        raise CodecError("malformed header: 'b' is not a list")
    base = start + (-start % _ALIGN)
    arrays = [_read_array(view, base, spec, i) for i, spec in enumerate(specs)]
    try:
        return _from_tree(tree, arrays)
    except RecursionError:
        raise CodecError("malformed header: nested too deeply") from None


def _read_array(view: memoryview, base: int, spec: Any, index: int) -> np.ndarray:
    try:
        key, shape, offset, nbytes = spec
        dtype = _DTYPES[key]
        shape = tuple(int(s) for s in shape)
        offset, nbytes = int(offset), int(nbytes)
    except (KeyError, TypeError, ValueError) as exc:
        raise CodecError(f"malformed buffer spec {index}: {spec!r}") from exc
    if any(s < 0 for s in shape) or offset < 0:
        raise CodecError(f"buffer {index}: negative shape or offset")
    expected = math.prod(shape) * dtype.itemsize
    if expected != nbytes:
        raise CodecError(f"buffer {index}: shape {shape} of {key} needs {expected} bytes, header says {nbytes}")
    if base + offset + nbytes > len(view):
        raise CodecError(f"buffer {index} runs past the payload (truncated?)")
    return np.frombuffer(view, dtype=dtype, count=expected // dtype.itemsize,
                         offset=base + offset).reshape(shape).copy()


def _from_tree(tree: Any, arrays: list[np.ndarray]) -> Any:
    if isinstance(tree, list):
        return [_from_tree(v, arrays) for v in tree]
    if not isinstance(tree, dict):
        return tree
    if "$nd" in tree:
        i = tree["$nd"]
        if not isinstance(i, int) or not 0 <= i < len(arrays):
            raise CodecError(f"array reference {i!r} out of range")
        return arrays[i]
    if "$tuple" in tree:
        return tuple(_from_tree(v, arrays) for v in _expect_list(tree["$tuple"]))
    if "$dict" in tree:
        inner = tree["$dict"]
        if not isinstance(inner, dict):
            raise CodecError("malformed '$dict'")
        return {k: _from_tree(v, arrays) for k, v in inner.items()}
    if "$msg" in tree:
        cls = MESSAGE_TYPES.get(tree["$msg"])
        if cls is None:
            raise CodecError(f"unknown message type {tree['$msg']!r}")
        fields = tree.get("f")
        if not isinstance(fields, dict):
            raise CodecError(f"{cls.__name__}: malformed fields")
        unknown = set(fields) - set(_FIELDS[cls])
        if unknown:
            raise CodecError(f"{cls.__name__}: unknown fields {sorted(unknown)}")
        try:
            return cls(**{k: _from_tree(v, arrays) for k, v in fields.items()})
        except TypeError as exc:
            raise CodecError(f"{cls.__name__}: {exc}") from exc
    return {k: _from_tree(v, arrays) for k, v in tree.items()}


def _expect_list(value: Any) -> list:
    if not isinstance(value, list):
        raise CodecError("malformed '$tuple'")
    return value


def to_jsonable(value: Any) -> Any:
    """A JSON-friendly view of a decoded value (arrays to lists, messages to dicts), for logs and --json."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "fc" and not np.all(np.isfinite(value)):
            obj = value.astype(object)
            obj[~np.isfinite(value)] = None          # JSON has no NaN
            return obj.tolist()
        return value.tolist()
    if isinstance(value, np.generic):
        return to_jsonable(value.item())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value
