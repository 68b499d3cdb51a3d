"""The one place that creates a run's foxglove-sdk channels and the sinks that receive them.

A `LogChannels` owns a `foxglove.Context`: every channel the recorder logs to is created here,
bound to that context, and the sinks attached to the context get its messages: the MCAP file
(`open_mcap`) and, for a live view, Foxglove's WebSocket server (`start_live`, 127.0.0.1 only).
The recorder converts each bus sample once; each sink then writes or streams the same bytes.

Latched topics (`latched=True`: static transforms, robot description, camera calibration) hold
messages written once, which a live client that subscribes late must still get. The SDK's server
has no sink id to aim a message at one sink, so such a topic has two channels with the same
topic and schema, split by `foxglove.SinkChannelFilter`s: the file's channel, which only the MCAP
sink takes, and, while a server runs, a live twin (metadata `ksyn.live: "1"`), which only the
servers take. `log` writes to both; `relog_live` re-sends to the twin only, so the file stores
each message once however many clients come late.

Crash safety (DESIGN.md §10) holds with the SDK's writer as with mcap's: chunks of `CHUNK_SIZE`
uncompressed bytes, and `MCAPWriter.flush()` (called by the recorder at least every 0.25 s) closes
the open chunk and flushes it, so a SIGKILL leaves a prefix of whole chunks with their message
indexes that the non-seeking reader (and `ksyn log recover`) reads.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import foxglove
from foxglove import channels as fc
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

CHUNK_SIZE = 64 * 1024
LIVE_KEY = "ksyn.live"          # channel metadata of a latched topic's live twin (servers only)
#: Longest wait for a live server to stop, s. The SDK's `stop()` (0.30) waits for every client's
#: handshake to end, so one client that never finishes its request would hold the run open forever.
LIVE_STOP_WAIT_S = 2.0


def stop_server(server: Any, timeout_s: float | None = None) -> bool:
    """Stop a Foxglove server, waiting `timeout_s` (default `LIVE_STOP_WAIT_S`) at most.

    Returns whether it stopped in time. If not, its port stays open until the process ends (the
    stop goes on in a daemon thread); the run ends on time either way.
    """
    wait = LIVE_STOP_WAIT_S if timeout_s is None else timeout_s
    stopper = threading.Thread(target=server.stop, name="ksyn-live-stop", daemon=True)
    stopper.start()
    stopper.join(wait)
    if stopper.is_alive():
        logging.getLogger("ksyn.live").warning(
            "the live view's server did not stop within %.1f s (a client that never finished its "
            "handshake); going on", wait)
        return False
    return True


def _file_sink_takes(channel: Any) -> bool:
    """The MCAP sink's channel filter: every channel but the live twins."""
    return channel.metadata.get(LIVE_KEY) != "1"


class _QuietTwins(logging.Filter):
    """Drop the SDK's warning about a second channel on a topic, for the twins made on purpose."""

    def __init__(self, topics: set[str]) -> None:
        super().__init__()
        self.topics = topics

    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage()
        return not (text.startswith("Channel with topic ") and "already exists" in text
                    and text[len("Channel with topic "):].split(" already exists")[0] in self.topics)


