"""Reading run logs, complete or cut short by a crash.

A killed writer leaves no summary section, so the seeking reader finds nothing; this module walks
the file with mcap's non-seeking ``StreamReader`` and stops cleanly at the cut, keeping the prefix
(DESIGN.md §10). ``summarize`` is what ``ksyn log info`` prints; ``iter_messages`` and
``iter_samples`` are for tests and tools that need the recorded values (e.g. the synergy trajectory
or the hand's grip force of a run).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.decoder import DecoderFactory

from ksyn_runtime import codec
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.recording.writer import RAW_ENCODING


@dataclass
class Message:
    topic: str
    log_time_ns: int
    data: bytes
    message_encoding: str
    schema_name: str


@dataclass
class _Scan:
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)
    schemas: dict[int, str] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: list[dict[str, Any]] = field(default_factory=list)
    complete: bool = False
    error: str = ""


def _records(path: Path, scan: _Scan) -> Iterator[Any]:
    """Every record of ``path`` in file order; a cut file ends the iteration and sets ``scan.error``."""
    from mcap import records as r
    from mcap.exceptions import McapError
    from mcap.stream_reader import StreamReader

    try:
        f = open(path, "rb")  # noqa: SIM115 - closed in finally
    except OSError as exc:
        raise UserInputError(f"cannot open log: {exc.strerror}", str(path)) from None
    try:
        reader = StreamReader(f, skip_magic=False, emit_chunks=False)
        try:
            for rec in reader.records:
                if isinstance(rec, r.Schema):
                    scan.schemas[rec.id] = rec.name
                elif isinstance(rec, r.Channel):
                    scan.channels[rec.id] = {"topic": rec.topic, "message_encoding": rec.message_encoding,
                                             "schema": scan.schemas.get(rec.schema_id, "")}
                elif isinstance(rec, r.Metadata):
                    scan.metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, r.Attachment):
                    scan.attachments.append({"name": rec.name, "media_type": rec.media_type, "bytes": len(rec.data),
                                             "data": rec.data})
                elif isinstance(rec, r.Footer):
                    scan.complete = True
                yield rec
        except (McapError, EOFError, ValueError, OSError, KeyError) as exc:
            scan.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        except Exception as exc:  # a corrupt chunk may raise anything from a decompressor
            scan.error = f"{type(exc).__name__}: {exc}"
    finally:
        f.close()


class KsynDecoderFactory(DecoderFactory):
    """An ``mcap`` decoder factory for ksyn logs: ``ksyn-codec`` channels via the codec, ``json`` via json.

    Use with mcap's own reader::

        reader = make_reader(f, decoder_factories=[KsynDecoderFactory()])
        for schema, channel, message, value in reader.iter_decoded_messages(): ...
    """

    def decoder_for(self, message_encoding: str, schema: Any) -> Any:
        if message_encoding == RAW_ENCODING:
            return codec.decode
        if message_encoding == "json":
            return json.loads
        return None


def _check_magic(path: Path) -> None:
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError as exc:
        raise UserInputError(f"cannot open log: {exc.strerror}", str(path)) from None
    if head[:5] != b"\x89MCAP":
        raise UserInputError("not an MCAP file (bad magic)", str(path))


def iter_messages(path: str | Path, topics: list[str] | tuple[str, ...] | None = None) -> Iterator[Message]:
    """Every message (optionally only ``topics``) in file order; stops quietly at a cut."""
    from mcap import records as r

    path = Path(path)
    _check_magic(path)
    scan = _Scan()
    for rec in _records(path, scan):
        if isinstance(rec, r.Message):
            ch = scan.channels.get(rec.channel_id, {})
            topic = ch.get("topic", f"<channel {rec.channel_id}>")
            if topics is None or topic in topics:
                yield Message(topic, rec.log_time, rec.data, ch.get("message_encoding", ""), ch.get("schema", ""))


def iter_samples(path: str | Path, topic: str) -> Iterator[tuple[int, Any]]:
    """``(log_time_ns, value)`` of one channel, decoded (ksyn codec or JSON)."""
    for msg in iter_messages(path, [topic]):
        if msg.message_encoding == RAW_ENCODING:
            yield msg.log_time_ns, codec.decode(msg.data)
        elif msg.message_encoding == "json":
            yield msg.log_time_ns, json.loads(msg.data)
        else:
            yield msg.log_time_ns, msg.data


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """The metadata records (``ksyn.run``, ``ksyn.plugins``, ``ksyn.outcome``...)."""
    path = Path(path)
    _check_magic(path)
    scan = _Scan()
    for _ in _records(path, scan):
        pass
    return scan.metadata


def summarize(path: str | Path) -> dict[str, Any]:
    """Channels with counts, duration, outcome, attachments; says whether the file was cut short."""
    from mcap import records as r

    path = Path(path)
    _check_magic(path)
    scan = _Scan()
    counts: dict[int, int] = {}
    first = last = None
    for rec in _records(path, scan):
        if isinstance(rec, r.Message):
            counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
            first = rec.log_time if first is None else min(first, rec.log_time)
            last = rec.log_time if last is None else max(last, rec.log_time)
    channels = [{"topic": ch["topic"], "schema": ch["schema"], "message_encoding": ch["message_encoding"],
                 "count": counts.get(cid, 0)} for cid, ch in sorted(scan.channels.items(), key=lambda kv: kv[1]["topic"])]
    outcome = scan.metadata.get("ksyn.outcome", {})
    return {
        "file": str(path),
        "bytes": path.stat().st_size,
        "complete": scan.complete,
        "truncated": not scan.complete,
        "error": scan.error,
        "messages": sum(counts.values()),
        "start_ns": first,
        "end_ns": last,
        "duration_s": (last - first) / 1e9 if first is not None else 0.0,
        "channels": channels,
        "outcome": outcome.get("status", "unknown (the run did not finish writing its log)" if not scan.complete
                               else "unknown"),
        "reason": outcome.get("reason", ""),
        "failed_node": outcome.get("failed_node", ""),
        "metadata": {k: v for k, v in scan.metadata.items()},
        "attachments": [{k: a[k] for k in ("name", "media_type", "bytes")} for a in scan.attachments],
    }
