"""``ksyn serve KIND``: serve one backend of a cell in its own process, until SIGINT or SIGTERM.

Example (three processes on one machine)::

    ksyn serve perception --plugin ksyn --listen tcp/127.0.0.1:7447
    ksyn serve hand --plugin sim --connect tcp/127.0.0.1:7447
    ksyn run tasks/mount_bulb.yaml --connect tcp/127.0.0.1:7447

Prints ``READY ksyn/<cell>/<kind>`` on stdout once the node answers. The backend comes from the cell
file (``--cell``, default the sim cell) with ``--plugin`` and ``--set`` overrides applied; the cell's
name must match the runner's, since keys are ``ksyn/<cell>/...``. On exit a hand or arm is stopped
before its node closes and the backend disconnects. A hand keeps itself safe if the runner dies: its
own watchdog holds the posture when commands stop arriving.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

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


def _run(args: argparse.Namespace) -> int:
    from ksyn_runtime.bus import acquire_session, create_backend, key, make_clock, release_session, serve
    from ksyn_runtime.cellconfig import load_cell
    from ksyn_runtime.registry import default_registry

    overrides = list(args.overrides)
    if args.plugin:
        overrides.insert(0, f"{args.kind}={args.plugin}")
    cell = load_cell(args.cell, overrides)
    if not (args.listen or args.connect or cell.zenoh["listen"] or cell.zenoh["connect"]):
        raise UserInputError("ksyn serve needs --listen EP or --connect EP (e.g. tcp/127.0.0.1:7447): "
                             "an in-process session would serve nobody")
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    session = acquire_session(cell.zenoh, listen=args.listen or None, connect=args.connect or None)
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


BENCH_DOC = """Bus costs against baselines run in the same process, as ratios.

    ksyn bench bus [--repeat N] [--json]

codec: encode + decode of a 640x480 cloud with colours vs copying its two arrays (memcpy).
query: a detect-sized query round trip on the in-process zenoh session (queryable answering from
a worker thread, as the nodes do) vs the same hand-off through a Python queue and thread.
"""


def _configure_bench(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--repeat", type=int, default=50, metavar="N", help="repetitions (default 50)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _median_s(fn, repeat: int) -> float:
    import time

    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return sorted(times)[len(times) // 2]


def _run_bench(args: argparse.Namespace) -> int:
    import json
    import queue

    import numpy as np

    from ksyn_runtime import codec
    from ksyn_runtime.bus import acquire_session, release_session
    from ksyn_runtime.bus.clients import query
    from ksyn_runtime.messages import Cloud

    if args.repeat < 3:
        raise UserInputError(f"--repeat must be >= 3, got {args.repeat}")
    rng = np.random.default_rng(0)
    cloud = Cloud(points=rng.normal(size=(307200, 3)).astype(np.float32),
                  colors=rng.integers(0, 255, (307200, 3), dtype=np.uint8), width=640, height=480)
    t_codec = _median_s(lambda: codec.decode(codec.encode(cloud)), args.repeat)
    t_copy = _median_s(lambda: (cloud.points.copy(), cloud.colors.copy()), args.repeat)

    jobs: queue.Queue = queue.Queue()

    def worker() -> None:
        while (job := jobs.get()) is not None:
            job()

    th = threading.Thread(target=worker, daemon=True)
    th.start()
    request = {"label": "bulb", "timeout_s": 1.0}

    def via_queue() -> None:
        done = threading.Event()
        jobs.put(lambda: (codec.encode(codec.decode(codec.encode(request))), done.set()))
        done.wait()

    session = acquire_session({})
    try:
        ke = "ksyn/bench/perception/detect"

        def answer(q) -> None:
            q.reply(q.key_expr, codec.encode(codec.decode(q.payload.to_bytes())))
            q.drop()

        qa = session.declare_queryable(ke, lambda q: jobs.put(lambda: answer(q)))
        query(session, ke, request, dict, 2.0).result()          # warm up
        t_query = _median_s(lambda: query(session, ke, request, dict, 2.0).result(), args.repeat)
        t_queue = _median_s(via_queue, args.repeat)
        qa.undeclare()
    finally:
        jobs.put(None)
        release_session()
    out = {"repeat": args.repeat,
           "codec_cloud_ms": t_codec * 1e3, "memcpy_cloud_ms": t_copy * 1e3, "codec_ratio": t_codec / t_copy,
           "query_rtt_us": t_query * 1e6, "queue_rtt_us": t_queue * 1e6, "query_ratio": t_query / t_queue}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"codec: 640x480 cloud encode+decode {out['codec_cloud_ms']:.2f} ms vs memcpy "
              f"{out['memcpy_cloud_ms']:.2f} ms: ratio {out['codec_ratio']:.2f}")
        print(f"query: zenoh round trip {out['query_rtt_us']:.0f} us vs queue+thread "
              f"{out['queue_rtt_us']:.0f} us: ratio {out['query_ratio']:.2f}")
    return 0


COMMANDS = [
    CommandSpec(path=("serve",), help="serve one backend on the zenoh bus in its own process",
                description=__doc__, configure=_configure, run=_run),
    CommandSpec(path=("bench", "bus"), help="codec and query round-trip costs vs in-process baselines",
                description=BENCH_DOC, configure=_configure_bench, run=_run_bench),
]
