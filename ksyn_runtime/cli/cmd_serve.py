"""`ksyn serve KIND [KIND ...]`: serve backends of a cell in their own process, until SIGINT or SIGTERM.

Example (three processes on one machine):

    ksyn serve perception --plugin ksyn --listen tcp/127.0.0.1:7447
    ksyn serve hand --plugin sim --connect tcp/127.0.0.1:7447
    ksyn run tasks/mount_bulb.yaml --connect tcp/127.0.0.1:7447

Prints `READY ksyn/<cell>/<kind>` on stdout for each kind once its node answers. The backend comes from the cell
file (`--cell`, default the sim cell) with `--plugin` and `--set` overrides applied; the cell's
name must match the runner's, since keys are `ksyn/<cell>/...`. On exit a hand or arm is stopped
before its node closes and the backend disconnects. A hand keeps itself safe if the runner dies: its
own watchdog holds the posture when commands stop arriving.

Backends that share one in-process world (the MuJoCo cell's hand, arm and camera) are served
together: `ksyn serve hand --cell tasks/cells/mujoco.yaml` serves the cell's `arm` and `sensor` of
the same world from the same process too, and prints a READY line for each, the asked kind first.
Several kinds may also be named at once (`ksyn serve hand arm`).

With `--security DIR` (certificates of `ksyn security init DIR`) the process presents the
certificate of its kind (`hand.pem` for `serve hand`), every endpoint is `tls/...`, and a
listening process enforces the access table of `ksyn_runtime.bus.security` (README, Security).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path
from typing import Any

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import BACKEND_KINDS, CommandSpec


def _configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("kinds", nargs="+", choices=BACKEND_KINDS, metavar="KIND",
                        help=f"which backends of the cell to serve ({', '.join(BACKEND_KINDS)}); backends sharing a "
                             "world with one of them are served too")
    parser.add_argument("--plugin", metavar="NAME",
                        help="backend name for the first KIND (default: the cell's choice)")
    parser.add_argument("--listen", action="append", metavar="EP", default=[],
                        help="zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)")
    parser.add_argument("--connect", action="append", metavar="EP", default=[],
                        help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    parser.add_argument("--cell", metavar="FILE", help="cell file (default tasks/cells/sim.yaml)")
    parser.add_argument("--set", action="append", metavar="KEY=VALUE", default=[], dest="overrides",
                        help="override the cell, e.g. --set hand.port=/dev/ttyUSB0 (repeatable)")
    parser.add_argument("--allow-dir", action="append", default=[], metavar="DIR", dest="allow_dirs",
                        help="a folder files named in the cell (a scene) may also come from; repeatable")
    from ksyn_runtime.bus.security import add_bus_arguments

    add_bus_arguments(parser)


def served_kinds(cell: Any, kinds: list[str], registry: Any) -> list[str]:
    """The kinds one `ksyn serve` process serves: `kinds` (in order, once each), then every other kind of
    the cell whose backend shares a world (`BackendSpec.world`) with one of them."""
    out = list(dict.fromkeys(kinds))
    for kind in list(out):
        plugin = cell.backends[kind].plugin
        world = registry.backend(kind, plugin).world
        if not world:
            continue
        for other in BACKEND_KINDS:
            b = cell.backends.get(other)
            if other not in out and b is not None and b.plugin == plugin and registry.backend(other, plugin).world == world:
                out.append(other)
    return out


def _run(args: argparse.Namespace) -> int:
    from ksyn_runtime.bus import acquire_session, create_backend, key, make_clock, release_session, serve
    from ksyn_runtime.bus.security import apply_bus_flags, cell_security
    from ksyn_runtime.cellconfig import load_cell
    from ksyn_runtime.registry import default_registry

    overrides = list(args.overrides)
    if args.plugin:
        overrides.insert(0, f"{args.kinds[0]}={args.plugin}")
    cell = apply_bus_flags(load_cell(args.cell, overrides), args.security, args.allow_remote)
    for d in args.allow_dirs:
        if not Path(d).is_dir():
            raise UserInputError(f"--allow-dir {d}: no such folder")
        cell.allow_dirs.append(str(Path(d).resolve()))
    if not (args.listen or args.connect or cell.zenoh["listen"] or cell.zenoh["connect"]):
        raise UserInputError("ksyn serve needs --listen EP or --connect EP (e.g. tcp/127.0.0.1:7447): "
                             "an in-process session would serve nobody")
    registry = default_registry()
    kinds = served_kinds(cell, args.kinds, registry)
    listens = bool(args.listen or cell.zenoh["listen"])
    if len(kinds) > 1 and getattr(cell, "security", None) and not listens:
        raise UserInputError(f"serving {', '.join(kinds)} from one process with --security needs --listen: a "
                             f"certificate names one role, and a connecting process is checked as that role "
                             f"by the router; listen here (the router checks the others), or serve one kind per "
                             f"process")
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    session = acquire_session(cell.zenoh, listen=args.listen or None, connect=args.connect or None,
                              security=cell_security(cell, kinds[0]))
    clock = make_clock(cell)
    served: list[tuple[str, Any, Any]] = []         # (kind, backend, node), in start order
    try:
        for kind in kinds:
            backend = create_backend(cell, kind, registry, clock)
            served.append((kind, backend, None))
            backend.connect()
            served[-1] = (kind, backend, serve(backend, kind, session, cell))
        for kind, _, _ in served:
            print(f"READY {key(cell.name, kind)}", flush=True)
        while not stop.wait(0.2):
            pass
    finally:
        for kind, backend, node in reversed(served):
            _shut(kind, backend, node)
        release_session()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


def _shut(kind: str, backend: Any, node: Any) -> None:
    """Stop a hand or arm before its node closes, close the node (its figures on stderr), disconnect."""
    if kind in ("hand", "arm"):
        try:
            backend.stop()
        except Exception as exc:
            print(f"ksyn serve: {kind} stop failed: {exc}", file=sys.stderr)
    if node is not None:
        node.close()
        s = node.stats
        print(f"ksyn serve: {kind} stopped: received {s.received}, published {s.published}, "
              f"malformed {s.malformed}, overflow {s.overflow}, errors {s.errors}", file=sys.stderr)
    backend.disconnect()


COMMANDS = [
    CommandSpec(path=("serve",), help="serve backends on the zenoh bus in their own process",
                description=__doc__, configure=_configure, run=_run),
]
