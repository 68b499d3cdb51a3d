"""Plugin manager: entry-point discovery, selection of backends by kind and name, clear errors.

`get_plugin_manager()` adds the hook specs, loads every module of the entry-point group `ksyn`
(the built-ins in `plugins/` are registered there exactly like a third party's), and remembers the
plugins that failed to import so that `ksyn plugins` can report them by name while the others work.
Set `KSYN_DISABLE_PLUGINS=name1,name2` to block plugins by entry-point name, or
`KSYN_NO_AUTOLOAD=1` to load none (tests register what they need).
"""

from __future__ import annotations

import difflib
import os
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from typing import Any

import pluggy

from ksyn_runtime import hookspecs
from ksyn_runtime.errors import PluginError, UserInputError
from ksyn_runtime.hookspecs import ALL_KINDS, MODEL_KINDS, BackendSpec, CommandSpec

ENTRY_POINT_GROUP = "ksyn"


@dataclass(frozen=True)
class PluginInfo:
    """What `ksyn plugins` shows about one loaded (or failed) plugin."""

    name: str
    module: str
    version: str
    origin: str            # distribution name, or "registered in process"
    error: str | None = None


class Registry:
    """The loaded plugins and what they provide."""

    def __init__(self, pm: pluggy.PluginManager, plugins: list[PluginInfo]) -> None:
        self.pm = pm
        self.plugins = plugins
        self._backends: dict[tuple[str, str], tuple[BackendSpec, str]] | None = None
        self._skills: dict[str, tuple[type, str]] | None = None
        self._hands: dict[str, tuple[Any, str]] | None = None
        self._retarget: dict[tuple[str, str], tuple[Any, str]] | None = None

    # -- backends -----------------------------------------------------------------------------
    def backends(self) -> dict[tuple[str, str], tuple[BackendSpec, str]]:
        """Every backend as `{(kind, name): (spec, plugin_name)}`."""
        if self._backends is None:
            def check(spec: BackendSpec, plugin: str) -> None:
                if spec.kind not in ALL_KINDS:
                    raise PluginError(f"plugin {plugin!r} provides a backend of unknown kind "
                                      f"{spec.kind!r}; kinds are {', '.join(ALL_KINDS)}", plugin)

            self._backends = self._collect("ksyn_backends", lambda s: (s.kind, s.name),
                                           lambda s: f"{s.kind} backend {s.name!r} is provided", check)
        return self._backends

    def backend_names(self, kind: str) -> list[str]:
        return sorted(name for (k, name) in self.backends() if k == kind)

    def backend(self, kind: str, name: str) -> BackendSpec:
        """The backend spec of `kind` called `name`; an error lists the installed names."""
        if kind not in ALL_KINDS:
            raise UserInputError(f"unknown backend kind {kind!r}; kinds are {', '.join(ALL_KINDS)}")
        try:
            return self.backends()[(kind, name)][0]
        except KeyError:
            raise self._not_found(f"no {kind} backend named {name!r}; installed", name,
                                  self.backend_names(kind)) from None

    def create(self, kind: str, name: str, **params: Any) -> Any:
        """Build backend `kind`/`name` from its parameters."""
        spec = self.backend(kind, name)
        try:
            return spec.factory(**params)
        except TypeError as exc:
            raise UserInputError(f"{kind} backend {name!r}: bad parameters: {exc}") from exc

    # -- hands ----------------------------------------------------------------------------------
    def hands(self) -> dict[str, Any]:
        """Every published hand as `{name: HandSpec}` (from the `ksyn_hands` hook)."""
        if self._hands is None:
            from ksyn_runtime.hands.spec import HandSpec

            def check(spec: Any, plugin: str) -> None:
                if not isinstance(spec, HandSpec):
                    raise PluginError(f"plugin {plugin!r}: ksyn_hands() must return HandSpec objects, got "
                                      f"{type(spec).__name__}", plugin)

            self._hands = self._collect("ksyn_hands", lambda s: s.name,
                                        lambda s: f"hand {s.name!r} is published", check)
        return {name: spec for name, (spec, _) in self._hands.items()}

    def hand_plugins(self) -> dict[str, str]:
        """Which plugin publishes each hand, as `{hand_name: plugin_name}`."""
        self.hands()
        return {name: plugin for name, (_, plugin) in (self._hands or {}).items()}

    def hand_spec(self, name: str) -> Any:
        """The `HandSpec` called `name`; a UserInputError lists the published hands."""
        hands = self.hands()
        try:
            return hands[name]
        except KeyError:
            raise self._not_found(f"no hand spec named {name!r}; published", str(name), sorted(hands)) from None

    def _not_found(self, what: str, name: str, known: list[str]) -> UserInputError:
        """The error for a name nobody provides: the known names, a close match, and broken plugins."""
        msg = f"{what}: {', '.join(known) or 'none'}"
        hint = difflib.get_close_matches(name, known, n=1)
        if hint:
            msg += f" (did you mean {hint[0]!r}?)"
        failed = [p for p in self.plugins if p.error]
        if failed:
            msg += "; plugins that failed to load: " + ", ".join(p.name for p in failed)
        return UserInputError(msg)

    # -- retargeting --------------------------------------------------------------------------
    def retarget_configs(self) -> dict[str, dict[str, Any]]:
        """Every published retargeting setup as `{hand_name: {method: VectorRetargetConfig}}`."""
        if self._retarget is None:
            self._retarget = self._collect("ksyn_retargeting", lambda c: (c.hand, c.method),
                                           lambda c: f"{c.method} retargeting for hand {c.hand!r} is published")
        out: dict[str, dict[str, Any]] = {}
        for (hand, method), (config, _) in self._retarget.items():
            out.setdefault(hand, {})[method] = config
        return out

    def retarget_config(self, hand: str, method: str = "vector") -> Any:
        """The retargeting setup of hand `hand` by `method`; a UserInputError lists what is published."""
        configs = self.retarget_configs()
        if hand not in configs:
            raise UserInputError(f"no retargeting setup for hand {hand!r} (a hand plugin publishes one through "
                                 f"ksyn_retargeting); hands with one: {', '.join(sorted(configs)) or 'none'}")
        if method not in configs[hand]:
            raise UserInputError(f"no {method!r} retargeting setup for hand {hand!r}; it has: "
                                 f"{', '.join(sorted(configs[hand]))}")
        return configs[hand][method]

    # -- skills and commands ------------------------------------------------------------------
    def skills(self) -> dict[str, type]:
        """Every skill as `{yaml_name: behaviour_class}`."""
        if self._skills is None:
            pairs = self._collect("ksyn_skills", lambda item: item[0], lambda item: f"skill {item[0]!r} is provided")
            self._skills = {name: (item[1], plugin) for name, (item, plugin) in pairs.items()}
        return {name: cls for name, (cls, _) in self._skills.items()}

    def skill_plugins(self) -> dict[str, str]:
        """Which plugin provides each skill, as `{yaml_name: plugin_name}` (for `ksyn plugins`)."""
        self.skills()
        return {name: plugin for name, (_, plugin) in (self._skills or {}).items()}

    def commands(self) -> list[CommandSpec]:
        out: list[CommandSpec] = []
        for _plugin, result in self._call_each("ksyn_commands"):
            out.extend(result or ())
        return out

    # -- what plugins provide on request ------------------------------------------------------
    def default_model(self, kind: str, hand: str | None = None, cell: dict[str, Any] | None = None,
                      progress: Any = None) -> Any:
        """The first plugin's default model of `kind` for `hand` on `cell`, or None (no plugin has one).

        See `hookspecs.ksyn_default_model`. A plugin's error while building the model propagates.
        """
        _check_model_kind(kind)
        return self.pm.hook.ksyn_default_model(kind=kind, hand=hand, cell=cell, progress=progress)

    def training_data(self, kind: str, hand: str | None = None, cell: dict[str, Any] | None = None,
                      **options: Any) -> Any:
        """The first plugin's training data of `kind` (see `hookspecs.ksyn_training_data`), or None."""
        _check_model_kind(kind)
        return self.pm.hook.ksyn_training_data(kind=kind, hand=hand, cell=cell, options=options)

    def _collect(self, hook: str, key: Callable[[Any], Any], says: Callable[[Any], str],
                 check: Callable[[Any, str], None] | None = None) -> dict[Any, tuple[Any, str]]:
        """Every item the plugins return from `hook`, as `{key(item): (item, plugin)}`; `check(item, plugin)`
        may refuse one, and two plugins giving the same key are refused with `says(item)` naming it."""
        found: dict[Any, tuple[Any, str]] = {}
        for plugin, result in self._call_each(hook):
            for item in result or ():
                if check is not None:
                    check(item, plugin)
                k = key(item)
                if k in found:
                    raise PluginError(f"{says(item)} by both {found[k][1]!r} and {plugin!r}", plugin)
                found[k] = (item, plugin)
        return found

    def _call_each(self, hook: str):
        """Call `hook` on each plugin separately, so one broken plugin is named, not fatal."""
        for plugin in self.pm.get_plugins():
            impl = getattr(plugin, hook, None)
            if impl is None:
                continue
            name = self.pm.get_name(plugin) or repr(plugin)
            try:
                yield name, impl()
            except Exception as exc:  # a broken plugin must not break the others
                self._mark_failed(name, f"{hook}() raised {type(exc).__name__}: {exc}")

    def _mark_failed(self, name: str, error: str) -> None:
        self.plugins = [PluginInfo(p.name, p.module, p.version, p.origin, error) if p.name == name else p
                        for p in self.plugins]


