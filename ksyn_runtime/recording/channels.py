"""The one place that creates a run's foxglove-sdk channels and the sinks that receive them.

A `LogChannels` owns a `foxglove.Context`: every channel the recorder logs to is created here,
bound to that context, and every sink attached to the context gets every message: the MCAP file
(`open_mcap`) and, for a live view, Foxglove's WebSocket server (`start_live`, 127.0.0.1 only).
The recorder converts each bus sample once; each sink then writes or streams the same bytes.

Crash safety (DESIGN.md §10) holds with the SDK's writer as with mcap's: chunks of `CHUNK_SIZE`
uncompressed bytes, and `MCAPWriter.flush()` (called by the recorder at least every 0.25 s) closes
the open chunk and flushes it, so a SIGKILL leaves a prefix of whole chunks with their message
indexes that the non-seeking reader (and `ksyn log recover`) reads.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import foxglove
from foxglove import channels as fc
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

CHUNK_SIZE = 64 * 1024


class LogChannels:
    """SDK channels by topic, created on first use, all in one `foxglove.Context`."""

    def __init__(self) -> None:
        self.context = foxglove.Context()
        self._channels: dict[str, Any] = {}
        self.servers: list[Any] = []

    def open_mcap(self, path: str | Path, *, chunk_size: int = CHUNK_SIZE) -> Any:
        """Attach an MCAP file sink (zstd chunks of `chunk_size`, one compression thread)."""
        opts = MCAPWriteOptions(compression=MCAPCompression.Zstd, chunk_size=chunk_size, profile="",
                                compression_threads=0)
        return foxglove.open_mcap(path, allow_overwrite=True, context=self.context, writer_options=opts)

    def start_live(self, port: int = 8765, host: str = "127.0.0.1", name: str = "ksyn",
                   server_listener: Any = None) -> Any:
        """Attach Foxglove's WebSocket server (loopback only): the app sees the same channels as the log.

        `server_listener` (a `foxglove.websocket.ServerListener`) hears subscriptions, e.g. to re-send
        the once-only messages to a client that subscribes late.
        """
        if host not in ("127.0.0.1", "localhost", "::1"):
            raise ValueError(f"the live view listens on loopback only, not {host!r}")
        server = foxglove.start_server(name=name, host=host, port=port, context=self.context,
                                       server_listener=server_listener)
        self.servers.append(server)
        return server

    def typed(self, topic: str, kind: str, metadata: dict[str, str] | None = None) -> Any:
        """The channel of a Foxglove well-known schema (`kind` e.g. "PointCloud", "FrameTransforms")."""
        ch = self._channels.get(topic)
        if ch is None:
            cls = getattr(fc, f"{kind}Channel")
            ch = self._channels[topic] = cls(topic, metadata=metadata or {}, context=self.context)
        return ch

    def json(self, topic: str, schema: dict[str, Any], metadata: dict[str, str] | None = None) -> Any:
        """A JSON channel with a JSON Schema (the schema's `title` names it)."""
        ch = self._channels.get(topic)
        if ch is None:
            ch = self._channels[topic] = foxglove.Channel(topic, schema=schema, metadata=metadata or {},
                                                          context=self.context)
        return ch

    def get(self, topic: str) -> Any:
        """The channel of `topic` if it exists (None otherwise)."""
        return self._channels.get(topic)

    def topics(self) -> list[str]:
        return sorted(self._channels)

    def close(self) -> None:
        """Close the channels and stop any live server (the MCAP writer is closed by its owner)."""
        for ch in self._channels.values():
            ch.close()
        self._channels.clear()
        for server in self.servers:
            server.stop()
        self.servers.clear()
