"""Rewrite a killed or damaged MCAP file as a valid, indexed one (`ksyn log recover`).

The input is walked twice with `ksyn_runtime.recording.scan.walk` (any MCAP file, whoever wrote
it): first for its schemas and channels, then for messages, metadata and attachments, which go into
a new file through mcap's own `Writer`, so the output has chunk indexes, a summary, statistics, a
footer and CRCs and `mcap.reader.make_reader(f).iter_messages()` reads it. Damaged chunks are
skipped and counted; messages whose channel record was lost with a damaged chunk are kept on a
placeholder channel `/ksyn/recovered/channel_<id>` (message encoding unknown) and counted.
The output is written next to its final name and renamed into place; the input is never touched.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.recording.scan import Scan, open_mcap, walk


def default_output(path: Path) -> Path:
    """`run.mcap` -> `run.recovered.mcap` beside it (`run.recovered-2.mcap`... if taken)."""
    stem = path.name[:-5] if path.name.endswith(".mcap") else path.name
    out = path.with_name(f"{stem}.recovered.mcap")
    n = 2
    while out.exists():
        out = path.with_name(f"{stem}.recovered-{n}.mcap")
        n += 1
    return out


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def recover(path: str | Path, out: str | Path | None = None) -> dict[str, Any]:
    """Write the readable records of `path` to `out` as a complete MCAP file; returns the figures."""
    from mcap import records as r
    from mcap.writer import CompressionType, Writer

    path = Path(path)
    open_mcap(path).close()
    out = Path(out) if out is not None else default_output(path)
    if _same_file(path, out) or out.resolve() == path.resolve():
        raise UserInputError("the output would overwrite the input; give another -o", str(out))
    if out.exists() and not out.is_file():
        raise UserInputError("the output exists and is not a regular file", str(out))
    if not out.parent.is_dir():
        raise UserInputError("the output's folder does not exist", str(out))

    first = Scan()
    schemas: dict[int, Any] = {}
    channels: dict[int, Any] = {}
    header: Any = None
    used: set[int] = set()
    for rec in walk(path, first):
        if isinstance(rec, r.Message):
            used.add(rec.channel_id)
        elif isinstance(rec, r.Schema):
            schemas.setdefault(rec.id, rec)
        elif isinstance(rec, r.Channel):
            channels.setdefault(rec.id, rec)
        elif isinstance(rec, r.Header) and header is None:
            header = rec

    tmp = out.with_name(f".{out.name}.part")
    scan = Scan()
    counts = {"messages": 0, "orphan_messages": 0, "lost_channels": 0, "metadata": 0, "attachments": 0,
              "schemas_lost": 0}
    try:
        with open(tmp, "wb") as f:
            writer = Writer(f, compression=CompressionType.ZSTD)
            writer.start(profile=header.profile if header else "", library=header.library if header else "ksyn")
            schema_ids: dict[int, int] = {}
            for sid, s in schemas.items():
                schema_ids[sid] = writer.register_schema(s.name, s.encoding, s.data)
            channel_ids: dict[int, int] = {}
            for cid, c in channels.items():
                if c.schema_id and c.schema_id not in schema_ids:
                    counts["schemas_lost"] += 1
                channel_ids[cid] = writer.register_channel(c.topic, c.message_encoding,
                                                           schema_ids.get(c.schema_id, 0), dict(c.metadata))
            for cid in sorted(used - set(channels)):         # the channel record was in a damaged chunk
                channel_ids[cid] = writer.register_channel(
                    f"/ksyn/recovered/channel_{cid}", "", 0,
                    {"ksyn.recovered": f"channel {cid}: its record was lost in a damaged chunk"})
                counts["lost_channels"] += 1
            for rec in walk(path, scan):
                if isinstance(rec, r.Message):
                    new = channel_ids[rec.channel_id]
                    if rec.channel_id not in channels:
                        counts["orphan_messages"] += 1
                    writer.add_message(new, rec.log_time, rec.data, rec.publish_time, rec.sequence)
                    counts["messages"] += 1
                elif isinstance(rec, r.Metadata):
                    writer.add_metadata(rec.name, dict(rec.metadata))
                    counts["metadata"] += 1
                elif isinstance(rec, r.Attachment):
                    writer.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
                    counts["attachments"] += 1
            writer.finish()
        os.replace(tmp, out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UserInputError(f"cannot write the recovered log: {exc.strerror or exc}", str(out)) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return {
        "input": str(path),
        "output": str(out),
        "input_complete": scan.complete,
        "input_error": scan.error,
        "chunks": scan.chunks,
        "corrupt_chunks": scan.corrupt_chunks,
        "skipped_bytes": scan.skipped_bytes,
        "damage": list(scan.corrupt),
        "channels": len(channels),
        "schemas": len(schemas),
        **counts,
        "bytes": out.stat().st_size,
    }
