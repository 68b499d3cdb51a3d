"""A record walker for any MCAP file, complete, killed mid-write or damaged.

mcap's indexed reader needs the summary a killed writer never wrote, and its stream reader stops at
the first bad byte. This walker frames the top-level records itself, so a chunk whose bytes are
damaged (bad CRC, a decompressor error, a record that does not parse) is counted and skipped and the
walk goes on with the next record; a record whose length field is damaged is skipped by searching
forward for the next chunk that parses. The file is complete only if it ends with a footer followed
by the closing magic and nothing else (a file cut by one byte is not).

    scan = Scan()
    for rec in walk(path, scan):
        ...                      # Schema, Channel, Message, Metadata, Attachment, ... in file order
    scan.corrupt_chunks, scan.complete, scan.error
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from ksyn_runtime.errors import UserInputError

MAGIC = b"\x89MCAP0\r\n"
#: Largest record the walker loads; a bigger length is damage, not data.
MAX_RECORD_BYTES = 1 << 30
#: Largest uncompressed chunk (writers use 64 KiB to a few MiB): a few KB of zstd or lz4 inflate to
#: 1 GB, so a bigger claim is damage, refused before decompressing.
MAX_CHUNK_BYTES = 64 << 20
#: The records a chunk may hold (MCAP: Schema, Channel, Message); anything else is damage.
_CHUNK_OPCODES = frozenset((0x03, 0x04, 0x05))
#: How far the walker searches forward for the next chunk after a damaged record header.
MAX_RESYNC_BYTES = 256 << 20
_OP_CHUNK = 0x06
_OP_FOOTER = 0x02
_OP_DATA_END = 0x0F
_KNOWN_OPCODES = frozenset(range(0x01, 0x10))


@dataclass
class Scan:
    """What a walk found besides the records: damage, completeness, counts."""

    chunks: int = 0
    corrupt_chunks: int = 0
    corrupt: list[dict[str, Any]] = field(default_factory=list)   # {"offset", "bytes", "reason"}
    skipped_bytes: int = 0
    complete: bool = False
    footer: bool = False
    end_offset: int = 0                                           # where the readable part ends
    error: str = ""                                               # why the walk stopped early

    def damaged(self, offset: int, length: int, reason: str) -> None:
        self.corrupt.append({"offset": offset, "bytes": length, "reason": reason})
        self.skipped_bytes += length


def _reason(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def _parse(opcode: int, body: bytes) -> Any:
    """One top-level record from its body (mcap's record classes); None for unknown opcodes."""
    from mcap import records as r
    from mcap.data_stream import ReadDataStream

    classes = {0x01: r.Header, 0x02: r.Footer, 0x03: r.Schema, 0x04: r.Channel, 0x06: r.Chunk,
               0x07: r.MessageIndex, 0x08: r.ChunkIndex, 0x09: r.Attachment, 0x0A: r.AttachmentIndex,
               0x0B: r.Statistics, 0x0C: r.Metadata, 0x0D: r.MetadataIndex, 0x0E: r.SummaryOffset,
               0x0F: r.DataEnd}
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == 0x05:
        return r.Message.read(stream, len(body))
    cls = classes.get(opcode)
    return cls.read(stream) if cls is not None else None


def chunk_records(chunk: Any) -> list[Any]:
    """The records inside `chunk`, its CRC checked; raises on any damage."""
    from mcap import records as r
    from mcap.data_stream import ReadDataStream

    if chunk.uncompressed_size > MAX_CHUNK_BYTES:
        raise ValueError(f"chunk claims {chunk.uncompressed_size} bytes uncompressed, more than "
                         f"{MAX_CHUNK_BYTES >> 20} MiB")
    if chunk.compression == "zstd":
        import zstandard

        data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        import lz4.frame

        # at most one byte past the claim: enough to see a chunk that holds more than it says
        data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=chunk.uncompressed_size + 1)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise ValueError(f"unknown chunk compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise ValueError(f"chunk holds {len(data)} bytes, header says {chunk.uncompressed_size}")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("chunk CRC mismatch")
    out: list[Any] = []
    pos = 0
    while pos < len(data):
        if pos + 9 > len(data):
            raise ValueError("chunk ends inside a record header")
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode not in _CHUNK_OPCODES:
            raise ValueError(f"a record of opcode 0x{opcode:02x} inside a chunk at byte {pos}")
        if pos + 9 + length > len(data):
            raise ValueError("a record runs past the end of its chunk")
        body = data[pos + 9:pos + 9 + length]
        stream = ReadDataStream(io.BytesIO(body))
        if opcode == 0x03:
            out.append(r.Schema.read(stream))
        elif opcode == 0x04:
            out.append(r.Channel.read(stream))
        elif opcode == 0x05:
            out.append(r.Message.read(stream, length))
        pos += 9 + length
    return out


def _plausible_chunk(f: BinaryIO, offset: int, size: int) -> bool:
    f.seek(offset)
    head = f.read(9 + 36)
    if len(head) < 9 + 36 or head[0] != _OP_CHUNK:
        return False
    length = struct.unpack_from("<Q", head, 1)[0]
    if not 36 <= length <= MAX_RECORD_BYTES or offset + 9 + length > size:
        return False
    comp_len = struct.unpack_from("<I", head, 9 + 28)[0]
    if comp_len > 8:
        return False
    f.seek(offset + 9 + 32)
    comp = f.read(comp_len)
    if comp not in (b"", b"zstd", b"lz4"):
        return False
    data_len = struct.unpack("<Q", f.read(8))[0]
    return 9 + 32 + comp_len + 8 + data_len == 9 + length


def _resync(f: BinaryIO, start: int, size: int) -> int | None:
    """The offset of the next plausible chunk record after `start`, or None."""
    pos = start
    limit = min(size, start + MAX_RESYNC_BYTES)
    block = 1 << 20
    while pos < limit:
        f.seek(pos)
        buf = f.read(min(block, limit - pos) + 1)
        i = buf.find(bytes([_OP_CHUNK]))
        while i != -1:
            if _plausible_chunk(f, pos + i, size):
                return pos + i
            i = buf.find(bytes([_OP_CHUNK]), i + 1)
        pos += block
    return None


def open_mcap(path: Path) -> BinaryIO:
    """`path` opened for reading after checking it is a regular file starting with the MCAP magic."""
    if not path.exists():
        raise UserInputError("no such log file", str(path))
    if not path.is_file():
        raise UserInputError("not a regular file", str(path))
    try:
        f = open(path, "rb")  # noqa: SIM115 - the caller closes it
    except OSError as exc:
        raise UserInputError(f"cannot open log: {exc.strerror}", str(path)) from None
    if f.read(8)[:5] != MAGIC[:5]:
        f.close()
        raise UserInputError("not an MCAP file (bad magic)", str(path))
    return f


def walk(path: str | Path, scan: Scan, *, chunks_raw: bool = False) -> Iterator[Any]:
    """Every readable record of `path` in file order (the records of intact chunks in place of them).

    With `chunks_raw` the Chunk records themselves are yielded too (before their contents).
    Damage is counted in `scan`; the iteration ends at the end of the file or at a cut.
    """
    path = Path(path)
    f = open_mcap(path)
    try:
        size = path.stat().st_size
        pos = 8
        while True:
            scan.end_offset = pos
            if pos == size:
                if not scan.footer:
                    scan.error = scan.error or "the file ends without a footer (the writer did not finish)"
                return
            if pos + 9 > size:
                scan.error = f"the file is cut inside a record header at byte {pos}"
                return
            f.seek(pos)
            opcode, length = struct.unpack("<BQ", f.read(9))
            bad_header = opcode not in _KNOWN_OPCODES or length > MAX_RECORD_BYTES
            if not bad_header and pos + 9 + length > size:
                if opcode == _OP_CHUNK:
                    scan.chunks += 1
                scan.error = f"the file is cut inside a record (opcode 0x{opcode:02x}) at byte {pos}"
                return
            if bad_header:
                nxt = _resync(f, pos + 1, size)
                scan.damaged(pos, (nxt or size) - pos, f"unreadable record header (opcode 0x{opcode:02x})")
                if nxt is None:
                    scan.error = f"no readable record after the damage at byte {pos}"
                    scan.end_offset = size
                    return
                pos = nxt
                continue
            body = f.read(length)
            end = pos + 9 + length
            try:
                rec = _parse(opcode, body)
            except Exception as exc:  # noqa: BLE001 - damage may raise anything from a record parser
                if opcode == _OP_CHUNK:
                    scan.chunks += 1
                    scan.corrupt_chunks += 1
                scan.damaged(pos, 9 + length, _reason(exc))
                pos = end
                continue
            if opcode == _OP_CHUNK:
                scan.chunks += 1
                try:
                    inner = chunk_records(rec)
                except Exception as exc:  # noqa: BLE001 - decompressors raise their own types
                    scan.corrupt_chunks += 1
                    scan.damaged(pos, 9 + length, _reason(exc))
                    pos = end
                    continue
                if chunks_raw:
                    yield rec
                yield from inner
            elif rec is not None:
                yield rec
            pos = end
            if opcode == _OP_FOOTER:
                scan.footer = True
                f.seek(pos)
                tail = f.read(9)
                if tail == MAGIC:
                    scan.complete = not scan.corrupt
                    scan.end_offset = size
                else:
                    scan.error = (f"the closing magic after the footer is {len(tail)} of 8 bytes"
                                  if len(tail) < 8 else "bytes after the closing magic"
                                  if tail[:8] == MAGIC else "the closing magic after the footer is damaged")
                    scan.end_offset = pos
                return
    finally:
        f.close()
