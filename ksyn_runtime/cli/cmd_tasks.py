"""`ksyn run`, `ksyn validate`, `ksyn show`, `ksyn schema`: task files from the command line.

    ksyn validate tasks/*.yaml                      # exit 0, or 2 with every error as file:line:col
    ksyn validate mount_bulb                        # a shipped task, by name
    ksyn show tasks/mount_bulb.yaml [--dot]         # the tree, as text or Graphviz
    ksyn schema > task.schema.json                  # JSON Schema for editors
    ksyn run tasks/mount_bulb.yaml --json --rate 5  # run on the simulated cell; last stdout line is JSON
    ksyn run mount_bulb                             # the shipped task of that name, from any folder
    ksyn run tasks/mount_bulb.yaml --set hand=inspire --set hand.port=/dev/ttyUSB0

Exit codes of `run`: 0 SUCCESS, 1 FAILURE, 2 bad input (task, cell, flags).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from typing import Any

from ksyn_runtime.cli.flags import count, number
from ksyn_runtime.errors import ReportedError
from ksyn_runtime.hookspecs import CommandSpec

_PARAM_HELP = "override a task parameter (value parsed as YAML), e.g. --param label=lemon"
_ALLOW_HELP = ("a folder includes and scenes may also come from (besides the task's folder and the shipped "
               "library); repeatable")
_TASK_HELP = "task file, or the name of a shipped task (e.g. mount_bulb; 'ksyn validate --help' lists them)"


def _shipped_epilog() -> str:
    """The shipped tasks, for the help of the commands that take a task name."""
    from ksyn_runtime.errors import KsynError
    from ksyn_runtime.paths import shipped_task_names

    try:
        return "shipped tasks: " + ", ".join(shipped_task_names())
    except KsynError as exc:
        return str(exc)


def parse_params(items: list[str] | None) -> dict[str, Any]:
    """`["label=lemon", "n=3"]` -> `{"label": "lemon", "n": 3}` (values parsed as YAML)."""
    from ksyn_runtime.errors import UserInputError
    from ksyn_runtime.safeyaml import load_value

    out: dict[str, Any] = {}
    for item in items or ():
        name, eq, text = item.partition("=")
        if not eq or not name.strip():
            raise UserInputError(f"--param {item[:60]!r}: expected NAME=VALUE")
        out[name.strip()] = load_value(text, f"--param {name.strip()[:60]}") if text.strip() else ""
    return out


def _print_errors(errors: list) -> None:
    for e in errors:
        print(str(e), file=sys.stderr)


def _error_json(e: Any) -> dict[str, Any]:
    return {"file": getattr(e, "path", None), "line": getattr(e, "line", None), "col": getattr(e, "col", None),
            "message": getattr(e, "message", str(e))}


def _reported(errors: list, what: str) -> ReportedError:
    """The CLI's exit-2 error for `errors` already printed: the first one, and how many there are."""
    first = str(errors[0]) if errors else what
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    return ReportedError(f"{what}: {first}{more}")


# -- validate ----------------------------------------------------------------------------------------
def _configure_validate(p: argparse.ArgumentParser) -> None:
    p.add_argument("files", nargs="+", metavar="TASK", help=_TASK_HELP)
    p.epilog = _shipped_epilog()
    p.add_argument("--param", action="append", metavar="NAME=VALUE", help=_PARAM_HELP)
    p.add_argument("--allow-dir", action="append", default=[], metavar="DIR", dest="allow_dirs", help=_ALLOW_HELP)
    p.add_argument("--cell", metavar="FILE", help="check against this cell's model (default: the shipped cells/sim.yaml)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override the cell, as for ksyn run")
    p.add_argument("--syntax-only", action="store_true",
                   help="skip the checks against the cell (synergy counts and ranges of its model)")
    p.add_argument("--json", action="store_true", help="print one JSON object of every file's result")


def _check_against_cell(spec: Any, args: argparse.Namespace, registry: Any, memo: dict) -> list:
    """The task's values against the cell it would run on (`ksyn run`'s cell, model and backends)."""
    from ksyn_runtime.errors import UserInputError
    from ksyn_runtime.tasks.runner import prepare_cell
    from ksyn_runtime.tasks.semantics import cell_limits, check_against_cell, check_backends

    skills = registry.skills()

    try:
        cfg = prepare_cell(spec, args.cell, list(args.overrides), None, None, args.allow_dirs)
        synergy = cfg.backends.get("synergy")
        key = (synergy.plugin, str(synergy.params.get("model"))) if synergy else None
        if key not in memo:
            memo[key] = cell_limits(cfg)
    except UserInputError as exc:
        return [exc]
    return check_against_cell(spec, memo[key], skills) + check_backends(cfg, registry)