class LogChannels:
    """SDK channels by topic, created on first use, all in one `foxglove.Context`."""

    def __init__(self) -> None:
        self.context = foxglove.Context()
        self._channels: dict[str, Any] = {}
        self._make: dict[str, Callable[[dict[str, str]], Any]] = {}   # latched topic -> channel factory
        self._twins: dict[str, Any] = {}
        self._quiet = _QuietTwins(set())
        self.servers: list[Any] = []

    def open_mcap(self, path: str | Path, *, chunk_size: int = CHUNK_SIZE) -> Any:
        """Attach an MCAP file sink (zstd chunks of `chunk_size`, one compression thread)."""
        opts = MCAPWriteOptions(compression=MCAPCompression.Zstd, chunk_size=chunk_size, profile="",
                                compression_threads=0)
        return foxglove.open_mcap(path, allow_overwrite=True, context=self.context, writer_options=opts,
                                  channel_filter=_file_sink_takes)

    def start_live(self, port: int = 8765, host: str = "127.0.0.1", name: str = "ksyn",
                   server_listener: Any = None) -> Any:
        """Attach Foxglove's WebSocket server (loopback only): the app sees the same channels as the log.

        `server_listener` (a `foxglove.websocket.ServerListener`) hears subscriptions, e.g. to re-send
        the once-only messages to a client that subscribes late.
        """
        if host not in ("127.0.0.1", "localhost", "::1"):
            raise ValueError(f"the live view listens on loopback only, not {host!r}")
        server = foxglove.start_server(name=name, host=host, port=port, context=self.context,
                                       server_listener=server_listener, channel_filter=self._server_takes)
        self.servers.append(server)
        for topic in list(self._make):
            self._twin(topic)
        return server

    def _server_takes(self, channel: Any) -> bool:
        """A server's channel filter: every channel but the file's channel of a latched topic."""
        return channel.topic not in self._make or channel.metadata.get(LIVE_KEY) == "1"

    def _add(self, topic: str, make: Callable[[dict[str, str]], Any], metadata: dict[str, str] | None,
             latched: bool) -> Any:
        if latched:
            self._make[topic] = make            # before the channel exists: the filters read it
        ch = self._channels[topic] = make(dict(metadata or {}))
        if latched and self.servers:
            self._twin(topic)
        return ch

    def _twin(self, topic: str) -> None:
        if topic in self._twins:
            return
        if not self._quiet.topics:
            logging.getLogger("foxglove.context").addFilter(self._quiet)
        self._quiet.topics.add(topic)
        meta = dict(self._channels[topic].metadata())
        self._twins[topic] = self._make[topic]({**meta, LIVE_KEY: "1"})

    def typed(self, topic: str, kind: str, metadata: dict[str, str] | None = None, latched: bool = False) -> Any:
        """The channel of a Foxglove well-known schema (`kind` e.g. "PointCloud", "FrameTransforms")."""
        ch = self._channels.get(topic)
        if ch is None:
            cls = getattr(fc, f"{kind}Channel")
            ch = self._add(topic, lambda meta: cls(topic, metadata=meta, context=self.context), metadata, latched)
        return ch

    def json(self, topic: str, schema: dict[str, Any], metadata: dict[str, str] | None = None,
             latched: bool = False) -> Any:
        """A JSON channel with a JSON Schema (the schema's `title` names it)."""
        ch = self._channels.get(topic)
        if ch is None:
            ch = self._add(topic, lambda meta: foxglove.Channel(topic, schema=schema, metadata=meta,
                                                                context=self.context), metadata, latched)
        return ch

    def log(self, ch: Any, msg: Any, log_time: int) -> None:
        """Log `msg` on `ch` (to every sink: a latched topic's file channel and its live twin)."""
        ch.log(msg, log_time=log_time)
        twin = self._twins.get(ch.topic()) if self._twins else None
        if twin is not None:
            twin.log(msg, log_time=log_time)

    def relog_live(self, topic: str, msgs: list[Any], log_time: int) -> int:
        """Send a latched topic's messages again to the live servers only (not to the file)."""
        twin = self._twins.get(topic)
        if twin is None:
            return 0
        for msg in msgs:
            twin.log(msg, log_time=log_time)
        return len(msgs)

    def get(self, topic: str) -> Any:
        """The channel of `topic` if it exists (None otherwise)."""
        return self._channels.get(topic)

    def topics(self) -> list[str]:
        return sorted(self._channels)

    def close(self) -> None:
        """Close the channels and stop any live server (the MCAP writer is closed by its owner)."""
        for server in self.servers:
            stop_server(server)
        self.servers.clear()
        for ch in [*self._channels.values(), *self._twins.values()]:
            ch.close()
        self._channels.clear()
        self._twins.clear()
        self._make.clear()
        if self._quiet.topics:
            logging.getLogger("foxglove.context").removeFilter(self._quiet)
