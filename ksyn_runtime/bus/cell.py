"""`open_cell`: create the cell's backends, serve them on the process's session, hand out clients.

Which backends run where, with `connect=EP` (`ksyn run TASK --connect tcp/127.0.0.1:7447`):

* a kind marked `remote: true` in the cell must be served by another process (`ksyn serve KIND`):
  `open_cell` waits up to `zenoh.query_timeout_s` for its liveliness token and fails with a
  `BusError` naming the kind if none appears;
* any other kind is used remotely if a live server for it is seen within about a second of
  connecting, and created in this process otherwise (a server started later is not used: start
  servers first, or mark their kinds `remote: true` / `--set hand.remote=true`).

Without `connect` every backend is created here, on an in-process session with no sockets.
On exit (normal or not) the hand is stopped first, then the arm; nodes are closed, backends
disconnected in reverse order, and the recorder finalises the MCAP file with the outcome.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ksyn_runtime.bus import clients, wire
from ksyn_runtime.bus.keys import commander_key, key
from ksyn_runtime.bus.nodes import Node, serve
from ksyn_runtime.bus.security import cell_security
from ksyn_runtime.bus.session import acquire_session, release_session
from ksyn_runtime.cellconfig import CellConfig, load_cell
from ksyn_runtime.clock import Clock, SimClock, WallClock
from ksyn_runtime.errors import BusError, UserInputError
from ksyn_runtime.hookspecs import BACKEND_KINDS

log = logging.getLogger("ksyn.bus")

#: Order backends are connected in; they are made safe in the reverse order, hand first of all.
#: Models first (the default ones may be trained on first use), then the devices: a camera that
#: already streams, or a hand loop that already runs, would only compete with that training.
CONNECT_ORDER = ("perception", "synergy", "sensor", "arm", "hand")
PROBE_S = 1.0


def make_clock(cell: CellConfig) -> Clock:
    """The cell's clock: `SimClock(rate)` for `clock: {type: sim}`, else wall time."""
    if cell.clock.get("type") == "sim":
        return SimClock(rate=cell.clock.get("rate", 1.0))
    return WallClock()


class Cell:
    """An open cell: clients per kind, the clock, tree publishing and the run's outcome."""

    def __init__(self, config: CellConfig, session: Any, clock: Clock) -> None:
        self.config = config
        self.name = config.name
        self.session = session
        self.clock = clock
        timeout = config.zenoh.get("query_timeout_s", 10.0)
        self.sensor = clients.SensorClient(session, self.name, timeout)
        self.perception = clients.PerceptionClient(session, self.name, timeout)
        self.synergy = clients.SynergyClient(session, self.name, timeout)
        self.hand = clients.HandClient(session, self.name, timeout)
        self.arm = clients.ArmClient(session, self.name, timeout)
        self.local: dict[str, Any] = {}          # kind -> backend created in this process
        self.nodes: dict[str, Node] = {}
        self.remote: list[str] = []              # kinds served by other processes
        self.recorder: Any = None
        self.outcome: dict[str, str] = {"status": "UNKNOWN", "reason": "", "failed_node": ""}
        self.watch: BusWatch | None = None
        self.commander: Any = None               # the runner's liveliness token, on a shared bus
        self._tree_pub = session.declare_publisher(key(self.name, "tree"))
        self._log_pub = session.declare_publisher(key(self.name, "log"))

    def publish_tree(self, snapshot: dict[str, Any]) -> None:
        """Publish one tree snapshot on `ksyn/<cell>/tree` (the runner calls it each tick)."""
        wire.put(self._tree_pub, snapshot, "TreeSnapshot")

    def log(self, level: str, message: str, node: str = "runner") -> None:
        """A line on `ksyn/<cell>/log` (recorded with the run)."""
        wire.put(self._log_pub, {"stamp_s": time.time(), "level": level, "node": node,
                                        "message": message}, "LogLine")

    def set_outcome(self, status: str, reason: str = "", failed_node: str = "") -> None:
        """The run's result, written into the MCAP metadata at close."""
        self.outcome = {"status": str(status), "reason": str(reason or ""), "failed_node": str(failed_node or "")}

    def bus_fault(self) -> str | None:
        """Why the run cannot go on (a served backend vanished, the router link is gone), else None."""
        return self.watch.fault() if self.watch is not None else None

    def _close_clients(self) -> None:
        if self.watch is not None:
            self.watch.close()
        if self.commander is not None:           # last: the hand and arm were stopped already
            with contextlib.suppress(Exception):
                self.commander.undeclare()
        for c in (self.sensor, self.perception, self.synergy, self.hand, self.arm):
            c.close()
        for pub in (self._tree_pub, self._log_pub):
            with contextlib.suppress(Exception):
                pub.undeclare()


