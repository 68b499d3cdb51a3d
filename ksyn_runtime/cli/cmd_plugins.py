"""`ksyn plugins`: what is installed: every backend, hand and skill with its plugin, version and origin.

Example:

    ksyn plugins            # a table
    ksyn plugins --json     # {"backends": [...], "hands": [...], "skills": [...], "plugins": [...]}

A plugin that failed to import, or whose hook raised, is listed by name with its error; the others
are listed as usual. The exit code is 0 either way (the listing itself worked).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from ksyn_runtime.errors import PluginError
from ksyn_runtime.hookspecs import CommandSpec


def collect(registry: Any) -> dict[str, Any]:
    """The listing as plain data (what `--json` prints)."""
    problems: list[str] = []
    try:
        backends = registry.backends()
    except PluginError as exc:
        backends = {}
        problems.append(str(exc))
    try:
        skill_plugins = registry.skill_plugins()
        skills = registry.skills()
    except PluginError as exc:
        skill_plugins, skills = {}, {}
        problems.append(str(exc))
    try:
        hand_plugins = registry.hand_plugins()
        hands = registry.hands()
    except PluginError as exc:
        hand_plugins, hands = {}, {}
        problems.append(str(exc))
    info = {p.name: p for p in registry.plugins}

    def origin(plugin: str) -> dict[str, str]:
        p = info.get(plugin)
        return {"plugin": plugin, "version": p.version if p else "?", "origin": p.origin if p else "?"}

    out_backends = []
    for (kind, name), (spec, plugin) in sorted(backends.items()):
        target = getattr(spec.factory, "target", None) or getattr(spec.factory, "__qualname__", repr(spec.factory))
        out_backends.append({"kind": kind, "name": name, **origin(plugin), "description": spec.description,
                             "factory": str(target)})
    out_hands = [{"kind": "hand spec", "name": name, **origin(hand_plugins.get(name, "?")),
                  "joints": list(spec.joint_names), "description": spec.description}
                 for name, spec in sorted(hands.items())]
    out_skills = []
    for name, cls in sorted(skills.items()):
        out_skills.append({"kind": "skill", "name": name, **origin(skill_plugins.get(name, "?")),
                           "class": f"{cls.__module__}.{cls.__qualname__}"})
    plugins = [{"name": p.name, "module": p.module, "version": p.version, "origin": p.origin, "error": p.error}
               for p in registry.plugins]
    return {"backends": out_backends, "hands": out_hands, "skills": out_skills, "plugins": plugins,
            "problems": problems}


def render(listing: dict[str, Any]) -> str:
    """The human table: backends and skills, then plugins (failed ones with their error)."""
    rows = [("KIND", "NAME", "PLUGIN", "VERSION", "ORIGIN", "DESCRIPTION")]
    rows += [(b["kind"], b["name"], b["plugin"], b["version"], b["origin"], b["description"])
             for b in listing["backends"]]
    rows += [(h["kind"], h["name"], h["plugin"], h["version"], h["origin"],
              f"{len(h['joints'])} joints: {', '.join(h['joints'])}") for h in listing.get("hands", ())]
    rows += [("skill", s["name"], s["plugin"], s["version"], s["origin"], s["class"]) for s in listing["skills"]]
    widths = [max(len(str(r[i])) for r in rows) for i in range(5)]
    lines = ["  ".join(str(c).ljust(w) for c, w in zip(r[:5], widths, strict=True)) + "  " + str(r[5])
             for r in rows]
    lines.append("")
    lines.append("plugins:")
    for p in listing["plugins"]:
        status = f"FAILED: {p['error']}" if p["error"] else "ok"
        lines.append(f"  {p['name']:<12} {p['version']:<8} {p['origin']:<24} {p['module']}  {status}")
    for problem in listing["problems"]:
        lines.append(f"problem: {problem}")
    return "\n".join(line.rstrip() for line in lines)


def _configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")


def _run(args: argparse.Namespace) -> int:
    from ksyn_runtime.registry import default_registry

    listing = collect(default_registry())
    print(json.dumps(listing, indent=2) if args.json else render(listing))
    return 0


COMMANDS = [
    CommandSpec(path=("plugins",), help="list backends, hand specs and skills with their plugin, version and origin",
                description=__doc__, configure=_configure, run=_run),
]
