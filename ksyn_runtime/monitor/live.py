"""The Foxglove live view: the SDK's WebSocket server on 127.0.0.1, on the same channels as the log.

The recorder (`ksyn_runtime.recording`) creates every channel in one `LogChannels` context;
`attach_live(recorder, port)` starts Foxglove's server on that context, so the Foxglove app
connected to `ws://127.0.0.1:<port>` sees exactly the log's channels. A client that subscribes
after the once-only messages went out (static transforms, robot description, camera calibration)
gets them again, on the topic's live twin that only the servers take (`LogChannels`), so the file
still stores each once. `start_relay(session, cell, port)` does the same for `ksyn monitor
--connect`: a recorder of the bus with no file, only the live server.
"""

from __future__ import annotations

import threading
from typing import Any

from ksyn_runtime.errors import UserInputError

LIVE_HOST = "127.0.0.1"
#: Delays after which once-only messages are re-sent to a new subscriber (its subscription must be in
#: place first; the second send covers a subscription the server completes late). Harmless twice:
#: they go to the live servers only, never to the file.
RELATCH_DELAYS_S = (0.2, 1.0)


class _Relatch:
    """A `foxglove.websocket.ServerListener` that re-sends a channel's once-only messages on subscribe.

    The SDK (0.30) names no sink for a client, so the messages go to every live client of the
    channel (all of them servers only; the file is left alone, see `Recorder.relog_latched`).
    """

    def __init__(self, recorder: Any) -> None:
        self.recorder = recorder

    def on_subscribe(self, client: Any, channel: Any) -> None:
        for delay in RELATCH_DELAYS_S:
            timer = threading.Timer(delay, self.recorder.relog_latched, args=(str(channel.topic),))
            timer.daemon = True
            timer.start()


def attach_live(recorder: Any, port: int) -> Any:
    """Start Foxglove's WebSocket server on `recorder`'s channels (loopback); returns the server."""
    channels = getattr(recorder, "channels", None)
    if channels is None:
        raise UserInputError("--live needs a run log: the live view streams the log's channels")
    if not 0 <= int(port) <= 65535:
        raise UserInputError(f"--live-port {port}: expected a port 0..65535")
    try:
        from foxglove.websocket import ServerListener

        listener = type("KsynRelatch", (_Relatch, ServerListener), {})(recorder)
        return channels.start_live(port=int(port), host=LIVE_HOST, server_listener=listener)
    except (OSError, RuntimeError) as exc:
        raise UserInputError(f"--live-port {port}: cannot listen on {LIVE_HOST}:{port}: {exc}") from None


class Relay:
    """A file-less recorder of a cell's bus whose channels Foxglove's server streams."""

    def __init__(self, recorder: Any, server: Any) -> None:
        self.recorder = recorder
        self.server = server
        self.port = int(getattr(server, "port", 0))

    def close(self) -> None:
        self.recorder.close()


def start_relay(session: Any, cell: str | None, port: int) -> Relay:
    """Subscribe to `ksyn/<cell>/**` and stream it to the Foxglove app on 127.0.0.1:`port`."""
    from types import SimpleNamespace

    from ksyn_runtime.recording import Recorder

    if not cell:
        raise UserInputError("--live-port needs --cell NAME: the live view streams one cell's channels")
    recorder = Recorder(None, SimpleNamespace(name=cell, transforms=None, recording={}, backends={}))
    try:
        server = attach_live(recorder, port)
    except BaseException:
        recorder.close()
        raise
    recorder.start(session)
    return Relay(recorder, server)
