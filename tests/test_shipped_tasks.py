"""The shipped task library: found with importlib.resources, run by name from any folder."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from ksyn_runtime.cellconfig import load_cell
from ksyn_runtime.cli import main
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.paths import default_cell, resolve_cell, resolve_task, shipped_task_names, shipped_tasks

ROOT = Path(__file__).resolve().parents[1]


def test_the_library_is_the_tasks_folder_with_its_cell_and_subtrees():
    """In a checkout (editable install) the shipped library is the repository's tasks/ folder."""
    root = shipped_tasks()
    assert root.resolve() == (ROOT / "tasks").resolve()
    assert (root / "lib" / "pick.yaml").is_file() and default_cell() == root / "cells" / "sim.yaml"
    assert shipped_task_names() == sorted(p.stem for p in (ROOT / "tasks").glob("*.yaml"))
    assert shipped_task_names() == ["mount_bulb", "spray_cleanser", "squeeze_lemon"]


def test_names_resolve_to_the_library_and_paths_stay_as_given(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert resolve_task("mount_bulb") == shipped_tasks() / "mount_bulb.yaml"
    assert resolve_task("somewhere/else.yaml") == Path("somewhere/else.yaml")
    (tmp_path / "mount_bulb").write_text("root: {wait: {seconds: 1}}\n")   # a local file wins over the name
    assert resolve_task("mount_bulb") == Path("mount_bulb")
    with pytest.raises(UserInputError, match="'nope' is neither a task file nor a shipped task; shipped tasks: "
                                             "mount_bulb, spray_cleanser, squeeze_lemon"):
        resolve_task("nope")
    with pytest.raises(UserInputError, match="runs as 'ksyn run squeeze_lemon'"):
        resolve_task("squeeze_lemon.yaml")
    with pytest.raises(UserInputError, match="empty task name"):
        resolve_task(" ")


def test_validate_show_and_the_default_cell_work_from_another_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["validate", "mount_bulb", "squeeze_lemon", "spray_cleanser"]) == 0
    out = capsys.readouterr().out
    assert f"{shipped_tasks() / 'mount_bulb.yaml'}: ok" in out
    assert main(["show", "spray_cleanser"]) == 0
    assert "spray_cleanser" in capsys.readouterr().out
    cell = load_cell()
    assert cell.path == str(default_cell()) and cell.backends["hand"].plugin == "sim"
    assert load_cell("sim").path == str(default_cell())           # a shipped cell by name
    assert resolve_cell("mujoco") == shipped_tasks() / "cells" / "mujoco.yaml"
    assert resolve_cell("no_such_cell") == Path("no_such_cell")  # left to the reader's "not found"


def test_an_unknown_name_is_exit_2_listing_the_shipped_tasks(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "no_such_task", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == ("ksyn: error: 'no_such_task' is neither a task file nor a shipped task; shipped tasks: "
                           "mount_bulb, spray_cleanser, squeeze_lemon (or give a path to a .yaml file)")
    assert main(["validate", "mount_bulb", "no_such_task"]) == 2
    assert "1 of 2 file(s) have errors" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def test_sim_scenes_are_package_data_of_the_sim_plugin():
    from ksyn_sim.scene import SCENES_DIR, resolve_scene_path

    assert SCENES_DIR == ROOT / "plugins" / "ksyn_sim" / "scenes"
    assert resolve_scene_path("mount_bulb") == SCENES_DIR / "mount_bulb.yaml"


def test_packaging_metadata_spdx_licence_and_ruff_in_the_dev_group():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    project = meta["project"]
    assert project["license"] == "BSD-3-Clause AND MIT" and project["license-files"][0] == "LICENSE"
    assert (ROOT / "LICENSE").read_text().startswith("BSD 3-Clause License\n\nCopyright (c) 2026, the ksyn authors")
    assert not any(d.startswith("ruff") for deps in project["optional-dependencies"].values() for d in deps)
    assert any(d.startswith("ruff") for d in meta["dependency-groups"]["dev"])
    assert "packages" not in meta["tool"]["setuptools"]      # setup.py computes packages and package_dir
    assert any(d.startswith("python-neo-lzf") for d in project["dependencies"])