class BusWatch:
    """Watches the liveliness tokens of the served backends and the client's link to its router.

    A token's DELETE (its process died or left) or no router any more (router restarted, link cut:
    zenoh drops a silent link after its lease, set to `LEASE_MS` by `session.config_dict`) makes
    `fault()` return the reason, and it stays so: a backend that comes back mid-run does not
    resume a run that already lost it.
    """

    #: How often `fault()` asks zenoh for the router (wall seconds).
    ROUTER_CHECK_S = 0.1

    def __init__(self, session: Any, cell: str, kinds: list[str], router: bool = True) -> None:
        import zenoh

        self.session = session
        self.cell = cell
        self.kinds = set(kinds)
        self._fault: str | None = None
        self._vanished: str | None = None      # from the zenoh callback; fault() words it
        self._router = router
        self._next_check = 0.0
        self._delete = zenoh.SampleKind.DELETE
        # history: the tokens already there are announced first, so zenoh reports their loss too
        self._sub = session.liveliness().declare_subscriber(key(cell, "*", "alive"), self._on_token, history=True)

    def _on_token(self, sample: Any) -> None:
        if sample.kind != self._delete or self._vanished is not None:
            return
        parts = str(sample.key_expr).split("/")
        if len(parts) >= 4 and parts[2] in self.kinds:
            self._vanished = parts[2]

    def _link_lost(self) -> str:
        return (f"lost the link to the zenoh router (router gone, restarted or link cut); served backends "
                f"{', '.join(sorted(self.kinds))} unreachable")

    def _routers(self) -> list[Any] | None:
        try:
            return list(self.session.info.routers_zid())
        except Exception:  # the session itself is gone
            return None

    def fault(self) -> str | None:
        """The first fault seen, or None."""
        if self._fault is None and self._vanished is not None:
            why = f"{self._vanished} backend {key(self.cell, self._vanished)} vanished"
            if self._router and not self._routers():
                if len(self.kinds) > 1:          # every token goes with the router: name the link, not one
                    why = self._link_lost()
                else:
                    why += " (and the link to the zenoh router with it: router gone, restarted or link cut)"
            self._fault = why
        if self._fault is None and self._router:
            now = time.monotonic()
            if now >= self._next_check:
                self._next_check = now + self.ROUTER_CHECK_S
                if not self._routers():
                    self._fault = self._link_lost()
        return self._fault

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._sub.undeclare()


def declare_commander(session: Any, cell: str) -> Any:
    """Declare the liveliness token of the process commanding `cell` (`ksyn/<cell>/runner/alive`).

    Served hand and arm nodes stop their device the moment it goes (the process died, its link
    broke), milliseconds after the kill instead of a watchdog period later. Keep the token while
    commanding; undeclare it after the last stop.
    """
    return session.liveliness().declare_token(commander_key(cell))


def live_kinds(session: Any, cell: str, timeout_s: float = 0.5) -> set[str]:
    """Kinds with a live server for `cell` on the bus (liveliness tokens `ksyn/<cell>/*/alive`)."""
    found = set()
    try:
        replies = session.liveliness().get(key(cell, "*", "alive"), timeout=timeout_s)
        for reply in replies:
            if reply.ok is not None:
                parts = str(reply.ok.key_expr).split("/")
                if len(parts) >= 4:
                    found.add(parts[2])
    except Exception as exc:
        raise BusError(f"liveliness query on {key(cell, '*', 'alive')} failed: {exc}") from exc
    return found


