"""YAML from strangers: bounded size, depth and expansion, regular files only, confined paths.

Every YAML ksyn reads from a user (task files and their includes, cell files, scenes, `--set` and
`--param` values) goes through here, so that a hostile file is a `file:line:col: message` error
(exit 2) and never a hang, a memory blow-up or a traceback:

- `read_text` refuses what is not a regular file (a FIFO would block forever, `/dev/zero` never
  ends) and files over `MAX_FILE_BYTES`; it opens without blocking and reads at most that much;
- `check_characters` names the line and column of a control character (NUL, BEL...), which
  PyYAML's reader would raise as a bare `ReaderError`;
- `Loader` (a `yaml.SafeLoader`) stops composing past `MAX_DEPTH` nested collections, before
  Python's recursion limit;
- `Budget` counts values as a tree is walked, aliases expanded, so a "billion laughs" file (a few
  hundred bytes, billions of values) stops at `MAX_NODES`; `check_merges` does the same for `<<`;
- `confine` tells whether a path (symlinks resolved) lies in one of the allowed folders.

    root, loader = compose(text, "task.yaml")      # a yaml.Node tree, limits enforced
    data = load_value("[1, 2]", "--set hand.x")    # plain data, limits enforced
"""

from __future__ import annotations

import errno
import os
import re
import stat
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml

from ksyn_runtime.errors import UserInputError

#: Largest YAML file ksyn reads (task, include, cell, scene): 256 KiB, 100 times a real task (PyYAML
#: parses about 100 KiB a second, so this also bounds the time).
MAX_FILE_BYTES = 256 << 10
#: Deepest nesting of mappings and lists in one document.
MAX_DEPTH = 64
#: Most values one document may stand for once its aliases are expanded.
MAX_NODES = 50_000
#: Largest YAML text given on the command line (`--set`, `--param`).
MAX_VALUE_BYTES = 64 << 10

_BAD_CHAR = re.compile("[^\x09\x0a\x0d\x20-\x7e\x85\xa0-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")
_CHAR_NAMES = {0: "NUL", 7: "BEL", 8: "BS", 0x1B: "ESC", 0x7F: "DEL", 0xFEFF: "BOM"}


def _where(text: str, pos: int) -> tuple[int, int]:
    line = text.count("\n", 0, pos) + 1
    return line, pos - (text.rfind("\n", 0, pos) + 1) + 1


def check_characters(text: str, file: str) -> None:
    """Raise at the first character YAML does not allow (control characters such as NUL or BEL)."""
    m = _BAD_CHAR.search(text)
    if m is None:
        return
    code = ord(m.group())
    if code == 0xFEFF and m.start() == 0:           # a leading byte-order mark is allowed
        m = _BAD_CHAR.search(text, 1)
        if m is None:
            return
        code = ord(m.group())
    name = _CHAR_NAMES.get(code, "control character")
    line, col = _where(text, m.start())
    raise UserInputError(f"character U+{code:04X} ({name}) is not allowed in YAML", file, line, col)


def regular_file(path: str | Path, what: str = "file", max_bytes: int | None = None) -> Path:
    """`path` if it is a regular file (at most `max_bytes`), else a UserInputError; never blocks on a FIFO."""
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise UserInputError(f"{what} not found", str(path)) from None
    except OSError as exc:
        raise UserInputError(f"cannot read {what}: {exc.strerror}", str(path)) from None
    if not stat.S_ISREG(st.st_mode):
        raise UserInputError(f"{what} is not a regular file", str(path))
    if max_bytes is not None and st.st_size > max_bytes:
        raise UserInputError(f"{what} is {st.st_size} bytes; the limit is {max_bytes} bytes", str(path))
    return path


def read_text(path: str | Path, what: str = "file", max_bytes: int = MAX_FILE_BYTES) -> str:
    """The UTF-8 text of the regular file `path`, at most `max_bytes` long; else a UserInputError.

    Read with `read_bytes`, then decoded (a byte that is not UTF-8 is a located error).
    """
    raw = read_bytes(path, what, max_bytes)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line, col = _where(raw[:exc.start].decode("utf-8", "replace"), exc.start)
        raise UserInputError("not UTF-8 text (a binary file?)", str(path), line, col) from None
    return text


