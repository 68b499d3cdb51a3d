"""Lossless JSON form of bus values, and a JSON Schema for every ksyn message, for the log's bus channels.

Every bus sample except clouds and log lines is stored once, on a channel named after its key, as
JSON that Foxglove plots directly (`position_rad[0]`, `grip_force_n`) and that turns back into the
exact value the codec had (so a replay re-publishes the same bytes):

* a message is an object with `"$msg": "<class name>"` and its fields by name; a field that is
  None is left out (its path marked `["none"]`);
* an array is a flat list in C order (non-finite numbers as null); `"$types"` at the top level
  maps the array's path (`"detections/0/centroid_camera"`) to `[dtype, shape]`, plus the flat
  indices of +inf and -inf entries when there are any (null alone means NaN);
* a tuple is a list whose path `"$types"` marks `["tuple"]`; a non-finite float is null marked
  `["float", "nan" | "inf" | "-inf"]`;
* a dict with a key starting with `$` is wrapped as `{"$dict": {...}}`; a top-level value that is
  not a dict or message is wrapped as `{"$value": ...}`.

The JSON Schemas keep to what Foxglove's JSON Schema reader takes (one `type` string per
property, arrays of scalars or objects, nested messages inline, no `$ref`): a null in a number
field stands for a non-finite value, as `$types` says. `to_json` and `from_json` are pure;
`schema_for(value)` is the channel's JSON Schema.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any

import numpy as np

from ksyn_runtime import codec

_NUM = {"type": "number"}
_NDARRAY = {"type": "array", "items": {"type": "number"},
            "description": "flat list in C order (null: non-finite); dtype and shape in $types"}


class JsonMessageError(ValueError):
    """A stored JSON value cannot be turned back into a bus value."""


# -- to JSON ---------------------------------------------------------------------------------------
def to_json(value: Any) -> dict[str, Any]:
    """The lossless JSON object of a bus value (see the module docstring)."""
    types: dict[str, list[Any]] = {}
    tree = _enc(value, "", types)
    if not (isinstance(tree, dict) and (type(value) in codec.MESSAGE_TYPES.values() or isinstance(value, dict))):
        tree = {"$value": tree}
        types = {f"$value/{k}" if k else "$value": v for k, v in types.items()}
    if types:
        tree = {**tree, "$types": types}
    return tree


def _all_finite(v: np.ndarray) -> bool:
    if v.size <= 64:            # a Python loop beats a numpy reduction on the hand's 6-vectors
        return all(map(math.isfinite, v.ravel().tolist()))
    return bool(np.isfinite(v).all())


def _join(path: str, part: str) -> str:
    return f"{path}/{part}" if path else part


def _enc(v: Any, path: str, types: dict[str, list[Any]]) -> Any:
    if v is None or isinstance(v, bool | str | int):
        return v
    if isinstance(v, float):
        if math.isfinite(v):
            return v
        types[path] = ["float", "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")]
        return None
    if isinstance(v, np.generic):
        return _enc(v.item(), path, types)
    if isinstance(v, np.ndarray):
        spec: list[Any] = [v.dtype.str.lstrip("<>|="), list(v.shape)]
        if v.dtype.kind in "fc" and v.size and not _all_finite(v):
            flat = v.reshape(-1)
            inf = {k: np.flatnonzero(flat == s).tolist() for k, s in (("inf", np.inf), ("-inf", -np.inf))}
            if inf["inf"] or inf["-inf"]:
                spec.append(inf)
            types[path] = spec
            return codec.to_jsonable(v.reshape(-1))
        types[path] = spec
        return v.reshape(-1).tolist()
    cls = type(v)
    if cls in codec.MESSAGE_TYPES.values():
        out: dict[str, Any] = {"$msg": cls.__name__}
        for f in dataclasses.fields(v):
            x = getattr(v, f.name)
            if x is None:
                types[_join(path, f.name)] = ["none"]
            else:
                out[f.name] = _enc(x, _join(path, f.name), types)
        return out
    if isinstance(v, dict):
        inner = {str(k): _enc(x, _join(path, str(k)), types) for k, x in v.items()}
        if any(str(k).startswith("$") for k in v):
            return {"$dict": inner}
        return inner
    if isinstance(v, tuple):
        types[path] = ["tuple"]
        return [_enc(x, _join(path, str(i)), types) for i, x in enumerate(v)]
    if isinstance(v, list):
        return [_enc(x, _join(path, str(i)), types) for i, x in enumerate(v)]
    raise JsonMessageError(f"cannot store a value of type {cls.__name__}")


# -- from JSON -------------------------------------------------------------------------------------
def from_json(obj: Any) -> Any:
    """The bus value `to_json` stored (arrays with their dtype and shape, messages as their classes)."""
    if not isinstance(obj, dict):
        raise JsonMessageError("a stored bus value is a JSON object")
    types = obj.get("$types", {})
    if not isinstance(types, dict):
        raise JsonMessageError("'$types' is not an object")
    tree = {k: v for k, v in obj.items() if k != "$types"}
    if set(tree) == {"$value"}:
        return _dec(tree["$value"], "$value", types)
    return _dec(tree, "", types)


def _array(v: Any, spec: list[Any], path: str) -> np.ndarray:
    try:
        dtype = codec._DTYPES[str(spec[0])]
        shape = tuple(int(s) for s in spec[1])
    except (KeyError, IndexError, TypeError, ValueError):
        raise JsonMessageError(f"{path}: bad array spec {spec!r}") from None
    if dtype.kind in "fc":
        flat = np.array([np.nan if x is None else x for x in _flatten(v)], dtype=np.float64)
        if len(spec) > 2 and isinstance(spec[2], dict):
            for name, value in (("inf", np.inf), ("-inf", -np.inf)):
                flat[np.asarray(spec[2].get(name, []), dtype=np.int64)] = value
        arr = flat.astype(dtype)
    else:
        arr = np.array(list(_flatten(v)), dtype=dtype)
    if arr.size != math.prod(shape):
        raise JsonMessageError(f"{path}: {arr.size} values for shape {shape}")
    return arr.reshape(shape)


def _flatten(v: Any) -> Any:
    if isinstance(v, list):
        for x in v:
            yield from _flatten(x)
    else:
        yield v


def _dec(v: Any, path: str, types: dict[str, Any]) -> Any:
    spec = types.get(path)
    if spec is not None:
        if spec[0] == "tuple":
            if not isinstance(v, list):
                raise JsonMessageError(f"{path}: a tuple is stored as a list")
            return tuple(_dec(x, _join(path, str(i)), types) for i, x in enumerate(v))
        if spec[0] == "float":
            return {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}.get(spec[1], math.nan)
        return _array(v, spec, path)
    if isinstance(v, list):
        return [_dec(x, _join(path, str(i)), types) for i, x in enumerate(v)]
    if not isinstance(v, dict):
        return v
    if set(v) == {"$dict"} and isinstance(v["$dict"], dict):
        return {k: _dec(x, _join(path, k), types) for k, x in v["$dict"].items()}
    if "$msg" in v:
        cls = codec.MESSAGE_TYPES.get(v["$msg"])
        if cls is None:
            raise JsonMessageError(f"{path or 'value'}: unknown message type {v['$msg']!r}")
        fields = {k: _dec(x, _join(path, k), types) for k, x in v.items() if k != "$msg"}
        for f in dataclasses.fields(cls):
            if f.name not in fields and types.get(_join(path, f.name)) == ["none"]:
                fields[f.name] = None
        try:
            return cls(**fields)
        except TypeError as exc:
            raise JsonMessageError(f"{cls.__name__}: {exc}") from None
    return {k: _dec(x, _join(path, k), types) for k, x in v.items()}


# -- JSON Schemas ----------------------------------------------------------------------------------
_TYPES_PROP = {"type": "object", "properties": {},
               "description": "path -> [dtype, shape] of arrays, ['tuple'], ['none'], ['float', 'nan']"}


def _field_schema(hint: Any) -> dict[str, Any]:
    origin = typing.get_origin(hint)
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if type(None) in typing.get_args(hint) and len(args) == 1:      # Optional[X]: left out when None
        return _field_schema(args[0])
    if hint is np.ndarray:
        return _NDARRAY
    if hint is str:
        return {"type": "string"}
    if hint is bool:
        return {"type": "boolean"}
    if hint is int:
        return {"type": "integer"}
    if hint is float:
        return _NUM
    if origin in (list, tuple):
        item = _field_schema(args[0]) if args else {"type": "string"}
        return {"type": "array", "items": item}
    if origin is dict:
        return {"type": "object", "properties": {}, "description": "name -> value"}
    if isinstance(hint, type) and hint in codec.MESSAGE_TYPES.values():
        return _message_schema(hint)
    return {"type": "object", "properties": {}}


def _message_schema(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    props: dict[str, Any] = {"$msg": {"type": "string", "enum": [cls.__name__]}}
    required = ["$msg"]
    for f in dataclasses.fields(cls):
        props[f.name] = _field_schema(hints[f.name])
        optional = type(None) in typing.get_args(hints[f.name])
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING and not optional:
            required.append(f.name)
    doc = (cls.__doc__ or cls.__name__).strip().splitlines()[0]
    return {"type": "object", "description": doc, "properties": props, "required": required}


def message_schema(name: str) -> dict[str, Any]:
    """The JSON Schema (title `ksyn.<name>`) of one codec message type, nested messages inline."""
    body = _message_schema(codec.MESSAGE_TYPES[name])
    body["properties"] = {**body["properties"], "$types": _TYPES_PROP}
    return {"title": f"ksyn.{name}", **body}


def value_schema(title: str, description: str) -> dict[str, Any]:
    """The JSON Schema of a bus payload that is a plain JSON tree (tree snapshots, acks, stop)."""
    return {"title": title, "type": "object", "description": description, "properties": {"$types": _TYPES_PROP}}


#: Bus keys (under `ksyn/<cell>/`) whose payload is a plain JSON tree, with their schema titles.
VALUE_SCHEMAS: dict[str, tuple[str, str]] = {
    "tree": ("ksyn.TreeSnapshot", "The task tree after one tick: nodes, statuses, blackboard"),
    "hand/stop": ("ksyn.Stop", "Hold the posture now (empty object)"),
    "arm/stop": ("ksyn.Stop", "Hold the posture now (empty object)"),
}


def schema_for(value: Any, key_tail: str = "") -> dict[str, Any]:
    """The JSON Schema a channel carrying `value` (on key `ksyn/<cell>/<key_tail>`) is registered with."""
    cls = type(value)
    if cls in codec.MESSAGE_TYPES.values():
        return message_schema(cls.__name__)
    title, description = VALUE_SCHEMAS.get(key_tail, ("ksyn.Value", "A bus payload as JSON"))
    return value_schema(title, description)
