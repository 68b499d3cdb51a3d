"""`ksyn plugins`: every backend and skill with origin; broken plugins named with their error."""

from __future__ import annotations

import json
import types
from importlib import metadata

import bus_fakes
import pytest

import ksyn_runtime.plugin as core_plugin
from ksyn_runtime import hookimpl
from ksyn_runtime import registry as registry_mod
from ksyn_runtime.cli import main as ksyn_main
from ksyn_runtime.cli.cmd_plugins import collect, render


def broken_hook_plugin() -> types.ModuleType:
    module = types.ModuleType("broken_hooks")

    @hookimpl
    def ksyn_backends():
        raise RuntimeError("the vendor SDK is not installed")

    module.ksyn_backends = ksyn_backends
    return module


@pytest.fixture
def registry(monkeypatch):
    """Autoload on, but the only entry point is a third party's that fails to import; plus in-process plugins."""
    bad_ep = metadata.EntryPoint(name="thirdparty", value="ksyn_no_such_module_xyz.plugin", group="ksyn")
    monkeypatch.setattr(registry_mod, "_entry_points", lambda: [bad_ep])
    monkeypatch.delenv("KSYN_NO_AUTOLOAD", raising=False)
    monkeypatch.delenv("KSYN_DISABLE_PLUGINS", raising=False)
    reg = registry_mod.get_plugin_manager(extra_plugins=[
        ("fake", bus_fakes.make_plugin()), ("broken", broken_hook_plugin()), ("core", core_plugin)], autoload=True)
    monkeypatch.setattr(registry_mod, "_default", reg)
    return reg


def test_listing_names_failed_plugins_and_keeps_the_others(registry):
    listing = collect(registry)
    by_name = {p["name"]: p for p in listing["plugins"]}
    assert "ksyn_no_such_module_xyz" in by_name["thirdparty"]["error"]
    assert by_name["thirdparty"]["error"].startswith("ModuleNotFoundError")
    assert "the vendor SDK is not installed" in by_name["broken"]["error"]
    assert by_name["fake"]["error"] is None
    fakes = [b for b in listing["backends"] if b["plugin"] == "fake"]
    assert sorted(b["kind"] for b in fakes) == ["arm", "hand", "perception", "sensor", "synergy"]
    assert all(b["origin"] == "registered in process" for b in fakes)


def test_text_table_lists_kinds_and_failures(registry):
    text = render(collect(registry))
    assert "KIND" in text.splitlines()[0] and "ORIGIN" in text.splitlines()[0]
    assert any(line.split()[:3] == ["hand", "fake", "fake"] for line in text.splitlines())
    assert "thirdparty" in text and "FAILED: ModuleNotFoundError" in text
    assert "broken" in text and "FAILED: ksyn_backends() raised RuntimeError" in text


def test_cli_json_output(registry, capsys):
    assert ksyn_main(["plugins", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"backends", "skills", "plugins"} <= set(out)
    failed = {p["name"] for p in out["plugins"] if p["error"]}
    assert {"thirdparty", "broken"} <= failed and "fake" not in failed
    for entry in out["backends"] + out["skills"]:
        assert {"kind", "name", "plugin", "version", "origin"} <= set(entry)


def test_skills_carry_their_plugin():
    """Skills are listed with the plugin that provides them (here a test plugin, not autoloaded)."""
    module = types.ModuleType("skills_plugin")

    class Wave:
        pass

    @hookimpl
    def ksyn_skills():
        return [("wave", Wave)]

    module.ksyn_skills = ksyn_skills
    reg = registry_mod.get_plugin_manager(extra_plugins=[("waver", module)], autoload=False)
    listing = collect(reg)
    assert [(s["name"], s["plugin"], s["kind"]) for s in listing["skills"]] == [("wave", "waver", "skill")]
    assert listing["skills"][0]["class"].endswith("Wave")
