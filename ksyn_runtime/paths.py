"""Where ksyn finds the files it ships and keeps the files it makes on its own.

`shipped_tasks()` is the task library installed with ksyn (the repository's `tasks/` folder, installed
as the package `ksyn_tasks`): the paper's tasks, `lib/` and the default cell `cells/sim.yaml`.
`resolve_task("mount_bulb")` turns a bare task name into the shipped file.

`cache_dir()` is `$KSYN_CACHE_DIR` if set, else `$XDG_CACHE_HOME/ksyn`, else `~/.cache/ksyn`.
Cached files are keyed by what made them (a hash of the training settings and the package
version) so that a changed trainer never serves a stale model.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable
from importlib import resources
from pathlib import Path
from typing import Any

from ksyn_runtime import __version__
from ksyn_runtime.errors import KsynError, UserInputError

#: The package the repository's `tasks/` folder is installed as (see pyproject.toml, package-dir).
TASKS_PACKAGE = "ksyn_tasks"
#: Suffixes of task files.
TASK_SUFFIXES = (".yaml", ".yml")


def shipped_tasks() -> Path:
    """The folder of the task library shipped with ksyn, found with `importlib.resources`.

    It holds the tasks (`*.yaml`), `lib/` (subtrees they include) and `cells/` (the default cell).
    The same call works from a checkout (editable install: the repository's `tasks/`) and from an
    installed wheel (`site-packages/ksyn_tasks/`). Raises `KsynError` if ksyn is installed in a form
    whose files are not on disk (a zip), which ksyn does not support.
    """
    try:
        root = resources.files(TASKS_PACKAGE)
    except ModuleNotFoundError:
        raise KsynError(f"the shipped task library ({TASKS_PACKAGE}) is not installed; reinstall ksyn "
                        "(pip install . or bash scripts/bootstrap)") from None
    if not isinstance(root, Path) or not root.is_dir():
        raise KsynError(f"the shipped task library ({TASKS_PACKAGE}) is not a folder on disk: {root}; "
                        "install ksyn from its wheel or source, not as a zip")
    return root


def default_cell() -> Path:
    """The cell file used when none is given: the simulated cell, `cells/sim.yaml` of the library."""
    return shipped_tasks() / "cells" / "sim.yaml"


def resolve_cell(name_or_path: str | Path) -> Path:
    """The cell file for a path or a shipped cell's name (`mujoco` -> the library's `cells/mujoco.yaml`).

    Anything that exists, has a folder separator or a YAML suffix is returned as given.
    """
    text = str(name_or_path)
    path = Path(text)
    if path.exists() or path.suffix in TASK_SUFFIXES or "/" in text or os.sep in text or not text.strip():
        return path
    candidate = shipped_tasks() / "cells" / f"{text}.yaml"
    return candidate if candidate.is_file() else path


def shipped_task_names() -> list[str]:
    """Names of the shipped tasks (the top-level task files of the library, without suffix)."""
    root = shipped_tasks()
    return sorted(p.stem for p in root.iterdir() if p.suffix in TASK_SUFFIXES and p.is_file())


def resolve_task(name_or_path: str | Path) -> Path:
    """The task file for a path or a shipped task's name (`mount_bulb` -> the library's file).

    An existing path, or anything that looks like one (a folder separator or a YAML suffix), is
    returned as given, so that errors name the file the user wrote. A bare name that is no file
    is looked up in the library; an unknown one is a `UserInputError` listing the shipped tasks.
    """
    text = str(name_or_path)
    if not text.strip():
        raise UserInputError("empty task name: give a task file or a shipped task's name")
    path = Path(text)
    if path.exists() or path.suffix in TASK_SUFFIXES or "/" in text or os.sep in text:
        if not path.exists() and "/" not in text and os.sep not in text and path.stem in shipped_task_names():
            raise UserInputError(f"file not found (the shipped task of that name runs as 'ksyn run {path.stem}')",
                                 text)
        return path
    candidate = shipped_tasks() / f"{text}.yaml"
    if candidate.is_file():
        return candidate
    names = shipped_task_names()
    raise UserInputError(f"{text!r} is neither a task file nor a shipped task; shipped tasks: "
                         f"{', '.join(names) if names else '(none)'} (or give a path to a .yaml file)")


def cache_dir() -> Path:
    """The folder for cached artefacts (created if missing)."""
    root = os.environ.get("KSYN_CACHE_DIR")
    if root:
        path = Path(root)
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        path = (Path(xdg) if xdg else Path.home() / ".cache") / "ksyn"
    path.mkdir(parents=True, exist_ok=True)
    return path


def source_fingerprint(modules: tuple[str, ...]) -> str:
    """A hash of the source files of `modules` (dotted names), for cache keys.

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
    """A short stable key for a cached artefact made with `settings` by the code in `sources`."""
    blob = json.dumps({"kind": kind, "version": __version__, "settings": settings,
                       "sources": source_fingerprint(sources) if sources else ""},
                      sort_keys=True, default=str)
    return f"{kind}-{hashlib.sha256(blob.encode()).hexdigest()[:12]}"


def output_file(path: str | Path, what: str = "output file", inputs: Iterable[str | Path] = ()) -> Path:
    """Check that a command may write the file `path`; returns it, or raises `UserInputError`.

    Refused: a folder (or anything else that is not a regular file) at `path`, and a `path` that
    is one of the command's `inputs` (the same file by another name included), so that a slip such
    as `--csv runs/x.mcap` or `--out demos/a.csv` never destroys what the command reads.
    """
    path = Path(path)
    if path.exists() and not path.is_file():
        kind = "a folder" if path.is_dir() else "not a regular file"
        raise UserInputError(f"{what} is {kind}; give a file name", str(path))
    if path.exists():
        for other in inputs:
            try:
                same = Path(other).exists() and os.path.samefile(path, other)
            except OSError:
                same = False
            if same:
                raise UserInputError(f"{what} is also an input of the command ({other}); refusing to "
                                     "overwrite it, give another name", str(path))
    if path.parent.exists() and not path.parent.is_dir():
        raise UserInputError(f"{what}: {path.parent} is not a folder", str(path))
    return path


def write_output(path: str | Path, data: bytes, what: str = "output file") -> Path:
    """Write `data` to `path` atomically (`atomic_write_bytes`); an OS refusal is a `UserInputError`."""
    path = Path(path)
    try:
        atomic_write_bytes(path, data)
    except OSError as exc:
        raise UserInputError(f"cannot write the {what}: {exc.strerror or exc}", str(path)) from None
    return path


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write `data` to `path` so that a crash never leaves a half-written file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
