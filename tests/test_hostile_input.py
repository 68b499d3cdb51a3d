"""A catalogue of hostile files and flags: each is a clear `file:line:col: message` (or one line) and exit 2.

Never a traceback, never a hang, never a read outside the folders a task may use.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ksyn_runtime import safeyaml
from ksyn_runtime.cellconfig import parse_cell
from ksyn_runtime.cli import main
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.tasks.validate import MAX_INCLUDES, check_task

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
    text = "root:\n  " + "- " * 1100 + "x\n"          # block sequences nested 1100 deep on one line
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


# -- semantics against the cell's model and hand, flags --------------------------------------------
BAD_VALUES = """\
task: bad
root:
  sequence:
    memory: true
    children:
      - detect: {label: bulb}
      - pre_grasp: {preshape: PRESHAPE}
      - synergy_grasp: {primitive: tripod, end_point: END}
      - manipulate:
          primitive: rotation
          via_points: VIAS
"""
GOOD = {"PRESHAPE": "tripod", "END": "[-0.5, 0.2]", "VIAS": "[{t: 0.0, e: [-0.19, 0.21]}, {t: 2.0, e: [-0.05, 0.37]}]"}


def _values_task(tmp: Path, **bad: str) -> Path:
    text = BAD_VALUES
    for key, value in {**GOOD, **bad}.items():
        text = text.replace(key, value)
    return _write(tmp / "values.yaml", text)


SEMANTICS = {
    "preshape_1000d": ({"PRESHAPE": "[" + ", ".join(["0.1"] * 1000) + "]"}, (7, 31), "expected at most 64 numbers"),
    "preshape_5d": ({"PRESHAPE": "[0.1, 0.2, 0.3, 0.4, 0.5]"}, (7, 9), "preshape has 5 synergy value(s)"),
    "end_point_11d": ({"END": "[" + ", ".join(["0.0"] * 11) + "]"}, (8, 9), "end_point has 11 synergy value(s)"),
    "via_point_5d": ({"VIAS": "[{t: 0.0, e: [0.1, 0.1, 0.1, 0.1, 0.1]}]"}, (9, 9), "via-point 1 has 5 synergy value(s)"),
    "via_point_10x_range": ({"VIAS": "[{t: 0.0, e: [5, -5]}]"}, (9, 9), "outside the range"),
    "via_point_e2_far": ({"VIAS": "[{t: 0.0, e: [0.1, 2.5]}]"}, (9, 9), "e2 = 2.5 is outside the range"),
    "via_points_1000": ({"VIAS": "[" + ", ".join(f"{{t: {i * 0.01:.2f}, e: [0.1, 0.1]}}" for i in range(1000))
                         + "]"}, (11, 23), "expected at most 200 item(s)"),
    "via_points_20000": ({"VIAS": "[" + ", ".join(f"{{t: {i * 0.01:.2f}, e: [0.1, 0.1]}}" for i in range(20000))
                          + "]"}, None, "bytes; the limit is"),
}


@pytest.mark.parametrize("name", sorted(SEMANTICS))
def test_values_are_checked_against_the_cells_model_at_validate_time(name, tmp_path, capsys):
    bad, where, words = SEMANTICS[name]
    task = _values_task(tmp_path, **bad)
    assert main(["validate", str(task)]) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err, err
    if where is not None:
        m = _LOCATION.match(err.splitlines()[0])
        assert m and (int(m["line"]), int(m["col"])) == where, err


def test_good_values_pass_and_syntax_only_skips_the_model(tmp_path, capsys):
    assert main(["validate", str(_values_task(tmp_path))]) == 0
    bad = _values_task(tmp_path, VIAS="[{t: 0.0, e: [5, -5]}]")
    assert main(["validate", str(bad), "--syntax-only"]) == 0


def test_run_refuses_bad_values_before_opening_the_cell(tmp_path, capsys):
    bad = _values_task(tmp_path, END="[" + ", ".join(["0.0"] * 11) + "]")
    assert main(["run", str(bad), "--log-dir", str(tmp_path / "runs"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "end_point has 11 synergy value(s)" in err and "opening cell" not in err
    assert not (tmp_path / "runs").exists()      # nothing was opened, nothing logged


FLAGS = {
    "rate_inf": (["run", "TASK", "--rate", "inf"], "--rate: must be a finite number in (0, 1000]"),
    "rate_nan": (["run", "TASK", "--rate", "nan"], "--rate: must be a finite number"),
    "rate_zero": (["run", "TASK", "--rate", "0"], "--rate: must be a finite number"),
    "max_duration_inf": (["run", "TASK", "--max-duration-s", "inf"], "--max-duration-s: must be a finite number"),
    "max_duration_negative": (["run", "TASK", "--max-duration-s", "-1"], "--max-duration-s: must be a finite"),
    "period_nan": (["run", "TASK", "--period-ms", "nan"], "--period-ms: must be a finite number"),
    "seed_negative": (["run", "TASK", "--seed", "-3"], "--seed: must be an integer"),
    "timeout_ms_inf": (["hand", "status", "--port", "/dev/null", "--timeout-ms", "inf"], "--timeout-ms: must be"),
    "timeout_ms_1e7": (["hand", "status", "--port", "/dev/null", "--timeout-ms", "1e7"], "--timeout-ms: must be"),
    "scan_timeout_ms_1e7": (["hand", "scan", "--port", "/dev/null", "--timeout-ms", "1e7"], "--timeout-ms: must be"),
    "scan_ids_huge": (["hand", "scan", "--port", "/dev/null", "--ids", "1-100000000"], "IDs must be 1..254"),
    "scan_ids_backwards": (["hand", "scan", "--port", "/dev/null", "--ids", "9-3"], "ends before it starts"),
    "emulate_latency_inf": (["hand", "emulate", "--latency-ms", "inf"], "--latency-ms: must be"),
    "bench_seconds_inf": (["bench", "hand", "--seconds", "inf"], "--seconds: must be"),
    "hand_id_huge": (["hand", "status", "--port", "/dev/null", "--id", "99999999999999999999999"], "--id: must be"),
    "watchdog_5s": (["run", "TASK", "--set", "hand.watchdog_s=5"], "watchdog_s must be a number of seconds in (0, 1]"),
    "safety_force_100n": (["run", "TASK", "--set", "hand.safety_force_n=100"], "safety_force_n must be in (0, 12]"),
    "zenoh_timeout_inf": (["run", "TASK", "--set", "zenoh.query_timeout_s=.inf"], "query_timeout_s' must be a number"),
}


def assert_one_line_exit_2(argv: list[str], words: str, capsys) -> None:
    """`ksyn ARGV` exits 2 with one line on stderr that contains `words`, and no traceback."""
    try:
        code = main(argv)
    except SystemExit as exc:      # argparse's own errors
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("name", sorted(FLAGS))
def test_bad_flags_are_one_line_and_exit_2(name, tmp_path, capsys):
    argv, words = FLAGS[name]
    task = str(ROOT / "tasks" / "mount_bulb.yaml")
    argv = [task if a == "TASK" else a for a in argv]
    if argv[0] == "run":
        argv += ["--log-dir", str(tmp_path), "--quiet"]
    assert_one_line_exit_2(argv, words, capsys)


# -- fuzz: any text is a task (or an error), never an exception of another kind ----------------------
_YAML_BITS = st.sampled_from(["root:", " ", "\n", "  ", "- ", "&a ", "*a", "<<: ", "{", "}", "[", "]", ",", ":",
                              "detect: {label: bulb}", "include: x.yaml", "sequence:", "memory: true",
                              "children:", "${p}", "params: {p: 1}", "!!python/object:os.system", "? ", "|",
                              "'", '"', "#", "\t", "\x00", "\x07", "é", "1e3", ".inf", "~", "---", "...", "%YAML 1.1"])


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(_YAML_BITS, max_size=60).map("".join))
def test_any_text_is_a_task_or_located_errors(tmp_path, text):
    f = tmp_path / "fuzz.yaml"
    f.write_text(text, encoding="utf-8")
    spec, errors = check_task(f)
    assert (spec is None) == bool(errors)
    for e in errors:
        assert isinstance(e, UserInputError) and e.message


@settings(max_examples=150, deadline=None)
@given(st.lists(_YAML_BITS, max_size=60).map("".join))
def test_any_text_is_a_cell_or_a_user_error(text):
    try:
        parse_cell(text, path="fuzz.yaml")
    except UserInputError as exc:
        assert str(exc).startswith("fuzz.yaml")
    try:
        safeyaml.load_value(text, "--set x")
    except UserInputError as exc:
        assert str(exc).startswith("--set x")


def test_a_fifo_as_the_synergy_model_is_refused_not_waited_on(tmp_path, capsys):
    os.mkfifo(tmp_path / "model.npz")
    task = str(ROOT / "tasks" / "mount_bulb.yaml")
    assert main(["validate", task, "--set", f"synergy.model={tmp_path / 'model.npz'}"]) == 2
    assert "synergy model file is not a regular file" in capsys.readouterr().err


def test_serve_confines_scenes_and_takes_allow_dir(tmp_path, capsys):
    scene = _write(tmp_path / "elsewhere" / "s.yaml", "not: a scene\n")
    argv = ["serve", "sensor", "--set", f"sensor.scene={scene}", "--listen", "tcp/127.0.0.1:0"]
    assert main(argv) == 2
    assert "outside the folders" in capsys.readouterr().err
    assert main([*argv, "--allow-dir", str(scene.parent)]) == 2        # allowed: now read, and checked as a scene
    err = capsys.readouterr().err
    assert "outside the folders" not in err and "s.yaml" in err and "Traceback" not in err


@pytest.mark.parametrize("setting, words", [
    ("hand.watchdog_s=5", "watchdog_s must be a number of seconds in (0, 1]"),
    ("hand.safety_force_n=100", "safety_force_n must be in (0, 12]"),
    ("sensor.scene=/etc/hostname", "outside the folders"),
])
def test_backend_settings_are_checked_by_validate_and_before_the_cell_opens(setting, words, tmp_path, capsys):
    task = str(ROOT / "tasks" / "mount_bulb.yaml")
    assert main(["validate", task, "--set", setting]) == 2
    assert words in capsys.readouterr().err
    assert main(["run", task, "--set", setting, "--log-dir", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    assert words in err and "opening cell" not in err and not (tmp_path / "runs").exists()
