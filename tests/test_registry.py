"""The plugin registry: discovery, selection by name, broken plugins reported by name."""

from __future__ import annotations

import types

import pytest

from ksyn_runtime import hookimpl
from ksyn_runtime.cli import main
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hookspecs import BackendSpec, CommandSpec
from ksyn_runtime.registry import get_plugin_manager


def _plugin(**hooks) -> types.ModuleType:
    module = types.ModuleType("fake_plugin")
    for name, fn in hooks.items():
        setattr(module, name, hookimpl(fn))
    return module


class Dummy:
    def __init__(self, speed: float = 1.0, clock=None, cell=None) -> None:
        self.speed = speed


def test_backend_selected_by_kind_and_name():
    plugin = _plugin(ksyn_backends=lambda: [BackendSpec(kind="hand", name="dummy", factory=Dummy)])
    reg = get_plugin_manager(extra_plugins=[("fake", plugin)], autoload=False)
    hand = reg.create("hand", "dummy", speed=2.5)
    assert isinstance(hand, Dummy) and hand.speed == 2.5


def test_unknown_backend_lists_installed_names_and_suggests():
    plugin = _plugin(ksyn_backends=lambda: [BackendSpec(kind="hand", name="inspire", factory=Dummy),
                                            BackendSpec(kind="hand", name="sim", factory=Dummy)])
    reg = get_plugin_manager(extra_plugins=[("fake", plugin)], autoload=False)
    with pytest.raises(UserInputError, match=r"no hand backend named 'inspir'; installed: inspire, sim "
                                             r"\(did you mean 'inspire'\?\)"):
        reg.backend("hand", "inspir")


def test_bad_parameters_are_a_user_error():
    plugin = _plugin(ksyn_backends=lambda: [BackendSpec(kind="arm", name="dummy", factory=Dummy)])
    reg = get_plugin_manager(extra_plugins=[("fake", plugin)], autoload=False)
    with pytest.raises(UserInputError, match="arm backend 'dummy': bad parameters"):
        reg.create("arm", "dummy", sped=1)


def test_a_raising_plugin_is_named_and_the_others_still_work():
    def broken():
        raise RuntimeError("driver library missing")

    good = _plugin(ksyn_backends=lambda: [BackendSpec(kind="arm", name="ok", factory=Dummy)])
    bad = _plugin(ksyn_backends=broken)
    reg = get_plugin_manager(extra_plugins=[("good", good), ("bad", bad)], autoload=False)
    assert reg.backend_names("arm") == ["ok"]
    failed = {p.name: p.error for p in reg.plugins if p.error}
    assert failed == {"bad": "ksyn_backends() raised RuntimeError: driver library missing"}


def test_duplicate_backend_is_reported():
    a = _plugin(ksyn_backends=lambda: [BackendSpec(kind="hand", name="x", factory=Dummy)])
    b = _plugin(ksyn_backends=lambda: [BackendSpec(kind="hand", name="x", factory=Dummy)])
    reg = get_plugin_manager(extra_plugins=[("a", a), ("b", b)], autoload=False)
    with pytest.raises(Exception, match="provided by both"):
        reg.backends()


def test_builtin_plugins_are_found_through_entry_points():
    reg = get_plugin_manager()
    names = {p.name for p in reg.plugins}
    assert {"core", "sim", "inspire", "files", "realsense", "baselines"} <= names


def test_cli_user_error_exits_2_with_one_line(monkeypatch, capsys):
    def run(args):
        raise UserInputError("bad value 7 for --speed", path="cell.yaml", line=3, col=5)

    plugin = _plugin(ksyn_commands=lambda: [CommandSpec(path=("boom",), help="fails", configure=lambda p: None,
                                                        run=run)])
    reg = get_plugin_manager(extra_plugins=[("fake", plugin)], autoload=False)
    monkeypatch.setattr("ksyn_runtime.registry._default", reg)
    assert main(["boom"]) == 2
    err = capsys.readouterr().err
    assert err == "ksyn: error: cell.yaml:3:5: bad value 7 for --speed\n"
