"""The `ksyn` command: one entry point, subcommands gathered from plugins.

Every subcommand, the core's included, is a `CommandSpec` returned by a plugin's `ksyn_commands`
hook, so a third-party plugin adds `ksyn <its-verb>` exactly as the built-ins do. Examples:

    ksyn run tasks/mount_bulb.yaml          # run a task on the simulated cell
    ksyn validate tasks/*.yaml              # check task files, file:line:col errors
    ksyn plugins                            # what is installed
    ksyn hand status --port /dev/ttyUSB0    # talk to an INSPIRE hand

User mistakes exit 2 with one line naming the file and the problem; a failed task exits 1.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence

from ksyn_runtime.errors import KsynError, ReportedError, UserInputError

DESCRIPTION = ("ksyn: grasp and manipulate objects with vision-adapted kernelized synergies.\n"
               "Task trees in YAML, backends as plugins, a zenoh bus, every run logged to MCAP.")
EPILOG = """examples:
  ksyn run mount_bulb                     run a shipped task on the simulated cell (default cell)
  ksyn run tasks/mount_bulb.yaml          the same from a task file
  ksyn run TASK --set hand=inspire --set hand.port=/dev/ttyUSB0
                                          the same task with the real INSPIRE hand
  ksyn validate tasks/*.yaml              check task files (file:line:col errors, exit 2)
  ksyn plugins                            installed backends, skills and their versions
  ksyn log info runs/<file>.mcap          what a run recorded

Exit codes: 0 success, 1 task failure or device fault, 2 bad input.
Run 'ksyn COMMAND --help' for a command's options."""

#: Help for top-level words that group several subcommands.
GROUP_HELP = {
    "train": "train a model (synergies, perception)",
    "eval": "evaluate a model (perception, segmentation)",
    "bench": "benchmarks against a baseline run in the same process",
    "model": "inspect model files",
    "log": "inspect MCAP run logs",
    "security": "certificates for an authenticated bus",
}





def build_parser(registry=None) -> argparse.ArgumentParser:
    """The argparse tree of every command the loaded plugins provide."""
    from ksyn_runtime.cli.flags import OneLineParser
    from ksyn_runtime.registry import default_registry

    registry = registry or default_registry()
    parser = OneLineParser(
        prog="ksyn", description=DESCRIPTION, epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    from ksyn_runtime import __version__
    parser.add_argument("--version", action="version", version=f"ksyn {__version__}")
    subparsers: dict[tuple[str, ...], argparse._SubParsersAction] = {
        (): parser.add_subparsers(dest="command", metavar="COMMAND")}
    parsers: dict[tuple[str, ...], argparse.ArgumentParser] = {(): parser}
    group_help = dict(GROUP_HELP)
    specs = sorted(registry.commands(), key=lambda s: s.path)
    for spec in specs:
        group_help.update(spec.group_help)
    for spec in specs:
        for depth in range(1, len(spec.path)):
            prefix = spec.path[:depth]
            if prefix not in parsers:
                sub = subparsers[prefix[:-1]].add_parser(
                    prefix[-1], help=group_help.get(" ".join(prefix), ""),
                    description=group_help.get(" ".join(prefix), ""))
                parsers[prefix] = sub
                subparsers[prefix] = sub.add_subparsers(dest="_".join(prefix) + "_command",
                                                        metavar="COMMAND", required=True)
        parent = subparsers[spec.path[:-1]]
        sub = parent.add_parser(spec.path[-1], help=spec.help,
                                description=(spec.description or spec.help).strip(),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
        spec.configure(sub)
        if spec.examples:               # after configure, which may set an epilog of its own
            examples = "examples:\n" + "\n".join(f"  {e}" for e in spec.examples)
            sub.epilog = f"{examples}\n\n{sub.epilog}" if sub.epilog else examples
        sub.set_defaults(_run=spec.run)
        parsers[spec.path] = sub
    return parser


class _StderrHandler(logging.StreamHandler):
    """A stream handler writing to whatever `sys.stderr` is now (not the one it was made with, which a
    test harness or a redirect may have closed since: that is a "Logging error" traceback)."""

    @property  # type: ignore[override]
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


def configure_logging(level: int = logging.INFO) -> None:
    """Send ksyn's log records (progress of long work, device warnings) to stderr as `ksyn: ...`."""
    logger = logging.getLogger("ksyn")
    if not any(getattr(h, "_ksyn", False) for h in logger.handlers):
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter("ksyn: %(message)s"))
        handler._ksyn = True  # type: ignore[attr-defined]
        logger.addHandler(handler)
        logger.propagate = False
    logger.setLevel(level)


def error_line(message: str, code: int) -> str:
    """The last stdout line of a command run with `--json` that ends in an error."""
    return json.dumps({"status": "ERROR", "error": message, "exit": code})


def _failed(args: argparse.Namespace | None, argv: list[str], message: str, code: int) -> int:
    wants_json = bool(getattr(args, "json", False)) if args is not None else "--json" in argv
    if wants_json:
        print(error_line(message, code), flush=True)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `ksyn` console script; returns the exit code.

    Every error leaves through here: a user mistake exits 2 with one line on stderr, a device or bus
    fault exits 1; with `--json` the last stdout line is then `{"status": "ERROR", "error", "exit"}`.
    """
    configure_logging()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = None
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        run = getattr(args, "_run", None)
        if run is None:
            parser.print_help()
            return 2
        return int(run(args) or 0)
    except ReportedError as exc:
        return _failed(args, argv, str(exc), 2)
    except UserInputError as exc:
        print(f"ksyn: error: {exc}", file=sys.stderr)
        return _failed(args, argv, str(exc), 2)
    except KsynError as exc:
        print(f"ksyn: {type(exc).__name__}: {exc}", file=sys.stderr)
        return _failed(args, argv, f"{type(exc).__name__}: {exc}", 1)
    except KeyboardInterrupt:
        print("ksyn: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
