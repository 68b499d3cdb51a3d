"""The core never imports a plugin: plugins provide models, data and commands through the hooks.

- importing every module of `ksyn_runtime` loads no plugin module, and module-level imports inside
  `ksyn_runtime` form no cycle;
- with the sim plugin disabled, the perception and synergy backends fail at connect with one line
  naming the command that makes a model, and nothing is rendered (`ksyn_sim` is never imported);
- a cell of real hardware gets no default model from the sim plugin;
- a plugin's default model, provided through `ksyn_default_model`, is what the backend uses;
- the plugin-dependent benchmarks are registered by their plugins.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import ksyn_runtime
from ksyn_runtime import hookimpl, registry
from ksyn_runtime.errors import UserInputError

ROOT = Path(ksyn_runtime.__file__).resolve().parent
PLUGIN_PACKAGES = ("ksyn_sim", "ksyn_baselines", "ksyn_inspire", "ksyn_files", "ksyn_realsense")


def _core_modules() -> list[str]:
    out = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        if parts[-1] != "__main__":
            out.append(".".join(parts))
    return out


def test_importing_every_core_module_loads_no_plugin():
    """A fresh interpreter imports all of `ksyn_runtime`; no plugin package ends up in sys.modules."""
    code = (
        "import importlib, json, sys\n"
        f"for name in {_core_modules()!r}:\n"
        "    importlib.import_module(name)\n"
        f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {PLUGIN_PACKAGES!r})))\n"
    )
    env = {**os.environ, "KSYN_NO_AUTOLOAD": "1"}
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert run.returncode == 0, run.stderr[-2000:]
    assert json.loads(run.stdout.strip().splitlines()[-1]) == []
    assert len(_core_modules()) > 60           # the walk found the package, not an empty folder


def test_no_core_source_names_a_plugin():
    """No file of the core mentions a plugin package, docstrings included."""
    found = [f"{p.relative_to(ROOT.parent)}:{i}" for p in ROOT.rglob("*.py")
             for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
             if any(name in line for name in PLUGIN_PACKAGES)]
    assert found == []


def _core_imports(path: Path, module: str, known: set[str]) -> set[str]:
    """Core modules `module` imports anywhere (module level or inside functions)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name in known)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            for a in node.names:
                if f"{node.module}.{a.name}" in known:
                    out.add(f"{node.module}.{a.name}")
                elif node.module in known:
                    out.add(node.module)
    # a package and its own submodules are not a circle: Python orders those itself
    return {d for d in out if d != module and not module.startswith(d + ".") and not d.startswith(module + ".")}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles_in_the_core():
    """Imports between core modules, lazy ones inside functions included, form no circle."""
    paths = {}
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        paths[".".join(parts)] = path
    known = set(paths)
    graph = {m: _core_imports(p, m, known) for m, p in paths.items()}
    assert _cycles(graph) == []
    assert "ksyn_runtime.perception.classifier" in graph["ksyn_runtime.perception.recognition"]


_CELL = {"name": "sim", "sensor": {"plugin": "sim"}, "hand": {"plugin": "sim", "params": {"spec": "inspire"}},
         "arm": {"plugin": "sim"}}
_REAL_CELL = {"name": "real", "sensor": {"plugin": "realsense"}, "hand": {"plugin": "inspire"},
              "arm": {"plugin": "ur"}}


