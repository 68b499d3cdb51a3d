"""Check a task file (and every file it includes) and turn it into a `TaskSpec`.

One pass collects EVERY error, each as `file:line:col: message`: bad YAML syntax, unknown keys,
unknown skills (with close-match suggestions), unknown or missing parameters, wrong types and
ranges, `${name}` references to undeclared parameters, includes that are missing or cyclic, and
blackboard keys that a skill reads but no node writes. Nothing is imported from a backend and
nothing runs: skills are checked against their declared `PARAMETERS`.

    spec = load_task("tasks/mount_bulb.yaml")           # raises ValidationErrors
    spec, errors = check_task("tasks/mount_bulb.yaml")  # or get them as a list
"""

from __future__ import annotations

import difflib
import os
import re
from pathlib import Path
from typing import Any

from ksyn_runtime import safeyaml
from ksyn_runtime.errors import UserInputError, ValidationErrors
from ksyn_runtime.hookspecs import BACKEND_KINDS
from ksyn_runtime.skills.params import Bool, Float, Int, Str, check_params
from ksyn_runtime.tasks.spec import (
    BUILTIN_KINDS,
    COMPOSITES,
    DECORATORS,
    INCLUDE,
    NODE_EXTRA_KEYS,
    PARALLEL_POLICIES,
    TASK_KEYS,
    NodeSpec,
    TaskSpec,
)
from ksyn_runtime.tasks.yamlmarks import Node, loads_marked

#: Most include expansions in one task (an include used twice counts twice: diamonds multiply).
MAX_INCLUDES = 256
#: Deepest chain of includes (a includes b includes c ...).
MAX_INCLUDE_DEPTH = 16
#: Most bytes of YAML read for one task, over every file and include expansion.
MAX_TASK_BYTES = 8 << 20

_REF = re.compile(r"\$\{([^}]*)\}")
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


class _Missing:
    """The value of a required parameter nobody gave (already reported; suppresses follow-ups)."""

    def __repr__(self) -> str:
        return "<missing>"


MISSING: Any = _Missing()


def _contains_missing(node: Node) -> bool:
    if node.value is MISSING:
        return True
    if isinstance(node.value, dict):
        return any(_contains_missing(v) for v in node.value.values())
    if isinstance(node.value, list):
        return any(_contains_missing(v) for v in node.value)
    return False


def _suggest(word: str, options: list[str] | tuple[str, ...]) -> str:
    hint = difflib.get_close_matches(word, list(options), n=3, cutoff=0.6)
    if not hint:
        return ""
    return "; did you mean " + " or ".join(repr(h) for h in hint) + "?"