def _run_validate(args: argparse.Namespace) -> int:
    from ksyn_runtime.errors import UserInputError
    from ksyn_runtime.paths import resolve_task
    from ksyn_runtime.registry import default_registry
    from ksyn_runtime.tasks.validate import check_task

    params = parse_params(args.param)
    registry = default_registry()
    skills = registry.skills()
    failed, results, all_errors = 0, [], []
    memo: dict = {}
    for f in args.files:
        try:
            path = resolve_task(f)
        except UserInputError as exc:            # neither a file nor a shipped task
            path, spec, errors = f, None, [exc]
        else:
            spec, errors = check_task(path, params, skills, allow_dirs=args.allow_dirs)
            if not errors and not args.syntax_only:
                errors = _check_against_cell(spec, args, registry, memo)
        if errors:
            failed += 1
            all_errors.extend(errors)
            _print_errors(errors)
            results.append({"file": str(path), "ok": False, "errors": [_error_json(e) for e in errors]})
        else:
            n = sum(1 for _ in spec.walk())
            results.append({"file": str(path), "ok": True, "nodes": n, "included": len(spec.files) - 1})
            if not args.json:
                print(f"{path}: ok ({n} nodes, {len(spec.files) - 1} included file(s))")
    if args.json:
        print(json.dumps({"status": "ERROR" if failed else "OK", "files": results}))
    if failed:
        summary = f"ksyn validate: {failed} of {len(args.files)} file(s) have errors"
        print(summary, file=sys.stderr)
        raise _reported(all_errors, summary)
    return 0


# -- show ----------------------------------------------------------------------------------------------
def _configure_show(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="TASK", help=_TASK_HELP)
    p.epilog = _shipped_epilog()
    p.add_argument("--dot", action="store_true", help="print Graphviz dot instead of text")
    p.add_argument("--param", action="append", metavar="NAME=VALUE", help=_PARAM_HELP)
    p.add_argument("--allow-dir", action="append", default=[], metavar="DIR", dest="allow_dirs", help=_ALLOW_HELP)
    p.add_argument("--json", action="store_true", help="print the tree as one JSON object (nodes depth first)")


def _run_show(args: argparse.Namespace) -> int:
    from ksyn_runtime.paths import resolve_task
    from ksyn_runtime.tasks.render import render_dot, render_text
    from ksyn_runtime.tasks.validate import check_task

    spec, errors = check_task(resolve_task(args.file), parse_params(args.param), allow_dirs=args.allow_dirs)
    if errors:
        _print_errors(errors)
        raise _reported(errors, f"ksyn show: {args.file} has errors")
    if args.json:
        print(json.dumps({"status": "OK", "task": spec.name, "file": args.file, "nodes": tree_json(spec)},
                         default=str))
        return 0
    print(render_dot(spec) if args.dot else render_text(spec))
    return 0


def tree_json(spec: Any) -> list[dict[str, Any]]:
    """The task's nodes depth first, each with its parent's index (-1 for the root), kind, skill and values."""
    out: list[dict[str, Any]] = []

    def visit(node: Any, parent: int) -> None:
        me = len(out)
        out.append({"name": node.name, "kind": node.kind, "skill": node.skill, "parent": parent,
                    "params": node.params, "where": node.where})
        for child in node.children:
            visit(child, me)

    visit(spec.root, -1)
    return out


# -- schema --------------------------------------------------------------------------------------------
def _configure_schema(p: argparse.ArgumentParser) -> None:
    p.add_argument("--indent", type=count(0, 16), default=2, metavar="N",
                   help="JSON indentation, 0..16 spaces (default 2; 0: one line)")


def _run_schema(args: argparse.Namespace) -> int:
    from ksyn_runtime.tasks.schema import task_schema

    print(json.dumps(task_schema(), indent=args.indent or None))
    return 0