def served_cells(session: Any, timeout_s: float = 0.3) -> set[str]:
    """Names of the cells with a live server on the bus (liveliness tokens `ksyn/*/*/alive`)."""
    try:
        replies = session.liveliness().get(key("*", "*", "alive"), timeout=timeout_s)
        return {str(r.ok.key_expr).split("/")[1] for r in replies if r.ok is not None}
    except Exception:  # noqa: BLE001 - only a hint for a warning: no answer is no hint
        return set()


def _nothing_served(session: Any, cell: str, connect: Any) -> str:
    """The warning for a `--connect` run that found no server of its cell: every backend runs here."""
    others = sorted(served_cells(session) - {cell})
    why = (f"the servers there are for cell {', '.join(repr(c) for c in others)} (serve with the same cell "
           "file, or run with theirs)") if others else "no server answered there"
    return (f"connected to {connect}, but no process there serves cell {cell!r}: {why}; "
            "every backend runs in this process")


def _find_remote(session: Any, cell: CellConfig, kinds: tuple[str, ...] | None = None) -> list[str]:
    required = {k for k, b in cell.backends.items() if b.remote and (kinds is None or k in kinds)}
    deadline_required = time.monotonic() + cell.zenoh.get("query_timeout_s", 10.0)
    deadline_probe = time.monotonic() + PROBE_S
    seen: set[str] = set()
    while True:
        seen |= live_kinds(session, cell.name, timeout_s=0.3)
        now = time.monotonic()
        if required <= seen and now >= deadline_probe:
            break
        if now >= deadline_required:
            missing = sorted(required - seen)
            raise BusError(f"cell {cell.name!r}: no live server for {', '.join(missing)} on the bus "
                           f"(marked remote: true; start it with 'ksyn serve {missing[0]} --plugin "
                           f"{cell.backends[missing[0]].plugin} --listen/--connect ...')")
        time.sleep(0.1)
    return [k for k in BACKEND_KINDS if k in seen and (kinds is None or k in kinds)]


def create_backend(cell: CellConfig, kind: str, registry: Any, clock: Clock) -> Any:
    """Build (not connect) the backend the cell names for `kind`.

    A factory that refuses its parameters with a plain `ValueError` or `TypeError` (`int('abc')` of a
    `--set sensor.width=abc`) is given a user's setting it cannot use: that is a `UserInputError`
    naming the backend, found by `ksyn validate` and reported with exit 2, not a failed cell.
    """
    b = cell.backends[kind]
    try:
        return registry.create(kind, b.plugin, clock=clock, cell=cell.to_dict(), **b.params)
    except UserInputError:
        raise
    except (ValueError, TypeError) as exc:
        raise UserInputError(f"{kind} {b.plugin}: bad setting in {kind}.params ({exc})") from None


