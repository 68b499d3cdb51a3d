"""The plugin contract of ksyn (pluggy hook specifications).

A plugin is a module registered under the entry-point group `ksyn`; it implements any of the hooks
below with `@ksyn_runtime.hookimpl`. The built-in backends in `plugins/` are registered exactly so.

The listing hooks (`ksyn_backends`, `ksyn_skills`, `ksyn_commands`) are called with keyword
arguments and return iterables; the registry gathers every plugin's answer (no `firstresult`: two
plugins may both provide backends, and a clash of the same kind and name is reported by the registry
rather than silently resolved by call order).

The providing hooks (`ksyn_default_model`, `ksyn_training_data`) are `firstresult`: the core
asks one question ("a default synergy model for this hand on this cell?") and the first plugin that
answers with something other than None is used. A plugin that has no answer returns None. The core
never imports a plugin to get these things; with no plugin answering it fails with a message naming
the command that makes what is missing.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import pluggy

hookspec = pluggy.HookspecMarker("ksyn")

#: The backend kinds a cell is made of (DESIGN.md §3).
BACKEND_KINDS: tuple[str, ...] = ("sensor", "perception", "synergy", "hand", "arm")
#: Kinds a cell may name but need not: `teleop` (a source of human hand keypoints, for `ksyn teach`).
OPTIONAL_KINDS: tuple[str, ...] = ("teleop",)
#: Every kind a plugin may provide a backend of.
ALL_KINDS: tuple[str, ...] = BACKEND_KINDS + OPTIONAL_KINDS

#: The kinds of model (and of training data) a plugin may provide through the providing hooks.
MODEL_KINDS: tuple[str, ...] = ("perception", "synergy")


@dataclass(frozen=True, kw_only=True)
class BackendSpec:
    """One backend a plugin provides.

    `factory(**params)` builds the backend from the cell config's parameters for that kind (plus
    `clock` and `cell` keyword arguments the runtime passes to every backend); it must not touch
    hardware: that happens in `connect()`.
    """

    kind: str                      # one of ALL_KINDS
    name: str                      # the name a cell file selects it by, e.g. "sim", "inspire"
    factory: Callable[..., Any]    # builds the backend object
    description: str = ""          # one line for `ksyn plugins`
    #: For a hand backend: the published hand spec (`ksyn_hands`) it drives when the cell's
    #: `hand.params.spec` names none ("" = a spec named like the backend).
    hand_spec: str = ""
    #: Backends of one plugin that share an in-process world (e.g. a physics simulation): a non-empty
    #: name here makes `ksyn serve` of one of them serve every backend of the cell with the same
    #: plugin and `world` from its process, so the world is not split across processes.
    world: str = ""


@dataclass(frozen=True, kw_only=True)
class CommandSpec:
    """One CLI subcommand a plugin adds, e.g. `("hand", "status")` -> `ksyn hand status`.

    `configure(parser)` adds the arguments; `run(args)` does the work and returns the exit code.
    Raise `UserInputError` for user mistakes: the CLI prints it and exits 2. `examples` are typical
    command lines, shown at the end of the command's `--help`.
    """

    path: tuple[str, ...]
    help: str
    configure: Callable[[Any], None]
    run: Callable[[Any], int]
    description: str = ""
    group_help: dict[str, str] = field(default_factory=dict)   # help for intermediate words
    examples: tuple[str, ...] = ()      # command lines `--help` shows under "examples:"


@hookspec
def ksyn_backends() -> Iterable[BackendSpec]:
    """Return the backends this plugin provides (sensor, perception, synergy, hand, arm).

    Example:

        @hookimpl
        def ksyn_backends():
            return [BackendSpec(kind="hand", name="sim", factory=SimHand)]
    """


@hookspec
def ksyn_skills() -> Iterable[tuple[str, type]]:
    """Return `(yaml_name, behaviour_class)` pairs: skills a task YAML may name.

    A behaviour class is a `py_trees.behaviour.Behaviour` subclass built as
    `cls(name=..., **params)`; it declares its parameters in a `PARAMETERS` class attribute
    (see `ksyn_runtime.skills.base`) so that `ksyn validate` can check them without running.
    """


@hookspec
def ksyn_hands() -> Iterable[Any]:
    """Return the hands this plugin describes, as `ksyn_runtime.hands.HandSpec` objects.

    A cell names its hand's spec by name (the hand backend's `spec` parameter, else the backend's
    own name); skills, demonstrations, training and the simulated hand look it up with
    `Registry.hand_spec(name)`. Example:

        @hookimpl
        def ksyn_hands():
            from my_hand.spec import SPEC
            return [SPEC]
    """


@hookspec
def ksyn_commands() -> Iterable[CommandSpec]:
    """Return the CLI subcommands this plugin adds (e.g. `ksyn hand status`)."""


@hookspec(firstresult=True)
def ksyn_default_model(kind: str, hand: str | None, cell: dict[str, Any] | None,
                       progress: Callable[[str], None] | None) -> Any:
    """Return the default model of `kind` for `hand` on `cell`, or None when this plugin has none.

    Asked when a cell's perception or synergy backend has no model file configured, and by
    `ksyn detect --model default`. `kind` is one of `MODEL_KINDS`: for "synergy" the answer is a
    `ksyn_runtime.synergy.model.SynergyModel` of `hand` (a hand spec name, e.g. "inspire"); for
    "perception" (`hand` is None) a `ksyn_runtime.perception.classifier.Classifier`. A path of a
    model file is accepted too and loaded by the core. `cell` is the cell as backends receive it
    (`CellConfig.to_dict()`), or None outside a cell (a CLI command). The plugin that builds a
    model owns its cache (`ksyn_runtime.paths.cache_dir()` and `cache_key`); `progress` takes
    one-line messages while it builds (it may be None).

    Example:
        A plugin that ships a trained synergy model for its own hand:

            @hookimpl
            def ksyn_default_model(kind, hand, cell, progress):
                if kind == "synergy" and hand == "allegro":
                    return importlib.resources.files("ksyn_allegro") / "allegro.ksyn.npz"
                return None
    """


@hookspec(firstresult=True)
def ksyn_training_data(kind: str, hand: str | None, cell: dict[str, Any] | None,
                       options: dict[str, Any]) -> Any:
    """Return training (or evaluation) data of `kind`, or None when this plugin has none.

    For "synergy": a list of `ksyn_runtime.synergy.demos.Demonstration` of `hand`. Options the
    core and the built-in plugins pass: `objects` (names of `ksyn_runtime.objects`), `per_object`
    (demonstrations per object and primitive), `seed`, `progress` (a callable or None).

    For "perception" (`hand` is None): a `ksyn_runtime.perception.classifier.Dataset` of
    recognition features, one row per object instance. Options: `objects`, `n_orientations`
    (instances per object), `seed`, `segmentation` ("pipeline" or "ground-truth"), `viewpoints`
    ("random" or "fixed"), `fallback` (take a missed instance's ground-truth segment), `progress`.

    A plugin ignores options it does not know and returns None for kinds or hands it cannot
    provide. `cell` is as in `ksyn_default_model`.

    Example:
        A plugin that serves recorded demonstrations of its hand:

            @hookimpl
            def ksyn_training_data(kind, hand, cell, options):
                if kind == "synergy" and hand == "allegro":
                    return load_demos([DEMO_DIR])
                return None
    """


def lazy(target: str) -> Callable[..., Any]:
    """A factory that imports `"package.module:attr"` only when first called.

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


@hookspec
def ksyn_retargeting() -> Iterable[Any]:
    """Return the hand-tracking retargeting setups this plugin publishes, one per hand and method.

    Each is a `ksyn_runtime.teleop.config.VectorRetargetConfig` naming its hand (the `HandSpec`
    name) and method (`vector`, the default, or `dexpilot`): the robot links and human keypoints
    that span the vectors to match, the scaling from a person's hand, filter settings and the map
    from URDF joints to the spec's joints.
    """
