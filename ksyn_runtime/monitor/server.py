"""The monitor's web server (Starlette on uvicorn, in a background thread) and its bus feed.

Routes: `/` the page, `/static/...` its script and style (shipped in the package, nothing is
fetched from elsewhere), `/api/state` the current state as JSON (with `?t=S` for a log), and
`/api/stream` server-sent events: the live state each time it changed, at most `PUSH_HZ` times a
second, the current state at once on connect (so a browser attaching mid-run sees it).

Read-only by construction: the feed only declares zenoh subscribers, and no route writes to the
bus. The server binds loopback unless `allow_remote` is given, and a loopback server answers only
requests whose `Host` names loopback (`allowed_hosts`): a web page elsewhere whose name an attacker
re-points at 127.0.0.1 (DNS rebinding) gets 400, not the cell's state.
"""

from __future__ import annotations

import asyncio
import ipaddress
import threading
import time
from pathlib import Path
from typing import Any

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.monitor.state import MonitorState

#: Pushes per second to each browser at most (the page must update >= 10 times a second).
PUSH_HZ = 20.0
#: Browsers watching at once.
MAX_CLIENTS = 32
STATIC = Path(__file__).with_name("static")


def parse_address(text: str, allow_remote: bool = False, flag: str = "--http") -> tuple[str, int]:
    """`HOST:PORT` (IPv6 as `[::1]:PORT`) -> `(host, port)`; a non-loopback host needs `allow_remote`."""
    host, sep, port = str(text).rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise UserInputError(f"{flag} {text!r}: expected HOST:PORT, e.g. 127.0.0.1:8080")
    loopback = host == "localhost"
    if not loopback:
        try:
            loopback = ipaddress.ip_address(host).is_loopback
        except ValueError:
            raise UserInputError(f"{flag} {text!r}: HOST must be an IP address or localhost") from None
    if not loopback and not allow_remote:
        raise UserInputError(f"{flag} {text!r}: the monitor binds loopback only (e.g. 127.0.0.1:8080); "
                             "pass --allow-remote-http to serve other hosts")
    return host, int(port)


#: `Host` names a loopback-bound page answers to (Starlette keeps IPv6 literals' brackets).
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")


def allowed_hosts(host: str) -> list[str]:
    """The `Host` header names the page bound to `host` serves: loopback names, or any for a remote bind."""
    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if not loopback:
        return ["*"]
    literal = f"[{host}]" if ":" in host else host
    return list(dict.fromkeys([*LOOPBACK_NAMES, literal]))


