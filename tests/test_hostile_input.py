"""A catalogue of hostile files and flags: each is a clear `file:line:col: message` (or one line) and exit 2.

Never a traceback, never a hang, never a read outside the folders a task may use.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path

import pytest

from ksyn_runtime import safeyaml
from ksyn_runtime.cli import main
from ksyn_runtime.tasks.validate import MAX_INCLUDES

ROOT = Path(__file__).resolve().parents[1]
TASK = """\
task: ok
root:
  sequence:
    memory: true
    children:
      - detect: {label: bulb}
"""

LAUGHS = "a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"a{i}: &a{i} [*a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, "
    f"*a{i - 1}, *a{i - 1}]\n" for i in range(1, 9))
MERGES = "m0: &m0 {k0: 1}\n" + "".join(
    f"m{i}: &m{i} {{<<: [*m{i - 1}, *m{i - 1}], k{i}: 1}}\n" for i in range(1, 40))


def _write(path: Path, text: str | bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


def _task_including(path: Path, target: str) -> Path:
    return _write(path, TASK.replace("      - detect: {label: bulb}", f"      - include: {target}"))


# -- the catalogue: name -> builder(tmp) returning the argv -----------------------------------------
def billion_laughs_task(tmp: Path) -> list[str]:
    f = _write(tmp / "laughs.yaml", LAUGHS + TASK)
    assert len(f.read_bytes()) < 900
    return ["validate", str(f)]


def billion_laughs_cell(tmp: Path) -> list[str]:
    cell = _write(tmp / "cell.yaml", LAUGHS)
    return ["run", str(_write(tmp / "t.yaml", TASK)), "--cell", str(cell), "--log-dir", str(tmp)]


def billion_laughs_set(tmp: Path) -> list[str]:
    value = "{" + ", ".join(line for line in LAUGHS.splitlines()) + "}"
    return ["run", str(_write(tmp / "t.yaml", TASK)), "--set", f"hand.x={value}", "--log-dir", str(tmp)]


def billion_laughs_param(tmp: Path) -> list[str]:
    value = "{" + ", ".join(line for line in LAUGHS.splitlines()) + "}"
    return ["validate", str(_write(tmp / "t.yaml", TASK)), "--param", f"label={value}"]


def merge_then_laughs(tmp: Path) -> list[str]:
    return ["validate", str(_write(tmp / "merge.yaml", MERGES + LAUGHS + TASK))]


def include_diamond(tmp: Path) -> list[str]:
    for i in range(21):     # each file includes the next twice: 2^21 expansions without a bound
        _write(tmp / f"d{i}.yaml", f"root:\n  sequence:\n    memory: true\n    children:\n"
                                    f"      - include: d{i + 1}.yaml\n      - include: d{i + 1}.yaml\n")
    _write(tmp / "d21.yaml", "root:\n  detect: {label: bulb}\n")
    return ["validate", str(_task_including(tmp / "top.yaml", "d0.yaml"))]


def include_60mb(tmp: Path) -> list[str]:
    big = tmp / "big.yaml"
    with open(big, "wb") as f:
        f.truncate(60 << 20)           # sparse: 60 MB by size, nothing written
    return ["validate", str(_task_including(tmp / "top.yaml", "big.yaml"))]


def task_is_fifo(tmp: Path) -> list[str]:
    os.mkfifo(tmp / "fifo.yaml")
    return ["validate", str(tmp / "fifo.yaml")]


def include_is_fifo(tmp: Path) -> list[str]:
    os.mkfifo(tmp / "fifo.yaml")
    return ["validate", str(_task_including(tmp / "top.yaml", "fifo.yaml"))]


def cell_is_fifo(tmp: Path) -> list[str]:
    os.mkfifo(tmp / "cell.yaml")
    return ["run", str(_write(tmp / "t.yaml", TASK)), "--cell", str(tmp / "cell.yaml"), "--log-dir", str(tmp)]


def task_is_dev_zero(tmp: Path) -> list[str]:
    return ["validate", "/dev/zero"]


def task_is_folder(tmp: Path) -> list[str]:
    return ["validate", str(tmp)]


def deep_flow(tmp: Path) -> list[str]:
    return ["validate", str(_write(tmp / "deep.yaml", "root: " + "[" * 1200 + "]" * 1200 + "\n"))]


def deep_block(tmp: Path) -> list[str]:
    text = "root:\n" + "".join(" " * (i + 1) + f"k{i}:\n" for i in range(1100))
    return ["validate", str(_write(tmp / "deep.yaml", text))]


def deep_cell(tmp: Path) -> list[str]:
    cell = _write(tmp / "cell.yaml", "name: " + "{a: " * 1100 + "1" + "}" * 1100 + "\n")
    return ["run", str(_write(tmp / "t.yaml", TASK)), "--cell", str(cell), "--log-dir", str(tmp)]


def nul_in_task(tmp: Path) -> list[str]:
    return ["validate", str(_write(tmp / "nul.yaml", TASK.replace("bulb", "bu\x00lb")))]


def bel_in_task(tmp: Path) -> list[str]:
    return ["validate", str(_write(tmp / "bel.yaml", TASK.replace("task: ok", "task: o\x07k")))]


def nul_in_cell(tmp: Path) -> list[str]:
    cell = _write(tmp / "cell.yaml", (ROOT / "tasks" / "cells" / "sim.yaml").read_text().replace("name: sim",
                                                                                                "name: s\x00im"))
    return ["run", str(_write(tmp / "t.yaml", TASK)), "--cell", str(cell), "--log-dir", str(tmp)]


def binary_task(tmp: Path) -> list[str]:
    return ["validate", str(_write(tmp / "bin.yaml", b"task: \xff\xfe\x00 binary\n"))]


def include_etc_passwd(tmp: Path) -> list[str]:
    return ["validate", str(_task_including(tmp / "top.yaml", "/etc/passwd"))]


def include_dotdot(tmp: Path) -> list[str]:
    depth = len(tmp.resolve().parts)
    return ["validate", str(_task_including(tmp / "top.yaml", "../" * depth + "etc/passwd"))]


def include_symlink_out(tmp: Path) -> list[str]:
    (tmp / "lib").mkdir()
    (tmp / "lib" / "p.yaml").symlink_to("/etc/passwd")
    return ["validate", str(_task_including(tmp / "top.yaml", "lib/p.yaml"))]


def scene_etc_passwd(tmp: Path) -> list[str]:
    return ["run", str(_write(tmp / "t.yaml", TASK)), "--set", "sensor.scene=/etc/passwd", "--log-dir", str(tmp)]


def scene_in_task_cell_patch(tmp: Path) -> list[str]:
    t = _write(tmp / "t.yaml", "cell: {sensor: {scene: /etc/hostname}}\n" + TASK)
    return ["run", str(t), "--log-dir", str(tmp)]


def allow_dir_missing(tmp: Path) -> list[str]:
    return ["validate", str(_write(tmp / "t.yaml", TASK)), "--allow-dir", str(tmp / "nope")]


CATALOGUE: dict[str, tuple[Callable[[Path], list[str]], str]] = {
    "billion_laughs_task": (billion_laughs_task, "once aliases are expanded"),
    "billion_laughs_cell": (billion_laughs_cell, "once aliases are expanded"),
    "billion_laughs_set": (billion_laughs_set, "once aliases are expanded"),
    "billion_laughs_param": (billion_laughs_param, "once aliases are expanded"),
    "merge_then_laughs": (merge_then_laughs, "once aliases are expanded"),
    "include_diamond": (include_diamond, f"more than {MAX_INCLUDES} include expansions"),
    "include_60mb": (include_60mb, "the limit is"),
    "task_is_fifo": (task_is_fifo, "is a FIFO"),
    "include_is_fifo": (include_is_fifo, "is a FIFO"),
    "cell_is_fifo": (cell_is_fifo, "is a FIFO"),
    "task_is_dev_zero": (task_is_dev_zero, "is a device"),
    "task_is_folder": (task_is_folder, "is a folder"),
    "deep_flow": (deep_flow, "nested more than"),
    "deep_block": (deep_block, "nested more than"),
    "deep_cell": (deep_cell, "nested more than"),
    "nul_in_task": (nul_in_task, "U+0000 (NUL)"),
    "bel_in_task": (bel_in_task, "U+0007 (BEL)"),
    "nul_in_cell": (nul_in_cell, "U+0000 (NUL)"),
    "binary_task": (binary_task, "not UTF-8"),
    "include_etc_passwd": (include_etc_passwd, "outside the folders"),
    "include_dotdot": (include_dotdot, "outside the folders"),
    "include_symlink_out": (include_symlink_out, "outside the folders"),
    "scene_etc_passwd": (scene_etc_passwd, "outside the folders"),
    "scene_in_task_cell_patch": (scene_in_task_cell_patch, "outside the folders"),
    "allow_dir_missing": (allow_dir_missing, "no such folder"),
}
#: Where the first error line must point: (file name, line, column) for the file cases.
LOCATED = {
    "billion_laughs_task": ("laughs.yaml", None), "merge_then_laughs": ("merge.yaml", None),
    "include_diamond": ("d", None), "deep_flow": ("deep.yaml", (1, 70)), "deep_block": ("deep.yaml", None),
    "nul_in_task": ("nul.yaml", (6, 27)), "bel_in_task": ("bel.yaml", (1, 8)), "binary_task": ("bin.yaml", (1, 7)),
    "include_etc_passwd": ("top.yaml", (6, 18)), "include_symlink_out": ("top.yaml", (6, 18)),
    "billion_laughs_cell": ("cell.yaml", None), "deep_cell": ("cell.yaml", None),
}
_LOCATION = re.compile(r"^(?P<file>[^:\n]+):(?P<line>\d+):(?P<col>\d+): ")


@pytest.mark.parametrize("name", sorted(CATALOGUE))
def test_hostile_input_is_a_clear_error_and_exit_2(name, tmp_path, capsys):
    build, words = CATALOGUE[name]
    argv = build(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert words in err, err
    first = err.splitlines()[0]
    assert len(first) < 600
    if name in LOCATED:
        fname, where = LOCATED[name]
        m = _LOCATION.match(first.removeprefix("ksyn: error: "))
        assert m, first
        assert Path(m["file"]).name.startswith(fname)
        if where is not None:
            assert (int(m["line"]), int(m["col"])) == where, first


def test_an_allowed_folder_lets_an_include_in(tmp_path, capsys):
    shared = tmp_path / "shared"
    _write(shared / "pick.yaml", "root:\n  detect: {label: bulb}\n")
    top = _task_including(tmp_path / "mine" / "top.yaml", "../shared/pick.yaml")
    assert main(["validate", str(top)]) == 2
    assert "--allow-dir" in capsys.readouterr().err
    assert main(["validate", str(top), "--allow-dir", str(shared)]) == 0


def test_shipped_tasks_still_validate():
    for task in sorted((ROOT / "tasks").glob("*.yaml")):
        assert main(["validate", str(task)]) == 0, task


def test_limits_leave_ordinary_yaml_alone():
    data = safeyaml.load_value("{a: &x [1, 2, 3], b: *x, c: {<<: {d: 1}, e: 2}}", "--set t")
    assert data == {"a": [1, 2, 3], "b": [1, 2, 3], "c": {"d": 1, "e": 2}}
    assert safeyaml.load_value("[" * 60 + "]" * 60, "--set t") is not None