def test_without_the_sim_plugin_backends_name_the_training_commands():
    """KSYN_DISABLE_PLUGINS=sim: connect fails with one line naming the command, and nothing renders."""
    code = (
        "import json, sys\n"
        "from ksyn_runtime.errors import UserInputError\n"
        "from ksyn_runtime.perception.backend import KsynPerception\n"
        "from ksyn_runtime.synergy.backend import KernelizedSynergyBackend\n"
        f"cell = {_CELL!r}\n"
        "out = {}\n"
        "for kind, backend in (('perception', KsynPerception(cell=cell)),\n"
        "                      ('synergy', KernelizedSynergyBackend(cell=cell))):\n"
        "    try:\n"
        "        backend.connect()\n"
        "        out[kind] = 'connected'\n"
        "    except UserInputError as exc:\n"
        "        out[kind] = str(exc)\n"
        "out['sim_modules'] = sorted(m for m in sys.modules if m.startswith('ksyn_sim'))\n"
        "print(json.dumps(out))\n"
    )
    env = {**os.environ, "KSYN_DISABLE_PLUGINS": "sim"}
    env.pop("KSYN_NO_AUTOLOAD", None)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert run.returncode == 0, run.stderr[-2000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert "ksyn train perception --out" in out["perception"] and "\n" not in out["perception"]
    assert "ksyn train synergies" in out["synergy"] and "'inspire'" in out["synergy"]
    assert out["sim_modules"] == []


def test_default_classifier_without_the_sim_plugin_names_the_command():
    """What `ksyn detect --model default` loads, with the sim plugin disabled: a one-line error naming
    the command."""
    env = {**os.environ, "KSYN_DISABLE_PLUGINS": "sim"}
    env.pop("KSYN_NO_AUTOLOAD", None)
    code = ("import sys\nfrom ksyn_runtime.perception.backend import load_classifier\n"
            "from ksyn_runtime.errors import UserInputError\n"
            "try:\n    load_classifier(None)\nexcept UserInputError as exc:\n    print(exc); sys.exit(2)\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert run.returncode == 2 and "ksyn train perception" in run.stdout, (run.stdout, run.stderr[-1000:])


def test_sim_plugin_gives_a_real_cell_no_default_model():
    """The sim plugin answers for a simulated cell only: a cell of real hardware gets None, so its
    backends fail at connect instead of training on simulated data."""
    reg = registry.get_plugin_manager(autoload=True)
    assert reg.default_model("perception", None, _REAL_CELL) is None
    assert reg.default_model("synergy", "inspire", _REAL_CELL) is None
    assert reg.training_data("synergy", "inspire", _REAL_CELL, objects=["bulb"], per_object=2) is None
    assert reg.default_model("synergy", "allegro", _CELL) is None          # a hand it has no demonstrator for
    from ksyn_sim.provide import simulated

    assert simulated(None) and simulated({}) and simulated({**_REAL_CELL, "arm": {"plugin": "sim"}})
    assert not simulated(_REAL_CELL)
    demos = reg.training_data("synergy", "inspire", _CELL, objects=["bulb"], per_object=2, seed=3)
    assert len(demos) == 2 * 5 and {d.object for d in demos} == {"bulb"}   # own + precision grasp, 3 manipulations
    with pytest.raises(ValueError, match="unknown model kind 'hand'"):
        reg.default_model("hand", "inspire", _CELL)


def test_a_plugins_default_model_is_what_the_backend_uses(monkeypatch):
    """A test plugin provides a perception model through the hook; the backend loads that model,
    the cell it is asked for is the backend's."""
    from ksyn_runtime.perception.backend import KsynPerception
    from ksyn_runtime.perception.classifier import Classifier

    rng = np.random.default_rng(0)
    X = np.concatenate([rng.normal(loc=k, scale=0.1, size=(5, 4)) for k in range(3)])
    model = Classifier.fit(X, [c for c in ("a", "b", "c") for _ in range(5)], cv=2)
    asked = []
    fake = types.ModuleType("fake_provider")

    @hookimpl
    def ksyn_default_model(kind, hand, cell, progress):
        asked.append((kind, hand, cell["name"]))
        return model if kind == "perception" else None

    fake.ksyn_default_model = ksyn_default_model
    monkeypatch.setattr(registry, "_default", registry.get_plugin_manager([("fake", fake)], autoload=False))
    backend = KsynPerception(cell={"name": "cell-x"})
    backend.connect()
    assert backend.classifier is model and asked == [("perception", None, "cell-x")]
    from ksyn_runtime.synergy.backend import KernelizedSynergyBackend

    with pytest.raises(UserInputError, match="ksyn train synergies DEMOS --out models/inspire.ksyn.npz"):
        KernelizedSynergyBackend(cell={"name": "cell-x", "hand": {"plugin": "inspire"}}).connect()


def test_plugin_benchmarks_are_registered_by_their_plugins():
    """`bench perception` comes from the sim plugin, `bench synergies` from the baselines plugin,
    the core's benches from the core."""
    reg = registry.get_plugin_manager(autoload=True)
    owner = {}
    for plugin, result in reg._call_each("ksyn_commands"):
        for spec in result:
            owner[spec.path] = plugin
    assert owner[("bench", "perception")] == "sim"
    assert owner[("bench", "synergies")] == "baselines"
    assert owner[("bench", "hand")] == "inspire"
    assert {owner[("bench", k)] for k in ("kmp", "tree", "bus")} == {"core"}
    assert owner[("train", "perception")] == owner[("train", "synergies")] == "core"
