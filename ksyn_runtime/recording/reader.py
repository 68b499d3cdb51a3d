"""Reading run logs, complete or cut short by a crash.

A killed writer leaves no summary section, so the seeking reader finds nothing; this module walks
the file with `ksyn_runtime.recording.scan.walk`, which stops cleanly at the cut, keeping the
prefix (DESIGN.md §10), and skips (and counts) damaged chunks instead of stopping at them. `summarize` is what `ksyn log info` prints; `iter_messages` and
`iter_samples` are for tests and tools that need the recorded values (e.g. the synergy trajectory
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
from ksyn_runtime.recording import jsonmsg, views
from ksyn_runtime.recording.scan import Scan, open_mcap, walk

LEGACY_ENCODING = "ksyn-codec"      # raw codec channels of logs written before foxglove-sdk


@dataclass
class Message:
    topic: str
    log_time_ns: int
    data: bytes
    message_encoding: str
    schema_name: str
    metadata: dict[str, str] = field(default_factory=dict)


@dataclass
class _Scan:
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)
    schemas: dict[int, str] = field(default_factory=dict)
    schema_records: dict[int, Any] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: list[dict[str, Any]] = field(default_factory=list)
    complete: bool = False
    error: str = ""
    walk: Scan = field(default_factory=Scan)


def _records(path: Path, scan: _Scan) -> Iterator[Any]:
    """Every readable record of `path` in file order; damage and the cut are noted in `scan`."""
    from mcap import records as r

    for rec in walk(path, scan.walk):
        if isinstance(rec, r.Schema):
            scan.schemas.setdefault(rec.id, rec.name)
            scan.schema_records.setdefault(rec.id, rec)
        elif isinstance(rec, r.Channel):
            scan.channels.setdefault(rec.id, {"topic": rec.topic, "message_encoding": rec.message_encoding,
                                              "schema": scan.schemas.get(rec.schema_id, ""),
                                              "schema_id": rec.schema_id, "metadata": dict(rec.metadata)})
        elif isinstance(rec, r.Metadata):
            scan.metadata[rec.name] = dict(rec.metadata)
        elif isinstance(rec, r.Attachment):
            scan.attachments.append({"name": rec.name, "media_type": rec.media_type, "bytes": len(rec.data),
                                     "data": rec.data})
        yield rec
    scan.complete = scan.walk.complete
    scan.error = scan.walk.error


class KsynDecoderFactory(DecoderFactory):
    """An `mcap` decoder factory for ksyn logs: protobuf (Foxglove's schemas) and JSON channels.

    Use with mcap's own reader:
    `make_reader(f, decoder_factories=[KsynDecoderFactory()])`, then `iter_decoded_messages()`
    yields ksyn messages (`HandState`...) for the `ksyn.*` JSON channels, protobuf messages for
    Foxglove's, and dicts for other JSON.
    """

    def __init__(self) -> None:
        from mcap_protobuf.decoder import DecoderFactory as ProtobufFactory

        self._protobuf = ProtobufFactory()

    def decoder_for(self, message_encoding: str, schema: Any) -> Any:
        if message_encoding == "json":
            if schema is not None and schema.name.startswith("ksyn."):
                return _ksyn_json
            return json.loads
        return self._protobuf.decoder_for(message_encoding, schema)


def _ksyn_json(data: bytes) -> Any:
    obj = json.loads(data)
    obj.pop("$arrays", None)            # a cloud's arrays live in its image channels (see iter_bus)
    return jsonmsg.from_json(obj)


def _check_magic(path: Path) -> None:
    open_mcap(path).close()


def iter_messages(path: str | Path, topics: list[str] | tuple[str, ...] | None = None) -> Iterator[Message]:
    """Every message (optionally only `topics`) in file order, undecoded; stops quietly at a cut."""
    for msg, _ in _iter(path, topics, decode=False):
        yield msg


def iter_decoded(path: str | Path, topics: list[str] | tuple[str, ...] | None = None,
                 match: Any = None) -> Iterator[tuple[Message, Any]]:
    """`(message, value)` in file order: JSON channels as parsed JSON, protobuf ones as protobuf messages.

    `match` (a callable on the topic) selects channels instead of `topics`.
    """
    yield from _iter(path, topics, decode=True, match=match)


def _iter(path: str | Path, topics: Any, decode: bool, match: Any = None) -> Iterator[tuple[Message, Any]]:
    from mcap import records as r
    from mcap_protobuf.decoder import DecoderFactory as ProtobufFactory

    path = Path(path)
    _check_magic(path)
    scan = _Scan()
    factory = ProtobufFactory()
    decoders: dict[int, Any] = {}
    wanted = None if topics is None else set(topics)
    for rec in _records(path, scan):
        if not isinstance(rec, r.Message):
            continue
        ch = scan.channels.get(rec.channel_id, {})
        topic = ch.get("topic", f"<channel {rec.channel_id}>")
        if (wanted is not None and topic not in wanted) or (match is not None and not match(topic)):
            continue
        msg = Message(topic, rec.log_time, rec.data, ch.get("message_encoding", ""), ch.get("schema", ""),
                      ch.get("metadata", {}))
        if not decode:
            yield msg, None
            continue
        if msg.message_encoding == "json":
            yield msg, json.loads(rec.data)
        elif msg.message_encoding == "protobuf":
            dec = decoders.get(rec.channel_id)
            if dec is None:
                dec = decoders[rec.channel_id] = factory.decoder_for("protobuf",
                                                                     scan.schema_records.get(ch.get("schema_id")))
            yield msg, dec(rec.data) if dec is not None else rec.data
        else:
            yield msg, rec.data


@dataclass
class BusSample:
    """One recorded bus sample, as the bus carried it: key expression, receive time, decoded value."""

    key: str
    log_time_ns: int
    value: Any


def _key_of(msg: Message) -> str | None:
    key = msg.metadata.get("ksyn.key")
    if key is None and msg.topic.startswith("/ksyn/"):
        key = msg.topic[1:]
    return key if key is not None and msg.metadata.get("ksyn.field") is None else None


def iter_bus(path: str | Path, match: Any = None) -> Iterator[BusSample]:
    """The recorded bus samples in file order, rebuilt as the bus carried them (`match` filters keys).

    Every message comes back exactly, except clouds (depth 1 mm, JPEG colour, see `views`) and log
    line stamps (nanoseconds).
    """
    pending: dict[str, tuple[int, Any]] = {}      # image topic -> (log time, decoded) of the newest

    def wanted(topic: str) -> bool:
        if topic.startswith("/ksyn/"):
            return match is None or match(topic[1:])
        if topic.startswith("ksyn/"):              # a log from before foxglove-sdk: raw codec channels
            return match is None or match(topic)
        return topic.endswith(("/camera/depth", "/camera/color", "/camera/points"))

    for msg, value in iter_decoded(path, match=wanted):
        if msg.metadata.get("ksyn.field") is not None:
            pending[msg.topic] = (msg.log_time_ns, value)
            continue
        if msg.message_encoding == LEGACY_ENCODING:
            try:
                yield BusSample(msg.topic, msg.log_time_ns, codec.decode(value))
            except codec.CodecError:
                pass
            continue
        key = _key_of(msg)
        if key is None:
            continue
        if msg.schema_name == "foxglove.Log":
            yield BusSample(key, msg.log_time_ns, views.log_value(value))
            continue
        if not isinstance(value, dict):
            continue
        arrays = value.pop("$arrays", None)
        out = jsonmsg.from_json(value)
        if arrays:
            out = _fill_cloud(out, arrays, pending, msg.log_time_ns)
            if out is None:
                continue
        yield BusSample(key, msg.log_time_ns, out)


def _fill_cloud(header: Any, arrays: dict[str, Any], pending: dict[str, tuple[int, Any]], t_ns: int) -> Any:
    import dataclasses

    import numpy as np

    pts_ref = arrays.get("points") or {}
    got = pending.get(pts_ref.get("topic", ""))
    if got is None or got[0] != t_ns:
        return None                                # the arrays did not make it into the file
    img = got[1]
    colors = None
    if pts_ref.get("kind") == "depth16":
        depth = np.frombuffer(img.data, "<u2").reshape(img.height, img.width)
        col_ref = arrays.get("colors")
        if col_ref:
            c = pending.get(col_ref.get("topic", ""))
            if c is not None and c[0] == t_ns:
                colors = views.unjpeg(c[1].data)
        K = np.asarray(pts_ref.get("K"), float).reshape(3, 3)
        cloud = views.cloud_from_images(depth, K, colors)
        return dataclasses.replace(header, points=cloud.points, colors=cloud.colors)
    has_rgb = len(img.fields) > 3
    pts, cols = views.points_from_cloud_bytes(img.data, img.point_stride, has_rgb)
    return dataclasses.replace(header, points=pts, colors=cols if arrays.get("colors") else None)


def iter_samples(path: str | Path, topic: str) -> Iterator[tuple[int, Any]]:
    """`(log_time_ns, value)` of one bus key (`ksyn/<cell>/...`) or one channel's decoded messages."""
    key = topic[1:] if topic.startswith("/ksyn/") else topic
    if key.startswith("ksyn/"):
        for s in iter_bus(path, match=lambda k: k == key):
            yield s.log_time_ns, s.value
        return
    for msg, value in iter_decoded(path, [topic]):
        yield msg.log_time_ns, value


def read_attachments(path: str | Path) -> dict[str, bytes]:
    """The attachments (`cell.yaml`, the task files...) by name."""
    path = Path(path)
    _check_magic(path)
    scan = _Scan()
    for _ in _records(path, scan):
        pass
    return {a["name"]: a["data"] for a in scan.attachments}


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """The metadata records (`ksyn.run`, `ksyn.plugins`, `ksyn.outcome`...)."""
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
        "chunks": scan.walk.chunks,
        "corrupt_chunks": scan.walk.corrupt_chunks,
        "skipped_bytes": scan.walk.skipped_bytes,
        "damage": list(scan.walk.corrupt),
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