class BusFeed:
    """Subscribes to a cell's tree, hand state and log lines and feeds them to a `MonitorState`."""

    def __init__(self, state: MonitorState, cell: str | None = None) -> None:
        self.state = state
        self.cell = cell
        self.subs: list[Any] = []
        self.errors = 0

    def attach(self, session: Any, cell: str | None = None) -> BusFeed:
        """Declare the subscribers (only subscribers: the monitor never puts or queries)."""
        from ksyn_runtime.bus.keys import key

        cell = cell or self.cell or "*"
        for tail in ("tree", "hand/state", "log"):
            self.subs.append(session.declare_subscriber(key(cell, *tail.split("/")), self._on_sample))
        return self

    def _on_sample(self, sample: Any) -> None:
        from ksyn_runtime import codec
        from ksyn_runtime.monitor.logview import split_key

        parts = split_key(str(sample.key_expr))
        if parts is None:
            return
        try:
            value = codec.decode(sample.payload.to_bytes())
        except codec.CodecError:
            self.errors += 1
            return
        self.state.on_value(parts[1], value, time.monotonic(), parts[0])

    def wait_tick(self, tick: int, timeout_s: float = 1.0) -> bool:
        """Wait until the snapshot of `tick` (the run's last) has arrived (True if it did in time)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            snap = self.state.snapshot
            if snap is not None and snap["tick"] >= tick:
                return True
            time.sleep(0.01)
        return False

    def close(self) -> None:
        for sub in self.subs:
            try:
                sub.undeclare()
            except Exception:  # the session closed first
                pass
        self.subs.clear()


def make_app(state: MonitorState | None = None, timeline: Any = None, stopping: threading.Event | None = None,
             sent: dict[int, int] | None = None, hosts: list[str] | None = None) -> Any:
    """The Starlette app for a live `state` or a finished log's `timeline`.

    `sent` (stream id -> last version sent) lets the owner wait until every browser has the final state.
    `hosts` are the `Host` names answered (default any; `MonitorServer` passes `allowed_hosts`).
    """
    from starlette.applications import Starlette
    from starlette.middleware import Middleware
    from starlette.middleware.trustedhost import TrustedHostMiddleware
    from starlette.responses import FileResponse, JSONResponse, Response, StreamingResponse
    from starlette.routing import Mount, Route
    from starlette.staticfiles import StaticFiles

    stopping = stopping or threading.Event()
    sent = {} if sent is None else sent

    async def index(request: Any) -> Any:
        return FileResponse(STATIC / "index.html", media_type="text/html")

    async def api_state(request: Any) -> Any:
        if timeline is not None:
            try:
                t = float(request.query_params.get("t", "0"))
            except ValueError:
                return JSONResponse({"error": "t must be a number of seconds"}, status_code=400)
            return Response(timeline.state_json(t if t == t else 0.0), media_type="application/json")
        return Response(state.current()[1], media_type="application/json")

    async def api_stream(request: Any) -> Any:
        if timeline is not None:
            return JSONResponse({"error": "a log has no stream; use /api/state?t=S"}, status_code=404)
        if len(sent) >= MAX_CLIENTS:
            return JSONResponse({"error": f"at most {MAX_CLIENTS} browsers at once"}, status_code=503)

        async def events() -> Any:
            me = id(request)
            sent[me] = -1
            try:
                last, quiet = -1, 0.0
                while not stopping.is_set():
                    version, text = state.current()
                    if version != last:
                        last, quiet = version, 0.0
                        yield f"data: {text}\n\n"
                        sent[me] = version
                    elif quiet >= 5.0:
                        quiet = 0.0
                        yield ": keep-alive\n\n"
                    await asyncio.sleep(1.0 / PUSH_HZ)
                    quiet += 1.0 / PUSH_HZ
            finally:
                sent.pop(me, None)

        return StreamingResponse(events(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})

    async def favicon(request: Any) -> Any:
        return Response(status_code=204)

    return Starlette(routes=[Route("/", index), Route("/favicon.ico", favicon), Route("/api/state", api_state),
                             Route("/api/stream", api_stream),
                             Mount("/static", app=StaticFiles(directory=STATIC), name="static")],
                     middleware=[Middleware(TrustedHostMiddleware, allowed_hosts=hosts or ["*"], www_redirect=False)])


class MonitorServer:
    """uvicorn serving `make_app(...)` on `host:port` in a daemon thread; `start()` returns once it listens."""

    def __init__(self, host: str, port: int, state: MonitorState | None = None, timeline: Any = None) -> None:
        try:
            import starlette  # noqa: F401
            import uvicorn
        except ImportError as exc:
            raise UserInputError(f"the monitor page needs the [monitor] extra ({exc.name} is missing): "
                                 "pip install 'ksyn[monitor]'") from None

        self.stopping = threading.Event()
        self.state = state
        self.sent: dict[int, int] = {}
        app = make_app(state, timeline, self.stopping, self.sent, allowed_hosts(host))
        config = uvicorn.Config(app, host=host, port=port, log_level="warning", access_log=False, lifespan="off",
                                timeout_graceful_shutdown=1, ws="none")
        self.server = uvicorn.Server(config)
        self.host = host
        self.port = port
        self._thread: threading.Thread | None = None
        self._sock: Any = None

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    def start(self, timeout_s: float = 10.0) -> MonitorServer:
        """Bind, then serve in the background; `UserInputError` if the address cannot be bound."""
        import socket

        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((self.host, self.port))
            sock.listen(64)
        except OSError as exc:
            sock.close()
            raise UserInputError(f"the monitor could not listen on {self.host}:{self.port}: {exc.strerror}") from None
        self.port = int(sock.getsockname()[1])
        self._sock = sock
        self._thread = threading.Thread(target=self.server.run, kwargs={"sockets": [sock]},
                                        name="ksyn-monitor-http", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self.server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise UserInputError(f"the monitor could not start serving on {self.host}:{self.port}")
            time.sleep(0.02)
        return self

    def wait_sent(self, timeout_s: float = 1.0) -> bool:
        """Wait until every connected browser was sent the current state (True if all were in time)."""
        if self.state is None:
            return True
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            version = self.state.current()[0]
            if all(v >= version for v in list(self.sent.values())):
                return True
            time.sleep(0.01)
        return False

    def stop(self) -> None:
        self.stopping.set()
        self.server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self._sock is not None:
            self._sock.close()