def read_bytes(path: str | Path, what: str = "file", max_bytes: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of the regular file `path`, at most `max_bytes` long; else a UserInputError.

    The file is opened non-blocking and checked with `fstat` on the open descriptor, so a FIFO, a
    device or a folder is refused without waiting and a file swapped in between cannot slip by.
    Used for YAML (through `read_text`) and for point clouds (`perception.io`).
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise UserInputError(f"{what} not found", str(path)) from None
    except OSError as exc:
        if exc.errno == errno.EISDIR:
            raise UserInputError(f"{what} is a folder, not a file", str(path)) from None
        raise UserInputError(f"cannot read {what}: {exc.strerror}", str(path)) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = ("a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode)
                    else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
                    else "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
            raise UserInputError(f"{what} is {kind}; give a regular file", str(path))
        if st.st_size > max_bytes:
            raise UserInputError(f"{what} is {st.st_size} bytes; the limit is {max_bytes} bytes", str(path))
        chunks, total = [], 0
        while total <= max_bytes:
            block = os.read(fd, min(max(st.st_size + 1, 1 << 16), max_bytes + 1 - total))
            if not block:
                break
            chunks.append(block)
            total += len(block)
        if total > max_bytes:
            raise UserInputError(f"{what} is over {max_bytes} bytes (the limit)", str(path))
    except OSError as exc:
        raise UserInputError(f"cannot read {what}: {exc.strerror}", str(path)) from None
    finally:
        os.close(fd)
    return b"".join(chunks)


def _mark(node: Any) -> tuple[int | None, int | None]:
    mark = getattr(node, "start_mark", None)
    return (mark.line + 1, mark.column + 1) if mark is not None else (None, None)


class Loader(yaml.SafeLoader):
    """PyYAML's safe loader that refuses documents nested deeper than `MAX_DEPTH`.

    It reads YAML 1.2 floats too: `1e-3` and `2e-1` are numbers, not the strings PyYAML's YAML 1.1
    rules make of them, in task files, cell files, scenes, `--set` and `--param` alike.
    """

    max_depth = MAX_DEPTH

    def compose_node(self, parent: Any, index: Any) -> Any:
        depth = getattr(self, "_ksyn_depth", 0)
        if depth >= self.max_depth and not self.check_event(yaml.AliasEvent) \
                and not self.check_event(yaml.ScalarEvent):
            line, col = _mark(self.peek_event())
            raise UserInputError(f"nested more than {self.max_depth} levels deep (the limit)",
                                 getattr(self, "_ksyn_file", None), line, col)
        self._ksyn_depth = depth + 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._ksyn_depth = depth


Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def yaml_error(exc: yaml.YAMLError, file: str) -> UserInputError:
    """A PyYAML error as a `file:line:col: YAML syntax error: ...` UserInputError."""
    if isinstance(exc, yaml.reader.ReaderError):
        return UserInputError(f"YAML error: {exc.reason}", file)
    if isinstance(exc, yaml.MarkedYAMLError):
        mark = exc.problem_mark or exc.context_mark
        problem = exc.problem or exc.context or "invalid YAML"
        if exc.context and exc.problem and exc.context not in problem:
            ctx = exc.context_mark
            opened = f" started at line {ctx.line + 1}" if ctx is not None and mark is not None and \
                ctx.line != mark.line else ""
            problem = f"{problem} ({exc.context}{opened})"
        return UserInputError(f"YAML syntax error: {problem}", file, mark.line + 1 if mark else None,
                              mark.column + 1 if mark else None)
    return UserInputError(f"YAML error: {exc}", file)


def compose(text: str, file: str, loader_cls: type[Loader] = Loader) -> tuple[yaml.Node | None, Loader]:
    """The node tree of the single document in `text` and its loader (call `loader.dispose()`).

    Characters, size and depth are checked; errors are UserInputErrors located in `file`.
    """
    if len(text) > MAX_FILE_BYTES:
        raise UserInputError(f"YAML text is {len(text)} characters; the limit is {MAX_FILE_BYTES}", file)
    check_characters(text, file)
    try:
        loader = loader_cls(text)
    except yaml.YAMLError as exc:
        raise yaml_error(exc, file) from None
    loader._ksyn_file = file
    try:
        return loader.get_single_node(), loader
    except yaml.YAMLError as exc:
        loader.dispose()
        raise yaml_error(exc, file) from None
    except RecursionError:
        loader.dispose()
        raise UserInputError("nested too deeply", file) from None
    except BaseException:
        loader.dispose()
        raise


class Budget:
    """Counts the values of a tree as it is walked (an alias counts each time it is used)."""

    def __init__(self, file: str, limit: int = MAX_NODES) -> None:
        self.file = file
        self.limit = limit
        self.used = 0
        self._seen: set[int] = set()
        self.repeats = 0                  # values reached again through an alias

    def spend(self, node: Any, n: int = 1) -> None:
        self.used += n
        if n == 1:
            if id(node) in self._seen:
                self.repeats += 1
            else:
                self._seen.add(id(node))
        if self.used > self.limit:
            line, col = _mark(node)
            if self.repeats or n > 1:
                raise UserInputError(f"more than {self.limit} values once aliases are expanded (the limit; "
                                     "an alias bomb?)", self.file, line, col)
            raise UserInputError(f"more than {self.limit} values in one document (the limit)", self.file, line, col)


def check_merges(node: yaml.MappingNode, budget: Budget, memo: dict[int, int] | None = None) -> None:
    """Refuse a `<<` merge that would flatten into more entries than `budget` has left."""
    memo = {} if memo is None else memo

    def size(n: Any, depth: int) -> int:
        if id(n) in memo:
            return memo[id(n)]
        if depth > MAX_DEPTH:
            raise UserInputError("merge keys nested too deeply", budget.file, *_mark(n))
        total = 0
        for k, v in n.value:
            if k.tag == "tag:yaml.org,2002:merge":
                subs = v.value if isinstance(v, yaml.SequenceNode) else [v]
                total += sum(size(s, depth + 1) for s in subs if isinstance(s, yaml.MappingNode))
            else:
                total += 1
            if total > budget.limit:
                break
        memo[id(n)] = total
        return total

    if size(node, 0) > budget.limit - budget.used:
        budget.spend(node, budget.limit + 1)


def to_plain(node: yaml.Node, loader: Loader, budget: Budget) -> Any:
    """Plain data (dicts, lists, scalars) of a node tree, every value paid for from `budget`."""
    budget.spend(node)
    if isinstance(node, yaml.MappingNode):
        check_merges(node, budget)
        loader.flatten_mapping(node)
        out: dict[Any, Any] = {}
        for k, v in node.value:
            key = to_plain(k, loader, budget)
            if not isinstance(key, str | int | float | bool | type(None)):
                raise UserInputError("a mapping key must be a plain value", budget.file, *_mark(k))
            out[key] = to_plain(v, loader, budget)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [to_plain(v, loader, budget) for v in node.value]
    try:
        return loader.construct_object(node, deep=True)
    except yaml.YAMLError as exc:
        line, col = _mark(node)
        raise UserInputError(f"bad YAML value: {getattr(exc, 'problem', None) or exc}", budget.file, line,
                             col) from None


def load_value(text: str, where: str, loader_cls: type[Loader] = Loader) -> Any:
    """`yaml.safe_load` for text from the command line, with every limit; errors name `where`."""
    if len(text) > MAX_VALUE_BYTES:
        raise UserInputError(f"{where}: value is {len(text)} characters; the limit is {MAX_VALUE_BYTES}")
    try:
        node, loader = compose(text, where, loader_cls)
    except UserInputError as exc:
        raise UserInputError(f"{where}: value is not valid YAML: {exc.message}") from None
    try:
        return None if node is None else to_plain(node, loader, Budget(where))
    except UserInputError as exc:
        raise UserInputError(f"{where}: {exc.message}") from None
    except yaml.YAMLError as exc:          # e.g. a `<<` merge of a scalar
        raise UserInputError(f"{where}: {yaml_error(exc, where).message}") from None
    finally:
        loader.dispose()


def shipped_library() -> Path:
    """The folder of the task library shipped with ksyn (tasks, `lib/` subtrees, `cells/`)."""
    try:
        from ksyn_runtime.paths import shipped_tasks  # type: ignore[attr-defined]
    except ImportError:
        return Path(__file__).resolve().parents[1] / "tasks"
    return shipped_tasks()


def confine(path: str | Path, roots: Iterable[str | Path]) -> Path | None:
    """`path` resolved (symlinks followed) if it lies inside one of `roots`, else None."""
    resolved = Path(path).resolve()
    for root in roots:
        if resolved.is_relative_to(Path(root).resolve()):
            return resolved
    return None


def describe_roots(roots: Iterable[str | Path]) -> str:
    """`a/, b/` for messages that list where files may come from."""
    return ", ".join(f"{Path(r)}{os.sep}" for r in roots)


def confined_file(path: str | Path, roots: Iterable[str | Path], what: str, hint: str = "--allow-dir DIR") -> Path:
    """`path` if it lies inside one of `roots` (symlinks resolved), else a UserInputError naming them."""
    roots = list(roots)
    if confine(path, roots) is None:
        raise UserInputError(f"{what} {str(path)!r} resolves to {Path(path).resolve()}, outside the folders it may "
                             f"come from ({describe_roots(roots)}); allow its folder with {hint}")
    return Path(path)