# -- run -----------------------------------------------------------------------------------------------
def _configure_run(p: argparse.ArgumentParser) -> None:
    p.add_argument("task", metavar="TASK", help=_TASK_HELP)
    p.epilog = _shipped_epilog()
    p.add_argument("--cell", metavar="FILE", help="cell file (default: the simulated cell, cells/sim.yaml of the "
                                                  "shipped task library)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override the cell: --set hand=inspire, --set hand.port=/dev/ttyUSB0")
    p.add_argument("--param", action="append", metavar="NAME=VALUE", help=_PARAM_HELP)
    p.add_argument("--allow-dir", action="append", default=[], metavar="DIR", dest="allow_dirs", help=_ALLOW_HELP)
    p.add_argument("--connect", metavar="EP", help="zenoh endpoint of served backends, e.g. tcp/127.0.0.1:7447")
    from ksyn_runtime.bus.security import add_bus_arguments

    add_bus_arguments(p)
    p.add_argument("--log-dir", default="runs", metavar="DIR", help="where the MCAP log goes (default runs/)")
    p.add_argument("--quiet", action="store_true", help="no live progress on stderr")
    p.add_argument("--json", action="store_true", help="end stdout with one JSON line of the result")
    p.add_argument("--seed", type=count(0, 2**32 - 1), metavar="N", help="seed of the simulated backends' noise")
    p.add_argument("--rate", type=number(0, 1000, lo_open=True), metavar="R",
                   help="simulated clock speed-up, (0, 1000] (sim cells only)")
    p.add_argument("--period-ms", type=number(0, 1000, lo_open=True, unit="ms"), default=20.0, metavar="MS",
                   help="tick period, (0, 1000] ms (default 20)")
    p.add_argument("--monitor", metavar="HOST:PORT",
                   help="serve the live tree page for this run, e.g. 127.0.0.1:8080 (read-only)")
    p.add_argument("--allow-remote-http", action="store_true",
                   help="allow a non-loopback --monitor address (the page is unauthenticated)")
    p.add_argument("--live", action="store_true",
                   help="stream the log's channels to the Foxglove app (WebSocket on 127.0.0.1)")
    p.add_argument("--live-port", type=count(0, 65535), default=8765, metavar="PORT",
                   help="port of the --live WebSocket server (default 8765)")
    p.add_argument("--max-duration-s", type=number(0, 86400, lo_open=True, unit="s"), default=600.0, metavar="S",
                   help="fail a task still running after this much cell time, (0, 86400] s (default 600)")


def _run_run(args: argparse.Namespace) -> int:
    from ksyn_runtime.errors import UserInputError, ValidationErrors
    from ksyn_runtime.paths import resolve_task
    from ksyn_runtime.tasks.runner import run_task

    if not args.period_ms > 0:
        raise UserInputError(f"--period-ms must be > 0, got {args.period_ms:g}")
    if args.quiet:        # progress of model training and device notes too; warnings still show
        logging.getLogger("ksyn").setLevel(logging.WARNING)
    try:
        result = run_task(resolve_task(args.task), cell_path=args.cell, overrides=args.overrides,
                          params=parse_params(args.param), connect=args.connect, log_dir=args.log_dir,
                          seed=args.seed, rate=args.rate, period_s=args.period_ms / 1000.0,
                          max_duration_s=args.max_duration_s, progress=None if args.quiet else sys.stderr,
                          allow_dirs=args.allow_dirs, monitor=args.monitor,
                          allow_remote_http=args.allow_remote_http, live_port=args.live_port if args.live else None,
                          security=args.security, allow_remote=args.allow_remote)
    except ValidationErrors as exc:
        _print_errors(exc.errors)
        raise _reported(exc.errors, f"ksyn run: {args.task} has errors") from None
    summary = (f"{result.status} {result.task} in {result.duration_s:.2f} s ({result.ticks} ticks)"
               + (f": {result.reason}" if result.status != "SUCCESS" else "") + f"; log {result.log}")
    if args.json:
        if not args.quiet:
            print(summary, file=sys.stderr)
        print(result.to_json(), flush=True)
    else:
        print(summary)
    return result.exit_code


COMMANDS: list[CommandSpec] = [
    CommandSpec(path=("run",), help="run a task on a cell", configure=_configure_run, run=_run_run,
                description="Run a task on a cell (default: the simulated cell), log it to MCAP.\n\n"
                            "  ksyn run mount_bulb --json --rate 4        (a shipped task, by name)\n"
                            "  ksyn run tasks/mount_bulb.yaml --json --rate 4\n"
                            "  ksyn run tasks/mount_bulb.yaml --set hand=inspire --set hand.port=/dev/ttyUSB0\n\n"
                            "Exit codes: 0 SUCCESS, 1 FAILURE, 2 bad input (task, cell, flags)."),
    CommandSpec(path=("validate",), help="check task files (file:line:col errors)",
                configure=_configure_validate, run=_run_validate,
                description="Check task files without running them: syntax, skills and their parameters, includes, "
                            "and the synergy values against the model of the cell's synergy backend (the cell's "
                            "backends are built, never connected). Errors are file:line:col lines; exit 2.",
                examples=("ksyn validate tasks/*.yaml", "ksyn validate mount_bulb --cell tasks/cells/mujoco.yaml",
                          "ksyn validate my_task.yaml --syntax-only --json")),
    CommandSpec(path=("show",), help="print a task's tree (--dot for Graphviz)", configure=_configure_show,
                run=_run_show,
                description="Print the tree a task file builds, its includes expanded and parameters applied.",
                examples=("ksyn show mount_bulb", "ksyn show tasks/mount_bulb.yaml --dot | dot -Tpng -o tree.png",
                          "ksyn show squeeze_lemon --json")),
    CommandSpec(path=("schema",), help="print the JSON Schema of task files", configure=_configure_schema,
                run=_run_schema,
                description="Print the JSON Schema of task files (every skill and its parameters), for editors.",
                examples=("ksyn schema > ksyn-task.schema.json", "ksyn schema --indent 0")),
]
