"""The wheel's package list and folders; every other setting is in pyproject.toml.

The repository keeps its task library in the user-facing top-level folder `tasks/`, and the wheel
installs it as the package `ksyn_tasks`, so that `ksyn run mount_bulb` finds the shipped tasks from any
folder; each `plugins/ksyn_*` folder is installed as its package. A `packages.find` table cannot rename
a folder, and a hand-written list goes stale when a plugin or subpackage is added, so both are computed
here. Data folders (scenes, cells, layouts, meshes) are listed as namespace packages, as setuptools
expects for package data in subfolders.
"""

from pathlib import Path

from setuptools import find_namespace_packages, setup

NOT_PACKAGES = ["*__pycache__*", "*.egg-info*"]
PLUGINS = sorted(p.name for p in Path("plugins").glob("ksyn_*") if (p / "__init__.py").is_file())


def _packages() -> list[str]:
    core = find_namespace_packages(".", include=["ksyn_runtime", "ksyn_runtime.*"], exclude=NOT_PACKAGES)
    plugins = find_namespace_packages("plugins", include=[f"{name}*" for name in PLUGINS], exclude=NOT_PACKAGES)
    tasks = ["ksyn_tasks", *(f"ksyn_tasks.{p}" for p in find_namespace_packages("tasks", exclude=NOT_PACKAGES))]
    return sorted({*core, *plugins, *tasks})


setup(packages=_packages(),
      package_dir={**{name: f"plugins/{name}" for name in PLUGINS}, "ksyn_tasks": "tasks"})
