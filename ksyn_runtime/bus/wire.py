"""Putting codec payloads on the bus with their zenoh `Encoding` (docs/wire-format.md).

Every sample and query payload says what it holds: `application/x-ksyn-codec;v1;HandState`, so a
foreign client (see `docs/wire-format.md` and its numpy-only decoder) knows the message type and
the codec version before it reads a byte.
"""

from __future__ import annotations

from typing import Any

import zenoh

from ksyn_runtime import codec

_CACHE: dict[str, Any] = {}


def encoding(value: Any, kind: str | None = None) -> Any:
    """The `zenoh.Encoding` of `value` once encoded (cached per name)."""
    name = codec.encoding_name(value, kind)
    enc = _CACHE.get(name)
    if enc is None:
        enc = _CACHE[name] = zenoh.Encoding(name)
    return enc


def pack(value: Any, kind: str | None = None) -> tuple[bytes, Any]:
    """(codec bytes, zenoh Encoding) of `value`."""
    return codec.encode(value), encoding(value, kind)


def put(publisher: Any, value: Any, kind: str | None = None) -> None:
    """`publisher.put` of `value`'s codec bytes with its encoding."""
    data, enc = pack(value, kind)
    publisher.put(data, encoding=enc)


def put_bytes(publisher: Any, data: bytes, encoding_text: str) -> None:
    """Re-publish recorded bytes with a recorded (or rebuilt) encoding string (for replay)."""
    enc = _CACHE.get(encoding_text)
    if enc is None:
        enc = _CACHE[encoding_text] = zenoh.Encoding(encoding_text)
    publisher.put(data, encoding=enc)
