"""The catalogue of broken task files: each reports its mistakes at the right line with a clear message."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ksyn_runtime.cli import main
from ksyn_runtime.errors import UserInputError, ValidationErrors
from ksyn_runtime.skills import SKILLS
from ksyn_runtime.skills.params import Float, Int, Str, Vector
from ksyn_runtime.tasks.validate import check_task, load_task
from ksyn_runtime.tasks.yamlmarks import Node

ROOT = Path(__file__).resolve().parents[1]
BROKEN = Path(__file__).resolve().parent / "data" / "broken_tasks"

#: file -> every expected error as (file it is in, line, column, words the message must contain).
CATALOGUE: dict[str, list[tuple[str, int, int, tuple[str, ...]]]] = {
    "unknown_skill.yaml": [("unknown_skill.yaml", 5, 9, ("unknown skill 'detcet'", "did you mean 'detect'"))],
    "unknown_param.yaml": [("unknown_param.yaml", 2, 25, ("detect: unknown parameter 'retires'",
                                                          "did you mean 'retries'"))],
    "missing_param.yaml": [("missing_param.yaml", 7, 9, ("manipulate: missing required parameter 'via_points'",))],
    "wrong_type.yaml": [("wrong_type.yaml", 4, 14, ("parameter 'retries'", "expected an integer",
                                                    "got a string 'three'"))],
    "out_of_range.yaml": [("out_of_range.yaml", 2, 36, ("parameter 'min_score'", "value 1.5 is out of range",
                                                        "[0, 1]"))],
    "missing_memory.yaml": [("missing_memory.yaml", 2, 3, ("selector: missing key 'memory'",))],
    "bad_policy.yaml": [("bad_policy.yaml", 3, 13, ("unknown value 'success_on_some'",
                                                    "success_on_all, success_on_one"))],
    "include_missing.yaml": [("include_missing.yaml", 5, 18, ("include file not found",
                                                              "lib/no_such_file.yaml"))],
    "include_cycle_a.yaml": [("include_cycle_b.yaml", 6, 18, (
        "include cycle: include_cycle_a.yaml -> include_cycle_b.yaml -> include_cycle_a.yaml",))],
    "syntax_error.yaml": [("syntax_error.yaml", 6, 18, ("YAML syntax error", "flow mapping started at line 5"))],
    "unknown_ref.yaml": [("unknown_ref.yaml", 4, 19, ("unknown parameter ${lable}", "did you mean 'label'"))],
    "include_bad_with.yaml": [
        ("include_bad_with.yaml", 2, 12, ("include 'find.yaml': missing parameter 'label'",
                                          "lib/find.yaml:2")),
        ("include_bad_with.yaml", 4, 12, ("find.yaml has no parameter 'lable'", "did you mean 'label'"))],
    "include_wrong_type.yaml": [("include_wrong_type.yaml", 3, 32, (
        "detect: parameter 'retries': value -1 is out of range", "via ${retries} at",
        "lib/find.yaml:5"))],
    "two_kinds.yaml": [("two_kinds.yaml", 6, 9, ("exactly one kind key", "'detect', 'wait'"))],
    "blackboard_unwritten.yaml": [("blackboard_unwritten.yaml", 6, 9, (
        "pre_grasp reads blackboard key 'detection'", "no node writes it", "did you mean 'bulb_detection'"))],
    "many_errors.yaml": [
        ("many_errors.yaml", 5, 13, ("sequence: 'memory': expected true or false", "'yes please'")),
        ("many_errors.yaml", 7, 42, ("parameter 'min_score': value -0.2 is out of range",)),
        ("many_errors.yaml", 8, 9, ("unknown skill 'wiat'", "did you mean 'wait'")),
        ("many_errors.yaml", 9, 36, ("unknown value 'tripd'", "did you mean 'tripod'")),
        ("many_errors.yaml", 9, 55, ("parameter 'duration_s': value 0 is out of range", "(0, 60] s"))],
    "bad_manipulation.yaml": [
        ("bad_manipulation.yaml", 11, 15, ("via_points", "missing field 'e'")),
        ("bad_manipulation.yaml", 13, 26, ("unknown value 'indx'", "did you mean 'index'"))],
    "move_arm_both.yaml": [("move_arm_both.yaml", 3, 5, ("give exactly one of 'position' and 'offset'",))],
    "decorator_list.yaml": [
        ("decorator_list.yaml", 3, 8, ("retry: 'n': value 0 is out of range",)),
        ("decorator_list.yaml", 5, 7, ("'child' is one node, not a list",))],
    "not_a_node.yaml": [
        ("not_a_node.yaml", 5, 9, ("got a string 'open_hand'", "write 'open_hand: {}'")),
        ("not_a_node.yaml", 6, 9, ("node has no kind key",))],
    "unknown_task_key.yaml": [("unknown_task_key.yaml", 2, 1, ("unknown task key 'parmas'", "did you mean 'params'"))],
    "duplicate_key.yaml": [("duplicate_key.yaml", 4, 5, ("duplicate key 'label'", "first given on line 3"))],
    "bad_cell_kind.yaml": [("bad_cell_kind.yaml", 2, 3, ("cell: unknown backend kind 'sensr'",
                                                         "did you mean 'sensor'"))],
}


def test_catalogue_covers_every_broken_file():
    """Every file in tests/data/broken_tasks is in the catalogue (lib/ holds valid subtrees)."""
    files = {p.name for p in BROKEN.glob("*.yaml")} - {"include_cycle_b.yaml"}
    assert files == set(CATALOGUE)


@pytest.mark.parametrize("name", sorted(CATALOGUE))
def test_broken_task_reports_each_error_at_its_line(name):
    """Exactly the expected errors, each at its file, line and column, with its words."""
    spec, errors = check_task(BROKEN / name, skills=SKILLS)
    assert spec is None
    got = [(Path(e.path).name, e.line, e.col, e.message) for e in errors]
    assert len(got) == len(CATALOGUE[name]), "\n".join(map(str, errors))
    for (file, line, col, words), (gfile, gline, gcol, message) in zip(CATALOGUE[name], got, strict=True):
        assert (gfile, gline, gcol) == (file, line, col), message
        for w in words:
            assert w in message


def test_errors_print_as_file_line_col():
    """str() of an error reads like a compiler's: path:line:col: message."""
    _, errors = check_task(BROKEN / "unknown_skill.yaml", skills=SKILLS)
    assert str(errors[0]).startswith(f"{BROKEN / 'unknown_skill.yaml'}:5:9: unknown skill 'detcet'")


