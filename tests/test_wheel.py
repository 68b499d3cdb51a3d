"""The wheel runs anywhere: build it, install it into a fresh venv, run a shipped task from a temp folder.

The build happens in a copy of the sources (a build writes `build/` and `*.egg-info/` beside them, and
tests must not write into the checkout), offline (`--no-build-isolation`, setuptools from the test
extra). The fresh venv (`python -m venv`, no system site-packages) gets the wheel with `--no-deps`;
its dependencies come from the test environment's site-packages through a `.pth` file placed after
the venv's own site-packages, so the wheel's `ksyn_runtime` and `ksyn_tasks` are the ones imported (the
test checks that) and nothing is downloaded. That `.pth` line only adds the folder: the test
environment's editable-install hooks in it are not run.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: What a build of the wheel reads from the checkout.
SOURCES = ("pyproject.toml", "setup.py", "README.md", "LICENSE", "ksyn_runtime", "plugins", "tasks")

pytestmark = pytest.mark.slow


def _copy_sources(dest: Path) -> Path:
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build", "dist")
    for name in SOURCES:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=ignore)
        else:
            shutil.copy2(src, dest / name)
    return dest


def _clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env.update(extra)
    return env


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """The built wheel and the build's verbose output."""
    src = _copy_sources(tmp_path_factory.mktemp("src"))
    dist = tmp_path_factory.mktemp("dist")
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "-v", "--no-deps", "--no-build-isolation",
                            "--no-index", "-w", str(dist), str(src)],
                           capture_output=True, text=True, env=_clean_env(), timeout=300)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    wheels = list(dist.glob("ksyn-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0], build.stdout + build.stderr


def test_wheel_ships_the_task_library_scenes_licence_and_spdx_metadata(wheel):
    path, log = wheel
    names = set(zipfile.ZipFile(path).namelist())
    repo_tasks = {p.relative_to(ROOT / "tasks").as_posix() for p in (ROOT / "tasks").rglob("*.yaml")}
    assert {f"ksyn_tasks/{n}" for n in repo_tasks} <= names
    assert "ksyn_tasks/cells/sim.yaml" in names and "ksyn_tasks/lib/pick.yaml" in names
    assert {f"ksyn_sim/scenes/{p.name}" for p in (ROOT / "plugins" / "ksyn_sim" / "scenes").glob("*.yaml")} <= names
    # Every data file beside the code (scenes, layouts, the INSPIRE URDF and meshes...) is in the wheel.
    data = {(root, p) for root in [ROOT / "ksyn_runtime", *(ROOT / "plugins").glob("ksyn_*")]
            for p in root.rglob("*") if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts}
    expected = {f"{root.name}/{p.relative_to(root).as_posix()}" for root, p in data}
    assert expected <= names, sorted(expected - names)
    assert "ksyn_sim/scenes/mount_bulb.yaml" in expected
    meta = zipfile.ZipFile(path).read("ksyn-0.1.0.dist-info/METADATA").decode()
    assert "License-Expression: BSD-3-Clause AND MIT" in meta
    assert "License-File: LICENSE" in meta
    assert "ksyn-0.1.0.dist-info/licenses/LICENSE" in names
    third = "plugins/ksyn_inspire/third_party/inspire_hand"
    assert {f"ksyn-0.1.0.dist-info/licenses/{third}/{n}" for n in ("LICENSE-dex-urdf", "NOTICE-inspire.txt")} <= names
    assert not any(n.startswith(("tasks/", "tests/")) for n in names)   # no generic top-level names
    assert "Requires-Dist: ruff" not in meta                             # ruff is a dev group, not an extra
    assert "DeprecationWarning" not in log and "deprecated" not in log.lower(), log[-3000:]


def test_installed_wheel_runs_a_shipped_task_from_a_temporary_folder(wheel, tmp_path):
    path, _ = wheel
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    install = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps",
                              "--no-index", str(path)], capture_output=True, text=True, env=_clean_env(),
                             timeout=300)
    assert install.returncode == 0, install.stderr[-3000:]
    test_paths = dict.fromkeys([sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]])
    (site / "zz_test_environment.pth").write_text("".join(f"{p}\n" for p in test_paths))

    work = tmp_path / "work"
    work.mkdir()
    env = _clean_env()
    where = subprocess.run([str(py), "-c", "import ksyn_runtime, ksyn_tasks, ksyn_sim; from ksyn_runtime.paths "
                            "import default_cell; print(ksyn_runtime.__file__); print(ksyn_tasks.__file__); "
                            "print(ksyn_sim.__file__); print(default_cell())"],
                           cwd=work, env=env, check=True, capture_output=True, text=True).stdout.split()
    assert all(Path(p).is_relative_to(site) for p in where), where

    ksyn = str(venv / "bin" / "ksyn")
    validate = subprocess.run([ksyn, "validate", "mount_bulb", "squeeze_lemon", "spray_cleanser"], cwd=work,
                              env=env, capture_output=True, text=True, timeout=120)
    assert validate.returncode == 0, validate.stderr
    assert f"{site / 'ksyn_tasks' / 'mount_bulb.yaml'}: ok" in validate.stdout

    unknown = subprocess.run([ksyn, "run", "no_such_task"], cwd=work, env=env, capture_output=True, text=True,
                             timeout=120)
    assert unknown.returncode == 2
    assert "shipped tasks: mount_bulb, spray_cleanser, squeeze_lemon" in unknown.stderr
    assert "Traceback" not in unknown.stderr

    run = subprocess.run([ksyn, "run", "mount_bulb", "--json", "--quiet", "--rate", "8"], cwd=work, env=env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-3000:]
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["status"] == "SUCCESS" and result["task"] == "mount_bulb"
    assert (work / result["log"]).is_file()                      # the log went to the temporary folder
