"""`ksyn monitor`: watch a running cell (or a finished log) in the browser, read-only.

    ksyn monitor --connect tcp/127.0.0.1:7447 --http 127.0.0.1:8080
    ksyn monitor --connect tcp/127.0.0.1:7447 --live-port 8765 --cell sim   # Foxglove: ws://127.0.0.1:8765
    ksyn monitor --log runs/x.mcap --http 127.0.0.1:8080           # the same page, with a time slider

The page shows the task's tree (each node with its status), the running skill's feedback, the
blackboard, the hand's joints and grip force, and the event log. It only subscribes: nothing it
does moves anything. Without `--live-port` the page is served on 127.0.0.1:8080 by default; a
non-loopback `--http` needs `--allow-remote-http`. Prints `READY <url>` on stdout, then serves
until Ctrl-C (or `--for-s S`).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path

from ksyn_runtime.cli.flags import count, number
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import CommandSpec

DEFAULT_HTTP = "127.0.0.1:8080"


def _configure(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--connect", metavar="EP", help="zenoh endpoint of the cell's bus, e.g. tcp/127.0.0.1:7447")
    src.add_argument("--log", metavar="FILE", help="a finished MCAP run log (the page gets a time slider)")
    p.add_argument("--http", metavar="HOST:PORT", help=f"serve the page here (default {DEFAULT_HTTP} "
                   "unless only --live-port is given)")
    p.add_argument("--live-port", type=count(0, 65535), metavar="PORT",
                   help="also start Foxglove's WebSocket server on 127.0.0.1:PORT (e.g. 8765; needs --cell)")
    p.add_argument("--cell", metavar="NAME", help="watch only this cell (default: any cell on the bus)")
    p.add_argument("--allow-remote-http", action="store_true",
                   help="allow a non-loopback --http address (the page is read-only but unauthenticated)")
    p.add_argument("--for-s", type=number(0, 7 * 86400, lo_open=True, unit="s"), metavar="S",
                   help="stop after S seconds, at most a week (default: until Ctrl-C)")
    p.add_argument("--json", action="store_true", help="print READY as one JSON line")
    from ksyn_runtime.bus.security import add_bus_arguments

    add_bus_arguments(p)                     # with --security it reads as the `monitor` role


def _run(args: argparse.Namespace) -> int:
    from ksyn_runtime.monitor import BusFeed, MonitorServer, MonitorState, Timeline, parse_address

    if args.log and args.live_port is not None:
        raise UserInputError("--live-port streams a running cell; open a log in the Foxglove app directly "
                             "(or replay it onto a bus and monitor that)")
    http = args.http if args.http is not None else (None if args.live_port is not None else DEFAULT_HTTP)
    address = parse_address(http, args.allow_remote_http) if http is not None else None
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    server = feed = relay = None
    session_open = False
    try:
        if args.log:
            path = Path(args.log)
            if not path.is_file():
                raise UserInputError("no such log file", str(path))
            timeline = Timeline.load(path)
            if not timeline.snaps:
                raise UserInputError("the log has no tree snapshots (ksyn/<cell>/tree) to show", str(path))
            server = MonitorServer(*address, timeline=timeline).start()
        else:
            from ksyn_runtime.bus import acquire_session
            from ksyn_runtime.bus.security import resolve

            session = acquire_session({"allow_remote_hosts": bool(args.allow_remote)}, connect=args.connect,
                                      security=resolve(args.security, None, "monitor"))
            session_open = True
            if address is not None:
                state = MonitorState("live", args.connect)
                server = MonitorServer(*address, state=state).start()
                feed = BusFeed(state, args.cell).attach(session)
            if args.live_port is not None:
                from ksyn_runtime.monitor.live import start_relay

                relay = start_relay(session, args.cell, args.live_port)
        ready = {"status": "READY", "url": server.url if server is not None else None,
                 "live": f"ws://127.0.0.1:{relay.port}" if relay is not None else None}
        print(json.dumps(ready) if args.json else
              "READY " + " ".join(x for x in (ready["url"], ready["live"]) if x), flush=True)
        stop.wait(args.for_s)
    finally:
        if feed is not None:
            feed.close()
        if relay is not None:
            relay.close()
        if server is not None:
            server.stop()
        if session_open:
            from ksyn_runtime.bus import release_session

            release_session()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print("ksyn monitor: stopped", file=sys.stderr)
    return 0


COMMANDS = [
    CommandSpec(path=("monitor",), help="watch a running cell or a finished log in the browser (read-only)",
                description=__doc__, configure=_configure, run=_run),
]
