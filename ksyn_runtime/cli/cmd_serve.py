"""`ksyn serve KIND`: serve one backend of a cell in its own process, until SIGINT or SIGTERM.

Example (three processes on one machine):

    ksyn serve perception --plugin ksyn --listen tcp/127.0.0.1:7447
    ksyn serve hand --plugin sim --connect tcp/127.0.0.1:7447
    ksyn run tasks/mount_bulb.yaml --connect tcp/127.0.0.1:7447

Prints `READY ksyn/<cell>/<kind>` on stdout once the node answers. The backend comes from the cell
file (`--cell`, default the sim cell) with `--plugin` and `--set` overrides applied; the cell's
name must match the runner's, since keys are `ksyn/<cell>/...`. On exit a hand or arm is stopped
before its node closes and the backend disconnects. A hand keeps itself safe if the runner dies: its
own watchdog holds the posture when commands stop arriving.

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

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import BACKEND_KINDS, CommandSpec


def _configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("kind", choices=BACKEND_KINDS, help="which backend of the cell to serve")
    parser.add_argument("--plugin", metavar="NAME", help="backend name (default: the cell's choice for KIND)")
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


def _run(args: argparse.Namespace) -> int:
    from ksyn_runtime.bus import acquire_session, create_backend, key, make_clock, release_session, serve
    from ksyn_runtime.bus.security import apply_bus_flags, cell_security
    from ksyn_runtime.cellconfig import load_cell
    from ksyn_runtime.registry import default_registry

    overrides = list(args.overrides)
    if args.plugin:
        overrides.insert(0, f"{args.kind}={args.plugin}")
    cell = apply_bus_flags(load_cell(args.cell, overrides), args.security, args.allow_remote)
    for d in args.allow_dirs:
        if not Path(d).is_dir():
            raise UserInputError(f"--allow-dir {d}: no such folder")
        cell.allow_dirs.append(str(Path(d).resolve()))
    if not (args.listen or args.connect or cell.zenoh["listen"] or cell.zenoh["connect"]):
        raise UserInputError("ksyn serve needs --listen EP or --connect EP (e.g. tcp/127.0.0.1:7447): "
                             "an in-process session would serve nobody")
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    session = acquire_session(cell.zenoh, listen=args.listen or None, connect=args.connect or None,
                              security=cell_security(cell, args.kind))
    backend = node = None
    try:
        backend = create_backend(cell, args.kind, default_registry(), make_clock(cell))
        backend.connect()
        node = serve(backend, args.kind, session, cell)
        print(f"READY {key(cell.name, args.kind)}", flush=True)
        while not stop.wait(0.2):
            pass
    finally:
        if backend is not None and args.kind in ("hand", "arm"):
            try:
                backend.stop()
            except Exception as exc:
                print(f"ksyn serve: {args.kind} stop failed: {exc}", file=sys.stderr)
        if node is not None:
            node.close()
            s = node.stats
            print(f"ksyn serve: {args.kind} stopped: received {s.received}, published {s.published}, "
                  f"malformed {s.malformed}, overflow {s.overflow}, errors {s.errors}", file=sys.stderr)
        if backend is not None:
            backend.disconnect()
        release_session()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


COMMANDS = [
    CommandSpec(path=("serve",), help="serve one backend on the zenoh bus in its own process",
                description=__doc__, configure=_configure, run=_run),
]
