"""YAML with line numbers: every value remembers where it was written.

PyYAML's `compose` step yields nodes that carry start marks; `load_marked` turns them into a tree
of `Node` (value + file, 1-based line and column), so that every later check (unknown skill,
wrong type, missing include) can point at the exact place in the user's file, as a compiler does:

    root = load_marked(Path("tasks/mount_bulb.yaml"))
    root["root"].line          # -> 7
    root.plain()               # the same data without marks

Mapping values are `dict[str, Node]`, sequences `list[Node]`, scalars plain Python values
(str, int, float, bool, None) as YAML's safe schema resolves them (plus `1e-3` as a float, as in
YAML 1.2). Duplicate keys, non-string keys
and syntax errors are reported as `ksyn_runtime.errors.UserInputError` with their position.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ksyn_runtime import safeyaml
from ksyn_runtime.errors import UserInputError


@dataclass(eq=False)
class Node:
    """One YAML value and where it was written (`line`/`col` 1-based; 0 when made in code).

    `key_marks` gives the (line, col) of each key of a mapping, `via` a note on how the value got
    here (`${name}` substitution), for messages.
    """

    value: Any
    file: str = "<code>"
    line: int = 0
    col: int = 0
    key_marks: dict[str, tuple[int, int]] = field(default_factory=dict)
    via: str = ""

    # -- access ---------------------------------------------------------------------------------
    def __getitem__(self, key: str | int) -> Node:
        return self.value[key]

    def get(self, key: str, default: Node | None = None) -> Node | None:
        return self.value.get(key, default) if isinstance(self.value, dict) else default

    @property
    def is_mapping(self) -> bool:
        return isinstance(self.value, dict)

    @property
    def is_sequence(self) -> bool:
        return isinstance(self.value, list)

    def key_error(self, key: str, message: str) -> UserInputError:
        """An error located at `key` of this mapping (or at the mapping if the key is absent)."""
        line, col = self.key_marks.get(key, (self.line, self.col))
        return UserInputError(message, self.file, line or None, col or None)

    def error(self, message: str) -> UserInputError:
        """An error located at this value."""
        msg = f"{message} ({self.via})" if self.via else message
        return UserInputError(msg, self.file, self.line or None, self.col or None)

    def plain(self) -> Any:
        """The value with every mark stripped (dicts, lists and scalars)."""
        if isinstance(self.value, dict):
            return {k: v.plain() for k, v in self.value.items()}
        if isinstance(self.value, list):
            return [v.plain() for v in self.value]
        return self.value

    @classmethod
    def from_plain(cls, value: Any, file: str = "<code>", line: int = 0, col: int = 0, via: str = "") -> Node:
        """Wrap plain data (all children get this node's mark), e.g. a `--param` from the CLI."""
        if isinstance(value, Node):
            return value
        if isinstance(value, dict):
            inner: Any = {str(k): cls.from_plain(v, file, line, col, via) for k, v in value.items()}
        elif isinstance(value, (list, tuple)):
            inner = [cls.from_plain(v, file, line, col, via) for v in value]
        else:
            inner = value
        return cls(inner, file, line, col, via=via)

    def with_via(self, via: str) -> Node:
        """A copy of this tree whose every node carries the note `via`."""
        if isinstance(self.value, dict):
            inner: Any = {k: v.with_via(via) for k, v in self.value.items()}
        elif isinstance(self.value, list):
            inner = [v.with_via(via) for v in self.value]
        else:
            inner = self.value
        return Node(inner, self.file, self.line, self.col, dict(self.key_marks), via or self.via)

    def type_name(self) -> str:
        """The YAML word for this value's type, for 'expected X, got Y' messages."""
        return yaml_type_name(self.value)


def yaml_type_name(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (dict, Node)) or hasattr(value, "items"):
        return "a mapping"
    if isinstance(value, (list, tuple)):
        return "a list"
    return type(value).__name__


_Loader = safeyaml.Loader       # reads YAML 1.2 floats: `1e-3` is a number, not the string "1e-3"


def loads_marked(text: str, file: str = "<string>") -> Node:
    """Parse YAML `text` into a marked `Node` tree; an empty document is `Node(None)`.

    The limits of `ksyn_runtime.safeyaml` apply: characters, size, depth, and at most
    `safeyaml.MAX_NODES` values once aliases are expanded.
    """
    root, loader = safeyaml.compose(text, file, _Loader)
    try:
        if root is None:
            return Node(None, file, 1, 1)
        return _convert(root, loader, file, safeyaml.Budget(file))
    except yaml.YAMLError as exc:
        raise safeyaml.yaml_error(exc, file) from None
    finally:
        loader.dispose()


def load_marked(path: Path | str) -> Node:
    """Read and parse the YAML file `path`; a missing, non-regular or oversized file is a UserInputError."""
    path = Path(path)
    return loads_marked(safeyaml.read_text(path), str(path))


def _convert(node: yaml.Node, loader: yaml.SafeLoader, file: str, budget: safeyaml.Budget) -> Node:
    budget.spend(node)
    line, col = node.start_mark.line + 1, node.start_mark.column + 1
    if isinstance(node, yaml.MappingNode):
        safeyaml.check_merges(node, budget)
        loader.flatten_mapping(node)          # resolve "<<" merge keys as PyYAML's loader does
        out: dict[str, Node] = {}
        marks: dict[str, tuple[int, int]] = {}
        for key_node, value_node in node.value:
            key = loader.construct_object(key_node)
            kline, kcol = key_node.start_mark.line + 1, key_node.start_mark.column + 1
            if not isinstance(key, str):
                raise UserInputError(f"mapping keys must be strings, got {yaml_type_name(key)} {key!r}",
                                     file, kline, kcol)
            if key in marks:
                first = marks[key][0]
                raise UserInputError(f"duplicate key {key!r} (first given on line {first})", file, kline, kcol)
            marks[key] = (kline, kcol)
            out[key] = _convert(value_node, loader, file, budget)
        return Node(out, file, line, col, marks)
    if isinstance(node, yaml.SequenceNode):
        return Node([_convert(v, loader, file, budget) for v in node.value], file, line, col)
    try:
        value = loader.construct_object(node)
    except yaml.constructor.ConstructorError as exc:
        raise UserInputError(f"bad YAML value: {exc.problem}", file, line, col) from None
    if not isinstance(value, (str, int, float, bool, type(None))):
        value = str(node.value)               # timestamps and binaries stay text for the checks
    return Node(value, file, line, col)