class _Checker:
    """Walks one task and its includes, collecting errors instead of stopping at the first."""

    def __init__(self, skills: dict[str, type], roots: list[Path] | None = None) -> None:
        self.skills = skills
        self.errors: list[UserInputError] = []
        self.files: list[str] = []
        self.roots = roots or []
        self.includes = 0
        self.bytes_read = 0
        self.stopped = False                 # a limit was hit: the rest of the walk is skipped

    def err(self, error: UserInputError) -> None:
        key = (error.path, error.line, error.col, error.message)
        if all((e.path, e.line, e.col, e.message) != key for e in self.errors):
            self.errors.append(error)

    # -- files ----------------------------------------------------------------------------------
    def check_file(self, path: Path, given: dict[str, Node] | None, site: Node | None,
                   stack: tuple[Path, ...]) -> tuple[NodeSpec | None, dict[str, Any], Node | None]:
        """Check one file; `given` are the parameter values an include passes (`site`)."""
        try:
            text = safeyaml.read_text(path)
            self.bytes_read += len(text)
            if self.bytes_read > MAX_TASK_BYTES:
                raise UserInputError(f"the task and its includes are over {MAX_TASK_BYTES} bytes of YAML "
                                     "(the limit)", str(path))
            doc = loads_marked(text, str(path))
        except UserInputError as exc:
            if self.bytes_read > MAX_TASK_BYTES:
                self.stopped = True
            if site is not None and exc.line is None:  # the include's target cannot be read
                self.err(site.error(f"include {str(path)!r}: {exc.message}"))
            else:
                self.err(exc)
            return None, {}, None
        self.files.append(str(path))
        if not doc.is_mapping:
            self.err(doc.error(f"a task file must be a mapping with keys {', '.join(TASK_KEYS)}, "
                               f"got {doc.type_name()}"))
            return None, {}, doc
        for key in doc.value:
            if key not in TASK_KEYS:
                self.err(doc.key_error(key, f"unknown task key {key!r}{_suggest(key, TASK_KEYS)} "
                                            f"(keys: {', '.join(TASK_KEYS)})"))
        for key in ("task", "description"):
            if key in doc.value and not isinstance(doc[key].value, str):
                self.err(doc[key].error(f"{key!r} must be a string, got {doc[key].type_name()}"))
        if "cell" in doc.value:
            cell = doc["cell"]
            if site is not None:
                self.err(doc.key_error("cell", "'cell' settings belong in the top task file, not in an "
                                               "included subtree"))
            elif not cell.is_mapping or not all(v.is_mapping for v in cell.value.values()):
                self.err(cell.error("'cell' must map a backend kind to its settings, e.g. "
                                    "{sensor: {scene: mount_bulb}}"))
            else:
                for kind in cell.value:
                    if kind not in BACKEND_KINDS:
                        self.err(cell.key_error(kind, f"cell: unknown backend kind {kind!r}"
                                                      f"{_suggest(kind, BACKEND_KINDS)} (kinds: "
                                                      f"{', '.join(BACKEND_KINDS)})"))
        scope = self.scope(doc, given or {}, site, path)
        if "root" not in doc.value:
            self.err(doc.error("missing key 'root' (the tree's top node)"))
            return None, self.plain_scope(scope), doc
        root = self.check_node(doc["root"], scope, stack)
        return root, self.plain_scope(scope), doc

    @staticmethod
    def plain_scope(scope: dict[str, Node]) -> dict[str, Any]:
        return {k: v.plain() for k, v in scope.items() if not _contains_missing(v)}

    def scope(self, doc: Node, given: dict[str, Node], site: Node | None, path: Path) -> dict[str, Node]:
        """The file's parameter values: `given` (from an include or --param) over the defaults."""
        declared: dict[str, Node | None] = {}
        params = doc.get("params")
        if params is not None and params.value is not None:
            if not params.is_mapping:
                self.err(params.error(f"'params' must be a mapping of name: default, got {params.type_name()}"))
            else:
                for name, decl in params.value.items():
                    if not _IDENT.match(name):
                        self.err(params.key_error(name, f"parameter name {name!r} is not an identifier "
                                                        "(letters, digits, _)"))
                        continue
                    declared[name] = self.default_of(decl)
        scope: dict[str, Node] = {}
        for name, node in given.items():
            if name not in declared:
                where = f"{path.name} has no parameter {name!r}{_suggest(name, list(declared))} " \
                        f"(parameters: {', '.join(declared) or 'none'})"
                self.err(UserInputError(where, node.file, node.line or None, node.col or None))
                continue
            scope[name] = node
        for name, default in declared.items():
            if name in scope:
                continue
            if default is None:
                line, _ = params.key_marks[name]
                if site is not None:
                    self.err(site.error(f"include {path.name!r}: missing parameter {name!r} "
                                        f"(declared without default at {path}:{line}); pass it in 'with:'"))
                else:
                    self.err(params.key_error(name, f"parameter {name!r} has no default; give it with "
                                                    f"--param {name}=VALUE"))
                scope[name] = Node(MISSING, str(path), line)
            else:
                scope[name] = default
        return scope

    def default_of(self, decl: Node) -> Node | None:
        """The default of one `params` entry (short form or `{default:, help:}`); None = required."""
        if decl.is_mapping and set(decl.value) <= {"default", "help"} and decl.value:
            if "help" in decl.value and not isinstance(decl["help"].value, str):
                self.err(decl["help"].error("'help' must be a string"))
            return decl.get("default")
        return decl

    # -- substitution -----------------------------------------------------------------------------
    def subst(self, node: Node, scope: dict[str, Node]) -> Node:
        """`node` with every `${name}` replaced from `scope` (unknown names are errors)."""
        if isinstance(node.value, dict):
            return Node({k: self.subst(v, scope) for k, v in node.value.items()}, node.file, node.line,
                        node.col, dict(node.key_marks), node.via)
        if isinstance(node.value, list):
            return Node([self.subst(v, scope) for v in node.value], node.file, node.line, node.col,
                        via=node.via)
        if not isinstance(node.value, str) or "${" not in node.value:
            return node
        whole = _REF.fullmatch(node.value.strip())
        for ref in _REF.findall(node.value):
            if ref not in scope:
                self.err(node.error(f"unknown parameter ${{{ref}}}{_suggest(ref, list(scope))} "
                                    f"(parameters: {', '.join(scope) or 'none'})"))
                return node
        if whole:
            value = scope[whole.group(1)]
            if value.value is MISSING:
                return value
            return value.with_via(f"via ${{{whole.group(1)}}} at {node.file}:{node.line}:{node.col}")
        text = node.value
        for ref in set(_REF.findall(text)):
            value = scope[ref]
            if value.value is MISSING:
                return Node(MISSING, node.file, node.line, node.col)
            if isinstance(value.value, (dict, list)):
                self.err(node.error(f"${{{ref}}} is {value.type_name()}; only a string that is exactly "
                                    f"'${{{ref}}}' can take a list or mapping"))
                return node
            text = text.replace(f"${{{ref}}}", str(value.value))
        return Node(text, node.file, node.line, node.col, via=node.via)

    # -- nodes ------------------------------------------------------------------------------------
    def kinds(self) -> list[str]:
        return [*BUILTIN_KINDS, *sorted(self.skills)]

    def check_node(self, node: Node, scope: dict[str, Node], stack: tuple[Path, ...]) -> NodeSpec | None:
        if not node.is_mapping:
            hint = ""
            if isinstance(node.value, str) and node.value in self.kinds():
                hint = f" (write '{node.value}: {{}}' for a node without parameters)"
            self.err(node.error(f"a node must be a mapping with one kind key (a skill, a composite, a "
                                f"decorator or include), got {node.type_name()} {node.plain()!r}{hint}"))
            return None
        kinds = [k for k in node.value if k not in NODE_EXTRA_KEYS]
        if not kinds:
            self.err(node.error("node has no kind key (a skill name, sequence, selector, parallel, a "
                                "decorator or include)"))
            return None
        if len(kinds) > 1:
            self.err(node.key_error(kinds[1], f"a node has exactly one kind key, found {', '.join(map(repr, kinds))}"
                                              " (is a list dash '-' missing?)"))
            return None
        kind = kinds[0]
        if kind != INCLUDE and "with" in node.value:
            self.err(node.key_error("with", "'with' belongs to include nodes; skills take their parameters "
                                            f"under their name ({kind}: {{...}})"))
        name = None
        if "name" in node.value:
            name_node = self.subst(node["name"], scope)
            if isinstance(name_node.value, str) and name_node.value.strip():
                name = name_node.value
            elif name_node.value is not MISSING:
                self.err(name_node.error(f"'name' must be a non-empty string, got {name_node.type_name()}"))
        line, col = node.key_marks[kind]
        if kind in (*COMPOSITES, *DECORATORS) and node[kind].is_mapping and "name" in node[kind].value:
            name_node = self.subst(node[kind]["name"], scope)
            if isinstance(name_node.value, str) and name_node.value.strip():
                name = name_node.value
            elif name_node.value is not MISSING:
                self.err(name_node.error(f"'name' must be a non-empty string, got {name_node.type_name()}"))
        if kind in COMPOSITES:
            return self.check_composite(kind, node, name, scope, stack, line, col)
        if kind in DECORATORS:
            return self.check_decorator(kind, node, name, scope, stack, line, col)
        if kind == INCLUDE:
            return self.check_include(node, name, scope, stack)
        if kind in self.skills:
            return self.check_skill(kind, node, name, scope, line, col)
        self.err(node.key_error(kind, f"unknown skill {kind!r}{_suggest(kind, self.kinds())} "
                                      f"(skills: {', '.join(sorted(self.skills))}; see 'ksyn schema')"))
        return None

    def body(self, kind: str, node: Node, allowed: dict[str, bool]) -> Node | None:
        """The mapping under `kind`; unknown and missing keys are errors. `allowed`: key -> required.

        A composite's or decorator's `name` may also be written inside this mapping.
        """
        body = node[kind]
        if not body.is_mapping:
            keys = ", ".join(f"{k}:" for k in allowed)
            self.err(body.error(f"{kind} takes a mapping with {keys} got {body.type_name()}"))
            return None
        if "name" in body.value and "name" in node.value:
            self.err(body.key_error("name", f"{kind}: 'name' given twice (next to '{kind}' and inside it)"))
        for key in body.value:
            if key == "name":
                continue
            if key not in allowed:
                self.err(body.key_error(key, f"{kind}: unknown key {key!r}{_suggest(key, list(allowed))} "
                                             f"(keys: {', '.join(allowed)})"))
        for key, required in allowed.items():
            if required and key not in body.value:
                self.err(node.key_error(kind, f"{kind}: missing key {key!r}" + (
                    " (true: resume the running child; false: re-check earlier children every tick)"
                    if key == "memory" else "")))
        return body

    def scalar(self, body: Node, key: str, ptype: Any, kind: str, scope: dict[str, Node]) -> Any:
        if key not in body.value:
            return None
        value = self.subst(body[key], scope)
        if value.value is MISSING:
            return None
        try:
            return ptype.check(value)
        except UserInputError as exc:
            self.err(UserInputError(f"{kind}: {key!r}: {exc.message}", exc.path, exc.line, exc.col))
            return None

    def check_composite(self, kind: str, node: Node, name: str | None, scope: dict[str, Node],
                        stack: tuple[Path, ...], line: int, col: int) -> NodeSpec | None:
        if kind == "parallel":
            allowed = {"policy": True, "synchronise": False, "children": True}
        else:
            allowed = {"memory": True, "children": True}
        body = self.body(kind, node, allowed)
        if body is None:
            return None
        params: dict[str, Any] = {}
        if kind == "parallel":
            params["policy"] = self.scalar(body, "policy", Str(PARALLEL_POLICIES), kind, scope)
            params["synchronise"] = bool(self.scalar(body, "synchronise", Bool(), kind, scope))
        else:
            params["memory"] = self.scalar(body, "memory", Bool(), kind, scope)
        children: list[NodeSpec] = []
        kids = body.get("children")
        if kids is not None:
            if not kids.is_sequence or not kids.value:
                self.err(kids.error(f"{kind}: 'children' must be a non-empty list of nodes, got "
                                    f"{kids.type_name() if not kids.is_sequence else 'an empty list'}"))
            else:
                for child in kids.value:
                    spec = self.check_node(child, scope, stack)
                    if spec is not None:
                        children.append(spec)
        return NodeSpec(kind, name or kind, node.file, line, col, params=params, children=children)

    def check_decorator(self, kind: str, node: Node, name: str | None, scope: dict[str, Node],
                        stack: tuple[Path, ...], line: int, col: int) -> NodeSpec | None:
        allowed = {"child": True}
        if kind in ("retry", "repeat"):
            allowed = {"n": True, "child": True}
        elif kind == "timeout":
            allowed = {"seconds": True, "child": True}
        body = self.body(kind, node, allowed)
        if body is None:
            return None
        params: dict[str, Any] = {}
        if "n" in allowed:
            params["n"] = self.scalar(body, "n", Int(1, 1_000_000), kind, scope)
        if "seconds" in allowed:
            params["seconds"] = self.scalar(body, "seconds", Float(0.0, 86400.0, "s", exclusive_lo=True),
                                            kind, scope)
        children = []
        if "child" in body.value:
            if body["child"].is_sequence:
                self.err(body["child"].error(f"{kind}: 'child' is one node, not a list (wrap several in a "
                                             "sequence)"))
            else:
                spec = self.check_node(body["child"], scope, stack)
                if spec is not None:
                    children.append(spec)
        return NodeSpec(kind, name or kind, node.file, line, col, params=params, children=children)

    def check_include(self, node: Node, name: str | None, scope: dict[str, Node],
                      stack: tuple[Path, ...]) -> NodeSpec | None:
        target = self.subst(node[INCLUDE], scope)
        if target.value is MISSING:
            return None
        if not isinstance(target.value, str) or not target.value.strip():
            self.err(target.error(f"include takes a file path, got {target.type_name()}"))
            return None
        if self.stopped:
            return None
        path = Path(os.path.normpath(Path(node.file).parent / target.value))   # as the user sees it
        resolved = path.resolve()
        if self.roots and safeyaml.confine(path, self.roots) is None:
            self.err(target.error(f"include {target.value!r} resolves to {resolved}, outside the folders "
                                  f"tasks may read ({safeyaml.describe_roots(self.roots)}); allow its "
                                  "folder with --allow-dir DIR"))
            return None
        if len(stack) > MAX_INCLUDE_DEPTH:
            self.err(target.error(f"includes nested more than {MAX_INCLUDE_DEPTH} deep (the limit)"))
            return None
        self.includes += 1
        if self.includes > MAX_INCLUDES:
            self.err(target.error(f"more than {MAX_INCLUDES} include expansions in one task (the limit; "
                                  "an include used by several nodes counts once per use)"))
            self.stopped = True
            return None
        if resolved in stack:
            chain = " -> ".join(p.name for p in (*stack[stack.index(resolved):], resolved))
            self.err(target.error(f"include cycle: {chain}"))
            return None
        if not path.exists():
            self.err(target.error(f"include file not found: {target.value!r} (looked for {path})"))
            return None
        given: dict[str, Node] = {}
        with_node = node.get("with")
        if with_node is not None and with_node.value is not None:
            if not with_node.is_mapping:
                self.err(with_node.error(f"'with' must be a mapping of parameter: value, got "
                                         f"{with_node.type_name()}"))
            else:
                given = {k: self.subst(v, scope) for k, v in with_node.value.items()}
        spec, _, _ = self.check_file(path, given, target, (*stack, resolved))
        if spec is None:
            return None
        if name:
            spec.name = name
        spec.included_from = str(path)
        return spec

    def check_skill(self, skill: str, node: Node, name: str | None, scope: dict[str, Node],
                    line: int, col: int) -> NodeSpec | None:
        cls = self.skills[skill]
        raw = node[skill]
        if raw.value is None:
            raw = Node({}, raw.file, raw.line, raw.col)
        if not raw.is_mapping:
            self.err(raw.error(f"{skill} takes a mapping of parameters, got {raw.type_name()} "
                               f"{raw.plain()!r}"))
            return None
        body = self.subst(raw, scope)
        unchecked = frozenset(k for k, v in body.value.items() if _contains_missing(v))
        where = Node(None, node.file, line, col)
        values, errors = check_params(skill, getattr(cls, "PARAMETERS", {}), body, where, unchecked)
        for e in errors:
            self.err(e)
        if not errors and not unchecked and hasattr(cls, "check_combination"):
            for key, message in cls.check_combination(values):
                self.err(body.key_error(key, f"{skill}: {message}") if key in body.value
                         else where.error(f"{skill}: {message}"))
        default = cls.default_name(values) if hasattr(cls, "default_name") else skill
        return NodeSpec("skill", name or default, node.file, line, col, skill=skill, params=values)