def _check_model_kind(kind: str) -> None:
    if kind not in MODEL_KINDS:
        raise ValueError(f"unknown model kind {kind!r}; kinds are {', '.join(MODEL_KINDS)}")


def _entry_points() -> list[metadata.EntryPoint]:
    return sorted(metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda ep: ep.name)


def get_plugin_manager(extra_plugins: list[tuple[str, Any]] | None = None,
                       autoload: bool | None = None) -> Registry:
    """Build the plugin manager: specs, entry-point plugins, then `extra_plugins`.

    Entry points are loaded in name order; hook calls then run in pluggy's LIFO order, which only
    matters for the order of listings and for which plugin answers a `firstresult` hook first
    (the one registered last).
    """
    pm = pluggy.PluginManager(ENTRY_POINT_GROUP)
    pm.add_hookspecs(hookspecs)
    infos: list[PluginInfo] = []
    if autoload is None:
        autoload = os.environ.get("KSYN_NO_AUTOLOAD", "") not in ("1", "true", "yes")
    blocked = {b.strip() for b in os.environ.get("KSYN_DISABLE_PLUGINS", "").split(",") if b.strip()}
    if autoload:
        for ep in _entry_points():
            if ep.name in blocked:
                continue
            dist = getattr(ep, "dist", None)
            version = dist.version if dist is not None else "?"
            origin = dist.metadata["Name"] if dist is not None else "?"
            try:
                module = ep.load()
            except Exception as exc:  # report by name, keep the others
                last = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
                where = f" ({last.filename}:{last.lineno})" if last else ""
                infos.append(PluginInfo(ep.name, ep.value, version, origin,
                                        f"{type(exc).__name__}: {exc}{where}"))
                continue
            pm.register(module, name=ep.name)
            infos.append(PluginInfo(ep.name, ep.value, version, origin))
    for name, module in extra_plugins or ():
        pm.register(module, name=name)
        infos.append(PluginInfo(name, getattr(module, "__name__", repr(module)), "-", "registered in process"))
    pm.check_pending()
    return Registry(pm, infos)


_default: Registry | None = None


def default_registry() -> Registry:
    """The process-wide registry, built on first use."""
    global _default
    if _default is None:
        _default = get_plugin_manager()
    return _default
