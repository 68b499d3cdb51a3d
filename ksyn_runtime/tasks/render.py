"""Text and Graphviz views of a checked task (`ksyn show`, `ksyn show --dot`)."""

from __future__ import annotations

import json
from typing import Any

from ksyn_runtime.tasks.spec import COMPOSITES, DECORATORS, NodeSpec, TaskSpec

_MAX_VALUE = 60


def _value(v: Any) -> str:
    text = json.dumps(v, default=str, separators=(",", ":")) if not isinstance(v, str) else v
    return text if len(text) <= _MAX_VALUE else text[: _MAX_VALUE - 3] + "..."


def describe(spec: NodeSpec, skills: dict[str, type] | None = None) -> str:
    """One line for a node: kind, name and its settings (skills: the parameters not at default)."""
    if spec.kind in COMPOSITES:
        if spec.kind == "parallel":
            extra = spec.params["policy"] + (", synchronise" if spec.params.get("synchronise") else "")
        else:
            extra = "memory" if spec.params["memory"] else "reactive"
        settings = f" ({extra})"
    elif spec.kind in DECORATORS:
        p = spec.params
        settings = (f" n={p['n']}" if "n" in p else "") + (f" {p['seconds']:g} s" if "seconds" in p else "")
    else:
        cls = (skills or {}).get(spec.skill)
        params = getattr(cls, "PARAMETERS", {})
        shown = [f"{k}={_value(v)}" for k, v in spec.params.items()
                 if k not in params or params[k].default != v]
        settings = " " + " ".join(shown) if shown else ""
    kind = spec.skill if spec.kind == "skill" else spec.kind
    name = "" if spec.name == kind else f" {spec.name!r}"
    origin = f"  [{spec.included_from}]" if spec.included_from else ""
    return f"{kind}{name}{settings}{origin}"


def render_text(task: TaskSpec, skills: dict[str, type] | None = None) -> str:
    """The tree as an indented outline with box-drawing branches and each node's file:line."""
    if skills is None:
        from ksyn_runtime.registry import default_registry

        skills = default_registry().skills()
    lines = [f"{task.name}: {task.description}" if task.description else task.name]
    if task.params:
        lines.append("params: " + ", ".join(f"{k}={_value(v)}" for k, v in task.params.items()))

    def walk(node: NodeSpec, prefix: str, last: bool, top: bool) -> None:
        branch = "" if top else ("└── " if last else "├── ")
        lines.append(f"{prefix}{branch}{describe(node, skills)}    ({node.file}:{node.line})")
        child_prefix = prefix if top else prefix + ("    " if last else "│   ")
        for i, c in enumerate(node.children):
            walk(c, child_prefix, i == len(node.children) - 1, False)

    walk(task.root, "", True, True)
    return "\n".join(lines)


_SHAPES = {"sequence": ("box", "→"), "selector": ("box", "?"), "parallel": ("box", "⇉")}


def render_dot(task: TaskSpec, skills: dict[str, type] | None = None) -> str:
    """The tree in Graphviz dot: composites as boxes (→ sequence, ? selector, ⇉ parallel),
    decorators as hexagons, skills as rounded boxes labelled with their name and skill."""
    out = [f"digraph {json.dumps(task.name, ensure_ascii=False)} {{", "  graph [rankdir=TB, fontname=Helvetica];",
           "  node [fontname=Helvetica, fontsize=11];"]
    ids: dict[int, str] = {}

    def walk(node: NodeSpec) -> str:
        nid = f"n{len(ids)}"
        ids[id(node)] = nid
        if node.kind in _SHAPES:
            shape, sym = _SHAPES[node.kind]
            memo = "" if node.kind == "parallel" else (" (memory)" if node.params["memory"] else " (reactive)")
            label = f"{sym} {node.name}{memo}"
            attrs = f'shape={shape}, style=filled, fillcolor="#e8eef7"'
        elif node.kind in DECORATORS:
            label = describe(node, skills).split("  [")[0]
            attrs = 'shape=hexagon, style=filled, fillcolor="#f3ecd9"'
        else:
            label = node.name if node.name == node.skill else f"{node.name}\\n[{node.skill}]"
            attrs = 'shape=box, style="rounded,filled", fillcolor="#e3f2e1"'
        out.append(f"  {nid} [label={json.dumps(label, ensure_ascii=False).replace(chr(92) * 2 + 'n', chr(92) + 'n')}, {attrs}];")
        for c in node.children:
            out.append(f"  {nid} -> {walk(c)};")
        return nid

    walk(task.root)
    out.append("}")
    return "\n".join(out)