def test_load_task_raises_every_error_together():
    with pytest.raises(ValidationErrors) as info:
        load_task(BROKEN / "many_errors.yaml", skills=SKILLS)
    assert len(info.value.errors) == 5


@pytest.mark.parametrize("task", ["mount_bulb", "squeeze_lemon", "spray_cleanser"])
def test_paper_tasks_are_valid(task):
    spec = load_task(ROOT / "tasks" / f"{task}.yaml", skills=SKILLS)
    assert spec.name == task
    assert [n.skill for n in spec.walk() if n.kind == "skill"][:4] == ["open_hand", "detect", "pre_grasp",
                                                                       "synergy_grasp"]


def test_cli_validate_exit_codes(capsys):
    """ksyn validate: 0 for good files; 2 and every error on stderr for bad ones."""
    assert main(["validate", str(ROOT / "tasks" / "mount_bulb.yaml")]) == 0
    assert "ok" in capsys.readouterr().out
    code = main(["validate", str(ROOT / "tasks" / "mount_bulb.yaml"), str(BROKEN / "many_errors.yaml")])
    err = capsys.readouterr().err.splitlines()
    assert code == 2
    lines = [line for line in err if "many_errors.yaml:" in line]
    assert [line.split(": ")[0].rsplit(":", 2)[1:] for line in lines] == [
        ["5", "13"], ["7", "42"], ["8", "9"], ["9", "36"], ["9", "55"]]
    assert "1 of 2 file(s) have errors" in err[-1]


def test_cli_validate_missing_file(capsys, tmp_path):
    assert main(["validate", str(tmp_path / "nope.yaml")]) == 2
    assert "nope.yaml: file not found" in capsys.readouterr().err


def test_param_override_is_checked(capsys):
    """--param values are checked as if written in the file; an unknown name gets a suggestion."""
    _, errors = check_task(ROOT / "tasks" / "mount_bulb.yaml", {"lable": "lemon"}, skills=SKILLS)
    assert len(errors) == 1 and "no parameter 'lable'; did you mean 'label'" in errors[0].message
    _, errors = check_task(ROOT / "tasks" / "mount_bulb.yaml", {"above_socket_m": [0.1, 0.2]}, skills=SKILLS)
    assert len(errors) == 1 and "expected 3 numbers, got 2" in errors[0].message
    assert errors[0].path == "--param above_socket_m" and "via ${position_m}" in errors[0].message


# -- parameter types: properties -------------------------------------------------------------------------
finite = st.floats(-1e6, 1e6, allow_nan=False)


@given(finite, finite, finite, st.booleans())
def test_float_accepts_exactly_its_range(a, b, v, open_lo):
    lo, hi = min(a, b), max(a, b)
    t = Float(lo, hi, exclusive_lo=open_lo)
    inside = (lo < v if open_lo else lo <= v) and v <= hi
    try:
        got = t.check(Node(v, "f.yaml", 3, 7))
    except UserInputError as exc:
        assert not inside and (exc.line, exc.col) == (3, 7) and "out of range" in exc.message
    else:
        assert inside and got == v and isinstance(got, float)


@given(st.integers(-1000, 1000), st.integers(-1000, 1000), st.integers(-2000, 2000))
def test_int_accepts_exactly_its_range_and_no_bools_or_floats(a, b, v):
    lo, hi = min(a, b), max(a, b)
    t = Int(lo, hi)
    if lo <= v <= hi:
        assert t.check(Node(v)) == v
    else:
        with pytest.raises(UserInputError, match="out of range"):
            t.check(Node(v))
    for bad in (True, float(v), str(v)):
        with pytest.raises(UserInputError, match="expected an integer"):
            t.check(Node(bad))


@given(st.integers(1, 5), st.lists(finite, max_size=7))
def test_vector_needs_exactly_n_numbers(n, values):
    t = Vector(n)
    if len(values) == n:
        assert t.check(Node.from_plain(values)) == values
    else:
        with pytest.raises(UserInputError, match=f"expected {n} numbers, got {len(values)}"):
            t.check(Node.from_plain(values))


def test_string_choice_suggests_the_closest():
    with pytest.raises(UserInputError, match=r"unknown value 'tripd'; expected one of power, precision, "
                                             r"tripod \(did you mean 'tripod'\?\)"):
        Str(("power", "precision", "tripod")).check(Node("tripd"))
