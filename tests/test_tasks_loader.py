"""YAML with marks, parameter substitution, includes, the builder and the JSON Schema."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import jsonschema
import pytest
import yaml
from hypothesis import example, given, settings
from hypothesis import strategies as st
from py_trees import common, composites, decorators
from py_trees.common import Status

from ksyn_runtime.cli import main
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.skills import SKILLS
from ksyn_runtime.tasks.build import ClockTimeout, build_tree
from ksyn_runtime.tasks.schema import task_schema
from ksyn_runtime.tasks.validate import check_task, load_task
from ksyn_runtime.tasks.yamlmarks import Node, loads_marked
from ksyn_runtime.testing import FakeCell, ManualClock

ROOT = Path(__file__).resolve().parents[1]
TASKS = sorted((ROOT / "tasks").glob("*.yaml"))
BROKEN = Path(__file__).resolve().parent / "data" / "broken_tasks"


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text))
    return path


# -- marks ---------------------------------------------------------------------------------------------
def test_marks_point_at_values_and_keys():
    doc = loads_marked("a: 1\nb:\n  - x\n  - {c: 2.5}\n", "f.yaml")
    assert (doc["a"].line, doc["a"].col) == (1, 4)
    assert doc.key_marks["b"] == (2, 1)
    assert (doc["b"][1].line, doc["b"][1].col) == (4, 5)
    assert (doc["b"][1]["c"].line, doc["b"][1]["c"].col, doc["b"][1]["c"].value) == (4, 9, 2.5)
    assert doc.plain() == {"a": 1, "b": ["x", {"c": 2.5}]}


def test_scalars_resolve_as_yaml_safe_schema():
    doc = loads_marked("i: 3\nf: 1e-3\nb: true\nn: null\ns: '3'\n")
    assert doc.plain() == {"i": 3, "f": 1e-3, "b": True, "n": None, "s": "3"}


def test_syntax_error_has_position():
    with pytest.raises(UserInputError) as info:
        loads_marked("a: [1, 2\nb: 3\n", "bad.yaml")
    assert info.value.path == "bad.yaml" and info.value.line == 2
    assert "YAML syntax error" in info.value.message


def test_non_string_key_is_an_error():
    with pytest.raises(UserInputError, match="mapping keys must be strings") as info:
        loads_marked("root:\n  1: x\n")
    assert (info.value.line, info.value.col) == (2, 3)


def test_merge_keys_are_flattened():
    doc = loads_marked("base: &b {x: 1}\nchild:\n  <<: *b\n  y: 2\n")
    assert doc["child"].plain() == {"x": 1, "y": 2}


yaml_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(st.characters(codec="utf-8", exclude_categories=("Cs", "Cc")), max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text("abcxyz_", min_size=1, max_size=5),
                                                                inner, max_size=4),
    max_leaves=12)


@settings(max_examples=150, deadline=None)
@given(yaml_values)
@example("0E0")
def test_marked_plain_round_trips_safe_dump(value):
    """Whatever PyYAML dumps, loads_marked(...).plain() gives back, and every node has a line >= 1.

    Compared with PyYAML's own constructor under the same resolvers (YAML 1.2 floats: safe_dump writes
    the string '0E0' unquoted, which ksyn reads as the number 0, on purpose).
    """
    from ksyn_runtime.tasks.yamlmarks import _Loader

    text = yaml.safe_dump({"v": value}, allow_unicode=True)
    doc = loads_marked(text)
    assert doc.plain() == yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass

    def lines(n: Node):
        yield n.line
        children = n.value.values() if n.is_mapping else n.value if n.is_sequence else ()
        for c in children:
            yield from lines(c)
    assert min(lines(doc)) >= 1


# -- parameters and includes ---------------------------------------------------------------------------
def test_substitution_keeps_types_and_formats_text(tmp_path):
    path = write(tmp_path, "t.yaml", """
        params:
          label: lemon
          offset: [0.0, 0.0, 0.2]
          n: 4
        root:
          sequence:
            memory: true
            children:
              - detect: {label: "${label}", retries: "${n}"}
                name: find ${label} x${n}
              - pre_grasp: {offset_m: "${offset}"}
        """)
    spec = load_task(path, skills=SKILLS)
    detect, pre = spec.root.children
    assert detect.params["label"] == "lemon" and detect.params["retries"] == 4
    assert detect.name == "find lemon x4"
    assert pre.params["offset_m"] == [0.0, 0.0, 0.2]
    assert spec.params == {"label": "lemon", "offset": [0.0, 0.0, 0.2], "n": 4}


def test_param_override_from_command_line(tmp_path):
    path = write(tmp_path, "t.yaml", """
        params: {label: bulb}
        root: {detect: {label: "${label}"}}
        """)
    assert load_task(path, {"label": "spray"}, skills=SKILLS).root.params["label"] == "spray"


def test_include_relative_to_including_file_with_parameters(tmp_path):
    write(tmp_path, "lib/find.yaml", """
        params:
          label: {help: "what"}
          retries: 1
        root:
          include: deeper/wait.yaml
          name: find ${label}
        """)
    write(tmp_path, "lib/deeper/wait.yaml", "root: {wait: {seconds: 0.25}}\n")
    top = write(tmp_path, "task.yaml", """
        root:
          sequence:
            memory: false
            children:
              - include: lib/find.yaml
                with: {label: cup}
        """)
    spec = load_task(top, skills=SKILLS)
    child = spec.root.children[0]
    assert child.skill == "wait" and child.name == "find cup" and child.params["seconds"] == 0.25
    assert child.file.endswith("lib/deeper/wait.yaml") and child.line == 1
    assert len(spec.files) == 3


def test_self_include_is_a_cycle(tmp_path):
    path = write(tmp_path, "self.yaml", "root: {include: self.yaml}\n")
    _, errors = check_task(path, skills=SKILLS)
    assert [e.message for e in errors] == ["include cycle: self.yaml -> self.yaml"]


def test_cell_patch_only_in_top_file(tmp_path):
    write(tmp_path, "sub.yaml", "cell: {sensor: {scene: x}}\nroot: {wait: {seconds: 1}}\n")
    top = write(tmp_path, "top.yaml", "cell: {sensor: {scene: mount_bulb}}\nroot: {include: sub.yaml}\n")
    _, errors = check_task(top, skills=SKILLS)
    assert len(errors) == 1 and "top task file" in errors[0].message and errors[0].path.endswith("sub.yaml")
    spec = load_task(ROOT / "tasks" / "squeeze_lemon.yaml", skills=SKILLS)
    assert spec.cell_patch == {"sensor": {"scene": "squeeze_lemon"}}


# -- builder -------------------------------------------------------------------------------------------
def test_builder_maps_kinds_to_py_trees(tmp_path):
    path = write(tmp_path, "t.yaml", """
        root:
          selector:
            memory: false
            name: top
            children:
              - parallel:
                  policy: success_on_one
                  children: [{wait: {seconds: 1}}, {open_hand: {}}]
              - retry: {n: 3, child: {wait: {seconds: 1}}}
              - timeout: {seconds: 2, child: {wait: {seconds: 1}}}
              - repeat: {n: 2, child: {wait: {seconds: 1}}}
              - inverter: {child: {wait: {seconds: 1}}}
              - force_success: {child: {wait: {seconds: 1}}}
              - force_failure: {child: {wait: {seconds: 1}}}
              - sequence: {memory: true, children: [{wait: {seconds: 1}}]}
        """)
    tree = build_tree(load_task(path, skills=SKILLS), SKILLS)
    root = tree.root
    assert isinstance(root, composites.Selector) and root.memory is False and root.name == "top"
    kinds = [type(c) for c in root.children]
    assert kinds == [composites.Parallel, decorators.Retry, ClockTimeout, decorators.Repeat, decorators.Inverter,
                     decorators.FailureIsSuccess, decorators.SuccessIsFailure, composites.Sequence]
    assert isinstance(root.children[0].policy, common.ParallelPolicy.SuccessOnOne)
    assert root.children[1].num_failures == 3 and root.children[3].num_success == 2
    assert root.children[7].memory is True
    assert tree.spec_of(root.children[1]).line == 10


def test_clock_timeout_uses_the_cell_clock(tmp_path):
    """timeout counts cell-clock seconds: a 1 s wait under a 0.5 s timeout fails at 0.5 s, not before."""
    path = write(tmp_path, "t.yaml", "root: {timeout: {seconds: 0.5, child: {wait: {seconds: 1}}}}\n")
    tree = build_tree(load_task(path, skills=SKILLS), SKILLS)
    clock = ManualClock()
    tree.setup(FakeCell(clock=clock))
    statuses = []
    for _ in range(4):
        tree.root.tick_once()
        statuses.append(tree.root.status)
        clock.advance(0.2)
    # Expect: 0.0 s RUNNING, 0.2 s RUNNING, 0.4 s RUNNING, 0.6 s FAILURE (timed out, wait stopped)
    assert statuses == [Status.RUNNING, Status.RUNNING, Status.RUNNING, Status.FAILURE]
    assert tree.root.feedback_message == "timed out after 0.5 s"
    assert tree.root.children[0].status is Status.INVALID


def test_two_trees_have_separate_blackboards():
    spec = load_task(ROOT / "tasks" / "mount_bulb.yaml", skills=SKILLS)
    a, b = build_tree(spec, SKILLS), build_tree(spec, SKILLS)
    assert a.namespace != b.namespace


# -- schema and show -----------------------------------------------------------------------------------
@pytest.mark.parametrize("path", TASKS + sorted((ROOT / "tasks" / "lib").glob("*.yaml")), ids=lambda p: p.name)
def test_task_files_match_the_schema(path):
    jsonschema.validate(yaml.safe_load(path.read_text()), task_schema(SKILLS))


def test_schema_rejects_what_the_validator_rejects():
    schema = task_schema(SKILLS)
    jsonschema.Draft202012Validator.check_schema(schema)
    for name in ("missing_memory.yaml", "unknown_skill.yaml", "out_of_range.yaml", "bad_policy.yaml"):
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(yaml.safe_load((BROKEN / name).read_text()), schema)
    assert schema["$defs"]["skill_detect"]["properties"]["detect"]["properties"]["min_score"]["anyOf"][0] == {
        "type": "number", "minimum": 0.0, "maximum": 1.0, "description": "lowest classifier score accepted",
        "default": 0.5}


def test_cli_schema_and_show(capsys):
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert "skill_manipulate" in schema["$defs"]
    assert main(["show", str(ROOT / "tasks" / "mount_bulb.yaml")]) == 0
    out = capsys.readouterr().out
    assert "sequence 'mount bulb' (memory)" in out
    assert "├── detect 'find bulb' label=bulb" in out
    assert "manipulate 'screw bulb in' primitive=rotation" in out
    assert main(["show", "--dot", str(ROOT / "tasks" / "mount_bulb.yaml")]) == 0
    dot = capsys.readouterr().out
    assert dot.startswith('digraph "mount_bulb" {') and dot.rstrip().endswith("}")
    assert dot.count(" -> ") == 11 and "find bulb\\n[detect]" in dot
    assert main(["show", str(BROKEN / "unknown_skill.yaml")]) == 2
    assert "unknown skill 'detcet'" in capsys.readouterr().err
