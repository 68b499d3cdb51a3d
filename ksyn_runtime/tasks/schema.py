"""The JSON Schema of task files (`ksyn schema`), generated from the installed skills.

For editors (e.g. the YAML language server: `# yaml-language-server: $schema=task.schema.json`):
completion of node kinds and skill parameters, with their help, ranges and defaults. `ksyn
validate` does not use it: its own checks give file:line:col messages and check includes and
blackboard keys, which a schema cannot.
"""

from __future__ import annotations

from typing import Any

from ksyn_runtime.tasks.spec import PARALLEL_POLICIES

#: A `${name}` reference, accepted wherever a value is.
REF = {"type": "string", "pattern": r"^\$\{[A-Za-z_][A-Za-z0-9_]*\}$"}


def _or_ref(schema: dict[str, Any]) -> dict[str, Any]:
    return {"anyOf": [schema, REF]}


def _allow_refs(schema: dict[str, Any]) -> dict[str, Any]:
    """`schema` with a `${name}` reference accepted at every level (a list item, a field)."""
    s = dict(schema)
    if "items" in s:
        s["items"] = _allow_refs(s["items"])
    if "properties" in s:
        s["properties"] = {k: _allow_refs(v) for k, v in s["properties"].items()}
    if "anyOf" in s:
        s["anyOf"] = [_allow_refs(o) for o in s["anyOf"]]
    return _or_ref(s)


def _kind(kind: str, body: dict[str, Any], extra: dict[str, Any] | None = None) -> dict[str, Any]:
    props: dict[str, Any] = {kind: body, "name": {"type": "string", "description": "node name"}}
    props.update(extra or {})
    return {"type": "object", "properties": props, "required": [kind], "additionalProperties": False}


def _body(props: dict[str, Any], required: list[str], description: str, named: bool = True) -> dict[str, Any]:
    """A node's mapping; composites and decorators may carry their `name` inside it too."""
    if named:
        props = {**props, "name": {"type": "string", "description": "node name"}}
    return {"type": "object", "description": description, "properties": props, "required": required,
            "additionalProperties": False}


def task_schema(skills: dict[str, type] | None = None) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a task file for `skills` (default: every plugin's)."""
    if skills is None:
        from ksyn_runtime.registry import default_registry

        skills = default_registry().skills()
    node = {"$ref": "#/$defs/node"}
    children = {"type": "array", "items": node, "minItems": 1}
    memory = _or_ref({"type": "boolean", "description": "true: resume the running child (memory); "
                                                        "false: re-tick from the first child (reactive)"})
    defs: dict[str, Any] = {
        "sequence": _kind("sequence", _body({"memory": memory, "children": children}, ["memory", "children"],
                                            "run children in order until one fails")),
        "selector": _kind("selector", _body({"memory": memory, "children": children}, ["memory", "children"],
                                            "try children in order until one succeeds")),
        "parallel": _kind("parallel", _body(
            {"policy": _or_ref({"enum": list(PARALLEL_POLICIES)}),
             "synchronise": _or_ref({"type": "boolean"}), "children": children},
            ["policy", "children"], "tick every child each tick")),
        "retry": _kind("retry", _body({"n": _or_ref({"type": "integer", "minimum": 1}), "child": node},
                                      ["n", "child"], "at most n attempts")),
        "repeat": _kind("repeat", _body({"n": _or_ref({"type": "integer", "minimum": 1}), "child": node},
                                        ["n", "child"], "succeed after n successes in a row")),
        "timeout": _kind("timeout", _body(
            {"seconds": _or_ref({"type": "number", "exclusiveMinimum": 0}), "child": node},
            ["seconds", "child"], "fail the child after this many seconds of the cell clock")),
        "include": _kind("include", {"type": "string", "description": "subtree file, relative to this file"},
                         {"with": {"type": "object", "description": "the subtree's parameters"}}),
    }
    for deco, what in (("inverter", "swap success and failure"), ("force_success", "failure becomes success"),
                       ("force_failure", "success becomes failure")):
        defs[deco] = _kind(deco, _body({"child": node}, ["child"], what))
    for name, cls in sorted(skills.items()):
        params = getattr(cls, "PARAMETERS", {})
        body = _body({p: _allow_refs(param.schema()) for p, param in params.items()},
                     [p for p, param in params.items() if param.required],
                     getattr(cls, "SUMMARY", "") or (cls.__doc__ or "").strip().split("\n")[0], named=False)
        body["type"] = ["object", "null"]
        defs[f"skill_{name}"] = _kind(name, body)
    defs["node"] = {"oneOf": [{"$ref": f"#/$defs/{k}"} for k in defs]}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "ksyn task",
        "type": "object",
        "properties": {
            "task": {"type": "string"},
            "description": {"type": "string"},
            "params": {"type": "object", "description": "name: default, or name: {default:, help:}"},
            "cell": {"type": "object", "description": "cell settings this task needs, per backend kind",
                     "additionalProperties": {"type": "object"}},
            "root": node,
        },
        "required": ["root"],
        "additionalProperties": False,
        "$defs": defs,
    }
