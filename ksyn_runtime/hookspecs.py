"""The plugin contract of ksyn (pluggy hook specifications).

A plugin is a module registered under the entry-point group ``ksyn``; it implements any of the hooks
below with ``@ksyn_runtime.hookimpl``. The built-in backends in ``plugins/`` are registered exactly so.

All hooks are called with keyword arguments and return iterables; the registry gathers every
plugin's answer (no ``firstresult``: two plugins may both provide backends, and a clash of the same
kind and name is reported by the registry rather than silently resolved by call order).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import pluggy

hookspec = pluggy.HookspecMarker("ksyn")

#: The backend kinds a cell is made of (DESIGN.md §3).
BACKEND_KINDS: tuple[str, ...] = ("sensor", "perception", "synergy", "hand", "arm")


@dataclass(frozen=True, kw_only=True)
class BackendSpec:
    """One backend a plugin provides.

    ``factory(**params)`` builds the backend from the cell config's parameters for that kind (plus
    ``clock`` and ``cell`` keyword arguments the runtime passes to every backend); it must not touch
    hardware: that happens in ``connect()``.
    """

    kind: str                      # one of BACKEND_KINDS
    name: str                      # the name a cell file selects it by, e.g. "sim", "inspire"
    factory: Callable[..., Any]    # builds the backend object
    description: str = ""          # one line for `ksyn plugins`


@dataclass(frozen=True, kw_only=True)
class CommandSpec:
    """One CLI subcommand a plugin adds, e.g. ``("hand", "status")`` -> ``ksyn hand status``.

    ``configure(parser)`` adds the arguments; ``run(args)`` does the work and returns the exit code.
    Raise ``UserInputError`` for user mistakes: the CLI prints it and exits 2.
    """

    path: tuple[str, ...]
    help: str
    configure: Callable[[Any], None]
    run: Callable[[Any], int]
    description: str = ""
    group_help: dict[str, str] = field(default_factory=dict)   # help for intermediate words


@hookspec
def ksyn_backends() -> Iterable[BackendSpec]:
    """Return the backends this plugin provides (sensor, perception, synergy, hand, arm).

    Example::

        @hookimpl
        def ksyn_backends():
            return [BackendSpec(kind="hand", name="sim", factory=SimHand)]
    """


@hookspec
def ksyn_skills() -> Iterable[tuple[str, type]]:
    """Return ``(yaml_name, behaviour_class)`` pairs: skills a task YAML may name.

    A behaviour class is a ``py_trees.behaviour.Behaviour`` subclass built as
    ``cls(name=..., **params)``; it declares its parameters in a ``PARAMETERS`` class attribute
    (see ``ksyn_runtime.skills.base``) so that ``ksyn validate`` can check them without running.
    """


@hookspec
def ksyn_commands() -> Iterable[CommandSpec]:
    """Return the CLI subcommands this plugin adds (e.g. ``ksyn hand status``)."""


def lazy(target: str) -> Callable[..., Any]:
    """A factory that imports ``"package.module:attr"`` only when first called.

    Lets a plugin list backends and commands without importing heavy dependencies (open3d,
    pyrealsense2) until they are used, so one missing optional dependency breaks only its backend.
    """
    module_name, _, attr = target.partition(":")

    def factory(*args: Any, **kwargs: Any) -> Any:
        import importlib

        return getattr(importlib.import_module(module_name), attr)(*args, **kwargs)

    factory.__qualname__ = factory.__name__ = f"lazy({target})"
    factory.target = target  # type: ignore[attr-defined]
    return factory
