"""Where ksyn keeps files it makes on its own: cached default models, run logs.

``cache_dir()`` is ``$KSYN_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/ksyn``, else ``~/.cache/ksyn``.
Cached files are keyed by what made them (a hash of the training settings and the package
version) so that a changed trainer never serves a stale model.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from ksyn_runtime import __version__


def cache_dir() -> Path:
    root = os.environ.get("KSYN_CACHE_DIR")
    if root:
        path = Path(root)
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        path = (Path(xdg) if xdg else Path.home() / ".cache") / "ksyn"
    path.mkdir(parents=True, exist_ok=True)
    return path


def source_fingerprint(modules: tuple[str, ...]) -> str:
    """A hash of the source files of ``modules`` (dotted names), for cache keys.

    A cached model depends on the code that made it (the demonstrator, the hand model, the
    renderer), not only on its settings; hashing that code means an edited trainer never serves a
    stale model, even between releases.
    """
    import importlib.util

    h = hashlib.sha256()
    for name in modules:
        spec = importlib.util.find_spec(name)
        origin = getattr(spec, "origin", None) if spec is not None else None
        h.update(name.encode())
        if origin and os.path.isfile(origin):
            with open(origin, "rb") as f:
                h.update(f.read())
    return h.hexdigest()[:16]


def cache_key(kind: str, settings: dict[str, Any], sources: tuple[str, ...] = ()) -> str:
    """A short stable key for a cached artefact made with ``settings`` by the code in ``sources``."""
    blob = json.dumps({"kind": kind, "version": __version__, "settings": settings,
                       "sources": source_fingerprint(sources) if sources else ""},
                      sort_keys=True, default=str)
    return f"{kind}-{hashlib.sha256(blob.encode()).hexdigest()[:12]}"


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that a crash never leaves a half-written file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
