"""The Foxglove live view: the SDK's WebSocket server on 127.0.0.1, on the same channels as the log.

The recorder (`ksyn_runtime.recording`, written with foxglove-sdk) creates every channel in one
`LogChannels` context; `attach_live(recorder, port)` starts Foxglove's server on that context, so
the Foxglove app connected to `ws://127.0.0.1:<port>` sees exactly the log's channels.
`start_relay(session, cell, port)` does the same for `ksyn monitor --connect`: a recorder of the
bus with no file, only the live server.

Both need the foxglove-sdk recorder (`LogChannels`); a build whose recorder writes with mcap alone
refuses `--live` with a one-line message instead.
"""

from __future__ import annotations

from typing import Any

from ksyn_runtime.errors import UserInputError

LIVE_HOST = "127.0.0.1"


def live_supported() -> bool:
    """Whether this build's recorder writes through foxglove-sdk channels (and so can stream them)."""
    try:
        from ksyn_runtime.recording.channels import LogChannels  # noqa: F401
    except ImportError:
        return False
    return True


def require_live() -> None:
    """`UserInputError` when `--live` cannot work in this build."""
    if not live_supported():
        raise UserInputError("--live needs the foxglove-sdk recorder (ksyn_runtime.recording.channels), which this "
                             "build does not have; use --monitor HOST:PORT for the browser page")


def attach_live(recorder: Any, port: int) -> Any:
    """Start Foxglove's WebSocket server on `recorder`'s channels (loopback); returns the server."""
    require_live()
    channels = getattr(recorder, "channels", None)
    if channels is None:
        raise UserInputError("--live needs a run log: the live view streams the log's channels")
    try:
        return channels.start_live(port=port, host=LIVE_HOST)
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
    require_live()
    from types import SimpleNamespace

    from ksyn_runtime.recording import Recorder

    if not cell:
        raise UserInputError("--live-port needs --cell NAME: the live view streams one cell's channels")
    try:
        recorder = Recorder(None, SimpleNamespace(name=cell, transforms=None, recording={}))
    except TypeError:
        raise UserInputError("--live-port with --connect needs a recorder that can run without a file "
                             "(Recorder(None, cell)); this build's cannot") from None
    server = attach_live(recorder, port)
    recorder.start(session)
    return Relay(recorder, server)