@contextlib.contextmanager
def open_cell(cell_cfg: CellConfig | str | Path | None = None, connect: str | list[str] | None = None,
              log_path: str | Path | None = None, attachments: dict[str, bytes] | None = None,
              metadata: dict[str, Any] | None = None, registry: Any = None, clock: Clock | None = None,
              listen: str | list[str] | None = None, kinds: tuple[str, ...] | None = None,
              role: str = "runner") -> Iterator[Cell]:
    """Open the cell: backends, nodes, clients and (with `log_path`) the MCAP recorder.

    `kinds` limits the backends used to those kinds (None: all); e.g. `ksyn teach` opens only the
    hand, so neither the camera nor a model is started for it.

    `cell_cfg` is a loaded `CellConfig` or a path (None: the default sim cell). `attachments`
    (name -> bytes, e.g. the task YAML) and `metadata` (name -> str-able values, e.g. the seed) go
    into the log; the cell YAML is attached as `cell.yaml` automatically. With the cell's
    `security` set, the session uses the certificate of `role` (see `ksyn_runtime.bus.security`).
    With `connect`, the served backends' liveliness tokens and the link to the router are watched
    (`Cell.bus_fault`), so a run ends promptly when one of them goes.
    """
    cell = cell_cfg if isinstance(cell_cfg, CellConfig) else load_cell(cell_cfg)
    if registry is None:
        from ksyn_runtime.registry import default_registry

        registry = default_registry()
    clock = clock or make_clock(cell)
    session = acquire_session(cell.zenoh, listen=listen, connect=connect, security=cell_security(cell, role))
    handle: Cell | None = None
    try:
        handle = Cell(cell, session, clock)
        if log_path is not None:
            from ksyn_runtime.recording import Recorder

            files = {"cell.yaml": cell.text.encode()} if cell.text else {}
            files.update(attachments or {})
            handle.recorder = Recorder(log_path, cell, attachments=files, registry=registry,
                                       metadata=_run_metadata(cell, registry, metadata, connect))
            handle.recorder.start(session)
        handle.remote = _find_remote(session, cell, kinds) if connect else []
        if connect and not handle.remote:
            log.warning("%s", _nothing_served(session, cell.name, connect))
        if handle.remote:
            handle.watch = BusWatch(session, cell.name, handle.remote,
                                    router=not (listen or cell.zenoh.get("listen")))
        for kind in CONNECT_ORDER:
            if kind in handle.remote or (kinds is not None and kind not in kinds):
                continue
            backend = create_backend(cell, kind, registry, clock)
            try:
                backend.connect()
            except BaseException:
                with contextlib.suppress(Exception):      # disconnect is idempotent: release what it took
                    backend.disconnect()
                raise
            handle.local[kind] = backend
        for kind in CONNECT_ORDER:         # serve once all are connected: a slow connect records nothing
            if kind in handle.local:
                handle.nodes[kind] = serve(handle.local[kind], kind, session, cell)
        if connect or listen or cell.zenoh.get("listen"):
            handle.commander = declare_commander(session, cell.name)
        if connect:
            where = (f"served by other processes: {', '.join(handle.remote) or 'none'}; "
                     f"in this process: {', '.join(k for k in BACKEND_KINDS if k in handle.local) or 'none'}")
            log.info("cell %s: %s", cell.name, where)
            handle.log("info", f"backends {where}", node="open_cell")
        yield handle
    finally:
        if handle is not None:
            _shutdown(handle)
        release_session()


def _run_metadata(cell: CellConfig, registry: Any, extra: dict[str, Any] | None,
                  connect: Any) -> dict[str, dict[str, str]]:
    plugins = {p.name: f"{p.version} ({p.origin})" + (f" FAILED: {p.error}" if p.error else "")
               for p in getattr(registry, "plugins", [])}
    backends = {k: b.plugin for k, b in cell.backends.items()}
    run = {"cell": cell.name, "cell_path": cell.path, "overrides": " ".join(cell.overrides),
           "connect": str(connect or ""), "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    try:
        from ksyn_runtime import __version__

        run["ksyn_version"] = __version__
    except ImportError:
        pass
    run.update({str(k): str(v) for k, v in (extra or {}).items()})
    return {"ksyn.run": run, "ksyn.plugins": plugins, "ksyn.backends": backends}


def _shutdown(handle: Cell) -> None:
    """Make everything safe: hand stop first, then arm; close nodes; disconnect; finalise the log."""
    for client in (handle.hand, handle.arm):
        with contextlib.suppress(Exception):
            client.stop()
    for kind in ("hand", "arm"):
        backend = handle.local.get(kind)
        if backend is not None:
            try:
                backend.stop()
            except Exception as exc:
                log.error("%s stop failed on close: %s", kind, exc)
    for kind in reversed(CONNECT_ORDER):
        node = handle.nodes.pop(kind, None)
        if node is not None:
            node.close()
    for kind in ("hand", "arm", *[k for k in reversed(CONNECT_ORDER) if k not in ("hand", "arm")]):
        backend = handle.local.pop(kind, None)
        if backend is not None:
            try:
                backend.disconnect()
            except Exception as exc:
                log.error("%s disconnect failed: %s", kind, exc)
    if handle.recorder is not None:
        try:
            handle.recorder.close(outcome=handle.outcome)
        except Exception as exc:
            log.error("recorder close failed: %s", exc)
    handle._close_clients()
