"""``ksyn log info FILE``: summarise a run log: channels, message counts, duration, outcome.

Example::

    ksyn log info runs/20261213T181500Z_mount_bulb.mcap
    ksyn log info runs/x.mcap --json

Reads files of killed runs too: the readable prefix is summarised and the output says the file was
truncated (no outcome is known then).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import CommandSpec


def render(info: dict[str, Any]) -> str:
    """The human summary of ``ksyn_runtime.recording.summarize``'s result."""
    run = info["metadata"].get("ksyn.run", {})
    lines = [f"file:      {info['file']} ({info['bytes']} bytes)"]
    if info["truncated"]:
        cut = f" ({info['error']})" if info["error"] else ""
        lines.append(f"status:    TRUNCATED: the writer did not finish; recovered the readable prefix{cut}")
    lines.append(f"outcome:   {info['outcome']}" + (f": {info['reason']}" if info["reason"] else "")
                 + (f" [failed node: {info['failed_node']}]" if info["failed_node"] else ""))
    for k in ("task", "cell", "seed", "started_utc"):
        if k in run:
            lines.append(f"{k + ':':<10} {run[k]}")
    lines.append(f"duration:  {info['duration_s']:.3f} s, {info['messages']} messages")
    if info["attachments"]:
        lines.append("attached:  " + ", ".join(f"{a['name']} ({a['bytes']} B)" for a in info["attachments"]))
    width = max((len(c["topic"]) for c in info["channels"]), default=5)
    lines.append("channels:")
    for c in info["channels"]:
        kind = c["schema"] or c["message_encoding"]
        rate = c["count"] / info["duration_s"] if info["duration_s"] > 0 else 0.0
        lines.append(f"  {c['topic']:<{width}}  {c['count']:>7}  {rate:8.1f}/s  {kind}")
    plugins = info["metadata"].get("ksyn.plugins", {})
    if plugins:
        lines.append("plugins:   " + ", ".join(f"{k} {v}" for k, v in sorted(plugins.items())))
    return "\n".join(lines)


def _configure_info(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="an MCAP run log")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _run_info(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ksyn_runtime.recording import summarize

    path = Path(args.file)
    if not path.is_file():
        raise UserInputError("no such log file", str(path))
    info = summarize(path)
    print(json.dumps(info, indent=2) if args.json else render(info))
    return 0


COMMANDS = [
    CommandSpec(path=("log", "info"), help="summarise a run log (channels, counts, duration, outcome)",
                description=__doc__, configure=_configure_info, run=_run_info),
]
