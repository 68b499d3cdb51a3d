"""Declared skill parameters: type, default, range and help, checked before anything runs.

Each skill class lists its parameters in `PARAMETERS = {"label": Param(Str(), help=...), ...}`.
`ksyn validate` checks a task file's values against them without touching a backend, and
`ksyn schema` turns them into JSON Schema for editors. A type's `check` takes a marked YAML
`ksyn_runtime.tasks.yamlmarks.Node` (so a bad element of a list is reported at its own
line) and returns the plain, normalised value (ints widened to float where a number is asked for).
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from typing import Any

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.tasks.yamlmarks import Node


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: Default of a parameter that must be given.
REQUIRED: Any = _Required()


class ParamType:
    """Base of parameter types: `check(node) -> value` (raises UserInputError), `schema()`."""

    description = "a value"

    def check(self, node: Node) -> Any:
        raise NotImplementedError

    def schema(self) -> dict[str, Any]:
        raise NotImplementedError

    def _wrong(self, node: Node) -> UserInputError:
        return node.error(f"expected {self.description}, got {node.type_name()} {node.plain()!r}")


def _range_text(lo: float | None, hi: float | None, unit: str) -> str:
    u = f" {unit}" if unit else ""
    if lo is not None and hi is not None:
        return f"in [{lo:g}, {hi:g}]{u}"
    if lo is not None:
        return f">= {lo:g}{u}"
    return f"<= {hi:g}{u}"


@dataclass(frozen=True)
class Float(ParamType):
    """A real number, optionally in a closed range; `exclusive_lo` makes the lower bound open."""

    lo: float | None = None
    hi: float | None = None
    unit: str = ""
    exclusive_lo: bool = False

    @property
    def description(self) -> str:  # type: ignore[override]
        return "a number"

    def check(self, node: Node) -> float:
        v = node.value
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self._wrong(node)
        v = float(v)
        bad_lo = self.lo is not None and (v <= self.lo if self.exclusive_lo else v < self.lo)
        if bad_lo or (self.hi is not None and v > self.hi):
            want = _range_text(self.lo, self.hi, self.unit)
            if self.exclusive_lo:
                want = want.replace(">=", ">").replace("in [", "in (")
            raise node.error(f"value {v:g} is out of range: must be {want}")
        return v

    def schema(self) -> dict[str, Any]:
        s: dict[str, Any] = {"type": "number"}
        if self.lo is not None:
            s["exclusiveMinimum" if self.exclusive_lo else "minimum"] = self.lo
        if self.hi is not None:
            s["maximum"] = self.hi
        return s


@dataclass(frozen=True)
class Int(ParamType):
    """A whole number, optionally in a closed range."""

    lo: int | None = None
    hi: int | None = None
    description = "an integer"

    def check(self, node: Node) -> int:
        v = node.value
        if isinstance(v, bool) or not isinstance(v, int):
            raise self._wrong(node)
        if (self.lo is not None and v < self.lo) or (self.hi is not None and v > self.hi):
            raise node.error(f"value {v} is out of range: must be {_range_text(self.lo, self.hi, '')}")
        return v

    def schema(self) -> dict[str, Any]:
        s: dict[str, Any] = {"type": "integer"}
        if self.lo is not None:
            s["minimum"] = self.lo
        if self.hi is not None:
            s["maximum"] = self.hi
        return s


@dataclass(frozen=True)
class Str(ParamType):
    """A string; with `choices` one of them (a wrong one gets a close-match suggestion)."""

    choices: tuple[str, ...] = ()
    description = "a string"

    def check(self, node: Node) -> str:
        v = node.value
        if not isinstance(v, str):
            raise self._wrong(node)
        if self.choices and v not in self.choices:
            hint = difflib.get_close_matches(v, self.choices, n=1)
            msg = f"unknown value {v!r}; expected one of {', '.join(self.choices)}"
            raise node.error(msg + (f" (did you mean {hint[0]!r}?)" if hint else ""))
        return v

    def schema(self) -> dict[str, Any]:
        return {"type": "string", "enum": list(self.choices)} if self.choices else {"type": "string"}


@dataclass(frozen=True)
class JointName(Str):
    """The name of a joint of some published hand (`ksyn_hands`), with a close-match suggestion.

    A task does not know its cell's hand when it is validated, so any published hand's joint is
    accepted; the synergy model checks the name against its own hand when it plans.
    """

    description = "a joint name"

    def check(self, node: Node) -> str:
        v = super().check(node)
        joints = published_joint_names()
        if joints and v not in joints:
            hint = difflib.get_close_matches(v, joints, n=1)
            msg = f"unknown value {v!r}; not a joint of any published hand ({', '.join(joints)})"
            raise node.error(msg + (f" (did you mean {hint[0]!r}?)" if hint else ""))
        return v


def published_joint_names() -> tuple[str, ...]:
    """Every joint name of every published hand, in publication order (empty when none is)."""
    from ksyn_runtime.registry import default_registry

    out: dict[str, None] = {}
    for spec in default_registry().hands().values():
        out.update(dict.fromkeys(spec.joint_names))
    return tuple(out)


@dataclass(frozen=True)
class Bool(ParamType):
    description = "true or false"

    def check(self, node: Node) -> bool:
        if not isinstance(node.value, bool):
            raise self._wrong(node)
        return node.value

    def schema(self) -> dict[str, Any]:
        return {"type": "boolean"}


@dataclass(frozen=True)
class Vector(ParamType):
    """A list of numbers of length `n` (any length in [`min_len`, `max_len`] when `n` is None)."""

    n: int | None = None
    item: Float = Float()
    min_len: int = 1
    max_len: int = 64

    @property
    def description(self) -> str:  # type: ignore[override]
        return f"a list of {self.n} numbers" if self.n else "a list of numbers"

    def check(self, node: Node) -> list[float]:
        if not node.is_sequence:
            raise self._wrong(node)
        if self.n is not None and len(node.value) != self.n:
            raise node.error(f"expected {self.n} numbers, got {len(node.value)}")
        if len(node.value) < self.min_len:
            raise node.error(f"expected at least {self.min_len} numbers, got {len(node.value)}")
        if self.n is None and len(node.value) > self.max_len:
            raise node.error(f"expected at most {self.max_len} numbers, got {len(node.value)}")
        return [self.item.check(v) for v in node.value]

    def schema(self) -> dict[str, Any]:
        s: dict[str, Any] = {"type": "array", "items": self.item.schema(), "minItems": self.n or self.min_len}
        s["maxItems"] = self.n or self.max_len
        return s


@dataclass(frozen=True)
class Quaternion(Vector):
    """An orientation quaternion (w, x, y, z): 4 numbers in [-1, 1], not all zero (normalised when used)."""

    n: int | None = 4
    item: Float = Float(-1.0, 1.0)

    @property
    def description(self) -> str:  # type: ignore[override]
        return "a quaternion of 4 numbers (w, x, y, z)"

    def check(self, node: Node) -> list[float]:
        q = super().check(node)
        if math.fsum(v * v for v in q) < 1e-12:
            raise node.error("the quaternion is zero; an orientation needs a non-zero (w, x, y, z), "
                             "e.g. [1, 0, 0, 0] for none")
        return q


@dataclass(frozen=True)
class ListOf(ParamType):
    """A list whose items all have type `item`."""

    item: ParamType
    min_len: int = 0
    max_len: int = 10_000

    @property
    def description(self) -> str:  # type: ignore[override]
        return f"a list of {self.item.description}"

    def check(self, node: Node) -> list[Any]:
        if not node.is_sequence:
            raise self._wrong(node)
        if len(node.value) < self.min_len:
            raise node.error(f"expected at least {self.min_len} item(s), got {len(node.value)}")
        if len(node.value) > self.max_len:
            raise node.error(f"expected at most {self.max_len} item(s), got {len(node.value)}")
        return [self.item.check(v) for v in node.value]

    def schema(self) -> dict[str, Any]:
        return {"type": "array", "items": self.item.schema(), "minItems": self.min_len, "maxItems": self.max_len}


@dataclass(frozen=True)
class Record(ParamType):
    """A mapping with named fields `{name: (type, required)}`; unknown fields are errors."""

    fields: tuple[tuple[str, ParamType, bool], ...]
    what: str = "a mapping"

    @property
    def description(self) -> str:  # type: ignore[override]
        return self.what

    def check(self, node: Node) -> dict[str, Any]:
        if not node.is_mapping:
            raise self._wrong(node)
        names = [f for f, _, _ in self.fields]
        for key in node.value:
            if key not in names:
                hint = difflib.get_close_matches(key, names, n=1)
                raise node.key_error(key, f"unknown field {key!r}; fields are {', '.join(names)}"
                                     + (f" (did you mean {hint[0]!r}?)" if hint else ""))
        out = {}
        for fname, ftype, required in self.fields:
            if fname in node.value:
                out[fname] = ftype.check(node.value[fname])
            elif required:
                raise node.error(f"missing field {fname!r} in {self.what}")
        return out

    def schema(self) -> dict[str, Any]:
        return {"type": "object", "additionalProperties": False,
                "properties": {f: t.schema() for f, t, _ in self.fields},
                "required": [f for f, _, r in self.fields if r]}


@dataclass(frozen=True)
class OneOf(ParamType):
    """The first of `options` whose `check` accepts the value (e.g. a name or a vector)."""

    options: tuple[ParamType, ...]

    @property
    def description(self) -> str:  # type: ignore[override]
        return " or ".join(o.description for o in self.options)

    def check(self, node: Node) -> Any:
        errors = []
        for option in self.options:
            try:
                return option.check(node)
            except UserInputError as exc:
                errors.append(exc)
        # the option of the value's own shape explains best (a bad name, a short vector)
        for option, exc in zip(self.options, errors, strict=True):
            if _same_shape(option, node):
                raise exc
        raise self._wrong(node)

    def schema(self) -> dict[str, Any]:
        return {"anyOf": [o.schema() for o in self.options]}


def _same_shape(option: ParamType, node: Node) -> bool:
    if isinstance(option, Str):
        return isinstance(node.value, str)
    if isinstance(option, (Vector, ListOf)):
        return node.is_sequence
    if isinstance(option, Record):
        return node.is_mapping
    return False


@dataclass(frozen=True)
class Param:
    """One declared parameter of a skill."""

    type: ParamType
    default: Any = REQUIRED
    help: str = ""

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def schema(self) -> dict[str, Any]:
        s = dict(self.type.schema())
        if self.help:
            s["description"] = self.help
        if not self.required:
            s["default"] = self.default
        return s


def check_params(skill: str, parameters: dict[str, Param], given: Node, where: Node,
                 unchecked: frozenset[str] = frozenset()) -> tuple[dict[str, Any], list[UserInputError]]:
    """Check `given` (a marked mapping) against `parameters`; defaults fill the rest.

    Returns the values and EVERY error found (unknown names with suggestions, missing required
    ones, wrong types and ranges); `where` locates errors about the skill as a whole. Names in
    `unchecked` are taken as given without a check (their value was already reported as wrong).
    """
    values: dict[str, Any] = {}
    errors: list[UserInputError] = []
    names = list(parameters)
    for key, node in given.value.items():
        if key not in parameters:
            hint = difflib.get_close_matches(key, names, n=1)
            known = ", ".join(names) or "none"
            errors.append(given.key_error(key, f"{skill}: unknown parameter {key!r}"
                                          + (f"; did you mean {hint[0]!r}?" if hint else "")
                                          + f" (parameters: {known})"))
            continue
        if key in unchecked or (node.value is None and parameters[key].default is None):
            values[key] = None           # reported already, or an optional parameter explicitly null
            continue
        try:
            values[key] = parameters[key].type.check(node)
        except UserInputError as exc:
            errors.append(UserInputError(f"{skill}: parameter {key!r}: {exc.message}", exc.path, exc.line,
                                         exc.col))
    for name, param in parameters.items():
        if name in values or name in given.value:
            continue
        if param.required:
            errors.append(where.error(f"{skill}: missing required parameter {name!r} ({param.help})"
                                      if param.help else f"{skill}: missing required parameter {name!r}"))
        else:
            values[name] = param.default
    return values, errors


def check_plain_params(skill: str, parameters: dict[str, Param], given: dict[str, Any]) -> dict[str, Any]:
    """`check_params` for values given in Python (no file); raises the errors together."""
    from ksyn_runtime.errors import ValidationErrors

    given = {k: v for k, v in given.items()       # an optional parameter left at its None default
             if not (v is None and k in parameters and parameters[k].default is None)}
    values, errors = check_params(skill, parameters, Node.from_plain(given), Node({}))
    if errors:
        raise ValidationErrors(errors)
    return values