def _check_blackboard(spec: NodeSpec, skills: dict[str, type], errors: list[UserInputError]) -> None:
    """Every key a skill reads must be written by some node of the task."""
    written = set()
    for n in spec.walk():
        if n.kind == "skill":
            written |= {n.params.get(p) for p in getattr(skills[n.skill], "WRITES", ())}
    for n in spec.walk():
        if n.kind != "skill":
            continue
        for p in getattr(skills[n.skill], "READS", ()):
            key = n.params.get(p)
            if key is not None and key not in written:
                others = sorted(k for k in written if k)
                errors.append(UserInputError(
                    f"{n.skill} reads blackboard key {key!r} (parameter {p!r}) but no node writes it"
                    + (_suggest(key, others) or (f" (written: {', '.join(others)})" if others else "")),
                    n.file, n.line, n.col))


def task_roots(path: Path | str, allow_dirs: list[str | Path] | tuple[str | Path, ...] = ()) -> list[Path]:
    """The folders a task's includes and scenes may come from: its own folder, the shipped task library
    and `allow_dirs` (`--allow-dir`); a folder that does not exist is a UserInputError."""
    roots = [Path(path).resolve().parent, safeyaml.shipped_library()]
    for d in allow_dirs:
        if not Path(d).is_dir():
            raise UserInputError(f"--allow-dir {d}: no such folder")
        roots.append(Path(d).resolve())
    return roots


def check_task(path: Path | str, params: dict[str, Any] | None = None,
               skills: dict[str, type] | None = None,
               allow_dirs: list[str | Path] | tuple[str | Path, ...] = ()) -> tuple[TaskSpec | None, list[UserInputError]]:
    """Check the task file `path`; returns (spec or None, every error).

    `params` override the task's parameters (e.g. `--param label=lemon`); `skills` defaults to
    the skills of every loaded plugin. Includes must resolve inside `task_roots(path, allow_dirs)`.
    """
    if skills is None:
        from ksyn_runtime.registry import default_registry

        skills = default_registry().skills()
    path = Path(path)
    checker = _Checker(skills, task_roots(path, allow_dirs))
    given = {k: Node.from_plain(v, f"--param {k}") for k, v in (params or {}).items()}
    root, values, doc = checker.check_file(path, given, None, (path.resolve(),))
    errors = checker.errors
    if root is not None and not errors:
        _check_blackboard(root, skills, errors)
    errors.sort(key=lambda e: (e.path != str(path), str(e.path), e.line or 0, e.col or 0))
    if errors or root is None:
        return None, errors
    name = doc["task"].value if "task" in doc.value else path.stem
    desc = doc["description"].value if "description" in doc.value else ""
    files = list(checker.files)
    patch = doc["cell"].plain() if "cell" in doc.value else {}
    return TaskSpec(name, str(path), desc, values, root, files, patch), []


def load_task(path: Path | str, params: dict[str, Any] | None = None,
              skills: dict[str, type] | None = None,
              allow_dirs: list[str | Path] | tuple[str | Path, ...] = ()) -> TaskSpec:
    """Check and return the task; raises `ValidationErrors` with every error found."""
    spec, errors = check_task(path, params, skills, allow_dirs)
    if errors:
        raise ValidationErrors(errors)
    assert spec is not None
    return spec
